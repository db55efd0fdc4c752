"""A simulated ball tracker: what a real table-tennis robot measures of the ball.

Real systems triangulate the ball from calibrated stereo cameras: one 3-D position per camera frame, with
noise, a processing latency and frames where the ball is not found (motion blur, occlusion by the
paddle). :class:`BallTracker` samples the simulator's true ball position once per control step and turns
it into such a measurement; the env and the ``z1_gantry`` robot's sim backend share it, so a policy
trained in the env sees the same observation on the simulated robot.

The measurement (``environment_state``, :data:`ENVIRONMENT_STATE_NAMES`) is 7 numbers: the measured
position (m, world frame), a velocity (m/s) estimated as the difference of the last two valid positions
over the time between them, and a ``valid`` flag (1 when this step's frame found the ball). During a
drop-out the position and velocity keep their last valid values and ``valid`` is 0.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from lerobot_mate.envs.pingpong.config import ENVIRONMENT_STATE_NAMES

ENVIRONMENT_STATE_DIM = len(ENVIRONMENT_STATE_NAMES)


class BallTracker:
    """Noisy, late, sometimes blind measurements of the ball position, one per control step.

    Args:
        noise_std: std (m) of the zero-mean Gaussian error on each coordinate of a measured position.
        latency_steps: the measurement returned at step ``k`` is of the true position at step
            ``k - latency_steps`` (whole control periods).
        dropout: probability that a step's frame finds no ball (independent per step).
        control_period: seconds between measurements (for the velocity estimate).
    """

    def __init__(self, noise_std: float, latency_steps: int, dropout: float, control_period: float):
        if noise_std < 0:
            raise ValueError(f"tracker noise_std must be >= 0 m, got {noise_std}")
        if int(latency_steps) != latency_steps or latency_steps < 0:
            raise ValueError(f"tracker latency_steps must be a whole number >= 0, got {latency_steps}")
        if not 0 <= dropout < 1:
            raise ValueError(f"tracker dropout must be in [0, 1), got {dropout}")
        self.noise_std = float(noise_std)
        self.latency_steps = int(latency_steps)
        self.dropout = float(dropout)
        self.control_period = float(control_period)
        self._rng = np.random.default_rng(0)
        self._pending: deque[np.ndarray] = deque()
        self._state = np.zeros(ENVIRONMENT_STATE_DIM)
        self._steps_since_valid = 1

    def reset(self, rng: np.random.Generator, resting_position: np.ndarray) -> np.ndarray:
        """Start an episode: the ball sat still at ``resting_position`` (the launcher) before it, so the
        frames still in the pipeline show it there. Returns the first measurement (velocity 0: still)."""
        self._rng = rng
        resting = np.asarray(resting_position, dtype=np.float64)
        self._pending = deque([resting.copy() for _ in range(self.latency_steps)])
        self._state = np.concatenate([resting, np.zeros(3), [1.0]])
        self._steps_since_valid = 1
        self.measure(resting)
        self._state[3:6] = 0.0
        return self._state.copy()

    def measure(self, true_position: np.ndarray) -> np.ndarray:
        """Take this step's frame of the ball at ``true_position``; returns the ``(7,)`` measurement."""
        self._pending.append(np.asarray(true_position, dtype=np.float64).copy())
        seen = self._pending.popleft()
        # Both draws every step, so the noise of a frame does not depend on the drop-out rate.
        noise = self._rng.normal(0.0, self.noise_std, 3) if self.noise_std > 0 else np.zeros(3)
        dropped = self._rng.random() < self.dropout
        if dropped:
            self._state[6] = 0.0
            self._steps_since_valid += 1
        else:
            position = seen + noise
            velocity = (position - self._state[:3]) / (self._steps_since_valid * self.control_period)
            self._state = np.concatenate([position, velocity, [1.0]])
            self._steps_since_valid = 1
        return self._state.copy()


def exact_ball_state(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """``environment_state`` without a tracker: the simulator's position and velocity, always valid."""
    return np.concatenate([position, velocity, [1.0]])
