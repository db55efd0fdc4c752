"""Measure LK tracking against the simulator's ground truth and the labelling throughput.

    python scripts/eval_tracker.py --repo_id=local/mw5_videos --root=data/mw5_videos --output=lk_eval.json

The dataset must come from scripts/make_metaworld_dataset.py (it holds the ground-truth sidecar).
Prints a table of pixel errors per camera and writes everything to the JSON file.
"""

import argparse
import json
import os
from pathlib import Path

from lerobot_mate.tracks import LKConfig, TrackLabelConfig
from lerobot_mate.tracks.evaluate import evaluate_lk, measure_annotation_throughput


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repo_id", required=True, help="the dataset's repo id (a label for local datasets)")
    parser.add_argument("--root", required=True, help="a dataset recorded with ground-truth tracks")
    parser.add_argument("--output", required=True, help="JSON file for the results")
    parser.add_argument("--horizon", type=int, default=TrackLabelConfig.horizon, help="window length T")
    parser.add_argument("--window_stride", type=int, default=4, help="evaluate windows starting every this many frames")
    parser.add_argument("--max_episodes", type=int, default=None, help="evaluate only the first episodes")
    parser.add_argument("--win_size", type=int, default=LKConfig.win_size, help="LK window side in pixels")
    parser.add_argument("--max_level", type=int, default=LKConfig.max_level, help="LK pyramid levels")
    parser.add_argument("--fb_threshold", type=float, default=LKConfig.fb_threshold, help="forward-backward limit, px")
    parser.add_argument("--skip_throughput", action="store_true", help="do not time a full annotation run")
    args = parser.parse_args()

    lk = LKConfig(win_size=args.win_size, max_level=args.max_level, fb_threshold=args.fb_threshold)
    accuracy = evaluate_lk(
        args.repo_id, args.root, lk=lk, horizon=args.horizon, window_stride=args.window_stride, max_episodes=args.max_episodes
    )
    results = {"lk": vars(lk), "horizon": args.horizon, "accuracy": accuracy, "cpu_count": os.cpu_count()}
    print(f"{'camera':<10}{'size':>10}{'median px':>11}{'p90 px':>9}{'mean px':>9}{'tracked':>9}{'vis acc':>9}{'n':>9}")
    for camera, row in accuracy.items():
        size = "x".join(str(s) for s in row["image_size"]) if camera != "all" else ""
        print(
            f"{camera:<10}{size:>10}{row['median_px']:>11.2f}{row['p90_px']:>9.2f}{row['mean_px']:>9.2f}"
            f"{row['tracked_fraction']:>9.2f}{row['visibility_accuracy']:>9.2f}{row['n_errors']:>9}"
        )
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
