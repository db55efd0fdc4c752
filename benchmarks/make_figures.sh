#!/usr/bin/env bash
# The pictures of benchmarks/RESULTS.md, from the runs of benchmarks/run_cpu_grid.sh (outputs/benchmark/).
set -euo pipefail
cd "$(dirname "$0")/.."
py=.venv/bin/python
mw=outputs/benchmark/metaworld_cpu_paired

# Fig. 4: route / processed load over training, without (MM-MoE) and with (MATE) temperature and noise
$py scripts/plot_routing.py --run "MM-MoE (no T/N)=$mw/track_models/mm_moe/telemetry.jsonl" \
    --run "MATE (T/N)=$mw/track_models/mate/telemetry.jsonl" --out benchmarks/routing_load.png
# the same without the load-balancing loss (aux_loss_coef = 0), where it cannot hide what T/N does
$py scripts/plot_routing.py --run "Cosine (no T/N)=$mw/track_models/cosine_moe_noaux/telemetry.jsonl" \
    --run "Cosine + T/N=$mw/track_models/cosine_moe_tn_noaux/telemetry.jsonl" \
    --run "MM-MoE (no T/N)=$mw/track_models/mm_moe_noaux/telemetry.jsonl" \
    --run "MATE (T/N)=$mw/track_models/mate_noaux/telemetry.jsonl" --out benchmarks/routing_load_noaux.png
# which experts the image / language / track-query sub-tokens of MATE's trajectory model go to
$py scripts/plot_expert_assignment.py $mw/track_models/mate/train/checkpoints/last/pretrained_model \
    --dataset.root $mw/data/metaworld_videos_tracks --frames 64 --out benchmarks/expert_assignment.png
# MATE's rollouts with the predicted tracks drawn, one per task
benchmarks/render_track_videos.sh $mw/cells/mate_seed0/train/checkpoints/last/pretrained_model
# validation success against stage-2 CPU-minutes (benchmark_fewdemo.py --curves)
$py scripts/plot_learning_curves.py --cells benchmarks/cells --out benchmarks/learning_curves.png
$py scripts/report_benchmark.py
