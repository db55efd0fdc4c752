"""LeRobot config of the Unitree Z1 arm on a 2-axis gantry (``--robot.type=z1_gantry``)."""

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots import RobotConfig

from lerobot_mate.envs.pingpong.config import (
    BALL_TRACKER_DROPOUT,
    BALL_TRACKER_LATENCY_MS,
    BALL_TRACKER_NOISE_STD,
)

BACKENDS = ("sim", "sdk")


@RobotConfig.register_subclass("z1_gantry")
@dataclass
class Z1GantryConfig(RobotConfig):
    """Unitree Z1 with a table-tennis paddle on a 2-axis gantry, simulated or real.

    The action and the joint part of the observation are ``<joint>.pos`` for ``gantry_x``, ``gantry_y``
    (m) and ``joint1`` ... ``joint6`` (rad); limits and kinematics come from the robot MJCF
    (:mod:`lerobot_mate.sim.z1_gantry_model`). Users most likely change ``backend`` and, for ``sdk``,
    ``gantry_driver`` and ``cameras``.

    Args:
        backend: ``"sim"`` runs the MuJoCo table-tennis cell; ``"sdk"`` drives a real Z1 through Unitree's
            ``unitree_arm_interface`` Python binding and the gantry through ``gantry_driver``.
        control_hz: rate at which ``send_action`` is called; each target is reached over one period, as fast
            as the speed limits allow.
        max_relative_target: if set, each command moves at most this far (m or rad) from the measured
            position, as LeRobot's other followers do; targets are always clipped into the joint ranges.
        sim_cameras: MuJoCo cameras rendered into the observation (``front``, ``side``; sim backend).
        sim_camera_width, sim_camera_height: size of the rendered images (sim backend).
        sim_realtime: with True the simulation follows the wall clock; with False every ``send_action``
            advances exactly one control period (reproducible, faster than real time).
        sim_environment_state: also observe the ball as the ``pingpong`` env's ``environment_state``:
            the floats ``ball.x`` ... ``ball.valid`` (sim backend); :func:`z1_gantry_dataset_features`
            maps them to ``observation.environment_state``, as a policy trained in the env expects.
        sim_ball_tracker, sim_tracker_noise_std, sim_tracker_latency_ms, sim_tracker_dropout: the same
            ball tracker as the env's ``ball_tracker``, ``tracker_*`` fields, with the same defaults.
        sim_seed: seed of the tracker's noise and drop-outs (sim backend).
        sdk_has_gripper: whether the real arm carries Unitree's gripper (the paddle mount does not).
        gantry_driver: ``"package.module:ClassName"`` of a
            :class:`~lerobot_mate.robots.gantry.GantryDriver` for the real gantry (sdk backend).
        gantry_driver_kwargs: keyword arguments for that class.
        cameras: LeRobot camera configs of the real cameras (sdk backend).
    """

    backend: str = "sim"
    control_hz: float = 100.0
    max_relative_target: float | None = None
    sim_cameras: list[str] = field(default_factory=lambda: ["front"])
    sim_camera_width: int = 128
    sim_camera_height: int = 128
    sim_realtime: bool = True
    sim_environment_state: bool = False
    sim_ball_tracker: bool = True
    sim_tracker_noise_std: float = BALL_TRACKER_NOISE_STD
    sim_tracker_latency_ms: float = BALL_TRACKER_LATENCY_MS
    sim_tracker_dropout: float = BALL_TRACKER_DROPOUT
    sim_seed: int = 0
    sdk_has_gripper: bool = False
    gantry_driver: str | None = None
    gantry_driver_kwargs: dict = field(default_factory=dict)
    cameras: dict[str, CameraConfig] = field(default_factory=dict)

    def __post_init__(self):
        super().__post_init__()
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.control_hz <= 0:
            raise ValueError(f"control_hz must be positive, got {self.control_hz}")
        if self.max_relative_target is not None and self.max_relative_target <= 0:
            raise ValueError(f"max_relative_target must be positive or None, got {self.max_relative_target}")
        if self.backend == "sdk" and self.sim_environment_state:
            raise ValueError(
                "sim_environment_state is the simulated ball tracker; a real tracker is not part of the sdk backend"
            )
        if self.backend == "sim" and self.cameras:
            raise ValueError(
                "cameras are real cameras for the sdk backend; the sim backend renders sim_cameras"
            )
