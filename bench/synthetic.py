"""A tiny generated LeRobotDataset with exact point tracks: coloured squares sliding over a gradient.

It exercises the whole stage-1 path (videos, per-camera track features, task strings) in seconds, so
the README's demo and the tests need no simulator and no download. The motion depends on the task
string, so a model that reads the language can predict it.
"""

from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_mate.feature_keys import image_key, track_feature_keys
from lerobot_mate.tracks.backends import future_window_indices

TASKS = {"slide the squares right": (1.0, 0.3), "slide the squares left": (-1.0, -0.3)}
SQUARE_COLOURS = np.array([[230, 40, 40], [40, 200, 60], [50, 80, 230]], dtype=np.uint8)


def _render(size: int, centres: np.ndarray, half: float, background: np.ndarray) -> np.ndarray:
    frame = background.copy()
    ys, xs = np.mgrid[0:size, 0:size]
    for colour, (cx, cy) in zip(SQUARE_COLOURS, centres * size, strict=False):
        frame[(np.abs(xs + 0.5 - cx) <= half * size) & (np.abs(ys + 0.5 - cy) <= half * size)] = colour
    return frame


def make_synthetic_track_dataset(
    root: str | Path,
    repo_id: str = "local/synthetic_tracks",
    num_episodes: int = 4,
    episode_length: int = 24,
    image_size: int = 64,
    cameras: tuple[str, ...] = ("front",),
    state_dim: int = 2,
    pool_size: int = 48,
    horizon: int = 16,
    fps: int = 10,
    seed: int = 0,
) -> LeRobotDataset:
    """Write the dataset at ``root`` (which must not exist) and return it.

    Each camera sees the same squares with its own background (camera "image" is stored as LeRobot's
    single-camera ``observation.image``); the track pool holds points on the squares (they move) and on
    the background (static), in [0, 1] image coordinates, all visible. ``observation.state`` and
    ``action`` (``state_dim`` wide) start with the first square's centre and velocity, zero-padded, so
    stage 2 can train on the same data, also with the shapes of another env (e.g. MetaWorld's 4-D).
    """
    if state_dim < 2:
        raise ValueError(f"`state_dim` must be >= 2 (the square's x and y), got {state_dim}.")
    rng = np.random.default_rng(seed)
    features = {
        "observation.state": {"dtype": "float32", "shape": (state_dim,), "names": None},
        "action": {"dtype": "float32", "shape": (state_dim,), "names": None},
    }
    for cam in cameras:
        features[image_key(cam)] = {
            "dtype": "video",
            "shape": (image_size, image_size, 3),
            "names": ["height", "width", "channels"],
        }
        tracks_key, vis_key = track_feature_keys(image_key(cam))
        features[tracks_key] = {"dtype": "float32", "shape": (horizon, pool_size, 2), "names": None}
        features[vis_key] = {"dtype": "float32", "shape": (horizon, pool_size), "names": None}
    dataset = LeRobotDataset.create(repo_id=repo_id, fps=fps, features=features, root=root, use_videos=True)

    half = 0.08
    tasks = list(TASKS)
    gradient = np.linspace(60, 180, image_size, dtype=np.float32)
    for episode in range(num_episodes):
        task = tasks[episode % len(tasks)]
        direction = np.array(TASKS[task], dtype=np.float32)
        start = rng.uniform(0.3, 0.7, size=(len(SQUARE_COLOURS), 2)).astype(np.float32)
        speed = rng.uniform(0.006, 0.012)
        steps = np.arange(episode_length, dtype=np.float32)[:, None, None]
        centres = np.clip(start[None] + steps * speed * direction, half, 1 - half)  # (L, S, 2)

        # Pool: points on the squares ride with them, the rest of the pool stays on the background.
        on_square = pool_size // 2
        owner = rng.integers(0, len(SQUARE_COLOURS), size=on_square)
        offset = rng.uniform(-half * 0.8, half * 0.8, size=(on_square, 2)).astype(np.float32)
        static = rng.uniform(0.02, 0.98, size=(pool_size - on_square, 2)).astype(np.float32)
        positions = np.concatenate(
            [centres[:, owner] + offset[None], np.broadcast_to(static, (episode_length, *static.shape))], axis=1
        )
        window = future_window_indices(episode_length, horizon)  # (L, horizon)
        tracks, vis = positions[window], np.ones(window.shape + (pool_size,), dtype=np.float32)

        backgrounds = {
            cam: np.stack(np.broadcast_arrays(gradient[None, :], gradient[:, None], 100.0 + 40 * i), -1)
            .astype(np.uint8)
            .copy()
            for i, cam in enumerate(cameras)
        }
        velocity = np.diff(centres[:, 0], axis=0, append=centres[-1:, 0])
        for t in range(episode_length):
            frame = {
                "observation.state": np.pad(centres[t, 0], (0, state_dim - 2)),
                "action": np.pad(velocity[t], (0, state_dim - 2)),
                "task": task,
            }
            for cam in cameras:
                frame[image_key(cam)] = _render(image_size, centres[t], half, backgrounds[cam])
                tracks_key, vis_key = track_feature_keys(image_key(cam))
                frame[tracks_key] = tracks[t].astype(np.float32)
                frame[vis_key] = vis[t]
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return dataset
