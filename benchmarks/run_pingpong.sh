#!/usr/bin/env bash
# Table tennis, the tracker-observation recipe of benchmarks/RESULTS.md: record expert returns (64 px `front`
# camera zoomed 2x on the hitting zone + the simulated ball tracker), label the action-free videos (LK), train
# the dense (`baseline`) and MATE trajectory models of the seed, then one `mate` policy per trajectory model and
# demo count, and evaluate each on 100 seeded serves with `lerobot-eval`. Two runs side by side, one torch thread
# each. The recorded data is shared by all seeds.
# Resumable: every step whose output exists is skipped. Usage: benchmarks/run_pingpong.sh [SEED] [DEMOS...]
# PRESETS="mate" trains the policies of those trajectory models only; OMP_NUM_THREADS (default 1) per run.
# Logs and runs: outputs/pingpong/
set -euo pipefail
cd "$(dirname "$0")/.."
seed=${1:-0}
shift || true
demo_counts=("${@:-400}")
out=outputs/pingpong
data=$out/data
bin=.venv/bin
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} LP_NUM_THREADS=1 MUJOCO_GL=egl HF_HUB_OFFLINE=1
read -r -a presets <<<"${PRESETS:-baseline mate}"
mkdir -p "$out"

env_flags=(--env.type=pingpong --env.obs_type=pixels_agent_pos_environment_state --env.observation_width=64
           --env.observation_height=64 --env.camera_zoom=2)
track_flags=(--policy.track_transformer.image_size=64 --policy.track_transformer.patch_size=16
             --policy.track_transformer.dim=64 --policy.track_transformer.depth=2
             --policy.track_transformer.heads=4 --policy.track_transformer.dim_head=16
             --policy.track_transformer.ffn_hidden_dim=256)
# The table-tennis settings of the policy (benchmarks/MEASUREMENTS.md, table tennis): no joint state (copycat),
# a 5-step history of the ball tracker of which only the newest step's frame is encoded (by a 32-channel stem),
# 10-step action chunks, executed with ACT's temporal ensembling (chosen on validation serves over executing 5 at a
# time: benchmarks/RESULTS.md), no dropout, 12000 steps (~50 min each, two side by side; the probe: epochs are
# what the return rate needs).
policy_flags=(--policy.use_robot_state=false --policy.n_obs_steps=5 --policy.n_image_steps=1 --policy.dropout=0
              --policy.chunk_size=10 --policy.n_action_steps=1 --policy.temporal_ensemble_coeff=0.01
              --policy.image_size=64 --policy.patch_size=16 --policy.stem_channels=32 --policy.spatial_dim=64
              --policy.spatial_depth=1 --policy.spatial_heads=4 --policy.spatial_ffn_dim=128 --policy.temporal_dim=64
              --policy.temporal_depth=2 --policy.temporal_heads=4 --policy.head_hidden_dim=512
              --policy.optimizer_lr=1e-3 --policy.scheduler_decay_steps=${POLICY_STEPS:-12000})

if [ ! -f "$data/pp_demos/meta/info.json" ]; then
    $bin/python scripts/make_pingpong_dataset.py --root="$data" --name=pp --n_demos=400 --n_videos=100 \
        --image_size=64 --camera_zoom=2 --obs_type=pixels_agent_pos_environment_state >"$out/record.log" 2>&1
fi
if [ ! -f "$data/pp_heldout_videos/meta/info.json" ]; then
    $bin/python scripts/make_pingpong_dataset.py --root="$data" --name=pp_heldout --n_demos=0 --n_videos=10 \
        --seed=1 --image_size=64 --camera_zoom=2 --obs_type=pixels_agent_pos_environment_state \
        >"$out/record_heldout.log" 2>&1
fi
if [ ! -f "$data/pp_videos_tracks/meta/info.json" ]; then
    $bin/python scripts/annotate_tracks.py --repo_id=local/pp_videos --root="$data/pp_videos" \
        --output_root="$data/pp_videos_tracks" >"$out/label.log" 2>&1
fi

train() {  # train TYPE DATASET OUTPUT STEPS BATCH FLAGS...: skipped once its last checkpoint exists
    local type=$1 dataset=$2 output=$3 steps=$4 batch=$5
    shift 5
    [ -d "$output/checkpoints/last/pretrained_model" ] && return 0
    rm -rf "$output"  # an interrupted run: start it again
    /usr/bin/time -f "%e s wall" -o "$output.time" $bin/lerobot-train --policy.type="$type" --policy.device=cpu \
        --policy.push_to_hub=false --dataset.repo_id="local/$(basename "$dataset")" --dataset.root="$dataset" \
        --output_dir="$output" --steps="$steps" --batch_size="$batch" --num_workers=1 --save_freq="$steps" \
        --log_freq=100 --seed="$seed" --wandb.enable=false "$@" >"$output.log" 2>&1
}

for preset in baseline mate; do
    train mate_track "$data/pp_videos_tracks" "$out/track_${preset}_s$seed" "${TRACK_STEPS:-1500}" 32 \
        --config_path="lerobot_mate/presets/$preset.json" "${track_flags[@]}" &
done
wait
for preset in baseline mate; do
    track=$out/track_${preset}_s$seed
    [ -f "$track/track_error.json" ] || $bin/python scripts/eval_track_model.py \
        --policy.path="$track/checkpoints/last/pretrained_model" --dataset.root="$data/pp_heldout_videos" \
        --output="$track/track_error.json" --plot="$track/track_error.png" >"$track/track_error.log" 2>&1
done

for demos in "${demo_counts[@]}"; do
    episodes=$(python3 -c "print('[' + ','.join(map(str, range($demos))) + ']')")
    for preset in "${presets[@]}"; do
        run=$out/policy_${preset}_d${demos}_s$seed
        (
            train mate "$data/pp_demos" "$run" "${POLICY_STEPS:-12000}" 64 --dataset.episodes="$episodes" \
                --policy.track_model_path="$out/track_${preset}_s$seed/checkpoints/last/pretrained_model" \
                "${policy_flags[@]}"
            [ -f "$run/eval/eval_info.json" ] || $bin/python bench/eval_episodes.py \
                --policy.path="$run/checkpoints/last/pretrained_model" --output_dir="$run/eval" \
                --eval.n_episodes=100 --eval.batch_size=10 --seed=100000 "${env_flags[@]}" >"$run/eval.log" 2>&1
        ) &
    done
    wait
done
$bin/python scripts/collect_pingpong_runs.py --runs "$out"
$bin/python scripts/report_benchmark.py
