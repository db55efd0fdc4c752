"""LeRobot ``Robot`` for the Unitree Z1 arm on a 2-axis gantry, simulated (MuJoCo) or real (Unitree SDK).

Both backends take absolute joint targets, clip them into the joint ranges of the robot MJCF (and, if
configured, to ``max_relative_target`` from the measured positions), and move the drives' set-points
linearly to them over one control period at no more than the speed limits
(:class:`~lerobot_mate.sim.z1_gantry_model.SetpointRamp`), so the simulated and the real robot
respond to the same commands the same way.

The sim backend can also measure the ball with the env's simulated tracker (``sim_environment_state``);
LeRobot 0.4.4's robot recorder puts every float of a robot into ``observation.state``, so
:func:`z1_gantry_dataset_features` gives the split a policy trained in the ``pingpong`` env expects.
"""

from __future__ import annotations

import logging
import threading
import time
from functools import cached_property

import numpy as np
from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.datasets.utils import hw_to_dataset_features
from lerobot.processor import RobotAction, RobotObservation
from lerobot.robots import Robot
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STR
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from lerobot_mate.envs.pingpong.ball_tracker import BallTracker, exact_ball_state
from lerobot_mate.envs.pingpong.config import ENVIRONMENT_STATE_NAMES
from lerobot_mate.robots.config_z1_gantry import Z1GantryConfig
from lerobot_mate.robots.gantry import GantryDriver, load_gantry_driver
from lerobot_mate.sim.scene import CAMERA_NAMES, PingPongScene
from lerobot_mate.sim.z1_gantry_model import SetpointRamp, Z1GantryLimits, z1_gantry_limits

logger = logging.getLogger(__name__)

SDK_MODULE = "unitree_arm_interface"
_MAX_CATCH_UP_SECONDS = 1.0  # the sim skips (with a warning) any wall time beyond this since the last call
_N_GANTRY_JOINTS = 2


class Z1Gantry(Robot):
    """Unitree Z1 with a paddle on a 2-axis gantry; see :class:`Z1GantryConfig` for the options.

    ``observation_features``: ``<joint>.pos`` (float) for ``gantry_x``, ``gantry_y``, ``joint1`` ...
    ``joint6``, one ``(height, width, 3)`` image per camera and, with ``sim_environment_state``, the ball
    measurement ``ball.x`` ... ``ball.valid`` (floats); ``action_features``: ``<joint>.pos``.
    ``send_action`` needs every joint, raises ValueError on missing, unknown or non-finite values, and
    returns the targets actually sent (after clipping).
    """

    config_class = Z1GantryConfig
    name = "z1_gantry"

    def __init__(self, config: Z1GantryConfig):
        super().__init__(config)
        self.config = config
        self.limits: Z1GantryLimits = z1_gantry_limits()
        self._backend: _SimulatedCell | _UnitreeArmOnGantry | None = None
        self.cameras = make_cameras_from_configs(config.cameras)

    @cached_property
    def _joint_keys(self) -> list[str]:
        return [f"{name}.pos" for name in self.limits.joint_names]

    @property
    def _camera_shapes(self) -> dict[str, tuple[int, int, int]]:
        if self.config.backend == "sim":
            size = (self.config.sim_camera_height, self.config.sim_camera_width, 3)
            return {camera: size for camera in self.config.sim_cameras}
        return {name: (cfg.height, cfg.width, 3) for name, cfg in self.config.cameras.items()}

    @property
    def observation_features(self) -> dict:
        ball = ENVIRONMENT_STATE_NAMES if self.config.sim_environment_state else ()
        return {**dict.fromkeys(self._joint_keys, float), **dict.fromkeys(ball, float), **self._camera_shapes}

    @property
    def action_features(self) -> dict:
        return dict.fromkeys(self._joint_keys, float)

    @property
    def is_connected(self) -> bool:
        return self._backend is not None

    @property
    def is_calibrated(self) -> bool:
        # The Z1 and the gantry report absolute positions; there is nothing to calibrate.
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        backend_class = _SimulatedCell if self.config.backend == "sim" else _UnitreeArmOnGantry
        backend = backend_class(self.config, self.limits)
        backend.connect()
        for camera in self.cameras.values():
            camera.connect()
        self._backend = backend
        logger.info("%s connected (%s backend).", self, self.config.backend)

    @check_if_not_connected
    def get_observation(self) -> RobotObservation:
        positions = self._backend.read_positions()
        observation: RobotObservation = dict(zip(self._joint_keys, map(float, positions), strict=True))
        observation.update(self._backend.environment_state())
        observation.update(self._backend.render())
        for name, camera in self.cameras.items():
            observation[name] = camera.async_read()
        return observation

    @check_if_not_connected
    def send_action(self, action: RobotAction) -> RobotAction:
        missing = [key for key in self._joint_keys if key not in action]
        unknown = [key for key in action if key not in self._joint_keys]
        if missing or unknown:
            raise ValueError(
                f"action must have exactly the keys {self._joint_keys}; missing {missing}, unknown {unknown}"
            )
        targets = self.limits.clamp_position(
            self.limits.validate([action[key] for key in self._joint_keys], "action")
        )
        if self.config.max_relative_target is not None:
            present = self._backend.read_positions()
            step = self.config.max_relative_target
            targets = np.clip(targets, present - step, present + step)
        self._backend.command(targets)
        return dict(zip(self._joint_keys, map(float, targets), strict=True))

    @check_if_not_connected
    def disconnect(self) -> None:
        for camera in self.cameras.values():
            camera.disconnect()
        backend, self._backend = self._backend, None
        backend.disconnect()
        logger.info("%s disconnected.", self)


