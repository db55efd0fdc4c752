"""Measure LK tracking against the simulator's ground truth and the labelling throughput.

    python scripts/eval_tracker.py --repo_id=local/suite_videos --root=data/suite_videos --output=lk_eval.json

The dataset must come from scripts/make_metaworld_dataset.py (it holds the ground-truth sidecar).
Prints a table of pixel errors per camera ("median/p90 px": where LK still tracks the point; "all
median/p90": at every truly visible step, lost points at their frozen position; "tracked": share of
truly visible steps LK still tracks) and writes everything to the JSON file.
"""

import argparse
import json
import os
from pathlib import Path

from lerobot_mate.dataset_check import check_dataset, exit_on_bad_input
from lerobot_mate.tracks import LKConfig, TrackLabelConfig
from lerobot_mate.tracks.evaluate import evaluate_lk, measure_annotation_throughput


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repo_id", required=True, help="the dataset's repo id (a label for local datasets)")
    parser.add_argument("--root", required=True, help="a dataset recorded with ground-truth tracks")
    parser.add_argument("--output", required=True, help="JSON file for the results")
    parser.add_argument("--horizon", type=int, default=TrackLabelConfig.horizon, help="window length T")
    parser.add_argument(
        "--window_stride", type=int, default=4, help="evaluate windows starting every this many frames"
    )
    parser.add_argument("--max_episodes", type=int, default=None, help="evaluate only the first episodes")
    parser.add_argument("--win_size", type=int, default=LKConfig.win_size, help="LK window side in pixels")
    parser.add_argument("--max_level", type=int, default=LKConfig.max_level, help="LK pyramid levels")
    parser.add_argument(
        "--fb_threshold", type=float, default=LKConfig.fb_threshold, help="forward-backward limit, px"
    )
    parser.add_argument("--skip_throughput", action="store_true", help="do not time a full annotation run")
    args = parser.parse_args()

    with exit_on_bad_input():
        check_dataset(args.root)
    lk = LKConfig(win_size=args.win_size, max_level=args.max_level, fb_threshold=args.fb_threshold)
    accuracy = evaluate_lk(
        args.repo_id,
        args.root,
        lk=lk,
        horizon=args.horizon,
        window_stride=args.window_stride,
        max_episodes=args.max_episodes,
    )
    results = {"lk": vars(lk), "horizon": args.horizon, "accuracy": accuracy, "cpu_count": os.cpu_count()}
    columns = {
        "median px": "median_px",
        "p90 px": "p90_px",
        "all median": "all_visible_median_px",
        "all p90": "all_visible_p90_px",
        "tracked": "tracked_fraction",
        "vis acc": "visibility_accuracy",
    }
    print(f"{'camera':<10}{'size':>10}" + "".join(f"{name:>12}" for name in columns) + f"{'n':>10}")
    for camera, row in accuracy.items():
        size = "x".join(map(str, row["image_size"])) if camera != "all" else ""
        values = "".join(f"{row[key]:>12.2f}" for key in columns.values())
        print(f"{camera:<10}{size:>10}{values}{row['n_errors']:>10}")
    if not args.skip_throughput:
        throughput = measure_annotation_throughput(args.repo_id, args.root, TrackLabelConfig(lk=lk))
        results["throughput"] = throughput
        print(
            f"annotation (lk): {throughput['frames']} frames x {throughput['cameras']} cameras in "
            f"{throughput['seconds']:.1f} s = {throughput['frames_per_s']:.1f} frames/s "
            f"({throughput['camera_frames_per_s']:.1f} camera-frames/s)"
        )
    Path(args.output).write_text(json.dumps(results, indent=2))
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
