"""Measurements of the cell's ball physics against ITTF rules and aerodynamic theory.

Each function runs the MuJoCo scene with the robot parked in its ready pose and reports one number; the
tests compare them with their targets and ``scripts/bench_pingpong_step.py`` prints them.
"""

from __future__ import annotations

import numpy as np

from lerobot_mate.sim.scene import PingPongScene

DRAG_COEFFICIENT = 0.5
"""C_d of a table-tennis ball in the speed range of play."""


def simulate_ball(scene: PingPongScene, position, velocity, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Launch a spin-free ball with the robot holding its ready pose; ball positions and velocities ``(T, 3)``
    after every physics step."""
    home = scene.limits.home_position
    scene.reset(home, position, velocity, np.zeros(3))
    scene.command(home, seconds)
    positions, velocities = [], []
    for _ in range(round(seconds / scene.model.opt.timestep)):
        scene.step(1)
        ball_position, ball_velocity, _ = scene.ball_state()
        positions.append(ball_position)
        velocities.append(ball_velocity)
    return np.array(positions), np.array(velocities)


def drop_bounce_height(scene: PingPongScene, drop_height: float = 0.30) -> float:
    """How high (m, bottom of the ball above the table) a ball dropped from ``drop_height`` bounces."""
    table = scene.table
    resting = table.surface_height + table.ball_radius
    positions, velocities = simulate_ball(scene, (0.5, 0.0, resting + drop_height), (0.0, 0.0, 0.0), 2.0)
    rising = np.flatnonzero(velocities[:, 2] > 0)[0]
    apex = rising + np.flatnonzero(velocities[rising:, 2] < 0)[0]
    return float(positions[apex, 2] - resting)


def theoretical_drag_deceleration(scene: PingPongScene, speed: float = 10.0) -> float:
    """rho C_d (pi r^2) v^2 / (2 m) for the scene's air and ball and C_d = :data:`DRAG_COEFFICIENT`."""
    radius = scene.table.ball_radius
    mass = scene.model.body("ball").mass[0]
    return float(0.5 * scene.model.opt.density * DRAG_COEFFICIENT * np.pi * radius**2 * speed**2 / mass)


def drag_deceleration(scene: PingPongScene, speed: float = 10.0, duration: float = 0.02) -> float:
    """Mean horizontal deceleration (m/s^2) of a ball flying at ``speed`` over ``duration`` seconds."""
    _, velocities = simulate_ball(scene, (0.0, 0.0, 3.0), (speed, 0.0, 0.0), duration)
    return float((speed - velocities[-1, 0]) / duration)


def paddle_impact(scene: PingPongScene, speed: float = 20.0) -> tuple[float, float]:
    """Fire a ball at ``speed`` square onto the parked paddle's face.

    Returns the deepest the ball's surface got behind the face (m; the collision body is 4 cm thick, so
    less than that means no tunnelling) and the ratio of its rebound speed along the face normal to
    ``speed`` (the paddle's normal restitution; negative if the ball went through).
    """
    scene.reset(scene.limits.home_position, (0.0, 0.0, 3.0), np.zeros(3), np.zeros(3))
    face, normal = scene.paddle_pose()
    radius = scene.table.ball_radius
    positions, velocities = simulate_ball(scene, face + (radius + 0.03) * normal, -speed * normal, 0.03)
    penetration = radius - ((positions - face) @ normal).min()
    return float(penetration), float(velocities[-1] @ normal / speed)
