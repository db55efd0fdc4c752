"""Measure tracks against the simulator's ground-truth tracks: a tracker's (LK), a trained trajectory
model's (``mate_track``) on held-out videos, and the labelling throughput.

Both measurements query, every ``window_stride`` frames, ground-truth points visible at the window's first
frame and compare the tracks over the next ``horizon - 1`` frames with the truth, in pixels of the stored
video, where the point is truly visible (steps past the episode end are not scored).
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_mate.feature_keys import camera_name
from lerobot_mate.recording import ground_truth_camera, load_ground_truth
from lerobot_mate.text_encoder import load_text_encoder
from lerobot_mate.tracks.annotate import annotate_dataset, decode_episode, video_cameras
from lerobot_mate.tracks.backends import future_window_indices
from lerobot_mate.tracks.config import TrackLabelConfig
from lerobot_mate.tracks.draw import draw_tracks
from lerobot_mate.tracks.lk import LKConfig, LKTracker
from lerobot_mate.tracks.queries import double_grid

if TYPE_CHECKING:
    from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy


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


def camera_ground_truth(root: str | Path, episode_index: int, video_key: str) -> tuple[np.ndarray, np.ndarray]:
    """(xy (N, M, 2), visible (N, M)) of one episode and camera of a dataset recorded with ground truth."""
    ground_truth = load_ground_truth(root, episode_index)
    camera = ground_truth_camera(video_key)
    if camera not in ground_truth:
        raise KeyError(
            f"Episode {episode_index} of {root} has ground-truth tracks for cameras {sorted(ground_truth)}, "
            f"not for {camera!r} ({video_key})."
        )
    return ground_truth[camera]


def query_windows(
    visible: np.ndarray, window_stride: int, max_points: int, rng: np.random.Generator
) -> list[tuple[int, np.ndarray]]:
    """(start frame, queried ground-truth point ids) every ``window_stride`` frames: up to ``max_points`` of
    the points visible at the start, in random order (none where no point is visible)."""
    return [
        (start, rng.permutation(np.flatnonzero(visible[start]))[:max_points])
        for start in range(0, len(visible), window_stride)
    ]


def window_errors(
    predicted: np.ndarray, xy: np.ndarray, visible: np.ndarray, start: int, ids: np.ndarray, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel error of one window's tracks against the ground truth at the steps inside the episode.

    Args:
        predicted: (T, C, 2) tracks of the points ``ids`` queried at frame ``start``, step 0 = the query.
        xy, visible: the episode's ground truth, (N, M, 2) in [0, 1] and (N, M).
        size: (height, width) of the video in pixels.

    Returns:
        steps (S,) = 1 .. min(T, N - start) - 1, error (S, C) in pixels, truly visible (S, C).
    """
    height, width = size
    steps = np.arange(1, min(len(predicted), len(xy) - start))
    truth_xy = xy[start + steps][:, ids]  # (S, C, 2)
    error = np.linalg.norm((predicted[steps] - truth_xy) * [width, height], axis=-1)
    return steps, error, visible[start + steps][:, ids]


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
    image_sizes = {}
    for episode_index in range(_episode_count(dataset, max_episodes)):
        for camera, video_key in cameras.items():
            frames = decode_episode(dataset, episode_index, video_key)
            n_frames, height, width = frames.shape[:3]
            image_sizes[camera] = [height, width]
            xy, visible = camera_ground_truth(root, episode_index, video_key)
            windows = query_windows(visible, window_stride, max_points_per_window, rng)
            point_ids = [np.zeros(0, dtype=int)] * n_frames
            for start, ids in windows:
                point_ids[start] = ids
            queries = [xy[start, ids] for start, ids in enumerate(point_ids)]
            tracks, tracked = tracker.track_windows(frames, queries, horizon)
            total = totals[camera]
            for start, ids in windows:
                steps, error, truth_visible = window_errors(
                    tracks[start].transpose(1, 0, 2), xy, visible, start, ids, (height, width)
                )
                if not error.size:
                    continue
                lk_visible = tracked[start][:, steps].T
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


def _episode_count(dataset: LeRobotDataset, max_episodes: int | None) -> int:
    total = dataset.meta.total_episodes
    return total if max_episodes is None else min(max_episodes, total)


# A point-step counts as moving when the truth lies this far from the query (pixels of the stored video): well
# beyond LK's median error on these videos (0.4-0.5 px), so the subset is motion, not label noise.
MOVING_MIN_PX = 2.0


