"""The expert row of RESULTS.md: MetaWorld's scripted experts on the grid's 50 evaluation seeds per task.

    python scripts/eval_mw_expert.py --profile cpu_paired --out benchmarks/expert_metaworld.json

``--goal_blind``: the experts aim for the middle of each task's goal range instead of the episode's goal, the success
a policy that cannot see the goal could reach at best.
"""

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package

os.environ.setdefault("MUJOCO_GL", "egl")

from bench.expert import expert_row  # noqa: E402
from bench.grid import EVAL_SEED_START, PROFILES, _suites  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--profile", choices=sorted(PROFILES), default="cpu_paired")
    parser.add_argument("--episodes", type=int, default=None, help="default: the profile's eval_episodes")
    parser.add_argument("--episode_length", type=int, default=None, help="default: the profile's")
    parser.add_argument("--action_noise", type=float, default=0.0)
    parser.add_argument("--goal_blind", action="store_true", help="aim for the middle of the goal range")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "expert_metaworld.json")
    args = parser.parse_args()
    profile = PROFILES[args.profile]
    episodes = args.episodes or profile.eval_episodes
    length = args.episode_length or profile.episode_length
    seeds = list(range(EVAL_SEED_START, EVAL_SEED_START + episodes))
    row = expert_row(profile.tasks_of(_suites()["metaworld"]), seeds, length, args.action_noise, args.goal_blind)
    for task, result in row["per_task"].items():
        print(f"{task}: {result['success_rate']:.0f}% in {length} steps (median {result['steps_median']}, "
              f"max {result['steps_max']} steps to success), {result['seconds']:.1f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"profile": profile.name, **row}, indent=2) + "\n")
    print(args.out)


if __name__ == "__main__":
    main()
