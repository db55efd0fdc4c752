"""Measure a tracker against the simulator's ground-truth tracks, and the labelling throughput."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_mate.recording import ground_truth_camera, load_ground_truth
from lerobot_mate.tracks.annotate import annotate_dataset, decode_episode, video_cameras
from lerobot_mate.tracks.config import TrackLabelConfig
from lerobot_mate.tracks.lk import LKConfig, LKTracker


def _percentiles(errors: list[np.ndarray], prefix: str) -> dict[str, float]:
    errors = np.concatenate(errors) if errors else np.zeros(0)
    if not len(errors):
        return {
            f"{prefix}median_px": float("nan"),
            f"{prefix}p90_px": float("nan"),
            f"{prefix}mean_px": float("nan"),
        }
    return {
        f"{prefix}median_px": float(np.median(errors)),
        f"{prefix}p90_px": float(np.percentile(errors, 90)),
        f"{prefix}mean_px": float(errors.mean()),
    }


def _summary(
    tracked_errors: list[np.ndarray], visible_errors: list[np.ndarray], n_agree: int, n_steps: int, image_size
) -> dict:
    n_tracked, n_visible = sum(map(len, tracked_errors)), sum(map(len, visible_errors))
    return {
        "image_size": image_size,
        "n_errors": n_tracked,
        # Where the point is truly visible and LK still tracks it.
        **_percentiles(tracked_errors, ""),
        # Where the point is truly visible, LK's (frozen, once lost) position whatever its visibility.
        **_percentiles(visible_errors, "all_visible_"),
        "tracked_fraction": n_tracked / max(n_visible, 1),
        "visibility_accuracy": n_agree / max(n_steps, 1),
    }


def evaluate_lk(
    repo_id: str,
    root: str | Path,
    lk: LKConfig | None = None,
    horizon: int = 16,
    window_stride: int = 4,
    max_points_per_window: int = 64,
    max_episodes: int | None = None,
    seed: int = 0,
    video_backend: str | None = None,
) -> dict[str, dict]:
    """LK's pixel error against the recorded ground truth, per camera and over all cameras.

    Windows start every ``window_stride`` frames; their queries are up to
    ``max_points_per_window`` ground-truth points visible at the start, which LK then tracks
    ``horizon - 1`` frames forward. Errors are measured at steps 1..T-1 inside the episode where
    the point is truly visible and LK still tracks it, in pixels of the stored video.

    Returns:
        ``{camera or "all": {...}}`` with ``median_px``/``p90_px``/``mean_px`` where LK still tracks
        the point, ``all_visible_*`` the same over every truly visible step (lost points counted at
        their frozen position), ``tracked_fraction`` (share of truly visible steps LK still tracks),
        ``visibility_accuracy`` (LK visibility equal to the truth), ``n_errors`` and ``image_size``.
    """
    dataset = LeRobotDataset(repo_id, root=root, video_backend=video_backend)
    cameras = video_cameras(dataset.meta)
    tracker = LKTracker(lk)
    rng = np.random.default_rng(seed)
    totals = {camera: {"tracked": [], "visible": [], "agree": 0, "steps": 0} for camera in cameras}
    n_episodes = (
        dataset.meta.total_episodes
        if max_episodes is None
        else min(max_episodes, dataset.meta.total_episodes)
    )
    image_sizes = {}
    for episode_index in range(n_episodes):
        ground_truth = load_ground_truth(root, episode_index)
        for camera, video_key in cameras.items():
            frames = decode_episode(dataset, episode_index, video_key)
            n_frames, height, width = frames.shape[:3]
            image_sizes[camera] = [height, width]
            xy, visible = ground_truth[ground_truth_camera(video_key)]
            point_ids = [np.zeros(0, dtype=int)] * n_frames
            for start in range(0, n_frames, window_stride):
                ids = np.flatnonzero(visible[start])
                point_ids[start] = rng.permutation(ids)[:max_points_per_window]
            queries = [xy[start, ids] for start, ids in enumerate(point_ids)]
            tracks, tracked = tracker.track_windows(frames, queries, horizon)
            total = totals[camera]
            for start, ids in enumerate(point_ids):
                steps = np.arange(1, min(horizon, n_frames - start))
                if not len(ids) or not len(steps):
                    continue
                truth_xy = xy[start + steps][:, ids]  # (S, C, 2)
                truth_visible = visible[start + steps][:, ids]  # (S, C)
                lk_xy = tracks[start][:, steps].transpose(1, 0, 2)
                lk_visible = tracked[start][:, steps].T
                error = np.linalg.norm((lk_xy - truth_xy) * [width, height], axis=-1)
                total["tracked"].append(error[truth_visible & lk_visible])
                total["visible"].append(error[truth_visible])
                total["agree"] += int((truth_visible == lk_visible).sum())
                total["steps"] += truth_visible.size
    results = {
        camera: _summary(t["tracked"], t["visible"], t["agree"], t["steps"], image_sizes.get(camera))
        for camera, t in totals.items()
    }
    results["all"] = _summary(
        [e for t in totals.values() for e in t["tracked"]],
        [e for t in totals.values() for e in t["visible"]],
        sum(t["agree"] for t in totals.values()),
        sum(t["steps"] for t in totals.values()),
        sorted({tuple(s) for s in image_sizes.values()}),
    )
    return results


def measure_annotation_throughput(
    repo_id: str, root: str | Path, config: TrackLabelConfig | None = None
) -> dict:
    """Wall time of :func:`annotate_dataset` on the whole dataset (written to a temporary folder)."""
    dataset = LeRobotDataset(repo_id, root=root)
    n_frames, n_cameras = dataset.meta.total_frames, len(dataset.meta.video_keys)
    with tempfile.TemporaryDirectory() as scratch:
        began = time.perf_counter()
        annotate_dataset(repo_id, root, Path(scratch) / "labelled", config=config)
        seconds = time.perf_counter() - began
    return {
        "frames": n_frames,
        "cameras": n_cameras,
        "seconds": seconds,
        "frames_per_s": n_frames / seconds,
        "camera_frames_per_s": n_frames * n_cameras / seconds,
    }
