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


def tool_and_object(env) -> np.ndarray:
    """A ``MWSuiteEnv``'s gripper tool centre and object position (6,; m; MetaWorld's 39-D state holds the object at
    4:7): the two points MetaWorld's rewards measure between."""
    return np.concatenate([env.tool_center, env.metaworld_obs[4:7]])


def replay_demos(task: str, n_demos: int, seed: int = 0, action_noise: float = 0.1) -> list[dict]:
    """Each demo ``record_expert_datasets`` keeps for ``task`` with this base ``seed`` and ``action_noise``: its
    initial ``placement`` (5,), ``length`` (steps) and ``tool_and_object`` after the reset and after every step
    (length + 1, 6)."""
    import gymnasium as gym

    from lerobot_mate.envs.mw_suite import MWSuiteEnv, make_mw_expert
    from lerobot_mate.recording import MAX_ATTEMPTS_PER_EPISODE, episode_seed, rollout

    class Traced(gym.Wrapper):
        """Keeps the latest episode's start placement and tool and object positions: rollout resets the env itself."""

        def reset(self, **kwargs):
            result = self.env.reset(**kwargs)
            self.start = placement(self.env.unwrapped.metaworld_obs)
            self.trace = [tool_and_object(self.env.unwrapped)]
            return result

        def step(self, action):
            result = self.env.step(action)
            self.trace.append(tool_and_object(self.env.unwrapped))
            return result

    env = MWSuiteEnv(task=task, image_size=REPLAY_IMAGE_SIZE, cameras=("corner",), n_ground_truth_points=0)
    expert, recorded = make_mw_expert(env), Traced(env)
    demos = []
    try:
        attempt = 0
        while len(demos) < n_demos:
            if attempt >= MAX_ATTEMPTS_PER_EPISODE * n_demos:
                raise RuntimeError(f"the expert of {task!r} succeeded in only {len(demos)} of {attempt} rollouts")
            episode = rollout(recorded, expert, episode_seed(seed, task, "demos", attempt), action_noise, task,
                              with_actions=True)  # fmt: skip
            if episode.success:
                demos.append({"placement": recorded.start, "length": len(episode.frames),
                              "tool_and_object": np.stack(recorded.trace)})  # fmt: skip
            attempt += 1
    finally:
        env.close()
    return demos


