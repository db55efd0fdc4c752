#!/usr/bin/env bash
# The learning curves of benchmarks/RESULTS.md (profile `cpu_curves`, one training seed, validation seeds) and
# the study arms (`cpu_curves_*`, each one change to it), on a 2-core machine: two processes side by side, one
# torch thread each. The cpu_paired budgets are read off these curves before benchmarks/run_cpu_grid.sh runs.
# Each rerun skips finished points and reuses finished stages. Logs: outputs/benchmark/grid_curves_{a,b}.log
set -euo pipefail
cd "$(dirname "$0")/.."
curves=(.venv/bin/python scripts/benchmark_fewdemo.py --curves --threads 1 --suite metaworld --seeds 0)
mkdir -p outputs/benchmark

(   # A: plain BC, then the first study arm (MATE with chunking + temporal ensembling), then the dense baseline
    "${curves[@]}" --profile cpu_curves --variants bc
    "${curves[@]}" --profile cpu_curves_chunks --variants mate
    "${curves[@]}" --profile cpu_curves --variants baseline diffusion
) >outputs/benchmark/grid_curves_a.log 2>&1 &

(   # B: MATE (its trajectory model first), then LeRobot's ACT
    "${curves[@]}" --profile cpu_curves --variants mate act
) >outputs/benchmark/grid_curves_b.log 2>&1 &

wait
.venv/bin/python scripts/plot_learning_curves.py --cells benchmarks/cells --out benchmarks/learning_curves.png
.venv/bin/python scripts/report_benchmark.py
