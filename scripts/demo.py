"""The main job on the embedded default: a small MetaWorld suite through both MATE stages.

    python scripts/demo.py [--work outputs/demo] [--variants mate bc] [--profile demo]

For each variant it records the suite with MetaWorld's scripted experts (demos + action-free videos),
labels the videos with point tracks (OpenCV Lucas-Kanade), trains the trajectory model with
``lerobot-train --policy.type=mate_track``, trains the policy with ``lerobot-train --policy.type=mate``
and evaluates each task with ``lerobot-eval``; then it prints a results table. It is the benchmark grid's
``demo`` profile (``bench/grid.py``): everything offline through LeRobot's CLIs, and a
rerun reuses what finished, so an interrupted demo continues where it stopped. ``--profile toy`` runs the same
steps on one task with tiny models in 2-3 minutes: a check of the set-up, not a result.
"""

import argparse
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
from bench import stats  # noqa: E402
from bench.grid import PROFILES, VARIANTS, Grid  # noqa: E402
from bench.report import render_report  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--work", type=Path, default=REPO / "outputs" / "demo")
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=["mate", "bc"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", choices=["demo", "toy"], default="demo")
    args = parser.parse_args()
    # The variants side by side, one torch thread per run: BC trains and evaluates while the trajectory model trains
    # (the grid's locks make the shared recordings once); each cell evaluates its two tasks side by side.
    grid = Grid(work=args.work, cells=args.work / "cells", threads=1, eval_workers=2)
    with ThreadPoolExecutor(max_workers=len(args.variants)) as pool:
        cells = list(pool.map(lambda variant: grid.run_cell("metaworld", PROFILES[args.profile], variant, args.seed),
                              args.variants))
    report = args.work / "RESULTS.md"
    report.write_text(render_report(cells))
    tasks = list(cells[0]["per_task_success"])
    print("\n| variant | " + " | ".join(tasks) + " | average | train s |")
    print("|---|" + "---|" * (len(tasks) + 2))
    for cell in cells:
        per_task, average = stats.estimate(stats.success_array([cell], tasks))
        seconds = sum(cell["train_seconds"].values())
        print(f"| {cell['variant']} | " + " | ".join(map(str, per_task)) + f" | {average} | {seconds:.0f} |")
    episodes = len(stats.episode_successes(cells[0], tasks[0]))
    print(f"\nsuccess in % over {episodes} episodes per task (one episode = {100 / episodes:.0f} points), 95% bootstrap "
          f"interval over the episodes in brackets; full report: {report}")


if __name__ == "__main__":
    main()
