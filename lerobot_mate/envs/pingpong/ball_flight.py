"""A fast, batched model of the ball's flight and bounces, identified from the MuJoCo cell.

Used to reject unreturnable serves and by the scripted expert to predict where to meet the ball and
how to send it back. Flight: ``a = g - k_d |v| v + k_m (omega x v)``, ``d omega / dt = -k_w |omega| omega``
(quadratic drag, Magnus lift, spin decay). Bounces (table or paddle) are a rigid-sphere impulse: the
normal velocity reverses scaled by the restitution, the contact point's slip keeps a fixed fraction of
itself (MuJoCo's soft friction acts like slip damping rather than Coulomb sliding), the tangential impulse
spins the ball, and the ball stays on the surface for the contact time.

All coefficients are measured from the simulator itself (:meth:`BallFlightModel.identify`), so the
model follows any change to the MJCF contact or fluid parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_mate.sim.scene import PingPongScene, TableGeometry

_PROBE_SPEED = 10.0  # m/s: the drag/Magnus probe speed (the drag reference point)
_PROBE_SPIN = 100.0  # rad/s


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of ``(N, 3)`` arrays; np.cross costs several times more on arrays this small."""
    a, b = np.broadcast_arrays(a, b)
    out = np.empty(a.shape)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


@dataclass(frozen=True)
class SurfaceBounce:
    """Impulse model of the ball bouncing off a flat surface."""

    restitution: float
    """Ratio of outgoing to incoming normal speed, relative to the surface."""
    slip_retention: float
    """Fraction of the contact point's tangential slip velocity left after the bounce."""
    contact_time: float
    """Seconds the ball stays on the surface."""
    inertia_ratio: float
    """m r^2 / I of the ball (1.5 for a thin shell)."""
    ball_radius: float

    def apply(self, velocity, spin, normal, surface_velocity=0.0):
        """Outgoing ``(velocity, spin)`` for incoming ``velocity`` and ``spin`` ``(N, 3)`` on a surface with
        unit ``normal`` ``(N, 3)`` or ``(3,)`` pointing towards the ball, moving at ``surface_velocity``."""
        normal = np.broadcast_to(normal, np.shape(velocity))
        relative = velocity - surface_velocity
        normal_speed = np.sum(relative * normal, axis=-1, keepdims=True)
        tangential = relative - normal_speed * normal
        lever = -self.ball_radius * normal  # from the ball centre to the contact point
        slip = tangential + _cross(spin, lever)
        impulse = (self.slip_retention - 1.0) * slip / (1.0 + self.inertia_ratio)  # tangential, per unit mass
        outgoing = tangential + impulse - self.restitution * normal_speed * normal + surface_velocity
        spin_out = spin + self.inertia_ratio / self.ball_radius**2 * _cross(lever, impulse)
        return outgoing, spin_out


@dataclass(frozen=True)
class Flight:
    """Predicted trajectories of ``N`` balls sampled every ``dt`` from time 0 (``T`` samples)."""

    times: np.ndarray
    """``(T,)`` seconds from the start of the prediction."""
    positions: np.ndarray
    """``(T, N, 3)`` ball centres (m)."""
    velocities: np.ndarray
    """``(T, N, 3)`` m/s."""
    spins: np.ndarray
    """``(T, N, 3)`` rad/s."""
    bounce_times: np.ndarray
    """``(N,)`` time of the first table bounce (NaN if none)."""
    bounce_positions: np.ndarray
    """``(N, 3)`` where the first table bounce happened (NaN if none)."""
    net_clearance: np.ndarray
    """``(N,)`` gap between the ball's bottom and the net top when first crossing the net plane (m; negative:
    the ball hits the net; +inf: it passes beside the net; NaN: it never crosses)."""


