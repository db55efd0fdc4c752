"""Tracker backends: each proposes candidate tracks for every window of one episode and camera.

A backend returns, per start frame ``t``, candidate tracks (C_t, T, 2) normalised to [0, 1] and
their visibility (C_t, T) for the window ``[t, t + T)`` (steps past the episode end repeat its last
frame); :func:`lerobot_mate.tracks.queries.select_tracks` then keeps the stored point pool.

- ``lk``: OpenCV pyramidal Lucas-Kanade from a double grid plus random query points (CPU, default).
- ``sim``: the exact simulator tracks recorded next to the dataset by :mod:`lerobot_mate.recording`.
- ``cotracker``: Meta's CoTracker (``cotracker`` package) with weights the user supplies.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from lerobot_mate.recording import ground_truth_camera, load_ground_truth
from lerobot_mate.tracks.config import TrackLabelConfig
from lerobot_mate.tracks.lk import LKConfig, LKTracker
from lerobot_mate.tracks.queries import double_grid, sample_queries

BACKENDS = ("lk", "sim", "cotracker")


def future_window_indices(n_frames: int, horizon: int) -> np.ndarray:
    """(N, T) frame index of each window step, the episode end padded by repeating the last frame."""
    return np.minimum(np.arange(n_frames)[:, None] + np.arange(horizon)[None], n_frames - 1)


class TrackerBackend(Protocol):
    needs_frames: bool  # whether candidates() reads the decoded video

    def candidates(
        self,
        frames: np.ndarray | None,
        video_key: str,
        episode_index: int,
        horizon: int,
        rng: np.random.Generator,
    ) -> tuple[list[np.ndarray], list[np.ndarray]]: ...


class LKBackend:
    """Query the double grid and uniformly random points at every frame, track them with LK."""

    needs_frames = True

    def __init__(self, grid_size: int, n_random_queries: int, lk: LKConfig):
        self.grid = double_grid(grid_size)
        self.n_random_queries = n_random_queries
        self.tracker = LKTracker(lk)

    def candidates(self, frames, video_key, episode_index, horizon, rng):
        queries = [sample_queries(self.grid, self.n_random_queries, rng) for _ in range(len(frames))]
        return self.tracker.track_windows(frames, queries, horizon)


class SimBackend:
    """Windows of the recorded ground truth; each point visible at the window start is a candidate."""

    needs_frames = False

    def __init__(self, dataset_root: str | Path):
        self.dataset_root = Path(dataset_root)

    def candidates(self, frames, video_key, episode_index, horizon, rng):
        ground_truth = load_ground_truth(self.dataset_root, episode_index)
        camera = ground_truth_camera(video_key)
        if camera not in ground_truth:
            raise KeyError(
                f"Episode {episode_index} of {self.dataset_root} has ground-truth tracks for cameras "
                f"{sorted(ground_truth)}, not for {camera!r}."
            )
        xy, visible = ground_truth[camera]  # (N, M, 2), (N, M)
        windows = future_window_indices(len(xy), horizon)
        # (N, T, M, ...) -> per window (M, T, ...)
        return list(xy[windows].transpose(0, 2, 1, 3)), list(visible[windows].transpose(0, 2, 1))


class CoTrackerBackend:
    """CoTracker on each window clip, from the same queries as ``lk``; needs the ``cotracker`` package."""

    needs_frames = True

    def __init__(self, weights: str | Path | None, device: str, grid_size: int, n_random_queries: int):
        if weights is None or not Path(weights).is_file():
            raise FileNotFoundError(
                f"The cotracker backend needs a CoTracker checkpoint file (--cotracker_weights), got "
                f"{weights!r}; nothing is downloaded at run time. Use --backend=lk to label on a CPU."
            )
        try:
            from cotracker.predictor import CoTrackerPredictor
        except ImportError as error:
            raise ImportError(
                "The cotracker backend needs Meta's co-tracker package (install it from its repository)."
            ) from error
        import torch

        self._torch = torch
        self.device = device
        self.model = CoTrackerPredictor(checkpoint=str(weights)).to(device)
        self.grid = double_grid(grid_size)
        self.n_random_queries = n_random_queries

    def candidates(self, frames, video_key, episode_index, horizon, rng):
        torch = self._torch
        n_frames, height, width = frames.shape[:3]
        video = torch.from_numpy(frames).permute(0, 3, 1, 2).float().to(self.device)  # (N, 3, H, W), 0-255
        size = np.array([width, height], dtype=np.float32)
        windows = future_window_indices(n_frames, horizon)
        tracks, visible = [], []
        for start in range(n_frames):
            points = sample_queries(self.grid, self.n_random_queries, rng)
            end = min(start + horizon, n_frames)
            # CoTracker's pixel centres are at integer coordinates, ours at i + 0.5.
            query = np.concatenate([np.zeros((len(points), 1), np.float32), points * size - 0.5], axis=1)
            clip_tracks, clip_visible = self.model(
                video[None, start:end], queries=torch.from_numpy(query)[None].to(self.device)
            )  # (1, L, C, 2), (1, L, C)
            steps = windows[start] - start
            tracks.append(
                np.clip((clip_tracks[0, steps].cpu().numpy().transpose(1, 0, 2) + 0.5) / size, 0.0, 1.0)
            )
            visible.append(clip_visible[0, steps].cpu().numpy().T.astype(bool))
        return tracks, visible


def make_backend(config: TrackLabelConfig, dataset_root: str | Path) -> TrackerBackend:
    """The backend named by ``config.backend``; fails before any work when it cannot run."""
    if config.backend == "lk":
        return LKBackend(config.grid_size, config.n_random_queries, config.lk)
    if config.backend == "sim":
        return SimBackend(dataset_root)
    if config.backend == "cotracker":
        return CoTrackerBackend(
            config.cotracker_weights, config.cotracker_device, config.grid_size, config.n_random_queries
        )
    raise ValueError(f"Unknown tracker backend {config.backend!r}: expected one of {BACKENDS}.")
