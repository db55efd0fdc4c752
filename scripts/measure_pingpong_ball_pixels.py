"""How many pixels the 40 mm ball spans where the robot hits it, per camera, image size and zoom.

python scripts/measure_pingpong_ball_pixels.py --output benchmarks/pingpong_ball_pixels.json

The ball positions are those of seeded serves after their bounce inside the env's hitting zone (the
flight model's prediction, 10 ms apart); each span is
:meth:`~lerobot_mate.envs.pingpong.pingpong.PingPongEnv.ball_pixel_diameters`.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from lerobot_mate.envs.pingpong.pingpong import PingPongEnv
from lerobot_mate.sim.scene import CAMERA_NAMES


def hitting_zone_ball_positions(env: PingPongEnv, n_serves: int, seed: int) -> np.ndarray:
    """Ball centres ``(N, 3)`` of ``n_serves`` seeded serves after the bounce, inside the hitting zone."""
    positions = []
    for serve_seed in range(seed, seed + n_serves):
        env.reset(seed=serve_seed)
        position, velocity, spin = env.scene.ball_state()
        flight = env.flight_model.predict(position, velocity, spin, 1.3, dt=0.01)
        after_bounce = flight.times > flight.bounce_times[0]
        path = flight.positions[:, 0]
        positions.append(path[after_bounce & env.hitting_zone.contains(path)])
    return np.concatenate(positions)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n_serves", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128], help="square image sides (px)")
    parser.add_argument("--zooms", type=float, nargs="+", default=[1.0, 2.0])
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    for size in args.sizes:
        for zoom in args.zooms:
            env = PingPongEnv(
                obs_type="environment_state_agent_pos", observation_width=size, observation_height=size,
                camera_zoom=zoom,
            )  # fmt: skip
            try:
                positions = hitting_zone_ball_positions(env, args.n_serves, args.seed)
                for camera in CAMERA_NAMES:
                    span = env.ball_pixel_diameters(camera, positions)
                    _, in_view = env.project_to_observation(camera, positions)
                    rows.append({
                        "camera": camera, "size": size, "camera_zoom": zoom, "min_px": float(span.min()),
                        "median_px": float(np.median(span)), "max_px": float(span.max()),
                        "fraction_at_least_3px": float(np.mean(span >= 3)), "fraction_in_view": float(np.mean(in_view)),
                    })  # fmt: skip
            finally:
                env.close()
    print(f"ball diameter in pixels over {len(positions)} hitting-zone positions of {args.n_serves} serves")
    print("camera  size  zoom   min  median   max  >=3px  in view")
    for row in rows:
        print(
            f"{row['camera']:6s} {row['size']:5d} {row['camera_zoom']:5.1f} {row['min_px']:5.2f} "
            f"{row['median_px']:7.2f} {row['max_px']:5.2f} {row['fraction_at_least_3px']:6.0%} {row['fraction_in_view']:8.0%}"
        )
    if args.output is not None:
        report = {"n_serves": args.n_serves, "seed": args.seed, "n_positions": len(positions), "spans": rows}
        args.output.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
