#!/usr/bin/env bash
# The `cpu` and `cpu_long` grids of benchmarks/RESULTS.md on a 2-core machine: two grid processes side by
# side, one torch thread each (more cells per hour than one process with two threads). Each rerun skips
# finished cells and reuses finished stages, so run it again to fill the remaining seeds.
# Logs: outputs/benchmark/grid_{a,b,long_a,long_b}.log
set -euo pipefail
cd "$(dirname "$0")/.."
grid=(.venv/bin/python scripts/benchmark_fewdemo.py --profile cpu --threads 1)
mkdir -p outputs/benchmark

(   # A: records the MetaWorld suite first
    "${grid[@]}" --suite metaworld --variants bc baseline switch_moe --seeds 0
    "${grid[@]}" --suite metaworld --variants mm_moe --track_models_only   # Fig. 4: routing without T/N
    "${grid[@]}" --suite metaworld --variants bc baseline switch_moe --seeds 1 2
) >outputs/benchmark/grid_a.log 2>&1 &

(   # B: records ping-pong meanwhile, then joins the MetaWorld suite once A has recorded it
    "${grid[@]}" --suite pingpong --variants baseline mate --track_models_only
    "${grid[@]}" --suite metaworld --variants mate act diffusion --seeds 0
    "${grid[@]}" --suite pingpong --variants baseline mate --seeds 0
    "${grid[@]}" --suite metaworld --variants mate act diffusion --seeds 1 2
) >outputs/benchmark/grid_b.log 2>&1 &

wait

# cpu_long: stage 2 trained 4x longer on the same recordings and trajectory models
long=(.venv/bin/python scripts/benchmark_fewdemo.py --profile cpu_long --threads 1)
(   "${long[@]}" --suite metaworld --variants mate --seeds 0
    "${long[@]}" --suite pingpong --variants baseline mate --seeds 0
    "${long[@]}" --suite metaworld --variants mate --seeds 1 2
) >outputs/benchmark/grid_long_a.log 2>&1 &
"${long[@]}" --suite metaworld --variants bc baseline --seeds 0 1 2 >outputs/benchmark/grid_long_b.log 2>&1 &

wait
.venv/bin/python scripts/report_benchmark.py
