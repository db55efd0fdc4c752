"""Limits and kinematics of the Unitree Z1 on its 2-axis gantry, read from the robot's one MJCF file.

``assets/z1_gantry.xml`` is the single source: the ping-pong simulator includes it, and everything here
(joint order, position/speed/torque limits, home pose, paddle forward and inverse kinematics) is read
from the compiled file, so the LeRobot robot class, the simulator and the scripted expert cannot drift
apart.

The 8 joints, in action / ``agent_pos`` order: ``gantry_x`` (fore-aft rail, m), ``gantry_y`` (lateral
rail, m), ``joint1`` ... ``joint6`` (Z1 arm, rad).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

ROBOT_XML_PATH = Path(__file__).resolve().parent / "assets" / "z1_gantry.xml"
PADDLE_FACE_SITE = "paddle_face"
"""Site at the centre of the paddle's rubber face; its x axis is the face normal."""


@dataclass(frozen=True)
class Z1GantryLimits:
    """Per-joint limits of the robot, in action order (see the module docstring)."""

    joint_names: tuple[str, ...]
    lower: np.ndarray
    """Lowest position (m or rad)."""
    upper: np.ndarray
    """Highest position (m or rad)."""
    max_velocity: np.ndarray
    """Speed limit (m/s or rad/s) that commands are rate-limited to."""
    max_effort: np.ndarray
    """Force (N) or torque (N m) limit of the drive."""
    home_position: np.ndarray
    """Ready pose: rails centred, paddle face forward about 1 m above the floor."""

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def validate(self, values, field: str = "action") -> np.ndarray:
        """``values`` as a float vector of joint positions; ValueError naming ``field`` if it is not one.

        Accepts any array-like of ``num_joints`` finite numbers (out-of-range values are allowed: see
        :meth:`clamp_position`).
        """
        try:
            vector = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(
                f"{field} must be {self.num_joints} numbers {self.joint_names}, got {values!r}"
            ) from error
        if vector.shape != (self.num_joints,):
            raise ValueError(
                f"{field} must have shape ({self.num_joints},) for joints {self.joint_names}, "
                f"got shape {vector.shape}"
            )
        if not np.all(np.isfinite(vector)):
            bad = [
                name for name, value in zip(self.joint_names, vector, strict=True) if not np.isfinite(value)
            ]
            raise ValueError(f"{field} has non-finite values for joints {bad}: {vector.tolist()}")
        return vector

    def clamp_position(self, positions: np.ndarray) -> np.ndarray:
        """Positions clipped into the joint ranges."""
        return np.clip(positions, self.lower, self.upper)


