"""Episodes per second of one MetaWorld task's evaluation, one episode at a time vs LeRobot's batched evaluation.

Trains a cpu-profile-sized ``mate`` policy for 2 steps on 1 demo (an untrained policy rarely succeeds, so
every episode runs the full ``episode_length``: the slowest case), then evaluates it with the grid's
evaluation at each ``--batch_sizes`` (``--eval.batch_size``, one vector env of that many envs):

    python scripts/bench_eval_speed.py --episodes 10 --batch_sizes 1 10 --out benchmarks/eval_speed.json
"""

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
from bench.grid import EVAL_SEED_START, PROFILES, VARIANTS, Grid, _suites, machine  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="button-press-v3")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--batch_sizes", type=int, nargs="+", default=[1, 10])
    parser.add_argument("--threads", type=int, default=1, help="torch threads of each run (OMP_NUM_THREADS)")
    parser.add_argument("--work", type=Path, default=REPO / "outputs" / "eval_speed")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "eval_speed.json")
    args = parser.parse_args()
    profile = replace(PROFILES["cpu_paired"], name="eval_speed", n_demos=1, n_videos=1, track_steps=2, policy_steps=2,
                      tasks={"metaworld": (args.task,)})  # fmt: skip
    grid = Grid(work=args.work, cells=args.work / "cells", threads=args.threads)
    suite = _suites()["metaworld"]
    policy_dir, _, _, _ = grid.train_policy(suite, profile, VARIANTS["mate"], seed=0)
    rows = []
    for batch in args.batch_sizes:
        out = args.work / "eval" / f"batch{batch}"
        started = time.perf_counter()
        result = grid.evaluate(policy_dir, suite, args.task, replace(profile, eval_batch_size=batch), EVAL_SEED_START,
                               args.episodes, out)  # fmt: skip
        seconds = time.perf_counter() - started
        steps = json.loads((out / "eval_info.json").read_text())["overall"]
        rows.append({"batch_size": batch, "episodes": args.episodes, "seconds": seconds,
                     "episodes_per_second": args.episodes / seconds, "successes": sum(result["success"]),
                     "lerobot_eval_s": steps["eval_s"]})  # fmt: skip
        print(f"batch {batch}: {args.episodes} episodes in {seconds:.1f} s = {args.episodes / seconds:.3f} episodes/s")
    report = {"task": args.task, "episode_length": profile.episode_length, "image_size": profile.image_size,
              "threads": args.threads, "load_average": os.getloadavg(), "machine": machine(), "rows": rows}  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(args.out)


if __name__ == "__main__":
    main()
