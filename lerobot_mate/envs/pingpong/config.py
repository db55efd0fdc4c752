"""LeRobot config and gym id of the table-tennis env, without the simulator.

``import lerobot_mate`` registers both through this module; MuJoCo and the env classes load only when
an env is made or configured (``PingPongEnvConfig(...)``), so a process that only runs a policy never
imports them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from gymnasium.envs.registration import WrapperSpec
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

GYM_NAMESPACE = "lerobot_mate"
GYM_TASK = "PingPong-v0"
GYM_ID = f"{GYM_NAMESPACE}/{GYM_TASK}"
TASK = "pingpong_return"
TASK_DESCRIPTION = "Hit the served ball back onto the opponent's side of the table."
OBS_TYPES = ("pixels_agent_pos", "pixels_agent_pos_environment_state", "environment_state_agent_pos")
DEFAULT_EPISODE_STEPS = 250
"""2.5 s at 100 Hz: the serve reaches the robot within 0.9 s and a return lands within another 1.2 s."""
ENVIRONMENT_STATE_NAMES = ("ball.x", "ball.y", "ball.z", "ball.vx", "ball.vy", "ball.vz", "ball.valid")
"""``environment_state``: ball position (m) and velocity (m/s) in the world frame, and whether this step's
measurement found the ball (1) or holds the last one (0); see :mod:`lerobot_mate.envs.pingpong.ball_tracker`."""
BALL_TRACKER_NOISE_STD = 0.003
"""m per axis: a stereo pair ~2 m from the ball with ~1 px disparity error triangulates to a few mm."""
BALL_TRACKER_LATENCY_MS = 20.0
"""Exposure, transfer and triangulation of a camera-rate tracker: two 100 Hz control periods."""
BALL_TRACKER_DROPOUT = 0.02
"""Fraction of frames in which the tracker misses the ball (blur, occlusion by the paddle)."""
SERVE_SPIN_LIMIT = 60.0
"""Default serve spin range per axis (rad/s) of :class:`~lerobot_mate.envs.pingpong.serve.ServeDistribution`."""


def register_pingpong_env() -> None:
    """Register ``lerobot_mate/PingPong-v0`` with gymnasium (idempotent); the env module loads on ``gym.make``."""
    if GYM_ID in gym.registry:
        return
    gym.register(
        id=GYM_ID,
        entry_point="lerobot_mate.envs.pingpong.pingpong:PingPongEnv",
        max_episode_steps=DEFAULT_EPISODE_STEPS,
        additional_wrappers=(WrapperSpec("ExposeTask", "lerobot_mate.envs.pingpong.pingpong:ExposeTask", kwargs={}),),
    )


@EnvConfig.register_subclass("pingpong")
@dataclass
class PingPongEnvConfig(EnvConfig):
    """LeRobot config of the table-tennis env: ``lerobot-eval --env.type=pingpong``; ``pc_success`` is the
    return rate.

    Args:
        task: gym id suffix; the env is ``lerobot_mate/<task>``.
        fps: control rate (Hz) = the env's ``control_hz`` and the dataset/video fps.
        episode_length: steps before truncation (250 = 2.5 s at 100 Hz).
        obs_type: ``pixels_agent_pos`` (default), ``pixels_agent_pos_environment_state`` or
            ``environment_state_agent_pos``.
        camera_names: cameras in ``pixels`` (``front`` and/or ``side``); each becomes
            ``observation.images.<camera>``.
        observation_width, observation_height: camera image size.
        camera_zoom: each camera image is the central ``1 / camera_zoom`` of the camera's view around the
            hitting zone, rendered at ``camera_zoom`` times the resolution and cropped to
            ``observation_width x observation_height`` (1 = the whole view). The 40 mm ball spans >= 3 px
            in the hitting zone from 128 px without zoom, or from 64 px with ``camera_zoom=2``
            (``scripts/measure_pingpong_ball_pixels.py``).
        ball_tracker: ``environment_state`` is a simulated stereo tracker's measurement (on by default:
            it is what the real robot has, so a policy trained on it can run there); false gives the
            simulator's exact ball state (valid always 1).
        tracker_noise_std: std (m) of the tracker's position error per axis (0 = exact positions).
        tracker_latency_ms: age (ms) of each measurement, rounded to whole control periods.
        tracker_dropout: probability that a step has no new measurement (its ``ball.valid`` is then 0
            and the last measurement is repeated).
        magnus: Magnus lift on spinning balls.
        spin_limit: serve spin range per axis (rad/s); 0 serves without spin.
    """

    task: str | None = GYM_TASK
    fps: int = 100
    episode_length: int = DEFAULT_EPISODE_STEPS
    obs_type: str = "pixels_agent_pos"
    camera_names: list[str] = field(default_factory=lambda: ["front"])
    observation_width: int = 128
    observation_height: int = 128
    camera_zoom: float = 1.0
    ball_tracker: bool = True
    tracker_noise_std: float = BALL_TRACKER_NOISE_STD
    tracker_latency_ms: float = BALL_TRACKER_LATENCY_MS
    tracker_dropout: float = BALL_TRACKER_DROPOUT
    magnus: bool = True
    spin_limit: float = SERVE_SPIN_LIMIT
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {self.obs_type!r}")
        from lerobot_mate.sim.z1_gantry_model import z1_gantry_limits  # compiles the MJCF: only when configured

        n_joints = z1_gantry_limits().num_joints
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(n_joints,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(n_joints,)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        if "pixels" in self.obs_type:
            for camera in self.camera_names:
                key = f"pixels/{camera}"
                self.features[key] = PolicyFeature(
                    type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
                )
                self.features_map[key] = f"{OBS_IMAGES}.{camera}"
        if "environment_state" in self.obs_type:
            self.features["environment_state"] = PolicyFeature(
                type=FeatureType.ENV, shape=(len(ENVIRONMENT_STATE_NAMES),)
            )
            self.features_map["environment_state"] = OBS_ENV_STATE

    @property
    def package_name(self) -> str:
        # make_env imports this when the gym id is missing; importing lerobot_mate registers it.
        return GYM_NAMESPACE

    @property
    def gym_kwargs(self) -> dict:
        from lerobot_mate.envs.pingpong.serve import ServeDistribution

        return {
            "obs_type": self.obs_type,
            "camera_names": tuple(self.camera_names),
            "observation_width": self.observation_width,
            "observation_height": self.observation_height,
            "camera_zoom": self.camera_zoom,
            "ball_tracker": self.ball_tracker,
            "tracker_noise_std": self.tracker_noise_std,
            "tracker_latency_ms": self.tracker_latency_ms,
            "tracker_dropout": self.tracker_dropout,
            "control_hz": self.fps,
            "magnus": self.magnus,
            "serve": ServeDistribution(spin_limit=self.spin_limit),
            "max_episode_steps": self.episode_length,
        }
