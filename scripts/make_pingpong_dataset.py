"""Record the table-tennis task: expert returns as labelled demos and action-free videos (LeRobotDatasets).

    MUJOCO_GL=egl python scripts/make_pingpong_dataset.py --root=data --name=pingpong
    # -> data/pingpong_demos (10 returns, with actions), data/pingpong_videos (50 returns, no actions)

Each frame holds the camera videos, ``observation.state`` (the 8 joint positions) and, in the demos,
``action`` (the 8 joint targets actually sent, expert plus noise). Each episode also gets the simulator's
ground-truth image tracks of the ball and of 5 paddle points (face centre and rim). See
``lerobot_mate.recording`` for the layout; only returned serves are kept.
"""

import argparse
import functools
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

from lerobot_mate.envs.pingpong.expert import PingPongExpert  # noqa: E402
from lerobot_mate.envs.pingpong.pingpong import TASK, make_pingpong_env  # noqa: E402
from lerobot_mate.recording import describe_datasets, record_expert_datasets  # noqa: E402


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
        default=0.003,
        help="std (m or rad) of the noise on the expert's joint targets; table tennis tolerates little "
        "(the expert returns 100%% of serves at 0.003 and about 75%% at 0.01)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace existing datasets")
    args = parser.parse_args()

    make_env = functools.partial(
        make_pingpong_env,
        camera_names=tuple(args.cameras),
        observation_width=args.image_size,
        observation_height=args.image_size,
        control_hz=args.fps,
    )
    datasets = record_expert_datasets(
        make_env=make_env,
        make_expert=PingPongExpert,
        tasks=[TASK],
        root=args.root,
        name=args.name,
        n_demos=args.n_demos,
        n_videos=args.n_videos,
        seed=args.seed,
        action_noise=args.action_noise,
        fps=args.fps,
        overwrite=args.overwrite,
        robot_type="z1_gantry",
    )
    print(describe_datasets(datasets))


if __name__ == "__main__":
    main()