@dataclass
class TrackErrorTally:
    """Pixel errors at truly visible steps, overall and per horizon step, of a model and of zero motion
    (every point staying at its query: the error a model that learned no motion gets).

    Zero motion's error is the point's true displacement, so it also picks out the moving point-steps
    (``MOVING_MIN_PX``): most queried points are static scene points, where standing still is exact and the
    overall error says little about whether motion was learned."""

    errors: list[np.ndarray] = field(default_factory=list)
    zero_motion: list[np.ndarray] = field(default_factory=list)
    per_step: dict[int, list[np.ndarray]] = field(default_factory=dict)
    n_windows: int = 0
    episodes: list[int] = field(default_factory=list)  # the video of each window
    # The model's tracks of the policy's query grid at each window's frame, as (T, G, 2) pixel offsets from the
    # grid, and their video
    grid_offsets: list[np.ndarray] = field(default_factory=list)
    grid_episodes: list = field(default_factory=list)  # merged tallies key them by (tally, video)

    def add(self, steps: np.ndarray, error: np.ndarray, zero_motion: np.ndarray, visible: np.ndarray,
            episode: int = 0) -> None:  # fmt: skip
        """One window of video ``episode``: steps (S,), errors (S, C) of the model and of zero motion, truly
        visible (S, C)."""
        self.n_windows += 1
        self.episodes.append(episode)
        self.errors.append(error[visible])
        self.zero_motion.append(zero_motion[visible])
        for row, step in enumerate(steps):
            self.per_step.setdefault(int(step), []).append(error[row][visible[row]])

    def add_grid(self, offsets: np.ndarray, episode: int = 0) -> None:
        """The model's tracks of the policy's query grid from one frame of video ``episode``: (T, G, 2) pixel
        offsets from the grid points."""
        self.grid_offsets.append(offsets)
        self.grid_episodes.append(episode)

    def grid_spread(self, seed: int = 0) -> dict[str, float]:
        """How much the grid's predicted tracks depend on the frame, which is all a guided policy can read from
        them: ``grid_frame_spread_px``, the mean distance (per point and horizon step) between the tracks
        predicted from a frame and from another frame of the same video (a random pairing within each video:
        same task and scene, so only the frame differs), and ``grid_motion_px``, their mean distance from the
        queries (step 0 included). Zero motion scores 0 on both."""
        by_episode: dict = {}
        for episode, offsets in zip(self.grid_episodes, self.grid_offsets, strict=True):
            by_episode.setdefault(episode, []).append(offsets)
        rng = np.random.default_rng(seed)
        spreads, motions = [], []
        for windows in by_episode.values():
            stacked = np.stack(windows)  # (W, T, G, 2)
            motions.append(np.linalg.norm(stacked, axis=-1).ravel())
            if len(windows) > 1:
                # a random cyclic shift: every window is paired with another one of its video
                other = (np.arange(len(windows)) + rng.integers(1, len(windows))) % len(windows)
                spreads.append(np.linalg.norm(stacked - stacked[other], axis=-1).ravel())
        return {
            "grid_frame_spread_px": float(np.concatenate(spreads).mean()) if spreads else float("nan"),
            "grid_motion_px": float(np.concatenate(motions).mean()) if motions else float("nan"),
        }

    def merged(self, *others: TrackErrorTally) -> TrackErrorTally:
        total = TrackErrorTally()
        for index, tally in enumerate((self, *others)):
            total.errors += tally.errors
            total.zero_motion += tally.zero_motion
            total.grid_offsets += tally.grid_offsets
            total.grid_episodes += [(index, episode) for episode in tally.grid_episodes]  # cameras never pair
            for step, errors in tally.per_step.items():
                total.per_step.setdefault(step, []).extend(errors)
            total.n_windows += tally.n_windows
            total.episodes += tally.episodes
        return total

    def per_episode_mean(self, errors: list[np.ndarray] | None = None) -> dict[int, float]:
        """Mean pixel error over each video's scored point-steps: the unit two models are compared on (the same
        windows and query points of the same held-out video). ``errors``: a subset of each window's errors
        (default: all of them); videos with none are left out."""
        grouped: dict[int, list[np.ndarray]] = {}
        for episode, window in zip(self.episodes, self.errors if errors is None else errors, strict=True):
            grouped.setdefault(episode, []).append(window)
        return {episode: float(np.concatenate(parts).mean())
                for episode, parts in sorted(grouped.items()) if sum(map(len, parts))}  # fmt: skip

    def summary(self) -> dict:
        """``median_px``/``p90_px``/``mean_px``, ``zero_motion_*`` the same for zero motion, ``per_step_median_px``
        (steps ahead -> median; step 0, the query, is not scored), ``per_episode_mean_px`` (video index -> mean),
        ``n_errors`` and ``n_windows``; ``moving_*``, ``moving_zero_motion_*``, ``moving_fraction`` and
        ``per_episode_moving_mean_px`` the same over the moving point-steps (truth over ``MOVING_MIN_PX`` from
        the query); :meth:`grid_spread`'s two keys."""
        n_errors = int(sum(map(len, self.errors)))
        masks = [motion > MOVING_MIN_PX for motion in self.zero_motion]
        moving = [errors[mask] for errors, mask in zip(self.errors, masks, strict=True)]
        moving_truth = [motion[mask] for motion, mask in zip(self.zero_motion, masks, strict=True)]
        return {
            "n_windows": self.n_windows,
            "n_errors": n_errors,
            **_percentiles(self.errors, ""),
            **_percentiles(self.zero_motion, "zero_motion_"),
            "per_step_median_px": {step: _percentiles(self.per_step[step], "")["median_px"]
                                   for step in sorted(self.per_step)},  # fmt: skip
            "per_episode_mean_px": self.per_episode_mean(),
            "moving_min_px": MOVING_MIN_PX,
            "moving_fraction": sum(map(len, moving)) / n_errors if n_errors else float("nan"),
            **_percentiles(moving, "moving_"),
            **_percentiles(moving_truth, "moving_zero_motion_"),
            "per_episode_moving_mean_px": self.per_episode_mean(moving),
            **self.grid_spread(),
        }


