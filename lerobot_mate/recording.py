"""Record scripted-expert rollouts of any simulated env as a pair of LeRobotDatasets.

This is the data side of the paper's few-demo protocol: per task, ``n_demos`` action-labelled
demonstrations for the policy (stage 2) and ``n_videos`` action-free videos for trajectory
pre-training (stage 1). It is env-agnostic; ``scripts/make_metaworld_dataset.py`` is one user.

Contract
--------
``make_env(task) -> gymnasium.Env`` builds one env per task. Its observations must be
``{"pixels": {camera: (H, W, 3) uint8}, "agent_pos": (D,) float}`` and its step info must hold
``info["is_success"]``. Its unwrapped env may provide:

- ``task_description`` (str): stored as each frame's ``task`` string (else the task name is);
- ``camera_names`` (sequence of str) and ``ground_truth_points()`` returning, for the latest
  observation, ``{camera: (xy, visible)}`` with ``xy`` float ``(M, 2)`` in [0, 1] (x / width,
  y / height) and ``visible`` bool ``(M,)``; the same ``M`` points, in the same order, for every
  frame of an episode. Envs that provide it get the ground-truth track sidecar described below.

``make_expert(env) -> policy`` returns a callable mapping an observation to an action; it may
read the simulator state through ``env.unwrapped``.

Output
------
``<root>/<name>_demos``: features ``observation.images.<camera>`` (video), ``observation.state``
(float32, ``agent_pos``), ``observation.environment_state`` if the env observes one, and ``action``
(float32, the executed, noisy action).
``<root>/<name>_videos``: the same without ``action`` (LeRobot accepts action-free datasets), so
stage 1 cannot read actions. Only successful episodes are kept; an episode ends at its first
success. Both datasets hold the tasks in the given order, demos and videos of a task drawn from
separate seed streams, so changing ``n_videos`` leaves the demos unchanged.

Ground-truth track sidecar: ``<dataset root>/ground_truth_tracks/episode_XXXXXX.npz`` (the dataset's
``episode_index``, six digits) holds, for each camera, ``<camera>.xy`` float32 ``(N, M, 2)`` and
``<camera>.visible`` bool ``(N, M)``, row ``i`` belonging to the episode's frame ``i``. LeRobot
ignores this folder; the ``sim`` tracker backend (:mod:`lerobot_mate.tracks`) reads it.
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
import uuid
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE
from tqdm.auto import tqdm

GROUND_TRUTH_DIR = "ground_truth_tracks"
SPLITS = ("demos", "videos")
MAX_ATTEMPTS_PER_EPISODE = 5
"""Rollouts per wanted episode before a recording gives up on a task (its expert is too unreliable)."""

Policy = Callable[[dict[str, Any]], np.ndarray]


def ground_truth_path(dataset_root: str | Path, episode_index: int) -> Path:
    """Where the ground-truth tracks of one episode of a recorded dataset live."""
    return Path(dataset_root) / GROUND_TRUTH_DIR / f"episode_{episode_index:06d}.npz"


def ground_truth_camera(video_key: str) -> str:
    """The sidecar's name of the camera stored as ``video_key`` (``observation.images.<camera>``)."""
    return video_key.removeprefix(f"{OBS_IMAGES}.")


