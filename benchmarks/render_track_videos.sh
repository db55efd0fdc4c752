#!/usr/bin/env bash
# A `mate` policy's rollouts with the tracks its trajectory model predicts drawn over the frames: one validation
# episode (env seed 5000) per MetaWorld task, corner camera, kept as benchmarks/tracks_<task>_corner.gif; which
# policy, seed and outcome each shows goes to benchmarks/tracks_render.json (RESULTS.md prints it under the GIF).
#   benchmarks/render_track_videos.sh POLICY_DIR      (a .../pretrained_model folder of a mate checkpoint)
set -euo pipefail
cd "$(dirname "$0")/.."
policy=${1:?usage: $0 POLICY_DIR, the pretrained_model folder of a mate checkpoint}
out=outputs/benchmark/tracks_video
for task in button-press-v3 door-open-v3 drawer-open-v3 push-v3 pick-place-v3; do
    .venv/bin/python scripts/render_policy_tracks.py --policy.path="$policy" --env.type=mwsuite --env.task=$task \
        --env.image_size=64 --env.episode_length=150 --eval.n_episodes=1 --eval.batch_size=1 --seed=5000 --scale=3 \
        --fps=15 --gif=true --output_dir=$out
    cp $out/${task}_episode0_corner.gif benchmarks/tracks_${task}_corner.gif
done
cp $out/render_tracks.json benchmarks/tracks_render.json
