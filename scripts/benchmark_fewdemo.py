"""Resumable few-demo benchmark grid: cells (suite, variant, seed), one JSON each.

    python scripts/benchmark_fewdemo.py --profile cpu_paired --suite metaworld \
        --variants bc baseline switch mate act diffusion --seeds 0 1 2
    python scripts/benchmark_fewdemo.py --profile cpu_curves --curves --variants bc baseline mate act diffusion --seeds 0
    python scripts/report_benchmark.py   # -> benchmarks/RESULTS.md

Variants: bc (no tracks), baseline (dense trajectory model), the Table 2 rows switch, linear_moe, cosine_moe,
cosine_moe_tn, mm_moe, mate (the presets of configs/policy/; *_noaux: without the load-balancing loss), and
LeRobot's act and diffusion trained on the same demos. Profiles: toy (seconds, for tests), demo, cpu_paired
(50 paired evaluation episodes per task of the cpu_curves runs' final checkpoints), cpu_curves (learning
curves on the validation seeds) and its arms cpu_curves_*, the stage-1 arms cpu_track_* (with
--track_models_only), paper (ATM's sizes). A rerun skips finished cells (and curve points) and reuses finished
stages, so the grid fills up over several runs.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
from bench.grid import PROFILES, VARIANTS, Grid  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--profile", choices=sorted(PROFILES), default="cpu_paired")
    parser.add_argument("--suite", nargs="+", default=["metaworld"])
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=["bc", "baseline", "switch", "mate"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--work", type=Path, default=REPO / "outputs" / "benchmark", help="data and training runs")
    parser.add_argument("--cells", type=Path, default=REPO / "benchmarks" / "cells", help="one JSON per finished cell")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads per training/eval run; on 2 cores two grid processes with --threads 1 "
                             "finish more cells per hour than one with 2 threads (they share stages through locks)")
    parser.add_argument("--eval_workers", type=int, default=1,
                        help="tasks of a cell evaluated side by side (one lerobot-eval each); 3 on 2 idle cores "
                             "(a guided cell in 8.4 min, benchmarks/MEASUREMENTS.md)")
    parser.add_argument("--curves", action="store_true",
                        help="learning curves (a profile with curve_steps) instead of cells")
    parser.add_argument("--track_models_only", action="store_true",
                        help="train only the variants' trajectory models (their telemetry feeds the routing plots) "
                             "and measure each one's track error on the held-out videos (one JSON per model under "
                             "<cells>/track_models; profiles cpu_track_* are stage-1 arms)")
    args = parser.parse_args()  # fmt: skip
    grid = Grid(work=args.work, cells=args.cells, threads=args.threads, eval_workers=args.eval_workers)
    if args.track_models_only:
        for suite in args.suite:
            for variant in args.variants:
                if VARIANTS[variant].track_preset is None:
                    parser.error(f"variant {variant!r} has no trajectory model")
                record = grid.run_track_model(suite, PROFILES[args.profile], variant)
                error = record["track_error"]["all"]
                print(f"[grid] {suite} {variant}: trajectory model {record['track_error']['file']}, held-out track "
                      f"error median {error['median_px']:.2f} px, p90 {error['p90_px']:.2f} px")
        return
    # Seed-major order: every variant gets its first seed before any gets a third.
    for seed in args.seeds:
        for suite in args.suite:
            for variant in args.variants:
                run = grid.run_curve if args.curves else grid.run_cell
                run(suite, PROFILES[args.profile], variant, seed)


if __name__ == "__main__":
    main()
