"""Gather the finished runs of ``benchmarks/run_pingpong.sh`` into one JSON for the report.

    python scripts/collect_pingpong_runs.py [--runs outputs/pingpong ...] [--out benchmarks/pingpong_policy.json]

Per policy run ``policy_<trajectory model>_d<demos>_s<seed>``: each serve's return (0/1) and miss class on
the evaluation seeds, the stage-2 training wall time and the settings it was trained with (runs of several
recipes, e.g. an earlier one kept in a subfolder, are told apart by these); per trajectory model
``track_<name>_s<seed>``: its training wall time and held-out track error. ``scripts/report_benchmark.py``
renders it.
"""

import argparse
import dataclasses
import json
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lerobot_mate.policies.mate.configuration_mate import MATEConfig  # noqa: E402

EVAL_SEED_START = 100_000  # benchmarks/run_pingpong.sh evaluates every policy on serves 100000-100099
RUN_NAME = re.compile(r"policy_(?P<track_model>\w+?)_d(?P<demos>\d+)_s(?P<seed>\d+)$")
TRACK_RUN_NAME = re.compile(r"track_(?P<name>\w+?)_s(?P<seed>\d+)$")
POLICY_SETTINGS = ("use_robot_state", "n_obs_steps", "n_image_steps", "chunk_size", "n_action_steps", "image_size",
                   "stem_channels", "spatial_depth", "temporal_depth", "dropout", "optimizer_lr", "temporal_ensemble_coeff")  # fmt: skip
# A setting newer than a run's checkpoint: the default, which is what the older version did.
DEFAULTS = {field.name: field.default for field in dataclasses.fields(MATEConfig)}


def wall_seconds(time_file: Path) -> float | None:
    """The ``/usr/bin/time -f "%e s wall"`` record of a run."""
    if not time_file.is_file():
        return None
    match = re.search(r"([\d.]+) s wall", time_file.read_text())
    return float(match.group(1)) if match else None


def run_dirs(folders: list[Path], name: re.Pattern) -> list[Path]:
    """Runs named ``name`` in ``folders`` or one level below them (an earlier recipe's runs kept in a subfolder)."""
    return sorted(p for folder in folders for p in (*folder.glob("*"), *folder.glob("*/*"))
                  if p.is_dir() and name.match(p.name))  # fmt: skip


def collect(folders: list[Path]) -> dict:
    policies = []
    for run in run_dirs(folders, RUN_NAME):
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
            "policy": {k: policy.get(k, DEFAULTS[k]) for k in POLICY_SETTINGS},
        })  # fmt: skip
    track_models = []
    for track in run_dirs(folders, TRACK_RUN_NAME):
        error_file = track / "track_error.json"
        if error_file.is_file():
            name, seed = TRACK_RUN_NAME.match(track.name).group("name", "seed")
            track_models.append({"name": name, "seed": int(seed), "track_error": json.loads(error_file.read_text()),
                                 "train_seconds": wall_seconds(track.parent / f"{track.name}.time")})  # fmt: skip
    return {"policies": policies, "track_models": track_models}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=Path, nargs="+", default=[Path("outputs/pingpong")], help="folders of runs (searched one level deep)")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/pingpong_policy.json"))
    args = parser.parse_args()
    collected = collect(args.runs)
    args.out.write_text(json.dumps(collected, indent=1) + "\n")
    print(f"{len(collected['policies'])} policy runs, {len(collected['track_models'])} trajectory models -> {args.out}")


if __name__ == "__main__":
    main()