def recorded_lengths(root) -> dict[str, list[int]]:
    """Each task description's demo lengths in a recorded LeRobotDataset at ``root``, in recording order: what a
    replay must reproduce."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    lengths: dict[str, list[int]] = {}
    for episode in meta.episodes:
        lengths.setdefault(episode["tasks"][0], []).append(int(episode["length"]))
    return lengths


def check_replay(demos: list[dict], task: str, root, recorded: dict[str, list[int]] | None = None) -> None:
    """Raise ValueError naming ``root`` unless ``replay_demos``' ``demos`` of ``task`` have the lengths of the demos
    recorded there (``recorded``: its ``recorded_lengths``, for a caller that checks several tasks against one read)."""
    from lerobot_mate.envs.mw_suite import task_description

    expected = (recorded if recorded is not None else recorded_lengths(root)).get(task_description(task))
    replayed = [demo["length"] for demo in demos]
    if expected != replayed:
        raise ValueError(f"{root}: the replay does not reproduce the demos of {task} (lengths {expected} recorded, "
                         f"{replayed} replayed): give the --record_seed, --action_noise and --n_demos it was recorded "
                         "with")  # fmt: skip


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


def approach(traces: list[np.ndarray], success: list[bool], reach_m: float = 0.02,
             at_steps: tuple[int, ...] = (0, 10, 25, 50, 100, 200)) -> dict:  # fmt: skip
    """How episodes came to the object, from each one's tool and object positions (steps + 1, 6; after the reset and
    after every step, as ``tool_and_object``) and its success: success and the share that came within ``reach_m``
    (each with a 95% bootstrap interval over the episodes), the median step at which those first did, the median
    distance at ``at_steps`` (an episode that ended sooner keeps its last distance), and for the episodes that never
    came within ``reach_m``, the median closest distance and the median signed offset (x, y, z) at it."""
    from bench.stats import estimate

    offsets = [trace[:, :3] - trace[:, 3:] for trace in traces]
    distances = [np.linalg.norm(offset, axis=1) for offset in offsets]
    reached = np.array([distance.min() <= reach_m for distance in distances])
    first = [int(np.argmax(distance <= reach_m)) for distance, hit in zip(distances, reached, strict=True) if hit]
    closest = [offset[int(np.argmin(distance))]
               for offset, distance, hit in zip(offsets, distances, reached, strict=True) if not hit]  # fmt: skip
    horizon = max(len(distance) for distance in distances)
    held = np.stack([np.pad(distance, (0, horizon - len(distance)), mode="edge") for distance in distances])

    def rate(values) -> dict:
        _, overall = estimate(np.asarray(values, dtype=float)[None, None, :])
        return {"percent": overall.mean, "low": overall.low, "high": overall.high}

    return {"episodes": len(offsets), "reach_m": reach_m, "success": rate(success), "reached": rate(reached),
            "median_first_step_within": float(np.median(first)) if first else None,
            "median_distance_m_at_step": {step: float(np.median(held[:, min(step, horizon - 1)])) for step in at_steps},
            "missed": len(closest),
            "missed_median_closest_m": float(np.median(np.linalg.norm(closest, axis=1))) if closest else None,
            "missed_median_offset_m": np.median(closest, axis=0).tolist() if closest else None}  # fmt: skip


def line_gain(x: np.ndarray, y: np.ndarray, replicates: int = 2000, seed: int = 0) -> dict:
    """The least-squares line y = gain * x + c over the episodes (x, y: (episodes,)): the gain with a 95% bootstrap
    interval over the episodes and the standard deviation of y around the line."""
    def slope(x: np.ndarray, y: np.ndarray) -> np.ndarray:  # least squares along the last axis
        x, y = x - x.mean(axis=-1, keepdims=True), y - y.mean(axis=-1, keepdims=True)
        return (x * y).sum(axis=-1) / (x * x).sum(axis=-1)

    draws = np.random.default_rng(seed).integers(len(x), size=(replicates, len(x)))
    gain = float(slope(x, y))
    low, high = np.percentile(slope(x[draws], y[draws]), [2.5, 97.5])
    residual = y - gain * x - (y.mean() - gain * x.mean())
    return {"gain": gain, "low": float(low), "high": float(high), "residual_sd_m": float(residual.std())}


def placement_gain(traces: list[np.ndarray], at_steps: tuple[int, ...] = (20, 30, 40), replicates: int = 2000,
                   seed: int = 0) -> dict:  # fmt: skip
    """Does the gripper go where the object lies? At each of ``at_steps``, per axis (x, y), the :func:`line_gain` of
    gripper = gain * object's start + c over the episodes (traces as in :func:`approach`; an episode that ended
    sooner keeps its last position): gain 1 follows the object, 0 goes to one place whatever the placement."""
    start = np.stack([trace[0, 3:5] for trace in traces])
    gains = {}
    for step in at_steps:
        gripper = np.stack([trace[min(step, len(trace) - 1), 0:2] for trace in traces])
        gains[step] = {name: line_gain(start[:, axis], gripper[:, axis], replicates, seed)
                       for axis, name in enumerate("xy")}  # fmt: skip
    return gains


def goal_gain(traces: list[np.ndarray], goals: np.ndarray, replicates: int = 2000, seed: int = 0) -> dict:
    """Does the object end where the goal is? Per axis (x, y), the :func:`line_gain` of the object's last position
    = gain * goal + c over the episodes (traces as in :func:`approach`, goals (episodes, 2+) from their placements):
    1 carries it to each episode's goal, 0 to one place whatever the goal; and the median distance (m, x-y plane)
    from the object's end to the goal."""
    end = np.stack([trace[-1, 3:5] for trace in traces])
    goals = np.asarray(goals)[:, :2]
    return {**{name: line_gain(goals[:, axis], end[:, axis], replicates, seed) for axis, name in enumerate("xy")},
            "median_end_to_goal_m": float(np.median(np.linalg.norm(end - goals, axis=1)))}  # fmt: skip
