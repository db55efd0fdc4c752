"""The expert row: MetaWorld's scripted experts on the grid's evaluation seeds, per episode.

Each task's expert runs in the same env the policies are evaluated in (``MWSuiteEnv`` at the profile's
``episode_length``), reset with the same env seeds as the grid's final evaluation (``EVAL_SEED_START + i``),
so it meets the same object placements. The env always renders; the expert reads the simulator state, so
it renders one camera at 16 px, the cheapest the env allows.
"""

import time

import numpy as np

EXPERT_IMAGE_SIZE = 16


def evaluate_mw_expert(task: str, seeds: list[int], episode_length: int, action_noise: float = 0.0,
                       goal_blind: bool = False) -> dict:  # fmt: skip
    """Per episode: success (0/1) and steps to success (None if it did not succeed), plus the wall time.

    ``goal_blind``: the expert aims for the middle of the task's goal range instead of each episode's goal: about the
    best a policy that cannot see the goal can do, where MetaWorld draws the goal uniformly over that range."""
    from lerobot_mate.envs.mw_suite import MWSuiteEnv, make_mw_expert

    env = MWSuiteEnv(task=task, image_size=EXPERT_IMAGE_SIZE, cameras=("corner",), episode_length=episode_length,
                     n_ground_truth_points=0)  # fmt: skip
    act = make_mw_expert(env, goal=sum(env.goal_range) / 2 if goal_blind else None)
    success, steps = [], []
    started = time.perf_counter()
    try:
        for seed in seeds:
            noise = np.random.default_rng(seed)
            observation, _ = env.reset(seed=seed)
            for step in range(1, episode_length + 1):
                action = np.clip(act(observation) + noise.normal(0.0, action_noise, 4), -1.0, 1.0)
                observation, _, terminated, truncated, info = env.step(action.astype(np.float32))
                if info["is_success"] or terminated or truncated:
                    break
            success.append(int(info["is_success"]))
            steps.append(step if info["is_success"] else None)
    finally:
        env.close()
    return {"success": success, "steps_to_success": steps, "seeds": list(seeds),
            "seconds": time.perf_counter() - started}  # fmt: skip


def expert_row(tasks, seeds: list[int], episode_length: int, action_noise: float = 0.0,
               goal_blind: bool = False) -> dict:  # fmt: skip
    """The expert row of a suite: per task the per-episode results, the success rate and the step quantiles."""
    per_task = {}
    for task in tasks:
        result = evaluate_mw_expert(task, seeds, episode_length, action_noise, goal_blind)
        done = [s for s in result["steps_to_success"] if s is not None]
        per_task[task] = {**result, "success_rate": 100 * float(np.mean(result["success"])),
                          "steps_median": float(np.median(done)) if done else None,
                          "steps_max": max(done) if done else None}  # fmt: skip
    return {"episode_length": episode_length, "action_noise": action_noise, "goal_blind": goal_blind,
            "eval_seeds": {"start": seeds[0], "count": len(seeds)}, "per_task": per_task}  # fmt: skip