class SetpointRamp:
    """Servo set-points that move linearly to each new target over one command period, never faster than the
    speed limits: the trajectory generator between successive position commands, shared by the simulator and
    the real robot's command stream.

    Args:
        limits: the robot's limits.
        setpoint: initial set-points (the measured positions when a controller starts).
    """

    def __init__(self, limits: Z1GantryLimits, setpoint: np.ndarray):
        self.limits = limits
        self.setpoint = np.array(setpoint, dtype=np.float64)
        self.target = self.setpoint.copy()
        self._speed = np.zeros_like(self.setpoint)

    def retarget(self, target: np.ndarray, period: float) -> None:
        """Head for ``target`` (in the joint ranges), to arrive in ``period`` s if the speed limits allow."""
        self.target = np.array(target, dtype=np.float64)
        self._speed = np.minimum(np.abs(self.target - self.setpoint) / period, self.limits.max_velocity)

    def step(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance by ``dt`` seconds; returns the new set-points and their velocity (for feed-forward)."""
        previous = self.setpoint
        max_step = self._speed * dt
        self.setpoint = previous + np.clip(self.target - previous, -max_step, max_step)
        return self.setpoint, (self.setpoint - previous) / dt


def _numeric(model: mujoco.MjModel, name: str) -> np.ndarray:
    numeric = model.numeric(name)
    return np.array(numeric.data, dtype=np.float64)


def limits_from_model(model: mujoco.MjModel) -> Z1GantryLimits:
    """Read the limits from a compiled model that contains the robot (alone or inside a scene).

    The joints are the ones driven by the position actuators, whose order defines the action vector;
    the velocity actuators (named ``<joint>_damping``) are the drives' damping halves.
    """
    names, lower, upper, effort = [], [], [], []
    for actuator_id in range(model.nu):
        actuator = model.actuator(actuator_id)
        if actuator.name.endswith("_damping"):
            continue
        joint = model.joint(int(actuator.trnid[0]))
        names.append(joint.name)
        lower.append(joint.range[0])
        upper.append(joint.range[1])
        effort.append(model.jnt_actfrcrange[joint.id][1])
    limits = Z1GantryLimits(
        joint_names=tuple(names),
        lower=np.array(lower),
        upper=np.array(upper),
        max_velocity=_numeric(model, "max_velocity"),
        max_effort=np.array(effort),
        home_position=_numeric(model, "home_position"),
    )
    for field in ("max_velocity", "home_position"):
        if getattr(limits, field).shape != (len(names),):
            raise ValueError(f"custom numeric '{field}' in the robot MJCF must have {len(names)} values")
    return limits


@functools.cache
def robot_model() -> mujoco.MjModel:
    """The robot alone (no scene), compiled from :data:`ROBOT_XML_PATH`."""
    return mujoco.MjModel.from_xml_path(str(ROBOT_XML_PATH))


@functools.cache
def z1_gantry_limits() -> Z1GantryLimits:
    """The robot's limits (cached; read once from :data:`ROBOT_XML_PATH`)."""
    return limits_from_model(robot_model())


class Z1GantryKinematics:
    """Forward and inverse kinematics of the paddle face, on the robot MJCF.

    Args:
        ik_damping: Damped-least-squares regulariser (units of the task error); larger is more robust
            near singularities and slower to converge.
        ik_rotation_weight: Weight of the face-normal error (rad) against the position error (m).
        ik_posture_gain: Pull of the null space towards ``posture`` per iteration (0 = none), which keeps
            the arm near its ready pose while the rails take up the rest of the motion.
    """

    def __init__(
        self, ik_damping: float = 0.02, ik_rotation_weight: float = 0.3, ik_posture_gain: float = 0.1
    ):
        self.model = robot_model()
        self.data = mujoco.MjData(self.model)
        self.limits = limits_from_model(self.model)
        self.ik_damping = ik_damping
        self.ik_rotation_weight = ik_rotation_weight
        self.ik_posture_gain = ik_posture_gain
        joint_ids = [self.model.joint(name).id for name in self.limits.joint_names]
        self._qpos_index = np.array([self.model.jnt_qposadr[j] for j in joint_ids])
        self._dof_index = np.array([self.model.jnt_dofadr[j] for j in joint_ids])
        self._site_id = self.model.site(PADDLE_FACE_SITE).id
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

    def paddle_pose(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position of the paddle face centre and its unit normal, for joint ``positions``."""
        self.data.qpos[self._qpos_index] = positions
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self._site_id].copy(), self.data.site_xmat[self._site_id].reshape(3, 3)[
            :, 0
        ].copy()

    def solve_ik(
        self,
        face_position: np.ndarray,
        face_normal: np.ndarray,
        initial: np.ndarray,
        posture: np.ndarray | None = None,
        max_iterations: int = 60,
        tolerance: float = 1e-3,
    ) -> tuple[np.ndarray, float]:
        """Joint positions that put the paddle face centre at ``face_position`` facing ``face_normal``.

        Damped least squares from ``initial``, within the joint ranges. The roll of the paddle about its
        normal is left free. Returns the solution and its residual (position error in m plus the weighted
        normal error), so callers can reject unreachable targets.
        """
        normal_target = face_normal / np.linalg.norm(face_normal)
        posture = self.limits.home_position if posture is None else posture
        # Rotations about the target normal do not change the task: project them out of the rotation rows.
        free_roll_projector = np.eye(3) - np.outer(normal_target, normal_target)
        q = self.limits.clamp_position(np.asarray(initial, dtype=np.float64))
        residual = np.inf
        for _ in range(max_iterations):
            position, normal = self.paddle_pose(q)
            error = np.concatenate(
                [face_position - position, self.ik_rotation_weight * np.cross(normal, normal_target)]
            )
            residual = float(np.linalg.norm(error))
            if residual < tolerance:
                break
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self._site_id)
            jacobian = np.vstack(
                [
                    self._jacp[:, self._dof_index],
                    self.ik_rotation_weight * free_roll_projector @ self._jacr[:, self._dof_index],
                ]
            )
            gram = jacobian @ jacobian.T + self.ik_damping**2 * np.eye(6)
            pseudo_inverse = jacobian.T @ np.linalg.solve(gram, np.eye(6))
            null_space = np.eye(len(q)) - pseudo_inverse @ jacobian
            step = pseudo_inverse @ error + self.ik_posture_gain * null_space @ (posture - q)
            q = self.limits.clamp_position(q + step)
        return q, residual
