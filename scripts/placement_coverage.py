"""Does success fall with the distance from the demos' placements? Per task, the evaluation episodes of the given
grid cells split into thirds by how far their placement (object x, y and goal x, y, z) lies from the nearest demo's.

    python scripts/placement_coverage.py --cells benchmarks/cells/metaworld__<profile>__*__seed*.json \
        [--cells <another group of cells> ...] --image_sizes 64 128 --output placements.json \
        --demos_root outputs/benchmark/metaworld_cpu_paired/data/metaworld_demos

The demos' placements are replayed from the recording's seeds (``--record_seed``, ``--action_noise``: the values
the datasets were recorded with; the grid records with 0 and 0.1); ``--demos_root`` checks the replay against the
recorded dataset (each demo's length) and refuses a mismatch. Each ``--cells`` is a group: a placement's success
pools the group's cells (all cells must be evaluated on the same seeds). Prints, per task and group: the near
third's and the far third's success and near - far, each with a 95% bootstrap interval over the placements; with
``--image_sizes``, per task, camera and size, how many pixels the first frames of two placements differ in (the
median over ten consecutive evaluation seeds). Writes it all as JSON with the placements and distances.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
from bench.placements import (  # noqa: E402
    check_replay, eval_placements, near_far, nearest_distance, pixels_changed, recorded_lengths, replay_demos)


def read_cells(paths: list[Path]) -> tuple[list[dict], list[str], list[int]]:
    """The cells, their common tasks and their common evaluation seeds (an error names the cell that differs)."""
    cells = [json.loads(path.read_text()) for path in paths]
    tasks = list(cells[0]["per_episode"])
    seeds = cells[0]["per_episode"][tasks[0]]["seeds"]
    for path, cell in zip(paths, cells, strict=True):
        for task in tasks:
            episodes = cell["per_episode"].get(task)
            if episodes is None or episodes["seeds"] != seeds:
                raise SystemExit(f"{path}: {task} is not evaluated on the seeds of {paths[0]} "
                                 f"({seeds[0]}..{seeds[-1]}, {len(seeds)} episodes)")  # fmt: skip
    return cells, tasks, seeds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", type=Path, nargs="+", action="append", required=True,
                        help="one group of cells; give --cells again for another group")
    parser.add_argument("--n_demos", type=int, default=10, help="demos per task in the training dataset")
    parser.add_argument("--record_seed", type=int, default=0)
    parser.add_argument("--action_noise", type=float, default=0.1)
    parser.add_argument("--demos_root", type=Path, default=None, help="the recorded demos, to check the replay")
    parser.add_argument("--image_sizes", type=int, nargs="*", default=[],
                        help="also count, per camera at each size, the pixels two placements' first frames differ in")
    parser.add_argument("--output", type=Path, required=True)
    args = parser.parse_args()

    cells, tasks, seeds = read_cells([path for paths in args.cells for path in paths])
    bounds = np.cumsum([0, *(len(paths) for paths in args.cells)])
    groups = [cells[start:end] for start, end in zip(bounds[:-1], bounds[1:], strict=True)]
    recorded = recorded_lengths(args.demos_root) if args.demos_root else None
    results = {}
    print(f"{len(seeds)} placements per task; a placement's success pools its group's cells")
    print("| task | group | near third: distance, success % [95%] | far third: distance, success % [95%] "
          "| near - far [95% interval] |")
    print("|---|---|---|---|---|")
    for task in tasks:
        replayed = replay_demos(task, args.n_demos, args.record_seed, args.action_noise)
        demos, lengths = np.stack([demo["placement"] for demo in replayed]), [demo["length"] for demo in replayed]
        if recorded is not None:
            try:
                check_replay(replayed, task, args.demos_root, recorded)
            except ValueError as error:
                raise SystemExit(str(error)) from None
        evals = eval_placements(task, seeds)
        distance = nearest_distance(evals, demos)
        splits = []
        for number, cells in enumerate(groups, start=1):
            split = near_far(np.array([cell["per_episode"][task]["success"] for cell in cells]), distance)
            splits.append(split)
            print(f"| {task} | {number} ({len(cells)} cells) | < {100 * split['near_below_m']:.1f} cm: "
                  f"{split['near']:.1f} [{split['near_low']:.1f}, {split['near_high']:.1f}] | "
                  f"> {100 * split['far_above_m']:.1f} cm: {split['far']:.1f} [{split['far_low']:.1f}, "
                  f"{split['far_high']:.1f}] | "
                  f"{split['difference']:+.1f} [{split['low']:+.1f}, {split['high']:+.1f}] |")
        results[task] = {"groups": splits, "demo_placements": demos.tolist(), "demo_lengths": lengths,
                         "eval_placements": evals.tolist(), "nearest_demo_m": distance.tolist()}  # fmt: skip
    if args.image_sizes:
        for task in tasks:
            # the first frames of ten placements: how much of a placement each camera shows at each size
            results[task]["pixels_changed"] = {size: pixels_changed(task, seeds[:10], size)
                                               for size in args.image_sizes}
        cameras = list(results[tasks[0]]["pixels_changed"][args.image_sizes[0]])
        print("\n| task | image size | " + " | ".join(f"{camera}: pixels that differ" for camera in cameras) + " |")
        print("|---|---|" + "---|" * len(cameras))
        for task in tasks:
            for size, changed in results[task]["pixels_changed"].items():
                counts = " | ".join(f"{changed[camera]:.0f} of {size * size}" for camera in cameras)
                print(f"| {task} | {size} | {counts} |")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps({"groups": [[str(p) for p in paths] for paths in args.cells], "seeds": seeds,
                                       "record_seed": args.record_seed, "action_noise": args.action_noise,
                                       "tasks": results}, indent=1))  # fmt: skip
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
