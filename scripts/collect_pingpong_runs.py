"""Gather the finished runs of ``benchmarks/run_pingpong.sh`` into one JSON for the report.

    python scripts/collect_pingpong_runs.py [--runs outputs/pingpong] [--out benchmarks/pingpong_policy.json]

Per policy run ``policy_<trajectory model>_d<demos>_s<seed>``: each serve's return (0/1) and miss class on
the evaluation seeds, the stage-2 training wall time and the flags it was trained with; per trajectory model:
its training wall time and held-out track error. ``scripts/report_benchmark.py`` renders it.
"""

import argparse
import json
import re
from pathlib import Path

EVAL_SEED_START = 100_000  # benchmarks/run_pingpong.sh evaluates every policy on serves 100000-100099
RUN_NAME = re.compile(r"policy_(?P<track_model>\w+?)_d(?P<demos>\d+)_s(?P<seed>\d+)$")


def wall_seconds(time_file: Path) -> float | None:
    """The ``/usr/bin/time -f "%e s wall"`` record of a run."""
    if not time_file.is_file():
        return None
    match = re.search(r"([\d.]+) s wall", time_file.read_text())
    return float(match.group(1)) if match else None


def collect(runs: Path) -> dict:
    policies = []
    for run in sorted(p for p in runs.iterdir() if p.is_dir() and RUN_NAME.match(p.name)):
        info = run / "eval" / "eval_info.json"
        outcomes_file = run / "eval" / "episode_outcomes.json"
        if not info.is_file() or not outcomes_file.is_file():
            continue
        (task,) = json.loads(info.read_text())["per_task"]
        config = json.loads((run / "checkpoints" / "last" / "pretrained_model" / "train_config.json").read_text())
        policy = config["policy"]
        policies.append({
            **{k: (int(v) if k != "track_model" else v) for k, v in RUN_NAME.match(run.name).groupdict().items()},
            "success": [int(bool(s)) for s in task["metrics"]["successes"]],
            "outcomes": json.loads(outcomes_file.read_text()),
            "eval_seed_start": EVAL_SEED_START,
            "train_seconds": wall_seconds(run.parent / f"{run.name}.time"),
            "steps": config["steps"], "batch_size": config["batch_size"],
            "policy": {k: policy[k] for k in ("use_robot_state", "n_obs_steps", "chunk_size", "n_action_steps",
                                              "image_size", "spatial_depth", "temporal_depth", "optimizer_lr")},
        })  # fmt: skip
    track_models = {}
    for track in sorted(runs.glob("track_*/track_error.json")):
        name = track.parent.name.removeprefix("track_")
        error = json.loads(track.read_text())
        track_models[name] = {"train_seconds": wall_seconds(runs / f"track_{name}.time"), "track_error": error}
    return {"policies": policies, "track_models": track_models}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=Path, default=Path("outputs/pingpong"))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/pingpong_policy.json"))
    args = parser.parse_args()
    collected = collect(args.runs)
    args.out.write_text(json.dumps(collected, indent=1) + "\n")
    print(f"{len(collected['policies'])} policy runs, {len(collected['track_models'])} trajectory models -> {args.out}")


if __name__ == "__main__":
    main()
