"""LeRobot config of the Unitree Z1 arm on a 2-axis gantry (``--robot.type=z1_gantry``)."""

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots import RobotConfig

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
        if self.backend == "sim" and self.cameras:
            raise ValueError(
                "cameras are real cameras for the sdk backend; the sim backend renders sim_cameras"
            )
