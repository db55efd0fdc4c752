"""Per-step cost of the table-tennis env (physics + rendering), for the README.

    MUJOCO_GL=egl python scripts/bench_pingpong_step.py --cameras front --image_size 128
"""

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

from lerobot_mate.envs.pingpong.timing import format_step_cost, measure_step_cost  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n_steps", type=int, default=500, help="env steps to time")
    parser.add_argument("--cameras", nargs="+", default=["front"], help="cameras rendered per step (front, side)")
    parser.add_argument("--image_size", type=int, default=128, help="camera image side in pixels")
    parser.add_argument("--control_hz", type=float, default=100.0, help="control rate")
    args = parser.parse_args()
    cost = measure_step_cost(
        n_steps=args.n_steps,
        camera_names=tuple(args.cameras),
        observation_width=args.image_size,
        observation_height=args.image_size,
        control_hz=args.control_hz,
    )
    print(format_step_cost(cost))


if __name__ == "__main__":
    main()
