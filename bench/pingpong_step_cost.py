"""Wall-clock cost of one ping-pong env step, split into physics and rendering."""

from __future__ import annotations

import time
from dataclasses import dataclass

from lerobot_mate.envs.pingpong.expert import PingPongExpert
from lerobot_mate.envs.pingpong.pingpong import make_pingpong_env


@dataclass(frozen=True)
class StepCost:
    """Milliseconds per control step, averaged over ``n_steps`` steps of expert rallies."""

    n_steps: int
    physics_ms: float
    """MuJoCo stepping, servo ramps and ball events (``physics_timestep`` substeps per control step)."""
    render_ms: float
    """Rendering every camera of the observation."""
    step_ms: float
    """Whole ``env.step`` (physics, rendering and bookkeeping), without the expert's planning."""


def measure_step_cost(n_steps: int = 500, seed: int = 0, **env_kwargs) -> StepCost:
    """Time ``env.step`` on expert-played serves (so the ball bounces and is hit, as in real use).

    ``env_kwargs`` go to :func:`make_pingpong_env` (cameras, image size, ``control_hz``...).
    """
    env = make_pingpong_env(**env_kwargs)
    sim = env.unwrapped
    expert = PingPongExpert(env)
    physics = render = step = 0.0
    try:
        observation, _ = env.reset(seed=seed)
        for index in range(n_steps):
            action = expert(observation)
            start = time.perf_counter()
            observation, _, terminated, truncated, _ = env.step(action)
            step += time.perf_counter() - start
            if terminated or truncated:
                observation, _ = env.reset(seed=seed + index + 1)
        # Physics and rendering alone, on the state the rallies left behind.
        targets = sim.scene.robot_positions()
        start = time.perf_counter()
        for _ in range(n_steps):
            sim.scene.advance(targets, sim.control_period)
        physics = time.perf_counter() - start
        if "pixels" in sim.obs_type:
            start = time.perf_counter()
            for _ in range(n_steps):
                for camera in sim.camera_names:
                    sim.scene.render(camera, sim.observation_width, sim.observation_height)
            render = time.perf_counter() - start
    finally:
        env.close()
    to_ms = 1e3 / n_steps
    return StepCost(n_steps, physics * to_ms, render * to_ms, step * to_ms)


def format_step_cost(cost: StepCost) -> str:
    return (
        f"{cost.step_ms:.2f} ms per env step ({cost.physics_ms:.2f} ms physics, "
        f"{cost.render_ms:.2f} ms rendering) "
        f"over {cost.n_steps} steps"
    )
