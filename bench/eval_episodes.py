"""``lerobot-eval`` that also writes, per episode, the step at which it first succeeded.

LeRobot 0.4.4's ``eval_info.json`` keeps each episode's success but not when it came. This runs LeRobot's
own ``eval_main`` with the same flags, its ``rollout`` wrapped to note each batch's first successful step
per env, and writes them in episode order (None: no success) to ``<output_dir>/episode_steps.json``; for an env
whose final ``info`` names an ``outcome`` (table tennis: ``returned`` / ``no_contact`` / ``net`` / ``long`` /
``wide``), each episode's outcome goes to ``<output_dir>/episode_outcomes.json``. With
``--eval.use_async_envs=true`` it also gives LeRobot's rollout the one ``SyncVectorEnv`` attribute it reads.
Episode i of a run uses the env seed ``--seed + i`` whatever ``--eval.batch_size`` is
(``lerobot_eval.eval_policy`` seeds batch b with ``seed + b * batch_size + env index``).

    python bench/eval_episodes.py --policy.path=... --env.type=mwsuite --seed=1000 --output_dir=...
"""

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import torch

STEPS_FILE = "episode_steps.json"
OUTCOMES_FILE = "episode_outcomes.json"


def steps_to_success(success: torch.Tensor) -> list[int | None]:
    """(batch, steps) bool -> the 1-based step of each row's first success, None where it never succeeded."""
    first = success.int().argmax(dim=1)
    return [int(step) + 1 if row.any() else None for step, row in zip(first, success)]


class FirstOutcomes:
    """While entered, wraps a vector env's ``step`` to keep each env's first episode-end ``outcome`` (None until
    it ends or where the env reports none); LeRobot's rollout keeps only ``is_success``."""

    def __init__(self, env):
        self.env = env
        self.outcomes: list[str | None] = [None] * env.num_envs
        self._step = env.step

    def __enter__(self) -> "FirstOutcomes":
        self.env.step = self.step
        return self

    def __exit__(self, *exc) -> None:
        self.env.step = self._step

    def step(self, action):
        result = self._step(action)
        final_info = result[-1].get("final_info", {})
        if "outcome" in final_info:
            ended = final_info.get("_outcome", [True] * len(self.outcomes))
            for index, (outcome, has) in enumerate(zip(final_info["outcome"], ended)):
                if has and self.outcomes[index] is None:
                    self.outcomes[index] = str(outcome)
        return result


def first_env_attributes(env) -> SimpleNamespace:
    """What LeRobot 0.4.4's rollout reads of ``env.envs[0]`` (a ``SyncVectorEnv`` attribute: "works with
    SyncVectorEnv but not AsyncVectorEnv", its TODO says): whether the envs have ``task_description`` / ``task``,
    asked of an ``AsyncVectorEnv``'s workers."""
    attributes = {}
    for name in ("task_description", "task"):
        try:
            attributes[name] = env.get_attr(name)[0]
        except AttributeError:
            pass
    return SimpleNamespace(**attributes)


def main() -> None:
    from lerobot.scripts import lerobot_eval

    steps: list[int | None] = []
    outcomes: list[str | None] = []
    rollout = lerobot_eval.rollout

    def recording_rollout(env, *args, **kwargs):
        if not hasattr(env, "envs"):  # an AsyncVectorEnv (--eval.use_async_envs=true)
            env.envs = [first_env_attributes(env)]
        with FirstOutcomes(env) as first:
            data = rollout(env, *args, **kwargs)
        steps.extend(steps_to_success(data["success"]))
        outcomes.extend(first.outcomes)
        return data

    lerobot_eval.rollout = recording_rollout  # eval_policy looks it up in the module at each batch
    lerobot_eval.main()
    out = Path(next(arg.split("=", 1)[1] for arg in sys.argv if arg.startswith("--output_dir=")))
    n_episodes = json.loads((out / "eval_info.json").read_text())["overall"]["n_episodes"]
    (out / STEPS_FILE).write_text(json.dumps(steps[:n_episodes]))
    if any(outcome is not None for outcome in outcomes):
        (out / OUTCOMES_FILE).write_text(json.dumps(outcomes[:n_episodes]))


if __name__ == "__main__":
    main()
