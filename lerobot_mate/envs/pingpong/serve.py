"""Randomised serves from a ball launcher on the far side, kept only if legal and returnable.

A serve is a launch position, velocity and spin drawn uniformly from :class:`ServeDistribution`. It is
accepted only if the drag- and spin-aware flight model predicts that it clears the net, lands on the
robot's half away from the edges and the net, and then passes through the robot's
:class:`HittingZone`; otherwise it is redrawn. The defaults give feeds of 4-7 m/s that bounce once on
the robot's half and reach the robot 0.5-0.9 s after launch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_mate.envs.pingpong.ball_flight import BallFlightModel
from lerobot_mate.envs.pingpong.config import SERVE_SPIN_LIMIT

_CANDIDATES_PER_DRAW = 32
_MAX_DRAWS = 30
_PREDICTION_HORIZON = 1.6  # s: longer than any serve needs to reach and pass the robot


@dataclass(frozen=True)
class HittingZone:
    """Where the robot can meet the ball comfortably (world frame, ball centre, metres)."""

    x_range: tuple[float, float] = (-1.90, -1.25)
    """Fore-aft band around the robot's end line (-1.37) that the paddle reaches at speed."""
    z_range: tuple[float, float] = (0.85, 1.30)
    """Heights the paddle reaches with its face towards the opponent."""
    y_limit: float = 0.75
    """Largest lateral offset (the gantry's travel is +-0.8 m)."""

    def contains(self, positions: np.ndarray) -> np.ndarray:
        """Boolean mask over ``positions`` ``(..., 3)``."""
        x, y, z = positions[..., 0], positions[..., 1], positions[..., 2]
        return (
            (x >= self.x_range[0])
            & (x <= self.x_range[1])
            & (z >= self.z_range[0])
            & (z <= self.z_range[1])
            & (np.abs(y) <= self.y_limit)
        )


@dataclass(frozen=True)
class ServeDistribution:
    """Uniform ranges of the launched ball (world frame: x towards the launcher, net at x = 0) and the
    acceptance tests of a serve."""

    x_range: tuple[float, float] = (1.4, 1.8)
    """Launch position along the table (m): at or just behind the far end line (1.37)."""
    y_range: tuple[float, float] = (-0.5, 0.5)
    """Launch position across the table (m)."""
    z_range: tuple[float, float] = (0.9, 1.1)
    """Launch height (m)."""
    vx_range: tuple[float, float] = (-7.0, -4.0)
    """Launch velocity towards the robot (m/s)."""
    vy_range: tuple[float, float] = (-0.6, 0.6)
    """Lateral launch velocity (m/s)."""
    vz_range: tuple[float, float] = (1.2, 2.8)
    """Upward launch velocity (m/s); flat throws below ~1.2 m/s hit the net."""
    spin_limit: float = SERVE_SPIN_LIMIT
    """Each spin component is uniform in [-spin_limit, spin_limit] rad/s (0 = no spin)."""
    min_net_clearance: float = 0.02
    """The serve must pass this far (m) above the net."""
    bounce_x_range: tuple[float, float] = (-1.30, -0.10)
    """Where the first bounce must land along the table (m): on the robot's half, off the net and edge."""
    bounce_y_limit: float = 0.70
    """Largest lateral offset of the first bounce (m): inside the side lines."""
    min_zone_time: float = 0.03
    """The ball must spend at least this long (s) in the robot's hitting zone after the bounce."""

    def __post_init__(self):
        for name in ("x_range", "y_range", "z_range", "vx_range", "vy_range", "vz_range", "bounce_x_range"):
            low, high = getattr(self, name)
            if not low <= high:
                raise ValueError(
                    f"ServeDistribution.{name} must be (low, high) with low <= high, got {(low, high)}"
                )
        if self.x_range[0] <= 0:
            raise ValueError(
                f"ServeDistribution.x_range must be on the launcher's side (x > 0), got {self.x_range}"
            )
        if self.spin_limit < 0:
            raise ValueError(f"ServeDistribution.spin_limit must be >= 0, got {self.spin_limit}")


@dataclass(frozen=True)
class Serve:
    position: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray


def accepted_serves(
    flight_model: BallFlightModel,
    distribution: ServeDistribution,
    zone: HittingZone,
    positions,
    velocities,
    spins,
) -> np.ndarray:
    """Mask of the candidate launches (arrays ``(N, 3)``) that are legal and returnable (module docstring)."""
    flight = flight_model.predict(positions, velocities, spins, _PREDICTION_HORIZON)
    bounce = flight.bounce_positions
    legal = (
        (flight.net_clearance >= distribution.min_net_clearance)
        & np.isfinite(flight.net_clearance)
        & (bounce[:, 0] >= distribution.bounce_x_range[0])
        & (bounce[:, 0] <= distribution.bounce_x_range[1])
        & (np.abs(bounce[:, 1]) <= distribution.bounce_y_limit)
    )
    after_bounce = flight.times[:, None] > flight.bounce_times[None, :]  # NaN compares False
    in_zone = zone.contains(flight.positions) & after_bounce
    dt = flight.times[1] - flight.times[0]
    return legal & (in_zone.sum(axis=0) * dt >= distribution.min_zone_time)


def sample_serve(
    rng: np.random.Generator,
    flight_model: BallFlightModel,
    distribution: ServeDistribution,
    zone: HittingZone,
) -> Serve:
    """Draw launches from ``distribution`` until one is accepted (the first accepted of each batch)."""
    low = np.array([r[0] for r in (distribution.x_range, distribution.y_range, distribution.z_range)])
    high = np.array([r[1] for r in (distribution.x_range, distribution.y_range, distribution.z_range)])
    velocity_low = np.array(
        [r[0] for r in (distribution.vx_range, distribution.vy_range, distribution.vz_range)]
    )
    velocity_high = np.array(
        [r[1] for r in (distribution.vx_range, distribution.vy_range, distribution.vz_range)]
    )
    for _ in range(_MAX_DRAWS):
        positions = rng.uniform(low, high, size=(_CANDIDATES_PER_DRAW, 3))
        velocities = rng.uniform(velocity_low, velocity_high, size=(_CANDIDATES_PER_DRAW, 3))
        spins = rng.uniform(-distribution.spin_limit, distribution.spin_limit, size=(_CANDIDATES_PER_DRAW, 3))
        accepted = np.flatnonzero(
            accepted_serves(flight_model, distribution, zone, positions, velocities, spins)
        )
        if accepted.size:
            first = accepted[0]
            return Serve(positions[first], velocities[first], spins[first])
    raise ValueError(
        f"No legal, returnable serve in {_MAX_DRAWS * _CANDIDATES_PER_DRAW} draws from {distribution}; "
        "widen the ranges or relax the acceptance tests."
    )
