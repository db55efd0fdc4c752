"""How does a trained policy come to the object, step by step, against the demos? The gripper-to-object distance over
each MetaWorld evaluation episode, beside the same over the replayed demos.

Takes ``lerobot-eval``'s flags and runs LeRobot's own rollout loop on the same env seeds (episode i: ``--seed + i``,
as ``bench/eval_episodes.py`` and the grid evaluate), reading the simulator's gripper tool centre (between the
finger pads, the point MetaWorld's rewards measure from) and object position after the reset and after every step.
The demos are replayed from the recording's seeds (``--record_seed``, ``--action_noise``; the grid records with 0
and 0.1); ``--demos_root`` checks the replay against the recorded dataset (each demo's length) and refuses a
mismatch.

    python scripts/probe_approach.py --policy.path=<run>/checkpoints/last/pretrained_model --env.type=mwsuite \
        --env.task=push-v3 --env.image_size=64 --eval.n_episodes=50 --eval.batch_size=10 --seed=1000 \
        --demos_root=<grid>/data/metaworld_demos --output=approach.json

Prints, for the policy's episodes and the demos: success and the share that came within ``--reach_cm`` of the
object (MetaWorld v2+ push and pick-place reward the grasp stage only within 2 cm), each with a 95% interval over
the episodes, the median step they first did, the median distance at a few steps, and where the episodes that
never came that close stopped short (median closest distance and signed gripper - object offset, x / y / z); then
whether the gripper goes where the object lies: at steps 20, 30 and 40, per axis, the gain of the line gripper = gain *
object's start + c over the episodes (1 follows the object, 0 goes to one place for every placement) with a 95%
interval, and the spread around it; then whether the object ends where the goal is (the same line, object's last
position against the episode's goal, and the median distance between them). Writes it all as JSON with every
episode's gripper and object positions.
"Within" needs an object whose MetaWorld position is where the gripper touches it (push's and pick-place's puck);
button-press's is 11 cm from where its demos stop, so there only the gain says something.
"""

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from lerobot.configs import parser  # noqa: E402
from lerobot.configs.eval import EvalPipelineConfig  # noqa: E402
from lerobot.envs.factory import make_env, make_env_pre_post_processors  # noqa: E402
from lerobot.envs.utils import close_envs  # noqa: E402
from lerobot.policies.factory import make_policy, make_pre_post_processors  # noqa: E402
from lerobot.scripts.lerobot_eval import rollout  # noqa: E402
from lerobot.utils.random_utils import set_seed  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
import lerobot_mate  # noqa: E402,F401  (registers the policies and envs)
from bench.placements import (  # noqa: E402
    approach,
    check_replay,
    goal_gain,
    placement,
    placement_gain,
    replay_demos,
    tool_and_object,
)


@dataclass
class ProbeApproachConfig(EvalPipelineConfig):
    output: Path | None = None  # the JSON to write (required)
    reach_cm: float = 2.0  # "came to the object": the gripper within this distance
    n_demos: int = 10  # demos per task in the training dataset
    record_seed: int = 0  # the recording's base seed
    action_noise: float = 0.1  # the recording's action noise
    demos_root: Path | None = None  # the recorded demos, to check the replay


class KeepsStepState(gym.Wrapper):
    """Keeps the tool and object positions after its latest step: LeRobot's vector env resets an env in the step
    that ends its episode (same-step autoreset), so after that step the simulator already holds the next episode."""

    def step(self, action):
        result = self.env.step(action)
        self.after_step = tool_and_object(self.env.unwrapped)
        return result


def policy_traces(cfg: ProbeApproachConfig) -> tuple[list[np.ndarray], list[bool], np.ndarray]:
    """Per evaluation episode: gripper and object positions (steps + 1, 6) after the reset and after every step up
    to its end, its success, and its goal (episodes, 3; m) as its reset placed it."""
    policy = make_policy(cfg=cfg.policy, env_cfg=cfg.env, rename_map=cfg.rename_map).eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=cfg.policy, pretrained_path=cfg.policy.pretrained_path,
        preprocessor_overrides={"device_processor": {"device": str(policy.config.device)}})  # fmt: skip
    env_preprocessor, env_postprocessor = make_env_pre_post_processors(env_cfg=cfg.env, policy_cfg=cfg.policy)
    envs = make_env(cfg.env, n_envs=cfg.eval.batch_size)
    (vec_env,) = [env for task_envs in envs.values() for env in task_envs.values()]
    vec_env.envs = [KeepsStepState(env) for env in vec_env.envs]
    traces, success, goals = [], [], []
    try:
        for start in range(0, cfg.eval.n_episodes, cfg.eval.batch_size):
            count = min(cfg.eval.batch_size, cfg.eval.n_episodes - start)
            steps: list[np.ndarray] = []  # (batch, 6) after the reset and after every step

            def note(env):  # called after the reset, then after every step
                if not steps:
                    goals.extend(placement(e.unwrapped.metaworld_obs)[2:] for e in env.envs[:count])
                steps.append(np.stack([e.after_step if steps else tool_and_object(e.unwrapped) for e in env.envs]))

            data = rollout(vec_env, policy, env_preprocessor, env_postprocessor, preprocessor, postprocessor,
                           seeds=[cfg.seed + start + i for i in range(cfg.eval.batch_size)],
                           render_callback=note)  # fmt: skip
            trace = np.stack(steps, axis=1)  # (batch, steps + 1, 6)
            for i in range(count):
                done = data["done"][i]
                end = int(done.float().argmax()) + 1 if done.any() else done.shape[0]
                traces.append(trace[i, : end + 1])
                success.append(bool(data["success"][i, :end].any()))
    finally:
        close_envs(envs)
    return traces, success, np.stack(goals)


