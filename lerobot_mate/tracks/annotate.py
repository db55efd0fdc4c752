"""Label any LeRobotDataset's videos with point tracks: the trajectory-pretraining processor.

The output is a new LeRobotDataset holding every feature of the input plus, for each video key
``observation.images.<camera>`` (``observation.image`` is camera ``img``, and "image" in a camera
name is spelled "img", see ``lerobot_mate.feature_keys.camera_name``):

- ``observation.tracks.<camera>``: float32 ``(T, P, 2)``, the P tracks over frames [t, t + T) of
  frame t, normalised to [0, 1] (x / width, y / height); the episode end is padded by repeating
  its last frame;
- ``observation.track_vis.<camera>``: float32 ``(T, P)``, 1.0 where the point is visible, else 0.0.

Their statistics (per coordinate) are written to ``meta/stats.json``. The input is only read.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.compute_stats import RunningQuantileStats
from lerobot.datasets.dataset_tools import add_features
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.utils import write_stats
from lerobot.datasets.video_utils import decode_video_frames
from tqdm.auto import tqdm

from lerobot_mate.dataset_check import check_dataset
from lerobot_mate.feature_keys import camera_name, track_vis_key, tracks_key
from lerobot_mate.recording import atomic_output_dir
from lerobot_mate.tracks.backends import TrackerBackend, make_backend
from lerobot_mate.tracks.config import TrackLabelConfig
from lerobot_mate.tracks.queries import double_grid, select_tracks

# Frames decoded at once: bounds the float32 copy LeRobot's decoders return.
DECODE_CHUNK = 128


def video_cameras(meta: LeRobotDatasetMetadata) -> dict[str, str]:
    """``{camera: video key}``, cameras named as the trajectory model spells them; raises without videos."""
    if not meta.video_keys:
        kinds = {key: feature["dtype"] for key, feature in meta.features.items()}
        raise ValueError(
            f"The dataset at {meta.root} has no video features (dtype 'video'), so there is nothing to "
            f"track. Its features are {kinds}."
        )
    return {camera_name(key): key for key in meta.video_keys}


def decode_episode(dataset: LeRobotDataset, episode_index: int, video_key: str) -> np.ndarray:
    """All frames of one episode of one video key, (N, H, W, 3) uint8, through LeRobot's decoders."""
    meta = dataset.meta
    episode = meta.episodes[episode_index]
    start, end = episode["dataset_from_index"], episode["dataset_to_index"]
    # The frame timestamps within the episode, shifted to where the episode starts in its video file.
    timestamps = dataset.hf_dataset.with_format("numpy", columns=["timestamp"])[start:end]["timestamp"]
    timestamps = timestamps + episode[f"videos/{video_key}/from_timestamp"]
    path = meta.root / meta.get_video_file_path(episode_index, video_key)
    chunks = []
    for first in range(0, len(timestamps), DECODE_CHUNK):
        try:
            frames = decode_video_frames(
                path,
                timestamps[first : first + DECODE_CHUNK].tolist(),
                dataset.tolerance_s,
                dataset.video_backend,
            )  # (n, 3, H, W) float32 in [0, 1]
        except Exception as error:  # the decoders' own messages ("Failed to open input buffer") name no file
            raise RuntimeError(
                f"Could not decode episode {episode_index} of {video_key} from {path} ({error}); run "
                f"scripts/check_dataset.py {meta.root} to find damaged files."
            ) from error
        chunks.append((frames * 255).round().to(torch.uint8).permute(0, 2, 3, 1).numpy())
    return np.concatenate(chunks)


def load_episode_tracks(
    dataset: LeRobotDataset, episode_index: int, camera: str
) -> tuple[np.ndarray, np.ndarray]:
    """The stored labels of one episode and camera: tracks (N, T, P, 2) and visibility (N, T, P)."""
    keys = [tracks_key(camera), track_vis_key(camera)]
    missing = [key for key in keys if key not in dataset.meta.features]
    if missing:
        raise KeyError(
            f"The dataset at {dataset.root} has no {missing}; label it with scripts/annotate_tracks.py first."
        )
    episode = dataset.meta.episodes[episode_index]
    rows = dataset.hf_dataset.with_format("numpy", columns=keys)[
        episode["dataset_from_index"] : episode["dataset_to_index"]
    ]
    return rows[keys[0]].astype(np.float32), rows[keys[1]].astype(np.float32)


