#!/usr/bin/env bash
# The `cpu_paired` grid of benchmarks/RESULTS.md on a 2-core machine: two grid processes side by side, one
# torch thread each (more cells per hour than one process with two threads). Each rerun skips finished cells
# and reuses finished stages, so run it again to fill the remaining seeds. Its budgets come from the learning
# curves of benchmarks/run_cpu_curves.sh. The old `cpu` / `cpu_long` cells
# (5 episodes, unmatched presets) stay in benchmarks/cells under their names.
# Logs: outputs/benchmark/grid_{a,b}.log
set -euo pipefail
cd "$(dirname "$0")/.."
grid=(.venv/bin/python scripts/benchmark_fewdemo.py --profile cpu_paired --threads 1)
mkdir -p outputs/benchmark

(   # A: records the MetaWorld suite first
    "${grid[@]}" --suite metaworld --variants bc baseline switch --seeds 0
    # Fig. 4: routing without T/N, and every T/N pair without the balance loss
    "${grid[@]}" --suite metaworld --variants mm_moe cosine_moe_noaux cosine_moe_tn_noaux mm_moe_noaux mate_noaux \
        --track_models_only
    "${grid[@]}" --suite metaworld --variants bc baseline switch --seeds 1 2
) >outputs/benchmark/grid_a.log 2>&1 &

(   # B: records ping-pong meanwhile, then joins the MetaWorld suite once A has recorded it
    "${grid[@]}" --suite pingpong --variants baseline mate --track_models_only
    "${grid[@]}" --suite metaworld --variants mate act diffusion --seeds 0
    "${grid[@]}" --suite pingpong --variants baseline mate --seeds 0
    "${grid[@]}" --suite metaworld --variants mate act diffusion --seeds 1 2
) >outputs/benchmark/grid_b.log 2>&1 &

wait

.venv/bin/python scripts/eval_mw_expert.py --profile cpu_paired
.venv/bin/python scripts/report_benchmark.py
