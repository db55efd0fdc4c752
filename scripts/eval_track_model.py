"""Track prediction error of a trained trajectory model (``mate_track``) on held-out videos.

    python scripts/eval_track_model.py --policy.path=outputs/track/checkpoints/last/pretrained_model \
        --dataset.root=data/heldout_videos --output=track_error.json --plot=track_error.png

The videos must come from scripts/make_metaworld_dataset.py or scripts/make_pingpong_dataset.py (they hold
the simulator's ground-truth tracks) and should be recorded with another ``--seed`` than the training videos.
Every ``--window_stride`` frames the model is queried with ground-truth points visible at that frame; its
predicted tracks are compared with the truth over its horizon where the points are truly visible. Prints,
per camera, the median / p90 / mean pixel error beside the same for zero motion (every point staying at its
query: what a model that learned no motion scores), and the mean over the moving point-steps only (the truth
over 2 px from the query; their share of all), how far the tracks a policy's query grid gets from one frame
lie from those of another frame of the same video (grid spread: 0 for a model whose tracks ignore the frame),
and writes everything, with the median error per horizon
step, to the JSON file. ``--plot`` draws true and predicted tracks on frames of one held-out video.
"""

import argparse
import json
import os
from pathlib import Path

import imageio.v3 as iio

import lerobot_mate  # noqa: F401  (registers the policy types)
from lerobot_mate.dataset_check import check_dataset, exit_on_bad_input
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy
from lerobot_mate.tracks.evaluate import draw_predicted_vs_true, evaluate_track_model


def load_track_model(path: Path) -> MATETrackPolicy:
    """The ``mate_track`` checkpoint at ``path``; any other folder is an error naming what it holds."""
    config = path / "config.json"
    if not config.is_file():
        raise FileNotFoundError(
            f"{config} does not exist: --policy.path must be a checkpoint's pretrained_model folder."
        )
    policy_type = json.loads(config.read_text()).get("type")
    if policy_type != "mate_track":
        raise ValueError(
            f"{path} holds a {policy_type!r} checkpoint, not a `mate_track` trajectory model: pass the stage-1 "
            "checkpoint (a `mate` policy names it in its `track_model_path`)."
        )
    return MATETrackPolicy.from_pretrained(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy.path", dest="policy_path", type=Path, required=True,
                        help="a mate_track checkpoint (.../checkpoints/last/pretrained_model)")
    parser.add_argument("--dataset.root", dest="root", type=Path, required=True,
                        help="held-out videos recorded with ground-truth tracks")
    parser.add_argument("--dataset.repo_id", dest="repo_id", default=None,
                        help="the dataset's repo id (a label for local datasets); default local/<folder name>")
    parser.add_argument("--output", type=Path, required=True, help="JSON file for the results")
    parser.add_argument("--plot", type=Path, default=None, help="PNG of true vs predicted tracks of one video")
    parser.add_argument("--plot_episode", type=int, default=0, help="episode index of the plotted video")
    parser.add_argument("--plot_camera", default=None, help="video key of the plot (default: the model's first)")
    parser.add_argument("--window_stride", type=int, default=4, help="query the model every this many frames")
    parser.add_argument("--max_points", type=int, default=None,
                        help="ground-truth points queried per window (default: the model's num_track_points)")
    parser.add_argument("--max_episodes", type=int, default=None, help="evaluate only the first episodes")
    parser.add_argument("--batch_size", type=int, default=32, help="windows per forward pass")
    parser.add_argument("--seed", type=int, default=0, help="seed of the query-point draw")
    args = parser.parse_args()  # fmt: skip

    repo_id = args.repo_id or f"local/{args.root.name}"
    with exit_on_bad_input(ValueError, KeyError):
        check_dataset(args.root)
        policy = load_track_model(args.policy_path)
        accuracy = evaluate_track_model(
            policy, repo_id, args.root, window_stride=args.window_stride, max_points_per_window=args.max_points,
            max_episodes=args.max_episodes, seed=args.seed, batch_size=args.batch_size,
        )  # fmt: skip
        if args.plot is not None:
            picture = draw_predicted_vs_true(
                policy, repo_id, args.root, episode_index=args.plot_episode, video_key=args.plot_camera, seed=args.seed
            )
    results = {
        "policy_path": str(args.policy_path), "dataset_root": str(args.root),
        "horizon": policy.config.track_transformer.num_track_ts, "window_stride": args.window_stride,
        "max_points_per_window": args.max_points or policy.config.num_track_points, "seed": args.seed,
        "accuracy": accuracy, "cpu_count": os.cpu_count(),
    }  # fmt: skip
    columns = {"median px": "median_px", "p90 px": "p90_px", "mean px": "mean_px",
               "0-motion med": "zero_motion_median_px", "0-motion p90": "zero_motion_p90_px",
               "moving share": "moving_fraction", "moving mean": "moving_mean_px",
               "0-motion mov.": "moving_zero_motion_mean_px", "grid spread": "grid_frame_spread_px"}  # fmt: skip
    print(f"{'camera':<10}{'size':>10}" + "".join(f"{name:>14}" for name in columns) + f"{'n':>10}")
    for camera, row in accuracy.items():
        size = "x".join(map(str, row["image_size"])) if camera != "all" and row["image_size"] else ""
        values = "".join(f"{row[key]:>14.2f}" for key in columns.values())
        print(f"{camera:<10}{size:>10}{values}{row['n_errors']:>10}")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    if args.plot is not None:
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(args.plot, picture)
        print(f"wrote {args.plot}")
    args.output.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