def z1_gantry_dataset_features(robot: Z1Gantry, use_video: bool = True) -> dict[str, dict]:
    """LeRobot dataset features of the robot, laid out as the ``pingpong`` env's: the joints as
    ``observation.state``, the ball measurement (if observed) as ``observation.environment_state``, the
    cameras as ``observation.images.<camera>`` and ``action``. LeRobot's ``build_dataset_frame`` turns a
    :meth:`Z1Gantry.get_observation` into a frame of them."""
    ball = set(ENVIRONMENT_STATE_NAMES)
    others = {key: value for key, value in robot.observation_features.items() if key not in ball}
    features = hw_to_dataset_features(others, OBS_STR, use_video)
    if robot.config.sim_environment_state:
        names = list(ENVIRONMENT_STATE_NAMES)
        features[OBS_ENV_STATE] = {"dtype": "float32", "shape": (len(names),), "names": names}
    features.update(hw_to_dataset_features(robot.action_features, ACTION, use_video))
    return features


class _SimulatedCell:
    """The MuJoCo table-tennis cell with an idle ball resting on the far half of the table.

    In real-time mode the physics catches up with the wall clock, in whole control periods, whenever the
    robot is read or commanded; otherwise each command advances exactly one control period. The ball
    tracker (if observed) takes one measurement per control period, as in the env.
    """

    def __init__(self, config: Z1GantryConfig, limits: Z1GantryLimits):
        unknown = [camera for camera in config.sim_cameras if camera not in CAMERA_NAMES]
        if unknown:
            raise ValueError(f"sim_cameras must be among {CAMERA_NAMES}, got unknown {unknown}")
        self.config = config
        self.limits = limits
        self.period = 1.0 / config.control_hz
        self.scene = PingPongScene()
        self._substeps = round(self.period / self.scene.model.opt.timestep)
        self._wall_start = 0.0
        self.tracker = (
            BallTracker(
                config.sim_tracker_noise_std,
                round(config.sim_tracker_latency_ms * 1e-3 * config.control_hz),
                config.sim_tracker_dropout,
                self.period,
            )
            if config.sim_environment_state and config.sim_ball_tracker
            else None
        )
        self._measurement: np.ndarray | None = None

    def connect(self) -> None:
        table = self.scene.table
        resting_ball = np.array([0.7, 0.0, table.surface_height + table.ball_radius])
        self.scene.reset(self.limits.home_position, resting_ball, np.zeros(3), np.zeros(3))
        if self.tracker is not None:
            self._measurement = self.tracker.reset(np.random.default_rng(self.config.sim_seed), resting_ball)
        self._wall_start = time.perf_counter()

    def _step_periods(self, n_periods: int) -> None:
        for _ in range(n_periods):
            self.scene.step(self._substeps)
            if self.tracker is not None:
                self._measurement = self.tracker.measure(self.scene.ball_state()[0])

    def _catch_up(self) -> None:
        if not self.config.sim_realtime:
            return
        dt = self.scene.model.opt.timestep
        behind = time.perf_counter() - self._wall_start - self.scene.time
        if behind > _MAX_CATCH_UP_SECONDS:
            logger.warning("z1_gantry sim fell %.2f s behind the wall clock; skipping ahead.", behind)
            self._wall_start += behind - _MAX_CATCH_UP_SECONDS
            behind = _MAX_CATCH_UP_SECONDS
        self._step_periods(int(behind / (self._substeps * dt)))
        if self.scene.is_unstable():
            raise RuntimeError(
                "z1_gantry sim diverged (MuJoCo reported bad accelerations); reconnect to reset it"
            )

    def read_positions(self) -> np.ndarray:
        self._catch_up()
        return self.scene.robot_positions()

    def command(self, targets: np.ndarray) -> None:
        self._catch_up()
        self.scene.command(targets, self.period)
        if not self.config.sim_realtime:
            self._step_periods(1)

    def environment_state(self) -> dict[str, float]:
        if not self.config.sim_environment_state:
            return {}
        if self.tracker is not None:
            state = self._measurement
        else:
            position, velocity, _ = self.scene.ball_state()
            state = exact_ball_state(position, velocity)
        return dict(zip(ENVIRONMENT_STATE_NAMES, map(float, state), strict=True))

    def render(self) -> dict[str, np.ndarray]:
        size = (self.config.sim_camera_width, self.config.sim_camera_height)
        return {camera: self.scene.render(camera, *size) for camera in self.config.sim_cameras}

    def disconnect(self) -> None:
        self.scene.close()


