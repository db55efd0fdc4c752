"""Which points to track: query sampling and the per-window choice of the stored point pool.

Follows ATM's labelling (Wen et al. 2024, ``scripts/preprocess_libero.py``): a double grid of points plus random
points kept only where they move. Coordinates here are normalised, x / width and y / height in
[0, 1], the pixel ``(i, j)`` covering ``[i, i + 1) / W x [j, j + 1) / H``.
"""

import numpy as np


def double_grid(grid_size: int) -> np.ndarray:
    """ATM's ``sample_double_grid``: two offset ``grid_size x grid_size`` grids, (2 * grid_size**2, 2).

    One grid spans [0.05, 0.85]^2 and the other [0.15, 0.95]^2, so together they cover the image
    more evenly than one grid of the same size.
    """
    if grid_size < 1:
        return np.zeros((0, 2), dtype=np.float32)
    axis = np.linspace(0.05, 0.85, grid_size)
    grid = np.stack(np.meshgrid(axis, axis, indexing="xy"), axis=-1).reshape(-1, 2)
    return np.concatenate([grid, grid + 0.1]).astype(np.float32)


def sample_queries(grid: np.ndarray, n_random: int, rng: np.random.Generator) -> np.ndarray:
    """The grid followed by ``n_random`` uniformly random points, (G + n_random, 2) float32."""
    return np.concatenate([grid, rng.uniform(0.0, 1.0, (n_random, 2)).astype(np.float32)])


def track_motion(tracks: np.ndarray) -> np.ndarray:
    """Spread of each track over its window, sqrt(var_x + var_y), in image-size units: (C, T, 2) -> (C,)."""
    return np.sqrt(tracks.var(axis=1).sum(axis=-1))


def select_tracks(
    tracks: np.ndarray,
    visible: np.ndarray,
    grid: np.ndarray,
    n_points: int,
    min_motion: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Choose ``n_points`` of the candidate tracks of one window; returns their indices.

    Only candidates visible at the window's first frame are eligible. First, for each grid location,
    the nearest eligible candidate not yet chosen (the grid itself when it was tracked). Then random
    eligible candidates whose motion exceeds ``min_motion``, topped up by the most moving ones,
    and, when fewer candidates are eligible than asked for, repeats of eligible ones (as ATM's
    sampling with replacement among visible tracks).

    Args:
        tracks: (C, T, 2) candidate tracks, normalised.
        visible: (C, T) bool visibility.
        grid: (G, 2) grid locations, G <= n_points.
        n_points: how many tracks to keep.
        min_motion: threshold on :func:`track_motion` for the random part.
        rng: the generator for the random part.
    """
    eligible = np.flatnonzero(visible[:, 0])
    if len(eligible) == 0:  # nothing visible: the choice does not matter, the labels say invisible
        return np.resize(np.arange(len(tracks)), n_points)
    chosen: list[int] = []
    free = np.ones(len(tracks), dtype=bool)
    starts = tracks[eligible, 0]
    for location in grid[: min(len(grid), len(eligible))]:
        distance = np.linalg.norm(starts - location, axis=1)
        distance[~free[eligible]] = np.inf
        best = eligible[int(np.argmin(distance))]
        chosen.append(best)
        free[best] = False
    remaining = eligible[free[eligible]]
    n_missing = n_points - len(chosen)
    motion = track_motion(tracks[remaining])
    moving = remaining[motion > min_motion]
    picked = rng.choice(moving, size=min(n_missing, len(moving)), replace=False)
    still_free = remaining[np.isin(remaining, picked, invert=True)]
    by_motion = still_free[np.argsort(-track_motion(tracks[still_free]), kind="stable")]
    selection = np.concatenate([np.asarray(chosen, dtype=int), picked, by_motion[: n_missing - len(picked)]])
    if len(selection) < n_points:
        selection = np.concatenate([selection, rng.choice(selection, size=n_points - len(selection))])
    return selection.astype(int)