def evaluate_track_model(
    policy: MATETrackPolicy,
    repo_id: str,
    root: str | Path,
    window_stride: int = 4,
    max_points_per_window: int | None = None,
    max_episodes: int | None = None,
    seed: int = 0,
    batch_size: int = 32,
    video_backend: str | None = None,
    query_grid: int = 4,
) -> dict[str, dict]:
    """A trained trajectory model's track error on videos recorded with ground truth (held-out ones: the
    model never saw them), per camera the model was trained on and over all of them.

    For every window (``window_stride`` frames apart) the model sees the frame, the episode's task string and
    up to ``max_points_per_window`` (default: the model's ``num_track_points``) ground-truth points visible
    there, and predicts their tracks over its horizon T; scored at steps 1..T-1 inside the episode where the
    point is truly visible, in pixels of the stored video. From the same frames the model also predicts the tracks
    of the double grid a ``mate`` policy queries (``query_grid``, the policy's default 4), for
    :meth:`TrackErrorTally.grid_spread`.

    Returns:
        ``{camera or "all": {...}}``: :meth:`TrackErrorTally.summary` plus ``image_size`` (height, width).
    """
    dataset = LeRobotDataset(repo_id, root=root, video_backend=video_backend)
    missing = sorted(set(policy.config.image_features) - set(dataset.meta.video_keys))
    if missing:
        raise ValueError(
            f"The trajectory model was trained on cameras {sorted(policy.config.image_features)}, but the dataset "
            f"at {root} has no video for {missing} (its videos: {dataset.meta.video_keys})."
        )
    n_points = max_points_per_window or policy.config.num_track_points
    rng = np.random.default_rng(seed)
    policy.eval()
    tallies = {key: TrackErrorTally() for key in policy.config.image_features}
    image_sizes = {}
    for episode_index in range(_episode_count(dataset, max_episodes)):
        task = dataset.meta.episodes[episode_index]["tasks"][0]
        for video_key, tally in tallies.items():
            frames = decode_episode(dataset, episode_index, video_key)
            image_sizes[video_key] = list(frames.shape[1:3])
            xy, visible = camera_ground_truth(root, episode_index, video_key)
            windows = [w for w in query_windows(visible, window_stride, n_points, rng) if len(w[1])]
            predicted = predict_windows(policy, frames, xy, windows, task, n_points, batch_size)
            for (start, ids), tracks in zip(windows, predicted, strict=True):
                steps, error, truth_visible = window_errors(tracks, xy, visible, start, ids, frames.shape[1:3])
                if not error.size:
                    continue
                stay = np.broadcast_to(xy[start, ids], tracks.shape)
                _, zero_motion, _ = window_errors(stay, xy, visible, start, ids, frames.shape[1:3])
                tally.add(steps, error, zero_motion, truth_visible, episode=episode_index)
            starts = [start for start, _ in windows]
            for offsets in predict_grid_offsets(policy, frames, starts, task, query_grid, batch_size):
                tally.add_grid(offsets, episode=episode_index)
    results = {}
    for video_key, tally in tallies.items():
        results[camera_name(video_key)] = {"image_size": image_sizes.get(video_key), **tally.summary()}
    first, *rest = tallies.values()
    results["all"] = {"image_size": sorted({tuple(s) for s in image_sizes.values()}), **first.merged(*rest).summary()}
    return results