def load_ground_truth(
    dataset_root: str | Path, episode_index: int
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{camera: (xy (N, M, 2) float32, visible (N, M) bool)}`` of one recorded episode."""
    path = ground_truth_path(dataset_root, episode_index)
    if not path.is_file():
        raise FileNotFoundError(
            f"No ground-truth tracks at {path}: the dataset was not recorded by lerobot_mate.recording "
            "from an env with ground_truth_points()."
        )
    with np.load(path) as arrays:
        cameras = sorted(key.removesuffix(".xy") for key in arrays.files if key.endswith(".xy"))
        return {cam: (arrays[f"{cam}.xy"], arrays[f"{cam}.visible"]) for cam in cameras}


@dataclass
class Episode:
    """One rollout, buffered until we know whether it succeeded."""

    frames: list[dict[str, Any]] = field(default_factory=list)
    ground_truth: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = field(default_factory=dict)
    success: bool = False


def episode_seed(seed: int, task: str, split: str, attempt: int) -> np.random.SeedSequence:
    """Seeds depend on the task's name, not its position, so adding a task leaves the others unchanged."""
    return np.random.SeedSequence([seed, zlib.crc32(task.encode()), SPLITS.index(split), attempt])


def rollout(
    env: gym.Env,
    policy: Policy,
    seed: np.random.SeedSequence,
    action_noise: float,
    task_string: str,
    with_actions: bool,
) -> Episode:
    """Run the policy with Gaussian action noise until success or the env's time limit."""
    reset_seed, noise_seed = seed.spawn(2)
    noise_rng = np.random.default_rng(noise_seed)
    record_ground_truth = hasattr(env.unwrapped, "ground_truth_points")
    low, high = env.action_space.low, env.action_space.high
    observation, _ = env.reset(seed=int(reset_seed.generate_state(1)[0]))
    episode = Episode()
    while True:
        action = np.asarray(policy(observation), dtype=np.float32)
        action = np.clip(action + noise_rng.normal(0.0, action_noise, action.shape), low, high).astype(
            np.float32
        )
        frame = {f"{OBS_IMAGES}.{cam}": image for cam, image in observation["pixels"].items()}
        frame[OBS_STATE] = np.asarray(observation["agent_pos"], dtype=np.float32)
        if "environment_state" in observation:
            frame[OBS_ENV_STATE] = np.asarray(observation["environment_state"], dtype=np.float32)
        if with_actions:
            frame[ACTION] = action
        frame["task"] = task_string
        episode.frames.append(frame)
        if record_ground_truth:
            for cam, (xy, visible) in env.unwrapped.ground_truth_points().items():
                track = episode.ground_truth.setdefault(cam, ([], []))
                track[0].append(np.asarray(xy, dtype=np.float32))
                track[1].append(np.asarray(visible, dtype=bool))
        observation, _, terminated, truncated, info = env.step(action)
        if info["is_success"] or terminated or truncated:
            episode.success = bool(info["is_success"])
            return episode


def dataset_features(env: gym.Env, with_actions: bool) -> dict[str, dict]:
    """LeRobot feature specs for the env's observation (and action) spaces."""
    pixels = env.observation_space["pixels"]
    features = {
        f"{OBS_IMAGES}.{cam}": {
            "dtype": "video",
            "shape": space.shape,
            "names": ["height", "width", "channels"],
        }
        for cam, space in pixels.items()
    }
    features[OBS_STATE] = {
        "dtype": "float32",
        "shape": env.observation_space["agent_pos"].shape,
        "names": None,
    }
    if "environment_state" in env.observation_space.spaces:
        features[OBS_ENV_STATE] = {
            "dtype": "float32",
            "shape": env.observation_space["environment_state"].shape,
            "names": None,
        }
    if with_actions:
        features[ACTION] = {"dtype": "float32", "shape": env.action_space.shape, "names": None}
    return features


def check_output_dir(path: Path, overwrite: bool) -> None:
    """Refuse an existing folder unless told to replace it, and then only if it is a dataset or empty."""
    if not path.exists():
        return
    if not overwrite:
        raise FileExistsError(f"{path} already exists; pass overwrite=True (--overwrite) to replace it.")
    if not (path / "meta" / "info.json").is_file() and any(path.iterdir()):
        raise FileExistsError(
            f"{path} exists and is not a LeRobotDataset; refusing to delete it even with overwrite."
        )


@contextlib.contextmanager
def atomic_output_dir(path: str | Path, overwrite: bool = False, check: bool = True) -> Iterator[Path]:
    """Build a folder in a temporary sibling and move it to ``path`` only when the block succeeds.

    Yields the sibling's path, not yet created (``LeRobotDataset.create`` insists on making it). On an
    exception the sibling is removed and ``path`` is untouched; on success an existing ``path`` (allowed by
    ``check_output_dir``, or by the caller when ``check=False``) is replaced, so ``overwrite`` never costs
    the previous output before the new one is complete.
    """
    path = Path(path).absolute()
    if check:
        check_output_dir(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A dot-name on the same file system: the final rename is atomic and LeRobot's loaders skip it.
    staging = path.with_name(f".{path.name}.partial-{uuid.uuid4().hex[:8]}")
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if not staging.is_dir():
        raise RuntimeError(f"Nothing was written to {staging}, so {path} was left as it was.")
    replace_dir(staging, path)


def replace_dir(source: Path, target: Path) -> None:
    """Rename ``source`` to ``target``, first moving an existing ``target`` aside and deleting it afterwards."""
    if not target.exists():
        source.rename(target)
        return
    previous = target.with_name(f".{target.name}.previous-{uuid.uuid4().hex[:8]}")
    target.rename(previous)
    try:
        source.rename(target)
    except BaseException:
        previous.rename(target)
        raise
    shutil.rmtree(previous)


def save_episode(dataset: LeRobotDataset, episode: Episode) -> None:
    """Append one successful episode to the dataset and write its ground-truth sidecar."""
    episode_index = dataset.meta.total_episodes
    for frame in episode.frames:
        dataset.add_frame(frame)
    dataset.save_episode()
    if episode.ground_truth:
        path = ground_truth_path(dataset.root, episode_index)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {}
        for cam, (xy, visible) in episode.ground_truth.items():
            arrays[f"{cam}.xy"] = np.stack(xy)
            arrays[f"{cam}.visible"] = np.stack(visible)
        np.savez(path, **arrays)


@contextlib.contextmanager
def _quiet_video_encoding():
    """Keep the console to the recording's own progress bar: SVT-AV1, FFmpeg and HF datasets otherwise print
    about 40 lines per saved episode (the encoder's banner twice, the mp4 muxer's "moving the moov atom"
    notice, a progress bar per parquet write)."""
    import av
    from datasets.utils import logging as datasets_logging

    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 reads it when each encoder starts: errors only
    # LeRobot hands FFmpeg's log back to FFmpeg's own printer after each encode; that printer obeys this level.
    av.logging.set_libav_level(av.logging.WARNING)
    bars = datasets_logging.is_progress_bar_enabled()
    datasets_logging.disable_progress_bar()
    try:
        yield
    finally:
        av.logging.set_libav_level(av.logging.INFO)  # FFmpeg's default
        if bars:
            datasets_logging.enable_progress_bar()


@_quiet_video_encoding()
def record_expert_datasets(
    make_env: Callable[[str], gym.Env],
    make_expert: Callable[[gym.Env], Policy],
    tasks: Sequence[str],
    root: str | Path,
    name: str,
    n_demos: int = 10,
    n_videos: int = 50,
    seed: int = 0,
    action_noise: float = 0.1,
    fps: int | None = None,
    overwrite: bool = False,
    max_attempts_per_episode: int = MAX_ATTEMPTS_PER_EPISODE,
    robot_type: str | None = None,
    vcodec: str = "libsvtav1",
) -> dict[str, LeRobotDataset]:
    """Write ``<root>/<name>_demos`` and ``<root>/<name>_videos`` from scripted-expert rollouts.

    Args:
        make_env: builds the env of one task (see the module docstring for the observation contract).
        make_expert: builds the scripted expert for an env.
        tasks: task names, passed to ``make_env``; recorded in this order.
        root: folder that receives both datasets.
        name: dataset name prefix; the repo ids are ``local/<name>_demos`` and ``local/<name>_videos``.
        n_demos: successful action-labelled episodes per task.
        n_videos: successful action-free episodes per task.
        seed: base seed; the same seed, tasks and settings reproduce the same datasets.
        action_noise: std of the Gaussian noise added to the expert's actions (then clipped to the
            action space); gives diverse demos.
        fps: frames per second stored in the datasets; None = the env's ``metadata["render_fps"]``.
        overwrite: replace existing datasets at the two paths. Without it existing paths raise.
        max_attempts_per_episode: give up on a task after ``max_attempts_per_episode * n`` rollouts
            for ``n`` wanted episodes (the expert is then too unreliable for this noise level).
        robot_type: stored in the datasets' metadata.
        vcodec: video codec for LeRobot's encoder (its default AV1 decodes through torchcodec and PyAV).

    Returns:
        ``{"demos": dataset, "videos": dataset}``, finalized (a split asked for 0 episodes is skipped).
    """
    if not tasks:
        raise ValueError("tasks is empty: give at least one task.")
    root = Path(root)
    wanted = {split: n for split, n in zip(SPLITS, (n_demos, n_videos), strict=True) if n > 0}
    paths = {split: root / f"{name}_{split}" for split in wanted}

    datasets: dict[str, LeRobotDataset] = {}
    with contextlib.ExitStack() as outputs:
        # Both paths are checked before any rollout; both datasets move into place only once both are complete.
        staging = {split: outputs.enter_context(atomic_output_dir(path, overwrite)) for split, path in paths.items()}
        progress = tqdm(total=len(tasks) * (n_demos + n_videos), desc="recording episodes", unit="ep")
        try:
            for task in tasks:
                env = make_env(task)
                try:
                    policy = make_expert(env)
                    task_string = getattr(env.unwrapped, "task_description", task)
                    for split in wanted:
                        with_actions = split == "demos"
                        if split not in datasets:
                            datasets[split] = LeRobotDataset.create(
                                repo_id=f"local/{name}_{split}",
                                fps=fps or env.unwrapped.metadata["render_fps"],
                                features=dataset_features(env, with_actions),
                                root=staging[split],
                                robot_type=robot_type,
                                use_videos=True,
                                vcodec=vcodec,
                            )
                        kept = attempt = 0
                        while kept < wanted[split]:
                            if attempt >= max_attempts_per_episode * wanted[split]:
                                raise RuntimeError(
                                    f"The expert of task {task!r} succeeded in only {kept} of {attempt} {split} "
                                    f"rollouts (action_noise={action_noise}); lower the noise or drop the task."
                                )
                            episode = rollout(
                                env,
                                policy,
                                episode_seed(seed, task, split, attempt),
                                action_noise,
                                task_string,
                                with_actions,
                            )
                            attempt += 1
                            if episode.success:
                                save_episode(datasets[split], episode)
                                kept += 1
                                progress.update()
                            progress.set_postfix(task=task, split=split, failed=attempt - kept)
                finally:
                    env.close()
        finally:
            progress.close()
            for dataset in datasets.values():
                dataset.finalize()
    # Reopened where they now live (the objects above still point at the staging folders).
    return {split: LeRobotDataset(dataset.repo_id, root=paths[split]) for split, dataset in datasets.items()}


def describe_datasets(datasets: dict[str, LeRobotDataset]) -> str:
    """One line per written dataset: split, folder, episode and frame counts (the recording scripts' summary)."""
    return "\n".join(
        f"{split}: {ds.root} ({ds.meta.total_episodes} episodes, {ds.meta.total_frames} frames)"
        for split, ds in datasets.items()
    )


def record_metaworld_suite(
    root: str | Path,
    name: str,
    tasks: Sequence[str],
    n_demos: int,
    n_videos: int,
    image_size: int = 128,
    seed: int = 0,
    action_noise: float = 0.1,
    n_ground_truth_points: int = 256,
    overwrite: bool = False,
) -> dict[str, LeRobotDataset]:
    """The MetaWorld few-demo suite's datasets (``scripts/make_metaworld_dataset.py`` and the benchmark grid)."""
    from lerobot_mate.envs.mw_suite import MWSuiteEnv, make_mw_expert

    return record_expert_datasets(
        make_env=functools.partial(MWSuiteEnv, image_size=image_size, n_ground_truth_points=n_ground_truth_points),
        make_expert=make_mw_expert, tasks=tasks, root=root, name=name, n_demos=n_demos, n_videos=n_videos,
        seed=seed, action_noise=action_noise, fps=MWSuiteEnv.metadata["render_fps"], overwrite=overwrite,
        robot_type="sawyer",
    )  # fmt: skip


PINGPONG_ACTION_NOISE = 0.003
"""Std (m or rad) of the noise on the table-tennis expert's joint targets: the task tolerates little (the
expert returns 100% of serves at 0.003 and about 75% at 0.01)."""


def record_pingpong(
    root: str | Path,
    name: str,
    n_demos: int,
    n_videos: int,
    cameras: Sequence[str] = ("front",),
    image_size: int = 128,
    fps: int = 100,
    seed: int = 0,
    action_noise: float = PINGPONG_ACTION_NOISE,
    overwrite: bool = False,
    obs_type: str = "pixels_agent_pos",
    camera_zoom: float = 1.0,
    ball_tracker: bool = True,
) -> dict[str, LeRobotDataset]:
    """The table-tennis datasets (``scripts/make_pingpong_dataset.py`` and the benchmark grid); only returned
    serves are kept. ``obs_type``, ``camera_zoom`` and ``ball_tracker`` are the env's (an ``obs_type``
    with ``environment_state`` also stores ``observation.environment_state``)."""
    from lerobot_mate.envs.pingpong.config import TASK
    from lerobot_mate.envs.pingpong.expert import PingPongExpert
    from lerobot_mate.envs.pingpong.pingpong import make_pingpong_env

    make_env = functools.partial(
        make_pingpong_env, camera_names=tuple(cameras), observation_width=image_size,
        observation_height=image_size, control_hz=fps, obs_type=obs_type, camera_zoom=camera_zoom,
        ball_tracker=ball_tracker,
    )  # fmt: skip
    return record_expert_datasets(
        make_env=make_env, make_expert=PingPongExpert, tasks=[TASK], root=root, name=name, n_demos=n_demos,
        n_videos=n_videos, seed=seed, action_noise=action_noise, fps=fps, overwrite=overwrite,
        robot_type="z1_gantry",
    )  # fmt: skip
