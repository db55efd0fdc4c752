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
# MATE's rollouts with the predicted tracks drawn: one validation episode per task, corner camera kept as GIF
# (MATE_POLICY: another checkpoint than the grid's seed-0 cell)
policy=${MATE_POLICY:-$mw/cells/mate_seed0/train/checkpoints/last/pretrained_model}
for task in button-press-v3 door-open-v3 drawer-open-v3 push-v3 pick-place-v3; do
    $py scripts/render_policy_tracks.py --policy.path="$policy" --env.type=mwsuite --env.task=$task \
        --env.image_size=64 --env.episode_length=150 --eval.n_episodes=1 --eval.batch_size=1 --seed=5000 --scale=3 \
        --fps=15 --gif=true --output_dir=outputs/benchmark/tracks_video
    cp outputs/benchmark/tracks_video/${task}_episode0_corner.gif benchmarks/tracks_${task}_corner.gif
done
cp outputs/benchmark/tracks_video/render_tracks.json benchmarks/tracks_render.json
# validation success against stage-2 CPU-minutes (benchmark_fewdemo.py --curves)
$py scripts/plot_learning_curves.py --cells benchmarks/cells --out benchmarks/learning_curves.png
$py scripts/report_benchmark.py
