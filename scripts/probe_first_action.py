"""Does a trained policy's first action depend on where the object lies? The action it takes on each demo's first
frame, against the demo's own first action.

    python scripts/probe_first_action.py --policy.path=<run>/checkpoints/last/pretrained_model \
        --dataset.root=<demos> --output=first_action.json

Any LeRobot policy type (``mate``, ``act``, ...) as saved by ``lerobot-train``. In a few-demo dataset whose demos start
from one robot pose, the first frame is the only input that tells the demos apart: the state and the task are the
same for all of them, so a policy that does not read the object's place from the frame takes one first action for
every demo of a task (their mean, about). Each demo's first observation goes through the policy's own pre- and
post-processors with a fresh ``reset()``, as at the start of an evaluation episode. Prints per task, for each action
dimension, how far the demos' first actions spread (their standard deviation over the task's demos), how far the
policy's do, and its mean absolute error against the demos'; writes every demo's pair as JSON.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

import lerobot_mate  # noqa: F401  (registers the policy types)


def first_actions(policy, preprocessor, postprocessor, dataset: LeRobotDataset) -> list[dict]:
    """Per episode: its task, the demo's first action and the policy's on the demo's first observation."""
    rows = []
    starts = dataset.meta.episodes["dataset_from_index"]
    for episode, start in enumerate(starts):
        item = dataset[int(start)]
        batch = {key: value.unsqueeze(0) if torch.is_tensor(value) else [value]
                 for key, value in item.items() if key.startswith("observation.") or key == "task"}  # fmt: skip
        policy.reset()
        with torch.no_grad():
            action = postprocessor(policy.select_action(preprocessor(batch)))
        rows.append({"episode": episode, "task": item["task"], "demo": item["action"].tolist(),
                     "policy": action[0].tolist()})  # fmt: skip
    return rows


def summarise(rows: list[dict]) -> dict[str, dict]:
    """Per task: the demos' and the policy's spread of first actions, and the policy's mean absolute error."""
    summary = {}
    for task in sorted({row["task"] for row in rows}):
        demo = np.array([row["demo"] for row in rows if row["task"] == task])
        policy = np.array([row["policy"] for row in rows if row["task"] == task])
        summary[task] = {"demos": len(demo), "demo_spread": demo.std(axis=0).tolist(),
                         "policy_spread": policy.std(axis=0).tolist(),
                         "mean_abs_error": np.abs(policy - demo).mean(axis=0).tolist()}  # fmt: skip
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy.path", dest="policy_path", type=Path, required=True)
    parser.add_argument("--dataset.root", dest="root", type=Path, required=True)
    parser.add_argument("--output", type=Path, required=True)
    args = parser.parse_args()

    config = PreTrainedConfig.from_pretrained(args.policy_path)
    config.device = "cpu"
    policy = get_policy_class(config.type).from_pretrained(args.policy_path, config=config).eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=config, pretrained_path=str(args.policy_path),
        preprocessor_overrides={"device_processor": {"device": "cpu"}})
    dataset = LeRobotDataset(f"local/{args.root.name}", root=args.root)
    rows = first_actions(policy, preprocessor, postprocessor, dataset)
    summary = summarise(rows)

    def cells(values: list[float]) -> str:
        return " / ".join(f"{value:.2f}" for value in values)

    print("| task | demos | demos' spread (std per action dim) | policy's spread | policy's mean abs error |")
    print("|---|---|---|---|---|")
    for task, entry in summary.items():
        print(f"| {task} | {entry['demos']} | {cells(entry['demo_spread'])} | {cells(entry['policy_spread'])} "
              f"| {cells(entry['mean_abs_error'])} |")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps({"policy_path": str(args.policy_path), "dataset_root": str(args.root),
                                       "summary": summary, "episodes": rows}, indent=2) + "\n")  # fmt: skip
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
