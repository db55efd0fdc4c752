"""Record the table-tennis task: expert returns as labelled demos and action-free videos (LeRobotDatasets).

    MUJOCO_GL=egl python scripts/make_pingpong_dataset.py --root=data --name=pingpong
    # -> data/pingpong_demos (10 returns, with actions), data/pingpong_videos (50 returns, no actions)

Each frame holds the camera videos, ``observation.state`` (the 8 joint positions) and, in the demos,
``action`` (the 8 joint targets actually sent, expert plus noise). Each episode also gets the simulator's
ground-truth image tracks of the ball and of 5 paddle points (face centre and rim). See
``lerobot_mate.recording`` for the layout; only returned serves are kept.
"""

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

from lerobot_mate.dataset_check import exit_on_bad_input  # noqa: E402
from lerobot_mate.recording import PINGPONG_ACTION_NOISE, describe_datasets, record_pingpong  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--root", default="data", help="folder that receives <name>_demos and <name>_videos")
    parser.add_argument("--name", default="pingpong", help="dataset name prefix")
    parser.add_argument("--n_demos", type=int, default=10, help="action-labelled returns")
    parser.add_argument("--n_videos", type=int, default=50, help="action-free returns")
    parser.add_argument("--cameras", nargs="+", default=["front"], help="cameras to record (front, side)")
    parser.add_argument("--image_size", type=int, default=128, help="camera image side in pixels")
    parser.add_argument("--fps", type=int, default=100, help="control rate = dataset fps")
    parser.add_argument("--seed", type=int, default=0, help="same seed, same datasets")
    parser.add_argument(
        "--action_noise",
        type=float,
        default=PINGPONG_ACTION_NOISE,
        help="std (m or rad) of the noise on the expert's joint targets (see recording.PINGPONG_ACTION_NOISE)",
    )
    parser.add_argument(
        "--obs_type", default="pixels_agent_pos", help="env obs_type; *_environment_state also stores the ball tracker"
    )
    parser.add_argument("--camera_zoom", type=float, default=1.0, help="camera magnification around the hitting zone")
    parser.add_argument(
        "--exact_ball_state", action="store_true", help="environment_state = exact simulator state, not the tracker"
    )
    parser.add_argument("--overwrite", action="store_true", help="replace existing datasets")
    args = parser.parse_args()

    with exit_on_bad_input():  # an existing output folder without --overwrite
        datasets = record_pingpong(
            args.root, args.name, args.n_demos, args.n_videos, cameras=args.cameras, image_size=args.image_size,
            fps=args.fps, seed=args.seed, action_noise=args.action_noise, overwrite=args.overwrite,
            obs_type=args.obs_type, camera_zoom=args.camera_zoom, ball_tracker=not args.exact_ball_state,
        )  # fmt: skip
    print(describe_datasets(datasets))


if __name__ == "__main__":
    main()