@dataclass(frozen=True)
class BallFlightModel:
    """Ball flight and bounce coefficients; see the module docstring for the equations."""

    gravity: np.ndarray
    drag: float
    """k_d (1/m): drag deceleration is k_d |v|^2."""
    magnus: float
    """k_m (dimensionless): Magnus acceleration is k_m omega x v."""
    spin_decay: float
    """k_w: spin deceleration is k_w |omega|^2."""
    table: TableGeometry
    table_bounce: SurfaceBounce
    paddle_bounce: SurfaceBounce

    @classmethod
    def identify(cls, scene: PingPongScene) -> BallFlightModel:
        """Measure the coefficients by probing ``scene``, which is left in an arbitrary state (reset it)."""
        home = scene.limits.home_position
        table = scene.table
        radius = table.ball_radius

        def ball_acceleration(velocity, spin):
            scene.reset(home, (0.0, 0.0, 3.0), velocity, spin)  # mid-air, touching nothing
            return scene.ball_acceleration()

        forward = np.array([_PROBE_SPEED, 0.0, 0.0])
        spin = np.array([0.0, _PROBE_SPIN, 0.0])
        drag_only, _ = ball_acceleration(forward, np.zeros(3))
        with_spin, _ = ball_acceleration(forward, spin)
        _, spin_deceleration = ball_acceleration(np.zeros(3), spin)
        lift_direction = np.cross(spin, forward)
        gravity = scene.model.opt.gravity.copy()

        def probe(start, velocity, normal, surface):
            scene.reset(home, start, velocity, np.zeros(3))
            dt = scene.model.opt.timestep
            started = None
            for _ in range(round(0.2 / dt)):
                scene.advance(home, dt)
                touching = surface in scene.ball_contacts()
                if touching and started is None:
                    started = scene.time
                if started is not None and not touching:
                    break
            else:
                raise RuntimeError(
                    f"bounce probe on the {surface} never ended; check the MJCF contact parameters"
                )
            _, velocity_out, spin_out = scene.ball_state()
            normal_in = velocity @ normal
            slip_in = velocity - normal_in * normal
            slip_out = velocity_out - (velocity_out @ normal) * normal + np.cross(spin_out, -radius * normal)
            return SurfaceBounce(
                restitution=float(-(velocity_out @ normal) / normal_in),
                slip_retention=float(slip_out @ slip_in / (slip_in @ slip_in)),
                contact_time=float(scene.time - started),
                inertia_ratio=scene.ball_inertia_ratio,
                ball_radius=radius,
            )

        up = np.array([0.0, 0.0, 1.0])
        table_bounce = probe(
            start=(0.5, 0.0, table.surface_height + radius + 1e-3),
            velocity=np.array([4.0, 0.0, -3.0]),
            normal=up,
            surface="table",
        )
        scene.reset(home, (0.0, 0.0, 3.0), np.zeros(3), np.zeros(3))
        face, face_normal = scene.paddle_pose()
        side = np.cross(face_normal, up)
        paddle_bounce = probe(
            start=face + (radius + 1e-3) * face_normal,
            velocity=-5.0 * face_normal + 1.5 * side / np.linalg.norm(side),
            normal=face_normal,
            surface="paddle",
        )
        return cls(
            gravity=gravity,
            drag=float(-(drag_only - gravity)[0] / _PROBE_SPEED**2),
            magnus=float((with_spin - drag_only) @ lift_direction / (lift_direction @ lift_direction)),
            spin_decay=float(-spin_deceleration[1] / _PROBE_SPIN**2),
            table=table,
            table_bounce=table_bounce,
            paddle_bounce=paddle_bounce,
        )

    def _derivatives(self, velocity, spin):
        speed = np.sqrt((velocity * velocity).sum(axis=-1, keepdims=True))
        spin_rate = np.sqrt((spin * spin).sum(axis=-1, keepdims=True))
        acceleration = self.gravity - self.drag * speed * velocity + self.magnus * _cross(spin, velocity)
        return acceleration, -self.spin_decay * spin_rate * spin

    def predict(
        self, position, velocity, spin, duration: float, dt: float = 0.01, table_bounces: bool = True
    ) -> Flight:
        """Integrate ``N`` balls (arrays ``(N, 3)`` or ``(3,)``) for ``duration`` seconds (midpoint rule; the
        default step keeps the integration error under 1 mm over a serve, bounce included).

        With ``table_bounces`` the balls bounce on the table top; otherwise they fly through it (used for
        the last leg of a return, which ends at its first landing anyway).
        """
        position = np.atleast_2d(np.asarray(position, dtype=np.float64)).copy()
        velocity = np.atleast_2d(np.asarray(velocity, dtype=np.float64)).copy()
        spin = np.atleast_2d(np.asarray(spin, dtype=np.float64)).copy()
        n_balls = len(position)
        n_steps = int(np.ceil(duration / dt))
        table, bounce = self.table, self.table_bounce
        resting_height = table.surface_height + table.ball_radius
        up = np.array([0.0, 0.0, 1.0])
        horizontal = np.array([1.0, 1.0, 0.0])
        contact_left = np.zeros(n_balls)  # seconds each ball still stays on the table
        bounce_times = np.full(n_balls, np.nan)
        bounce_positions = np.full((n_balls, 3), np.nan)
        net_clearance = np.full(n_balls, np.nan)
        positions = np.empty((n_steps + 1, n_balls, 3))
        velocities, spins = np.empty_like(positions), np.empty_like(positions)
        positions[0], velocities[0], spins[0] = position, velocity, spin
        for step in range(1, n_steps + 1):
            acceleration, spin_rate = self._derivatives(velocity, spin)
            half_velocity = velocity + 0.5 * dt * acceleration
            half_spin = spin + 0.5 * dt * spin_rate
            half_acceleration, half_spin_rate = self._derivatives(half_velocity, half_spin)
            new_position = position + dt * half_velocity
            new_velocity = velocity + dt * half_acceleration
            new_spin = spin + dt * half_spin_rate

            on_table = contact_left > 0
            if np.any(on_table):
                # Slide along the surface for the rest of the contact time, then fly (Euler) for the rest.
                sliding = np.minimum(contact_left[on_table], dt)[:, None]
                flying = dt - sliding
                v, a = velocity[on_table], acceleration[on_table]
                new_position[on_table] = position[on_table] + sliding * v * horizontal + flying * v
                new_velocity[on_table] = v + flying * a
                new_spin[on_table] = spin[on_table]
                contact_left[on_table] -= dt

            crossing_net = (np.sign(position[:, 0]) != np.sign(new_position[:, 0])) & np.isnan(net_clearance)
            if np.any(crossing_net):
                fraction = position[crossing_net, 0] / (
                    position[crossing_net, 0] - new_position[crossing_net, 0]
                )
                at_net = position[crossing_net] + fraction[:, None] * (
                    new_position[crossing_net] - position[crossing_net]
                )
                clearance = at_net[:, 2] - table.ball_radius - table.net_top_height
                net_clearance[crossing_net] = np.where(
                    np.abs(at_net[:, 1]) > table.net_half_width, np.inf, clearance
                )

            if table_bounces:
                landing = (
                    ~on_table
                    & (new_position[:, 2] < resting_height)
                    & (new_velocity[:, 2] < 0)
                    & (position[:, 2] >= resting_height)
                    & (np.abs(new_position[:, 0]) <= table.half_length)
                    & (np.abs(new_position[:, 1]) <= table.half_width)
                )
                if np.any(landing):
                    fraction = (position[landing, 2] - resting_height) / (
                        position[landing, 2] - new_position[landing, 2]
                    )
                    touch = position[landing] + fraction[:, None] * (
                        new_position[landing] - position[landing]
                    )
                    touch_velocity = velocity[landing] + fraction[:, None] * (
                        new_velocity[landing] - velocity[landing]
                    )
                    out_velocity, out_spin = bounce.apply(touch_velocity, spin[landing], up)
                    rest_of_step = ((1 - fraction) * dt)[:, None]  # spent sliding on the surface
                    touch[:, 2] = resting_height
                    new_position[landing] = touch + rest_of_step * out_velocity * horizontal
                    new_velocity[landing], new_spin[landing] = out_velocity, out_spin
                    contact_left[landing] = bounce.contact_time - rest_of_step[:, 0]
                    first = landing.copy()
                    first[landing] = np.isnan(bounce_times[landing])
                    bounce_times[first] = (step - 1 + fraction[first[landing]]) * dt
                    bounce_positions[first] = touch[first[landing]]

            position, velocity, spin = new_position, new_velocity, new_spin
            positions[step], velocities[step], spins[step] = position, velocity, spin
        return Flight(
            times=np.arange(n_steps + 1) * dt,
            positions=positions,
            velocities=velocities,
            spins=spins,
            bounce_times=bounce_times,
            bounce_positions=bounce_positions,
            net_clearance=net_clearance,
        )
