"""Label a LeRobotDataset's videos with point tracks for trajectory pre-training (a new dataset).

    python scripts/annotate_tracks.py --repo_id=local/suite_videos --root=data/suite_videos \
        --output_root=data/suite_videos_tracks
    # sim ground truth instead of LK (datasets from scripts/make_metaworld_dataset.py only):
    python scripts/annotate_tracks.py ... --backend=sim

Adds ``observation.tracks.<camera>`` (T, P, 2) and ``observation.track_vis.<camera>`` (T, P) for every
video key; see ``lerobot_mate.tracks.annotate``. The input dataset is never modified, and the copy appears
at --output_root only once complete (with --overwrite, the previous copy is replaced only then).
"""

import argparse

from lerobot_mate.dataset_check import exit_on_bad_input
from lerobot_mate.tracks import LKConfig, TrackLabelConfig, annotate_dataset
from lerobot_mate.tracks.backends import BACKENDS


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repo_id", required=True, help="the input's repo id (a label for local datasets)")
    parser.add_argument("--root", required=True, help="the input dataset's folder")
    parser.add_argument("--output_root", required=True, help="folder of the labelled copy")
    parser.add_argument(
        "--output_repo_id", default=None, help="repo id of the copy; default <repo_id>_tracks"
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing dataset at --output_root once the new one is complete"
    )
    labels = parser.add_argument_group("labels (lerobot_mate.tracks.TrackLabelConfig)")
    labels.add_argument("--backend", choices=BACKENDS, default=TrackLabelConfig.backend, help="tracker")
    labels.add_argument(
        "--horizon", type=int, default=TrackLabelConfig.horizon, help="T, frames per track window"
    )
    labels.add_argument(
        "--n_points", type=int, default=TrackLabelConfig.n_points, help="P, tracks stored per frame"
    )
    labels.add_argument(
        "--grid_size", type=int, default=TrackLabelConfig.grid_size, help="2*g*g grid points in the pool"
    )
    labels.add_argument(
        "--n_random_queries",
        type=int,
        default=TrackLabelConfig.n_random_queries,
        help="random queries per window",
    )
    labels.add_argument(
        "--min_motion", type=float, default=TrackLabelConfig.min_motion, help="motion filter, image fraction"
    )
    labels.add_argument("--seed", type=int, default=TrackLabelConfig.seed, help="same seed, same labels")
    labels.add_argument("--win_size", type=int, default=LKConfig.win_size, help="LK window side, pixels")
    labels.add_argument("--max_level", type=int, default=LKConfig.max_level, help="LK pyramid levels")
    labels.add_argument(
        "--fb_threshold", type=float, default=LKConfig.fb_threshold, help="LK forward-backward limit, px"
    )
    labels.add_argument("--cotracker_weights", default=None, help="CoTracker checkpoint (backend cotracker)")
    labels.add_argument(
        "--cotracker_device", default=TrackLabelConfig.cotracker_device, help="torch device for CoTracker"
    )
    labels.add_argument("--video_backend", default=None, help="LeRobot video decoder; default LeRobot's")
    args = parser.parse_args()

    config = TrackLabelConfig(
        backend=args.backend,
        horizon=args.horizon,
        n_points=args.n_points,
        grid_size=args.grid_size,
        n_random_queries=args.n_random_queries,
        min_motion=args.min_motion,
        seed=args.seed,
        lk=LKConfig(win_size=args.win_size, max_level=args.max_level, fb_threshold=args.fb_threshold),
        cotracker_weights=args.cotracker_weights,
        cotracker_device=args.cotracker_device,
        video_backend=args.video_backend,
    )
    with exit_on_bad_input():
        dataset = annotate_dataset(
            args.repo_id,
            args.root,
            args.output_root,
            args.output_repo_id,
            config=config,
            overwrite=args.overwrite,
        )
    print(
        f"wrote {dataset.root} ({dataset.meta.total_episodes} episodes, {dataset.meta.total_frames} frames)"
    )


if __name__ == "__main__":
    main()
