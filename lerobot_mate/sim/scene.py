"""The MuJoCo table-tennis cell: physics stepping, ball events, cameras.

Shared by the gymnasium env (:mod:`lerobot_mate.envs.pingpong.pingpong`) and the ``sim`` backend of the
Z1 robot (:mod:`lerobot_mate.robots.z1_gantry`). The robot part of the model is the robot's own MJCF
(:data:`lerobot_mate.sim.z1_gantry_model.ROBOT_XML_PATH`), so its limits are read from the same file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from lerobot_mate.sim.z1_gantry_model import (
    PADDLE_FACE_SITE,
    ROBOT_XML_PATH,
    SetpointRamp,
    limits_from_model,
)

SCENE_XML_PATH = Path(__file__).resolve().parent / "assets" / "pingpong.xml"
CAMERA_NAMES = ("front", "side")
"""Cameras of the scene: ``front`` looks down the table from behind the robot, ``side`` from its right."""
MAX_PHYSICS_TIMESTEP = 1e-3
"""Above 1 ms a 10 m/s ball moves half its diameter per step and bounces stop being repeatable."""
MAX_BALL_SPEED = 60.0
"""m/s; no serve or return comes near it, so a faster ball means the simulation blew up."""

GROUND_TRUTH_RIM_RADIUS = 0.07
"""m: the 4 tracked paddle points lie this far from the face centre (the rubber's radius is 7.5 cm)."""

_INSTABILITY_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
)
# Geom groups that hide track points: the rendered scene (0) and robot (1); the net (2) is see-through.
_OCCLUDING_GROUPS = np.array([1, 1, 0, 0, 0, 0], dtype=np.uint8)
_MAGNUS_COEFFICIENT_INDEX = 5  # geom_fluid = [interaction flag, blunt, slender, angular, Kutta, Magnus, ...]


@dataclass(frozen=True)
class TableGeometry:
    """ITTF table and net as they are in the model (metres, world frame; the net stands at x = 0)."""

    surface_height: float
    half_length: float
    half_width: float
    net_top_height: float
    net_half_width: float
    ball_radius: float


@dataclass(frozen=True)
class BallEvent:
    """The start of a ball contact: with ``surface`` in {table, paddle, net, floor}, where, and when."""

    surface: str
    position: np.ndarray
    time: float


def load_scene_model(physics_timestep: float = 0.0005) -> mujoco.MjModel:
    """Compile the cell (scene + robot MJCF) with the given physics time step (s, at most 1 ms)."""
    if not 0 < physics_timestep <= MAX_PHYSICS_TIMESTEP:
        raise ValueError(
            f"physics_timestep must be in (0, {MAX_PHYSICS_TIMESTEP}] s so balls cannot skip contacts, "
            f"got {physics_timestep}"
        )
    model = mujoco.MjModel.from_xml_string(
        SCENE_XML_PATH.read_text(), {ROBOT_XML_PATH.name: ROBOT_XML_PATH.read_bytes()}
    )
    model.opt.timestep = physics_timestep
    return model


