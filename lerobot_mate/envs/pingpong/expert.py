"""Scripted table-tennis expert: predict the serve, pick where to meet it, solve the stroke, swing.

Each plan (at the serve, then every ``replan_interval`` until the swing starts, so the plans made after
the bounce use the exact post-bounce ball state):

1. predict the ball's flight with the drag/Magnus/bounce model identified from the simulator;
2. take the predicted positions after the bounce that lie in the robot's hitting zone, nearest the
   preferred hitting plane first;
3. for a candidate, solve the return: the outgoing velocity that lands the ball on ``landing_target``
   after each of ``return_flight_times`` (Newton on the flight model), keep those that clear the net,
   and invert the paddle bounce for the paddle normal and the speed along it; the slowest stroke wins;
4. inverse kinematics (gantry + arm) for the paddle at contact and at the start of the swing; the first
   candidate with both reachable is the plan.

The joint targets then hold the swing-start pose and accelerate through the contact pose at contact
time, so the paddle meets the ball at the planned point with the planned velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from lerobot_mate.envs.pingpong.ball_flight import BallFlightModel
from lerobot_mate.envs.pingpong.pingpong import make_pingpong_env
from lerobot_mate.sim.z1_gantry_model import Z1GantryKinematics

_PREDICTION_HORIZON = 1.3  # s: covers the rest of any serve's approach
_RETURN_DT = 0.02  # s: step of the return-flight predictions (smooth flight, no bounce: < 1 mm error)
_NEWTON_STEP = 1e-3  # m/s: finite-difference step on the outgoing velocity


@dataclass(frozen=True)
class StrokePlan:
    """Joint targets of one stroke: hold ``start`` until ``hit_time - swing_time``, accelerate uniformly from
    rest to reach ``contact`` at ``hit_time`` (so the swing's speed peaks at contact), then carry on at that
    speed to ``finish`` over the follow-through.

    Starting from rest rather than with a jump in velocity keeps the drives' tracking transient out of the
    contact, so the paddle meets the ball at the planned speed.
    """

    hit_time: float
    start: np.ndarray
    contact: np.ndarray
    finish: np.ndarray
    swing_time: float
    follow_through_time: float

    def targets_at(self, time: float) -> np.ndarray:
        swing_start = self.hit_time - self.swing_time
        if time <= swing_start:
            return self.start
        if time <= self.hit_time:
            return self.start + ((time - swing_start) / self.swing_time) ** 2 * (self.contact - self.start)
        fraction = min(1.0, (time - self.hit_time) / self.follow_through_time)
        return self.contact + fraction * (self.finish - self.contact)


class PingPongExpert:
    """Callable policy ``observation -> joint targets`` for :class:`~lerobot_mate.envs.pingpong.PingPongEnv`.

    It reads the ball's state (including spin) and the clock from the simulator (``env.unwrapped``), so it
    works with every ``obs_type``, and notices new serves by the env's ``serve_count``.

    Args:
        env: the env (wrapped or not).
        landing_target: (x, y) aim point of the return on the opponent's half (m); the default is the
            middle of that half.
        return_flight_times: candidate flight times (s, rounded to 20 ms) from contact to landing; the
            slowest stroke that clears the net is chosen.
        min_return_net_clearance: the return must pass this far above the net (m).
        preferred_hit_x: hitting plane (m) tried first; other points in the hitting zone follow by
            distance from it.
        max_hit_candidates: how many points along the predicted path to try before giving up.
        swing_time: duration (s) of the sweep into contact.
        follow_through_time: duration (s) of the sweep after contact.
        replan_interval: seconds between plans until the swing starts.
        ik_tolerance: largest IK residual (m of position error plus 0.3 x the normal error in rad) accepted
            as reaching a paddle pose; 6 mm keeps the return's landing error to a few centimetres.
    """

    def __init__(
        self,
        env: gym.Env,
        landing_target: tuple[float, float] = (0.70, 0.0),
        return_flight_times: tuple[float, ...] = (0.56, 0.66, 0.76, 0.86),
        min_return_net_clearance: float = 0.08,
        preferred_hit_x: float = -1.5,
        max_hit_candidates: int = 8,
        swing_time: float = 0.10,
        follow_through_time: float = 0.05,
        replan_interval: float = 0.1,
        ik_tolerance: float = 6e-3,
    ):
        self.env = env.unwrapped
        self.flight_model: BallFlightModel = self.env.flight_model
        self.kinematics = Z1GantryKinematics()
        self.limits = self.kinematics.limits
        self.landing_target = np.array(
            [*landing_target, self.flight_model.table.surface_height + self.flight_model.table.ball_radius]
        )
        if not 0 < landing_target[0] < self.flight_model.table.half_length:
            raise ValueError(
                f"landing_target x must be on the opponent's half (0, {self.flight_model.table.half_length})"
            )
        self.return_flight_times = (
            np.round(np.asarray(return_flight_times, dtype=np.float64) / _RETURN_DT) * _RETURN_DT
        )
        self.min_return_net_clearance = min_return_net_clearance
        self.preferred_hit_x = preferred_hit_x
        self.max_hit_candidates = max_hit_candidates
        self.swing_time = swing_time
        self.follow_through_time = follow_through_time
        self.replan_interval = replan_interval
        self.ik_tolerance = ik_tolerance
        self._serve = -1
        self._plan: StrokePlan | None = None
        self._last_plan_time = -np.inf

    def __call__(self, observation) -> np.ndarray:
        env = self.env
        now = env.scene.time
        if env.serve_count != self._serve:
            self._serve, self._plan, self._last_plan_time = env.serve_count, None, -np.inf
        # The last plan is kept once the next one would come after the swing has started.
        committed = (
            self._plan is not None and now >= self._plan.hit_time - self.swing_time - self.replan_interval
        )
        if not env.paddle_hit and not committed and now - self._last_plan_time >= self.replan_interval - 1e-9:
            self._last_plan_time = now
            self._plan = self.plan(now) or self._plan
        if self._plan is None:
            return self.limits.home_position.astype(np.float32)
        # A target is reached at the end of the control period it is sent in.
        return self._plan.targets_at(now + env.control_period).astype(np.float32)

    # --- planning ----------------------------------------------------------------------------------
    def plan(self, now: float) -> StrokePlan | None:
        """A stroke for the ball as it is now, or None if no candidate contact point is reachable."""
        position, velocity, spin = self.env.scene.ball_state()
        flight = self.flight_model.predict(position, velocity, spin, _PREDICTION_HORIZON)
        bounced = self.env.own_half_bounces > 0
        earliest = self.swing_time + 2 * self.env.control_period
        after_bounce = flight.times > (0.0 if bounced else flight.bounce_times[0])
        usable = (
            after_bounce & (flight.times >= earliest) & self.env.hitting_zone.contains(flight.positions[:, 0])
        )
        candidates = np.flatnonzero(usable)
        if candidates.size == 0:
            return None
        # Try points spread along the usable stretch of the path, nearest the preferred plane first.
        spread = candidates[
            np.unique(np.linspace(0, len(candidates) - 1, self.max_hit_candidates).round().astype(int))
        ]
        order = spread[np.argsort(np.abs(flight.positions[spread, 0, 0] - self.preferred_hit_x))]
        initial = self._plan.contact if self._plan is not None else self.env.scene.robot_positions()
        for index in order:
            stroke = self._stroke_for(
                flight.positions[index, 0], flight.velocities[index, 0], flight.spins[index, 0], initial
            )
            if stroke is not None:
                start, contact, finish = stroke
                return StrokePlan(
                    now + flight.times[index],
                    start,
                    contact,
                    finish,
                    self.swing_time,
                    self.follow_through_time,
                )
        return None

    def _stroke_for(self, ball_position, ball_velocity, ball_spin, initial):
        """(start, contact, finish) joint positions that return a ball met at this state, or None."""
        solution = self.solve_return(ball_position, ball_velocity, ball_spin)
        if solution is None:
            return None
        normal, paddle_speed = solution
        face_at_contact = ball_position - self.flight_model.table.ball_radius * normal
        # Contact pose first (it must be exact), then the swing start from it: uniform acceleration from
        # rest covers half the contact speed times the swing time.
        poses = []
        for offset in (0.0, -0.5 * self.swing_time):
            target = face_at_contact + offset * paddle_speed * normal
            # The previous solution is the natural start; the ready pose gets the arm out of a bad branch.
            for start in (initial, self.limits.home_position):
                q, residual = self.kinematics.solve_ik(target, normal, start)
                if residual <= self.ik_tolerance:
                    break
            else:
                return None
            poses.append(q)
            initial = poses[0]
        contact, start = poses
        # Follow through in joint space at the contact velocity 2 (contact - start) / swing_time.
        finish = self.limits.clamp_position(
            contact + 2 * self.follow_through_time / self.swing_time * (contact - start)
        )
        return start, contact, finish

    def solve_return(self, ball_position, ball_velocity, ball_spin) -> tuple[np.ndarray, float] | None:
        """Paddle normal and speed along it that send the ball to ``landing_target``, or None.

        The outgoing spin depends on the stroke, and the flight on the spin, so the outgoing velocity is
        solved twice: first with the spin of a frictionless-guess stroke, then with the spin of that
        solution's stroke.
        """
        bounce = self.flight_model.paddle_bounce
        outgoing_spin = np.zeros((len(self.return_flight_times), 3))
        outgoing = None
        for newton_iterations in (3, 1):  # the second pass only corrects for the changed spin
            outgoing, clearance = self._aim(ball_position, outgoing_spin, outgoing, newton_iterations)
            strokes = [self._invert_paddle_bounce(ball_velocity, ball_spin, v_out) for v_out in outgoing]
            for index, (normal, speed) in enumerate(strokes):
                _, spin_out = bounce.apply(ball_velocity[None], ball_spin[None], normal, speed * normal)
                outgoing_spin[index] = spin_out[0]
        feasible = [
            index
            for index, (normal, _) in enumerate(strokes)
            # The face must look towards the opponent's side, and the return must clear the net.
            if clearance[index] >= self.min_return_net_clearance and normal[0] > 0.5
        ]
        if not feasible:
            return None
        best = min(feasible, key=lambda index: abs(strokes[index][1]))
        return strokes[best]

    def _aim(
        self, ball_position, outgoing_spin, initial_velocity, iterations: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Outgoing velocities ``(K, 3)`` that land on the target after each candidate flight time, and
        their net clearances ``(K,)``, by Newton's method on the flight model (no table bounce), from
        ``initial_velocity`` or, if None, the drag-free ballistic solution."""
        model = self.flight_model
        flight_times = self.return_flight_times
        n_times = len(flight_times)
        velocity = initial_velocity
        if velocity is None:  # p + v T + g T^2 / 2 = target
            velocity = (self.landing_target - ball_position) / flight_times[
                :, None
            ] - 0.5 * model.gravity * flight_times[:, None]
        landing_index = np.round(flight_times / _RETURN_DT).astype(int)
        probes = np.concatenate([np.zeros((1, 3)), _NEWTON_STEP * np.eye(3)])  # base + one step per axis
        for _ in range(iterations):
            trial = (velocity[:, None, :] + probes[None]).reshape(-1, 3)  # (K * 4, 3)
            flight = model.predict(
                np.broadcast_to(ball_position, trial.shape),
                trial,
                np.repeat(outgoing_spin, 4, axis=0),
                flight_times.max(),
                dt=_RETURN_DT,
                table_bounces=False,
            )
            landed = flight.positions[np.repeat(landing_index, 4), np.arange(len(trial))].reshape(
                n_times, 4, 3
            )
            error = landed[:, 0] - self.landing_target  # (K, 3)
            jacobian = (landed[:, 1:] - landed[:, :1]).transpose(0, 2, 1) / _NEWTON_STEP  # (K, 3, 3)
            velocity = velocity - np.linalg.solve(jacobian, error[..., None])[..., 0]
        # Clearance of the last iterate; the final Newton update moves the path by well under a millimetre.
        clearance = flight.net_clearance.reshape(n_times, 4)[:, 0]
        return velocity, np.nan_to_num(clearance, nan=-np.inf)

    def _invert_paddle_bounce(self, ball_velocity, ball_spin, outgoing) -> tuple[np.ndarray, float]:
        """Paddle normal and speed along it (m/s) whose bounce turns the incoming ball into ``outgoing``.

        Starts from the frictionless answer (normal along the velocity change) and corrects for the
        paddle's friction by Newton's method on (two tilts of the normal, speed).
        """
        bounce = self.flight_model.paddle_bounce
        change = outgoing - ball_velocity
        guess = change / np.linalg.norm(change)
        # Frictionless: outgoing - v = (1 + e) (s - v.n) n.
        speed = float(np.linalg.norm(change) / (1 + bounce.restitution) + ball_velocity @ guess)
        tilt_a = np.cross(guess, [0.0, 0.0, 1.0])
        tilt_a /= np.linalg.norm(tilt_a)
        tilt_b = np.cross(guess, tilt_a)
        unknowns = np.array([0.0, 0.0, speed])

        def outgoing_for(parameters):  # parameters (M, 3) -> outgoing velocities (M, 3), normals (M, 3)
            normals = guess + parameters[:, :1] * tilt_a + parameters[:, 1:2] * tilt_b
            normals /= np.linalg.norm(normals, axis=1, keepdims=True)
            out, _ = bounce.apply(
                np.broadcast_to(ball_velocity, normals.shape),
                np.broadcast_to(ball_spin, normals.shape),
                normals,
                parameters[:, 2:] * normals,
            )
            return out, normals

        step = 1e-4
        for _ in range(4):
            trial = unknowns + np.concatenate([np.zeros((1, 3)), step * np.eye(3)])
            out, _ = outgoing_for(trial)
            jacobian = (out[1:] - out[:1]).T / step
            unknowns = unknowns - np.linalg.solve(jacobian, out[0] - outgoing)
        _, normals = outgoing_for(unknowns[None])
        return normals[0], float(unknowns[2])


@dataclass(frozen=True)
class ServeOutcome:
    seed: int
    returned: bool
    paddle_hit: bool
    landing_position: tuple[float, float]
    """(x, y) of the return's first table contact (NaN if it never landed on the table)."""
    outcome: str
    """``returned`` or the miss class (:data:`lerobot_mate.envs.pingpong.outcomes.OUTCOMES`)."""


def evaluate_expert(
    n_serves: int = 100, seed: int = 0, env_kwargs: dict | None = None, expert_kwargs: dict | None = None
) -> list[ServeOutcome]:
    """Run the expert on serves seeded ``seed, seed + 1, ...`` and report each outcome.

    ``env_kwargs`` go to :func:`~lerobot_mate.envs.pingpong.pingpong.make_pingpong_env` (default: no
    cameras, which the expert does not need); ``expert_kwargs`` to :class:`PingPongExpert`. The return
    rate is the fraction of outcomes with ``returned``.
    """
    env = make_pingpong_env(**{"obs_type": "environment_state_agent_pos", **(env_kwargs or {})})
    expert = PingPongExpert(env, **(expert_kwargs or {}))
    outcomes = []
    try:
        for serve_seed in range(seed, seed + n_serves):
            observation, info = env.reset(seed=serve_seed)
            terminated = truncated = False
            while not (terminated or truncated):
                observation, _, terminated, truncated, info = env.step(expert(observation))
            x, y = info.get("landing_position", (np.nan, np.nan))
            outcomes.append(
                ServeOutcome(
                    serve_seed,
                    bool(info["is_success"]),
                    bool(info["paddle_hit"]),
                    (float(x), float(y)),
                    info["outcome"],
                )
            )
    finally:
        env.close()
    return outcomes
