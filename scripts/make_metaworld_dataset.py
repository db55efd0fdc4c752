"""Record the MetaWorld few-demo suite: expert demos and action-free videos as two LeRobotDatasets.

    python scripts/make_metaworld_dataset.py --root=data --name=suite
    # -> data/suite_demos (10 demos per task, with actions), data/suite_videos (50 videos per task)

See ``lerobot_mate.recording`` for the layout (including the ground-truth track sidecar).
"""

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

from lerobot_mate.dataset_check import exit_on_bad_input  # noqa: E402
from lerobot_mate.envs.mw_suite import FEW_DEMO_TASKS  # noqa: E402
from lerobot_mate.recording import describe_datasets, record_metaworld_suite  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--root", default="data", help="folder that receives <name>_demos and <name>_videos")
    parser.add_argument("--name", default="suite", help="dataset name prefix")
    parser.add_argument("--tasks", nargs="+", default=list(FEW_DEMO_TASKS), help="MT50 task names (*-v3)")
    parser.add_argument("--n_demos", type=int, default=10, help="action-labelled demos per task")
    parser.add_argument("--n_videos", type=int, default=50, help="action-free videos per task")
    parser.add_argument("--image_size", type=int, default=128, help="camera image side in pixels")
    parser.add_argument("--seed", type=int, default=0, help="same seed, same datasets")
    parser.add_argument("--action_noise", type=float, default=0.1, help="std of the noise on expert actions")
    parser.add_argument(
        "--n_ground_truth_points",
        type=int,
        default=256,
        help="simulator points tracked per episode (0: none, faster)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace existing datasets")
    args = parser.parse_args()

    with exit_on_bad_input():  # an existing output folder without --overwrite
        datasets = record_metaworld_suite(
            args.root, args.name, args.tasks, args.n_demos, args.n_videos, image_size=args.image_size, seed=args.seed,
            action_noise=args.action_noise, n_ground_truth_points=args.n_ground_truth_points, overwrite=args.overwrite,
        )  # fmt: skip
    print(describe_datasets(datasets))


if __name__ == "__main__":
    main()