class PingPongScene:
    """Model, data and renderers of the cell, with the robot's drives modelled as rate-limited servos.

    The drives follow :class:`~lerobot_mate.sim.z1_gantry_model.SetpointRamp` set-points (linear moves to
    each commanded target, capped at the speed limits) with the set-point velocity fed forward; stepping
    reports where the ball started touching things.

    Args:
        physics_timestep: MuJoCo time step (s), at most 1 ms.
        magnus: apply Magnus lift to a spinning ball. Off, spin still changes bounces but not the flight.
    """

    def __init__(self, physics_timestep: float = 0.0005, magnus: bool = True):
        self.model = load_scene_model(physics_timestep)
        self.data = mujoco.MjData(self.model)
        self.limits = limits_from_model(self.model)
        ball_geom = self.model.geom("ball")
        if not magnus:
            self.model.geom_fluid[ball_geom.id, _MAGNUS_COEFFICIENT_INDEX] = 0.0
        table, net = self.model.geom("table"), self.model.geom("net")
        self.table = TableGeometry(
            surface_height=float(table.pos[2] + table.size[2]),
            half_length=float(table.size[0]),
            half_width=float(table.size[1]),
            net_top_height=float(net.pos[2] + net.size[2]),
            net_half_width=float(net.size[1]),
            ball_radius=float(ball_geom.size[0]),
        )
        self._ball_geom = ball_geom.id
        self._surface_of_geom = {self.model.geom(name).id: name for name in ("table", "net", "floor")}
        self._surface_of_geom[self.model.geom("paddle_collision").id] = "paddle"
        ball_joint = self.model.joint("ball_joint")
        self._ball_qpos = int(ball_joint.qposadr[0])
        self._ball_dof = int(ball_joint.dofadr[0])
        ball_body = self.model.body("ball")
        self._ball_body = ball_body.id
        self.ball_inertia_ratio = float(ball_body.mass[0] * self.table.ball_radius**2 / ball_body.inertia[0])
        """m r^2 / I of the ball (1.5 for a thin shell)."""
        joints = [self.model.joint(name) for name in self.limits.joint_names]
        self._robot_qpos = np.array([int(j.qposadr[0]) for j in joints])
        actuator_ids = {self.model.actuator(i).name: i for i in range(self.model.nu)}
        self._position_actuators = np.array([actuator_ids[name] for name in self.limits.joint_names])
        self._velocity_actuators = np.array(
            [actuator_ids[f"{name}_damping"] for name in self.limits.joint_names]
        )
        self._paddle_site = self.model.site(PADDLE_FACE_SITE).id
        self._paddle_body = int(self.model.site_bodyid[self._paddle_site])
        self._ray_geom = np.zeros(1, dtype=np.int32)
        self._ramp = SetpointRamp(self.limits, self.limits.home_position)
        self._touching: set[str] = set()
        self._warnings_at_reset = np.zeros(len(_INSTABILITY_WARNINGS))
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}

    # --- state -------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, robot_positions: np.ndarray, ball_position, ball_velocity, ball_spin) -> None:
        """Robot at rest at ``robot_positions``; ball at ``ball_position`` (m) with velocity (m/s) and
        spin (rad/s, world frame)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._robot_qpos] = robot_positions
        self._ramp = SetpointRamp(self.limits, robot_positions)
        self.data.ctrl[self._position_actuators] = robot_positions
        self.data.qpos[self._ball_qpos : self._ball_qpos + 3] = ball_position
        self.data.qpos[self._ball_qpos + 3 : self._ball_qpos + 7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[self._ball_dof : self._ball_dof + 3] = ball_velocity
        # With the identity orientation the free joint's body-frame angular velocity is the world one.
        self.data.qvel[self._ball_dof + 3 : self._ball_dof + 6] = ball_spin
        mujoco.mj_forward(self.model, self.data)
        self._touching = set()
        self._warnings_at_reset = self._warning_counts()

    def robot_positions(self) -> np.ndarray:
        return self.data.qpos[self._robot_qpos].copy()

    def ball_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ball position (m), velocity (m/s) and spin (rad/s), all in the world frame."""
        position = self.data.qpos[self._ball_qpos : self._ball_qpos + 3].copy()
        velocity = self.data.qvel[self._ball_dof : self._ball_dof + 3].copy()
        spin = (
            self.data.xmat[self._ball_body].reshape(3, 3)
            @ self.data.qvel[self._ball_dof + 3 : self._ball_dof + 6]
        )
        return position, velocity, spin

    def ball_acceleration(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear (m/s^2) and angular (rad/s^2, body frame) acceleration of the ball at the current state."""
        acceleration = self.data.qacc[self._ball_dof : self._ball_dof + 6].copy()
        return acceleration[:3], acceleration[3:]

    def ball_contacts(self) -> set[str]:
        """Surfaces the ball touches now."""
        return set(self._touching)

    def paddle_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position of the paddle face centre and its unit normal."""
        return (
            self.data.site_xpos[self._paddle_site].copy(),
            self.data.site_xmat[self._paddle_site].reshape(3, 3)[:, 0].copy(),
        )

    def _warning_counts(self) -> np.ndarray:
        return np.array([self.data.warning[w].number for w in _INSTABILITY_WARNINGS], dtype=np.float64)

    def is_unstable(self) -> bool:
        """Whether the physics diverged since the last reset.

        MuJoCo resets the state by itself when accelerations go bad (and warns), so a diverged run can
        look finite afterwards; the warning counters and an impossible ball speed catch both cases.
        """
        if np.any(self._warning_counts() > self._warnings_at_reset):
            return True
        if not (np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel))):
            return True
        return bool(np.linalg.norm(self.data.qvel[self._ball_dof : self._ball_dof + 3]) > MAX_BALL_SPEED)

    # --- stepping ----------------------------------------------------------------------------------
    def command(self, joint_targets: np.ndarray, period: float) -> None:
        """Send the drives to ``joint_targets`` (within the joint ranges), to be reached in ``period`` seconds
        if the speed limits allow; :meth:`step` then moves the set-points linearly."""
        self._ramp.retarget(joint_targets, period)

    def step(self, n_steps: int) -> list[BallEvent]:
        """Run ``n_steps`` physics steps; returns the ball contacts that started meanwhile, in time order.

        Check :meth:`is_unstable` afterwards.
        """
        dt = self.model.opt.timestep
        events: list[BallEvent] = []
        for _ in range(n_steps):
            setpoint, setpoint_velocity = self._ramp.step(dt)
            self.data.ctrl[self._position_actuators] = setpoint
            self.data.ctrl[self._velocity_actuators] = setpoint_velocity
            mujoco.mj_step(self.model, self.data)
            events.extend(self._new_ball_contacts())
        return events

    def advance(self, joint_targets: np.ndarray, duration: float) -> list[BallEvent]:
        """:meth:`command` the targets for ``duration`` seconds and :meth:`step` through it."""
        self.command(joint_targets, duration)
        return self.step(max(1, round(duration / self.model.opt.timestep)))

    def _new_ball_contacts(self) -> list[BallEvent]:
        touching, events = set(), []
        for index in range(self.data.ncon):
            contact = self.data.contact[index]
            geom1, geom2 = int(contact.geom[0]), int(contact.geom[1])
            if self._ball_geom not in (geom1, geom2):
                continue
            surface = self._surface_of_geom[geom2 if geom1 == self._ball_geom else geom1]
            touching.add(surface)
            if surface not in self._touching:
                events.append(BallEvent(surface, contact.pos.copy(), self.time))
        self._touching = touching
        return events

    # --- cameras -----------------------------------------------------------------------------------
    def render(self, camera: str, width: int, height: int) -> np.ndarray:
        """``(height, width, 3)`` uint8 image from a scene camera."""
        key = (width, height)
        if key not in self._renderers:
            # The offscreen buffer must be at least as large as the image, before the renderer exists.
            self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
            self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
            self._renderers[key] = mujoco.Renderer(self.model, height=height, width=width)
        renderer = self._renderers[key]
        renderer.update_scene(self.data, camera=camera)
        return renderer.render()

    def project(
        self, camera: str, points: np.ndarray, width: int, height: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image coordinates (x / width, y / height) of world ``points`` ``(M, 3)`` and whether
        each is in front of the camera and inside the image (occlusion is not tested)."""
        camera_id = self.model.camera(camera).id
        rotation = self.data.cam_xmat[camera_id].reshape(3, 3)
        in_camera = (points - self.data.cam_xpos[camera_id]) @ rotation  # (M, 3); the camera looks along -z
        depth = -in_camera[:, 2]
        focal = 0.5 * height / np.tan(0.5 * np.deg2rad(self.model.cam_fovy[camera_id]))
        safe_depth = np.where(depth > 1e-6, depth, 1e-6)
        u = (0.5 * width + focal * in_camera[:, 0] / safe_depth) / width
        v = (0.5 * height - focal * in_camera[:, 1] / safe_depth) / height
        visible = (depth > 1e-6) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
        return np.stack([u, v], axis=1), visible

    def ground_truth_points(
        self, cameras: tuple[str, ...], width: int, height: int
    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Ball centre, paddle face centre and 4 points on the paddle rim in each camera's image.

        Returns ``{camera: (xy (6, 2) normalised to [0, 1], visible (6,))}``; a point is visible when it is
        inside the image and the ray from the camera reaches it without hitting other rendered geometry
        (the net is see-through and ignored).
        """
        face, _ = self.paddle_pose()
        axes = self.data.site_xmat[self._paddle_site].reshape(3, 3)
        rim = [
            face + sign * GROUND_TRUTH_RIM_RADIUS * axes[:, axis] for axis in (1, 2) for sign in (1.0, -1.0)
        ]
        ball_position, _, _ = self.ball_state()
        points = np.stack([ball_position, face, *rim])
        owner = [self._ball_body] + [self._paddle_body] * 5
        result = {}
        for camera in cameras:
            xy, visible = self.project(camera, points, width, height)
            origin = self.data.cam_xpos[self.model.camera(camera).id]
            for index in np.flatnonzero(visible):
                ray = points[index] - origin
                hit = mujoco.mj_ray(
                    self.model, self.data, origin, ray, _OCCLUDING_GROUPS, 1, owner[index], self._ray_geom
                )
                # mj_ray returns the hit distance in units of |ray| (-1: nothing hit).
                visible[index] = not 0 <= hit < 1 - 1e-6
            result[camera] = (xy, visible)
        return result

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
