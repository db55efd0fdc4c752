"""Return rate and miss breakdown of the scripted table-tennis expert over seeded serves.

python scripts/eval_pingpong_expert.py --n_serves 100 --seed 0 --output benchmarks/pingpong_expert_outcomes.json

Each serve is classified as returned / no_contact / net / long / wide (``info["outcome"]``, defined in
``lerobot_mate.envs.pingpong.outcomes``).
"""

import argparse
import collections
import dataclasses
import json
import math
from pathlib import Path

from lerobot_mate.envs.pingpong.expert import evaluate_expert
from lerobot_mate.envs.pingpong.outcomes import OUTCOMES
from lerobot_mate.envs.pingpong.serve import ServeDistribution


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n_serves", type=int, default=100, help="serves to play")
    parser.add_argument("--seed", type=int, default=0, help="serves use seeds seed, seed + 1, ...")
    parser.add_argument("--spin_limit", type=float, default=None, help="serve spin range per axis (rad/s)")
    parser.add_argument("--output", type=Path, default=None, help="JSON file for the per-serve outcomes")
    args = parser.parse_args()
    env_kwargs = {}
    if args.spin_limit is not None:
        env_kwargs["serve"] = ServeDistribution(spin_limit=args.spin_limit)
    outcomes = evaluate_expert(n_serves=args.n_serves, seed=args.seed, env_kwargs=env_kwargs)
    returned = sum(outcome.returned for outcome in outcomes)
    rate = returned / len(outcomes)
    print(
        f"return rate {rate:.1%} ({returned}/{len(outcomes)} serves, "
        f"seeds {args.seed}-{args.seed + args.n_serves - 1})"
    )
    counts = collections.Counter(outcome.outcome for outcome in outcomes)
    breakdown = {name: counts.get(name, 0) for name in OUTCOMES}
    print("outcomes: " + ", ".join(f"{name} {count}" for name, count in breakdown.items()))
    missed = [(outcome.seed, outcome.outcome) for outcome in outcomes if not outcome.returned]
    if missed:
        print("not returned (seed, outcome): " + ", ".join(f"{seed} {name}" for seed, name in missed))
    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        report = {
            "n_serves": len(outcomes),
            "seed": args.seed,
            "return_rate": rate,
            "outcomes": breakdown,
            "serves": [
                # JSON has no NaN: a return that never landed on the table has no landing position.
                {**dataclasses.asdict(outcome), "landing_position": None}
                if math.isnan(outcome.landing_position[0])
                else dataclasses.asdict(outcome)
                for outcome in outcomes
            ],
        }
        args.output.write_text(json.dumps(report, indent=2, allow_nan=False))
        print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