def predict_windows(
    policy: MATETrackPolicy,
    frames: np.ndarray,
    xy: np.ndarray,
    windows: list[tuple[int, np.ndarray]],
    task: str,
    n_points: int,
    batch_size: int = 32,
) -> list[np.ndarray]:
    """The model's tracks (T, C, 2) of each window's queried points ``xy[start, ids]``, from ``frames[start]``.

    Each window is queried with exactly ``n_points`` points, its C <= ``n_points`` points repeated to fill up
    (training draws its queries with replacement too), so windows batch together; the repeats are dropped."""
    device = next(policy.parameters()).device
    cfg = policy.config.track_transformer
    text = load_text_encoder(cfg.text_encoder, cfg.text_pooling)([task]).to(device)  # (1, D)
    out = []
    for first in range(0, len(windows), batch_size):
        chunk = windows[first : first + batch_size]
        images = torch.from_numpy(frames[[start for start, _ in chunk]]).permute(0, 3, 1, 2).float() / 255
        queries = torch.from_numpy(np.stack([xy[start, np.resize(ids, n_points)] for start, ids in chunk]))
        tracks = policy.predict_tracks(images.to(device), text.expand(len(chunk), -1), queries.float().to(device))
        tracks = tracks[:, 0].cpu().numpy()  # (B, T, n_points, 2)
        out += [window[:, : len(ids)] for window, (_, ids) in zip(tracks, chunk, strict=True)]
    return out


def predict_grid_offsets(
    policy: MATETrackPolicy, frames: np.ndarray, starts: list[int], task: str, query_grid: int, batch_size: int = 32
) -> list[np.ndarray]:
    """The model's tracks of the double grid (``query_grid``) from each frame ``frames[start]``, as (T, G, 2)
    offsets from the grid in pixels."""
    grid = double_grid(query_grid)
    grid_windows = [(start, np.arange(len(grid))) for start in starts]
    tracks = predict_windows(policy, frames, np.broadcast_to(grid, (len(frames), *grid.shape)), grid_windows, task,
                             len(grid), batch_size)  # fmt: skip
    height, width = frames.shape[1:3]
    return [(window - grid) * [width, height] for window in tracks]


def draw_predicted_vs_true(
    policy: MATETrackPolicy,
    repo_id: str,
    root: str | Path,
    episode_index: int = 0,
    video_key: str | None = None,
    n_windows: int = 4,
    max_points: int = 16,
    scale: int = 4,
    seed: int = 0,
    video_backend: str | None = None,
) -> np.ndarray:
    """A picture of one episode: ``n_windows`` evenly spaced frames, the true tracks of points visible there on
    top, the model's predicted tracks of the same points below (the same colour per point in both rows).

    ``video_key`` defaults to the model's first camera. Returns an RGB uint8 image."""
    dataset = LeRobotDataset(repo_id, root=root, video_backend=video_backend)
    video_key = video_key or next(iter(policy.config.image_features))
    frames = decode_episode(dataset, episode_index, video_key)
    xy, visible = camera_ground_truth(root, episode_index, video_key)
    horizon = policy.config.track_transformer.num_track_ts
    rng = np.random.default_rng(seed)
    starts = np.linspace(0, max(len(frames) - horizon, 0), n_windows).round().astype(int)
    windows = [(int(start), rng.permutation(np.flatnonzero(visible[start]))[:max_points]) for start in starts]
    task = dataset.meta.episodes[episode_index]["tasks"][0]
    predicted = predict_windows(policy, frames, xy, windows, task, max_points)
    inside = future_window_indices(len(frames), horizon)
    columns = []
    for (start, ids), tracks in zip(windows, predicted, strict=True):
        truth = draw_tracks(frames[start], xy[inside[start]][:, ids], visible[inside[start]][:, ids], scale=scale)
        guess = draw_tracks(frames[start], tracks, np.ones(tracks.shape[:2], bool), scale=scale)
        columns.append(np.concatenate([_label(truth, f"truth t={start}"), _label(guess, "predicted")], axis=0))
    return np.concatenate(columns, axis=1)


def _label(image: np.ndarray, text: str) -> np.ndarray:
    cv2.putText(image, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    return image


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