class _UnitreeArmOnGantry:
    """A real Z1 in Unitree's low-level command mode plus a :class:`GantryDriver`.

    A background thread streams the ramped set-points to both at the SDK's rate (500 Hz), with the set-point
    velocity and the SDK model's gravity torque as feed-forward, as Unitree's low-level example does.
    """

    def __init__(self, config: Z1GantryConfig, limits: Z1GantryLimits):
        try:
            import unitree_arm_interface
        except ImportError as error:
            raise ImportError(
                f"The z1_gantry 'sdk' backend needs Unitree's Python binding '{SDK_MODULE}', which is not "
                "importable. Build it for this Python from unitreerobotics/z1_sdk "
                "(examples_py/arm_python_interface.cpp; the prebuilt lib/*.so only fits Python 3.8/3.10) and "
                "put its folder on PYTHONPATH, or use backend='sim'."
            ) from error
        self._sdk = unitree_arm_interface
        self.config = config
        self.limits = limits
        self.period = 1.0 / config.control_hz
        self.gantry: GantryDriver = load_gantry_driver(config.gantry_driver, config.gantry_driver_kwargs)
        self.arm = None
        self._ramp: SetpointRamp | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def connect(self) -> None:
        self.gantry.connect()
        self.arm = self._sdk.ArmInterface(self.config.sdk_has_gripper)
        self.arm.setFsmLowcmd()
        self._ramp = SetpointRamp(self.limits, self._measured())
        self._stop.clear()
        self._thread = threading.Thread(target=self._stream, name="z1_gantry_stream", daemon=True)
        self._thread.start()

    def _measured(self) -> np.ndarray:
        return np.concatenate([self.gantry.read_positions(), self.arm.lowstate.getQ()])

    def _stream(self) -> None:
        dt = self.arm._ctrlComp.dt
        model = self.arm._ctrlComp.armModel
        zeros = np.zeros(len(self.limits.joint_names) - _N_GANTRY_JOINTS)
        while not self._stop.is_set():
            with self._lock:
                setpoint, velocity = self._ramp.step(dt)
            q, qd = setpoint[_N_GANTRY_JOINTS:], velocity[_N_GANTRY_JOINTS:]
            self.arm.setArmCmd(q, qd, model.inverseDynamics(q, qd, zeros, zeros))
            self.arm.sendRecv()
            self.gantry.command_positions(setpoint[:_N_GANTRY_JOINTS], velocity[:_N_GANTRY_JOINTS])
            time.sleep(dt)

    def read_positions(self) -> np.ndarray:
        return self._measured()

    def command(self, targets: np.ndarray) -> None:
        with self._lock:
            self._ramp.retarget(targets, self.period)

    def environment_state(self) -> dict[str, float]:
        return {}  # a real ball tracker is not part of this backend (the config refuses the option)

    def render(self) -> dict[str, np.ndarray]:
        return {}  # real images come from the robot's LeRobot cameras

    def disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        # Hand the arm back to Unitree's controller and park it, as the SDK examples do.
        self.arm.loopOn()
        self.arm.backToStart()
        self.arm.loopOff()
        self.gantry.disconnect()
