"""Render an episode's point tracks over its video as an .mp4 or .gif.

    python scripts/show_tracks.py --repo_id=local/suite_videos_tracks --root=data/suite_videos_tracks \
        --episode=0 --camera=corner --output=tracks.mp4

Labelled tracks come from the dataset's ``observation.tracks.<camera>`` features; predicted ones can
be given instead with ``--tracks_file``, an .npz holding ``tracks`` (N, T, P, 2) and ``vis`` (N, T, P).
"""

import argparse

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_mate.dataset_check import check_dataset, exit_on_bad_input
from lerobot_mate.tracks import (
    decode_episode,
    draw_tracks,
    load_episode_tracks,
    save_animation,
    video_cameras,
)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repo_id", required=True, help="the dataset's repo id (a label for local datasets)")
    parser.add_argument("--root", required=True, help="the dataset's folder")
    parser.add_argument("--episode", type=int, default=0, help="episode index")
    parser.add_argument(
        "--camera", default=None, help="camera name (suffix of observation.images.*); default: the first"
    )
    parser.add_argument("--output", required=True, help="output file, .mp4 or .gif")
    parser.add_argument(
        "--tracks_file", default=None, help=".npz with predicted 'tracks' and 'vis' to draw instead"
    )
    parser.add_argument("--scale", type=int, default=4, help="enlarge frames by this factor")
    parser.add_argument("--fps", type=float, default=20.0, help="playback frame rate")
    parser.add_argument("--video_backend", default=None, help="LeRobot video decoder; default LeRobot's")
    args = parser.parse_args()

    with exit_on_bad_input():
        check_dataset(args.root)
    dataset = LeRobotDataset(args.repo_id, root=args.root, video_backend=args.video_backend)
    cameras = video_cameras(dataset.meta)
    camera = args.camera or next(iter(cameras))
    if camera not in cameras:
        parser.error(f"--camera={camera} is not one of the dataset's cameras {list(cameras)}")
    frames = decode_episode(dataset, args.episode, cameras[camera])
    if args.tracks_file:
        with np.load(args.tracks_file) as arrays:
            tracks, vis = arrays["tracks"], arrays["vis"]
    else:
        tracks, vis = load_episode_tracks(dataset, args.episode, camera)
    path = save_animation(args.output, draw_tracks(frames, tracks, vis, scale=args.scale), args.fps)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
