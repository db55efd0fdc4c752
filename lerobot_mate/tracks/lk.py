"""OpenCV pyramidal Lucas-Kanade point tracking over short windows, on a CPU.

Every window starts at its own frame with its own query points and follows them ``horizon - 1``
frames forward. A point is lost (and stays lost for the rest of its window, its position frozen)
when LK fails, when tracking it back one frame misses where it came from by more than
``fb_threshold`` pixels (forward-backward consistency), or when it leaves the frame.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class LKConfig:
    """OpenCV ``calcOpticalFlowPyrLK`` settings.

    Args:
        win_size: side of the LK search window at each pyramid level, in pixels.
        max_level: number of pyramid levels above the full image (0 = no pyramid).
        fb_threshold: largest forward-backward error, in pixels, of a point still considered tracked.
        min_eigen_threshold: OpenCV's ``minEigThreshold``: points in flatter patches are lost
            (textureless regions cannot be tracked).
        max_iterations: LK iterations per level.
        epsilon: LK stops iterating once a step is smaller than this, in pixels.
    """

    win_size: int = 9
    max_level: int = 3
    fb_threshold: float = 1.0
    min_eigen_threshold: float = 1e-3
    max_iterations: int = 30
    epsilon: float = 0.01


class LKTracker:
    """Forward LK tracking of many windows of one video, batched per frame pair.

    All windows that cross the same pair of frames are tracked in one OpenCV call, so a video costs
    2 (N - 1) calls whatever the number of windows.
    """

    def __init__(self, config: LKConfig | None = None):
        self.config = config or LKConfig()
        c = self.config
        self._lk_params = {
            "winSize": (c.win_size, c.win_size),
            "maxLevel": c.max_level,
            "criteria": (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, c.max_iterations, c.epsilon),
            "minEigThreshold": c.min_eigen_threshold,
        }

    def _flow(self, source: np.ndarray, target: np.ndarray, points: np.ndarray):
        moved, status, _ = cv2.calcOpticalFlowPyrLK(
            source, target, points.reshape(-1, 1, 2), None, **self._lk_params
        )
        return moved.reshape(-1, 2), status.reshape(-1).astype(bool)

    def track_windows(
        self, frames: np.ndarray, queries: Sequence[np.ndarray], horizon: int
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Track ``queries[t]`` from frame ``t`` over the window ``[t, t + horizon)``.

        Args:
            frames: (N, H, W, 3) uint8 RGB video.
            queries: for each start frame ``t`` < N, (C_t, 2) normalised points (C_t may be 0).
            horizon: window length T.

        Returns:
            Per start frame, tracks (C_t, T, 2) normalised and clipped to [0, 1], and visibility
            (C_t, T) bool. Steps past the last frame repeat the last frame's values.
        """
        n_frames, height, width = frames.shape[:3]
        if len(queries) != n_frames:
            raise ValueError(f"Expected one query array per frame ({n_frames}), got {len(queries)}.")
        size = np.array([width, height], dtype=np.float32)
        # OpenCV puts pixel centres at integer coordinates; ours are at i + 0.5.
        positions = [
            np.repeat((np.asarray(q, np.float32) * size - 0.5)[:, None], horizon, axis=1) for q in queries
        ]
        alive = [np.zeros((len(q), horizon), dtype=bool) for q in queries]
        for start in range(n_frames):
            alive[start][:, 0] = True
        grays = [cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY) for frame in frames]
        for source in range(n_frames - 1):
            # Windows that are at frame `source` and still have a step to go.
            starts = range(max(0, source - horizon + 2), source + 1)
            slots = [(start, np.flatnonzero(alive[start][:, source - start])) for start in starts]
            slots = [(start, idx) for start, idx in slots if len(idx)]
            if not slots:
                continue
            points = np.concatenate([positions[start][idx, source - start] for start, idx in slots])
            moved, forward_ok = self._flow(grays[source], grays[source + 1], points)
            back, backward_ok = self._flow(grays[source + 1], grays[source], moved)
            inside = np.all((moved >= -0.5) & (moved < size - 0.5), axis=1)
            tracked = (
                forward_ok
                & backward_ok
                & inside
                & (np.linalg.norm(back - points, axis=1) <= self.config.fb_threshold)
            )
            offset = 0
            for start, idx in slots:
                step = source + 1 - start
                ok = tracked[offset : offset + len(idx)]
                # Lost points keep their last position for the rest of the window.
                positions[start][idx, step:] = np.where(
                    ok[:, None, None],
                    moved[offset : offset + len(idx), None],
                    positions[start][idx, step - 1 : step],
                )
                alive[start][idx, step] = ok
                offset += len(idx)
        for start in range(n_frames):
            last = n_frames - 1 - start
            if last < horizon - 1:  # window runs past the episode end: repeat its last frame
                alive[start][:, last + 1 :] = alive[start][:, last : last + 1]
        tracks = [np.clip((p + 0.5) / size, 0.0, 1.0) for p in positions]
        return tracks, alive
