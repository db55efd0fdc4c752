"""Does a policy's success fall with the distance from the demos' placements? The few-demo suite's coverage check.

A placement is where MetaWorld put the object (initial x, y) and the goal (x, y, z) in an episode. The demos'
placements come from replaying the recording's rollouts: the same episode seeds, action noise and success filter as
``lerobot_mate.recording.record_expert_datasets`` (the expert reads the simulator state and rendering does not
change the physics, so the replay renders one camera at 16 px). The evaluation's come from resetting the env with
the grid's evaluation seeds, as ``bench.expert`` does.
"""

import numpy as np

REPLAY_IMAGE_SIZE = 16


def placement(metaworld_obs: np.ndarray) -> np.ndarray:
    """Object x, y and goal x, y, z (m) from MetaWorld's 39-D observation (object at 4:7, goal at 36:39)."""
    return np.concatenate([metaworld_obs[4:6], metaworld_obs[36:39]])


def demo_placements(task: str, n_demos: int, seed: int = 0, action_noise: float = 0.1) -> tuple[np.ndarray, list[int]]:
    """The initial placement (n_demos, 5) and length of each demo ``record_expert_datasets`` keeps for ``task``
    with this base ``seed`` and ``action_noise``."""
    import gymnasium as gym

    from lerobot_mate.envs.mw_suite import MWSuiteEnv, make_mw_expert
    from lerobot_mate.recording import MAX_ATTEMPTS_PER_EPISODE, episode_seed, rollout

    class StartPlacement(gym.Wrapper):
        """Keeps the placement of the latest reset: rollout resets the env itself."""

        def reset(self, **kwargs):
            result = self.env.reset(**kwargs)
            self.start = placement(self.env.unwrapped.metaworld_obs)
            return result

    env = MWSuiteEnv(task=task, image_size=REPLAY_IMAGE_SIZE, cameras=("corner",), n_ground_truth_points=0)
    expert, recorded = make_mw_expert(env), StartPlacement(env)
    placements, lengths = [], []
    try:
        attempt = 0
        while len(placements) < n_demos:
            if attempt >= MAX_ATTEMPTS_PER_EPISODE * n_demos:
                raise RuntimeError(f"the expert of {task!r} succeeded in only {len(placements)} of {attempt} rollouts")
            episode = rollout(recorded, expert, episode_seed(seed, task, "demos", attempt), action_noise, task,
                              with_actions=True)  # fmt: skip
            if episode.success:
                placements.append(recorded.start)
                lengths.append(len(episode.frames))
            attempt += 1
    finally:
        env.close()
    return np.stack(placements), lengths


def eval_placements(task: str, seeds: list[int]) -> np.ndarray:
    """The placement (len(seeds), 5) of each evaluation episode: the env reset with that seed."""
    from lerobot_mate.envs.mw_suite import MWSuiteEnv

    env = MWSuiteEnv(task=task, image_size=REPLAY_IMAGE_SIZE, cameras=("corner",), n_ground_truth_points=0)
    try:
        rows = []
        for seed in seeds:
            env.reset(seed=seed)
            rows.append(placement(env.metaworld_obs))
    finally:
        env.close()
    return np.stack(rows)


def nearest_distance(points: np.ndarray, references: np.ndarray) -> np.ndarray:
    """Each point's Euclidean distance to its nearest reference."""
    return np.linalg.norm(points[:, None] - references[None], axis=-1).min(axis=1)


def near_far(success: np.ndarray, distance: np.ndarray, replicates: int = 10_000, seed: int = 0) -> dict:
    """Success (%) of the third of the placements nearest the demos, of the farthest third, and near - far, each
    with a 95% bootstrap interval over the placements (each third resampled on its own).

    ``success``: (cells, placements) 0/1, the same placements in every row; a placement's rate pools the rows."""
    rate = np.asarray(success, dtype=float).mean(axis=0)
    if rate.shape != distance.shape:
        raise ValueError(f"success has {rate.shape[0]} placements per row, distance {distance.shape[0]}")
    third = len(rate) // 3
    if third < 2:
        raise ValueError(f"{len(rate)} placements: need at least 6 for two thirds to compare")
    order = np.argsort(distance, kind="stable")
    near, far = order[:third], order[-third:]
    rng = np.random.default_rng(seed)
    near_draws = rate[rng.choice(near, (replicates, third))].mean(axis=1)
    far_draws = rate[rng.choice(far, (replicates, third))].mean(axis=1)
    (near_low, near_high), (far_low, far_high), (low, high) = (
        100 * np.percentile(draws, [2.5, 97.5]) for draws in (near_draws, far_draws, near_draws - far_draws))
    near_rate, far_rate = 100 * rate[near].mean(), 100 * rate[far].mean()
    return {"near": near_rate, "near_low": near_low, "near_high": near_high,
            "far": far_rate, "far_low": far_low, "far_high": far_high,
            "difference": near_rate - far_rate, "low": low, "high": high,
            "near_below_m": float(distance[order[third - 1]]),
            "far_above_m": float(distance[order[-third]])}  # fmt: skip


def pixels_changed(task: str, seeds: list[int], image_size: int, threshold: int = 30) -> dict[str, float]:
    """Per camera, the median number of pixels of the first frame that differ (summed RGB difference over
    ``threshold``) between the placements of consecutive ``seeds``: how much of a placement the policy can see."""
    from lerobot_mate.envs.mw_suite import MWSuiteEnv

    env = MWSuiteEnv(task=task, image_size=image_size, n_ground_truth_points=0)
    try:
        frames = []
        for seed in seeds:
            observation, _ = env.reset(seed=seed)
            frames.append({camera: image.astype(int) for camera, image in observation["pixels"].items()})
    finally:
        env.close()
    return {camera: float(np.median([(np.abs(a[camera] - b[camera]).sum(axis=-1) > threshold).sum()
                                     for a, b in zip(frames[:-1], frames[1:], strict=True)]))
            for camera in frames[0]}  # fmt: skip