@parser.wrap()
def main(cfg: ProbeApproachConfig) -> None:
    if cfg.output is None:
        raise SystemExit("--output is required: the JSON to write")
    if cfg.env is None or cfg.env.type != "mwsuite":
        raise SystemExit("--env.type=mwsuite is required: the probe reads MetaWorld's gripper and object positions")
    task = cfg.env.task
    set_seed(cfg.seed)
    demos = replay_demos(task, cfg.n_demos, cfg.record_seed, cfg.action_noise)
    if cfg.demos_root is not None:
        try:
            check_replay(demos, task, Path(cfg.demos_root))
        except ValueError as error:
            raise SystemExit(str(error)) from None
    traces, success, policy_goals = policy_traces(cfg)
    reach_m = cfg.reach_cm / 100
    demo_traces = [demo["tool_and_object"] for demo in demos]
    rows = {"policy": approach(traces, success, reach_m), "demos": approach(demo_traces, [True] * len(demos), reach_m)}
    gains = {"policy": placement_gain(traces), "demos": placement_gain(demo_traces)}
    goals = {"policy": goal_gain(traces, policy_goals),
             "demos": goal_gain(demo_traces, np.stack([demo["placement"][2:] for demo in demos]))}  # fmt: skip

    steps = list(rows["policy"]["median_distance_m_at_step"])
    print(f"{task}: gripper-to-object distance, policy episodes (env seeds {cfg.seed}..{cfg.seed + len(traces) - 1}) "
          f"against the replayed demos; 'within': came within {cfg.reach_cm:g} cm")
    print("| episodes | n | success % | within % | median first step within | "
          + " | ".join(f"cm at step {step}" for step in steps)
          + " | never within: n, median closest cm, median offset x / y / z cm |")
    print("|---|---|---|---|---|" + "---|" * len(steps) + "---|")
    for name, row in rows.items():
        rate = {key: f"{row[key]['percent']:.1f} [{row[key]['low']:.1f}, {row[key]['high']:.1f}]"
                for key in ("success", "reached")}  # fmt: skip
        first = "-" if row["median_first_step_within"] is None else f"{row['median_first_step_within']:.0f}"
        distances = " | ".join(f"{100 * row['median_distance_m_at_step'][step]:.1f}" for step in steps)
        missed = (f"{row['missed']}" if not row["missed"] else
                  f"{row['missed']}, {100 * row['missed_median_closest_m']:.1f}, "
                  + " / ".join(f"{100 * v:+.1f}" for v in row["missed_median_offset_m"]))  # fmt: skip
        print(f"| {name} | {row['episodes']} | {rate['success']} | {rate['reached']} | {first} | {distances} "
              f"| {missed} |")
    print("\nDoes the gripper go where the object lies? Per step and axis: gripper = gain * object's start + c over "
          "the episodes, the gain [95% interval] (1: follows the object, 0: one place for all) and the spread around "
          "the line")
    print("| episodes | step | x gain | x spread cm | y gain | y spread cm |")
    print("|---|---|---|---|---|---|")
    for name, per_step in gains.items():
        for step, axes in per_step.items():
            cells = " | ".join(f"{axes[a]['gain']:.2f} [{axes[a]['low']:.2f}, {axes[a]['high']:.2f}] | "
                               f"{100 * axes[a]['residual_sd_m']:.1f}" for a in "xy")  # fmt: skip
            print(f"| {name} | {step} | {cells} |")
    print("\nDoes the object end where the goal is? Per axis: object's last position = gain * goal + c over the "
          "episodes, the gain [95% interval] (1: to each episode's goal, 0: one place for all) and the spread; and "
          "the median distance from the object's end to the goal in the x-y plane")
    print("| episodes | x gain | x spread cm | y gain | y spread cm | median end to goal cm |")
    print("|---|---|---|---|---|---|")
    for name, axes in goals.items():
        cells = " | ".join(f"{axes[a]['gain']:.2f} [{axes[a]['low']:.2f}, {axes[a]['high']:.2f}] | "
                           f"{100 * axes[a]['residual_sd_m']:.1f}" for a in "xy")  # fmt: skip
        print(f"| {name} | {cells} | {100 * axes['median_end_to_goal_m']:.1f} |")
    output = Path(cfg.output)
    output.parent.mkdir(parents=True, exist_ok=True)
    # millimetres, one line: a 50-episode file stays a few hundred kB
    episodes = [{"seed": cfg.seed + i, "success": hit, "goal_m": goal.round(3).tolist(),
                 "tool_and_object_m": trace.round(3).tolist()}
                for i, (trace, hit, goal) in enumerate(zip(traces, success, policy_goals, strict=True))]  # fmt: skip
    replayed = [{"placement": demo["placement"].tolist(),
                 "tool_and_object_m": demo["tool_and_object"].round(3).tolist()} for demo in demos]
    output.write_text(json.dumps({"policy_path": str(cfg.policy.pretrained_path), "task": task, "seed_start": cfg.seed,
                                  "record_seed": cfg.record_seed, "action_noise": cfg.action_noise, "summary": rows,
                                  "placement_gain": gains, "goal_gain": goals, "episodes": episodes, "demos": replayed},
                                 separators=(",", ":")) + "\n")
    print(f"wrote {output}")


if __name__ == "__main__":
    main()
