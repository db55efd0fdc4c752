"""Per-step cost of the table-tennis env (physics + rendering) and its ball-physics figures, for the README.

MUJOCO_GL=egl python scripts/bench_pingpong_step.py --cameras front --image_size 128
"""

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

from bench.pingpong_calibration import (  # noqa: E402
    drag_deceleration,
    drop_bounce_height,
    paddle_impact,
    theoretical_drag_deceleration,
)
from bench.pingpong_step_cost import format_step_cost, measure_step_cost  # noqa: E402
from lerobot_mate.sim.scene import PingPongScene  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n_steps", type=int, default=500, help="env steps to time")
    parser.add_argument(
        "--cameras", nargs="+", default=["front"], help="cameras rendered per step (front, side)"
    )
    parser.add_argument("--image_size", type=int, default=128, help="camera image side in pixels")
    parser.add_argument("--control_hz", type=float, default=100.0, help="control rate")
    args = parser.parse_args()

    scene = PingPongScene()
    print(f"30 cm drop bounces to {100 * drop_bounce_height(scene, 0.30):.1f} cm (ITTF: about 23 cm)")
    print(
        f"drag deceleration at 10 m/s: {drag_deceleration(scene, 10.0):.2f} m/s^2 "
        f"(theory for C_d 0.5: {theoretical_drag_deceleration(scene, 10.0):.2f})"
    )
    for speed in (10.0, 20.0):
        penetration, rebound = paddle_impact(scene, speed)
        print(
            f"{speed:.0f} m/s onto the paddle: sinks {1000 * penetration:.1f} mm of 40, "
            f"rebounds at {rebound:.2f} x"
        )
    scene.close()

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