def label_episode(
    backend: TrackerBackend,
    frames: np.ndarray | None,
    video_key: str,
    episode_index: int,
    config: TrackLabelConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Tracks (N, T, P, 2) float32 and visibility (N, T, P) float32 of one episode and video key."""
    candidate_tracks, candidate_visible = backend.candidates(
        frames, video_key, episode_index, config.horizon, rng
    )
    grid = double_grid(config.grid_size)
    tracks, visible = [], []
    for window_tracks, window_visible in zip(candidate_tracks, candidate_visible, strict=True):
        chosen = select_tracks(window_tracks, window_visible, grid, config.n_points, config.min_motion, rng)
        tracks.append(window_tracks[chosen].transpose(1, 0, 2))  # (T, P, 2)
        visible.append(window_visible[chosen].T)  # (T, P)
    return np.stack(tracks).astype(np.float32), np.stack(visible).astype(np.float32)


def _feature_stats(running: RunningQuantileStats, n_frames: int) -> dict[str, np.ndarray]:
    stats = running.get_statistics()
    stats["count"] = np.array([n_frames])
    return stats


def annotate_dataset(
    repo_id: str,
    root: str | Path,
    output_root: str | Path,
    output_repo_id: str | None = None,
    config: TrackLabelConfig | None = None,
    overwrite: bool = False,
) -> LeRobotDataset:
    """Write a copy of the dataset at ``root`` with point-track labels at ``output_root``.

    Args:
        repo_id: the input's repo id (a label for local datasets).
        root: the input dataset's folder; only read.
        output_root: folder of the new dataset; must not exist unless ``overwrite``. The copy is built in
            a temporary sibling and moved here only when complete, so a failure leaves any previous
            dataset at ``output_root`` as it was.
        output_repo_id: the new dataset's repo id; default ``<repo_id>_tracks``.
        config: labelling settings.
        overwrite: replace an existing dataset at ``output_root`` (once the new one is complete).

    Returns:
        The new dataset.
    """
    config = config or TrackLabelConfig()
    root, output_root = Path(root).resolve(), Path(output_root).resolve()
    if output_root == root or root in output_root.parents or output_root in root.parents:
        raise ValueError(
            f"output_root {output_root} must lie outside the input dataset {root} (never modified)."
        )
    check_dataset(root)  # names a missing or damaged file before LeRobot would fall through to the hub
    dataset = LeRobotDataset(repo_id, root=root, video_backend=config.video_backend)
    cameras = video_cameras(dataset.meta)
    backend = make_backend(config, root)
    output_repo_id = output_repo_id or f"{repo_id}_tracks"
    with atomic_output_dir(output_root, overwrite) as staging:
        _write_labelled_copy(dataset, cameras, backend, config, staging, output_repo_id)
    return LeRobotDataset(output_repo_id, root=output_root, video_backend=config.video_backend)


def _write_labelled_copy(
    dataset: LeRobotDataset,
    cameras: dict[str, str],
    backend: TrackerBackend,
    config: TrackLabelConfig,
    output_root: Path,
    output_repo_id: str,
) -> None:
    """Label every episode and camera, then write the input plus the labels and their stats at ``output_root``."""
    rng = np.random.default_rng(config.seed)
    labels: dict[str, dict[int, np.ndarray]] = {}
    running = {}
    for camera in cameras:
        for key in (tracks_key(camera), track_vis_key(camera)):
            labels[key], running[key] = {}, RunningQuantileStats()
    for episode_index in tqdm(range(dataset.meta.total_episodes), desc="labelling tracks", unit="ep"):
        for camera, video_key in cameras.items():
            frames = decode_episode(dataset, episode_index, video_key) if backend.needs_frames else None
            tracks, visible = label_episode(backend, frames, video_key, episode_index, config, rng)
            labels[tracks_key(camera)][episode_index] = tracks
            labels[track_vis_key(camera)][episode_index] = visible
            running[tracks_key(camera)].update(tracks.reshape(-1, 2))
            running[track_vis_key(camera)].update(visible.reshape(-1, 1))

    horizon, n_points = config.horizon, config.n_points
    new_features = {}
    for camera in cameras:
        new_features[tracks_key(camera)] = {
            "dtype": "float32",
            "shape": (horizon, n_points, 2),
            "names": ["time", "point", "xy"],
        }
        new_features[track_vis_key(camera)] = {
            "dtype": "float32",
            "shape": (horizon, n_points),
            "names": ["time", "point"],
        }

    def lookup(key: str):
        return lambda row, episode_index, frame_index: labels[key][int(episode_index)][int(frame_index)]

    logging.info("Writing %s", output_root)
    labelled = add_features(
        dataset,
        {key: (lookup(key), info) for key, info in new_features.items()},
        output_dir=output_root,
        repo_id=output_repo_id,
    )
    # add_features copies the input's stats only; the normaliser needs the new features' too.
    stats = dict(labelled.meta.stats or {})
    for key in new_features:
        stats[key] = _feature_stats(running[key], dataset.meta.total_frames)
    write_stats(stats, output_root)
