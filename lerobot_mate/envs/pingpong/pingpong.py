"""Table tennis with a Unitree Z1 arm on a 2-axis gantry: return a served ball (gymnasium + LeRobot)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import RecordConstructorArgs

from lerobot_mate.envs.mw_suite import close_before_gl_teardown
from lerobot_mate.envs.pingpong.ball_flight import BallFlightModel
from lerobot_mate.envs.pingpong.ball_tracker import ENVIRONMENT_STATE_DIM, BallTracker, exact_ball_state
from lerobot_mate.envs.pingpong.config import (
    BALL_TRACKER_DROPOUT,
    BALL_TRACKER_LATENCY_MS,
    BALL_TRACKER_NOISE_STD,
    GYM_ID,
    OBS_TYPES,
    TASK,
    TASK_DESCRIPTION,
    register_pingpong_env,
)
from lerobot_mate.envs.pingpong.outcomes import ServeJudge
from lerobot_mate.envs.pingpong.serve import HittingZone, ServeDistribution, sample_serve
from lerobot_mate.sim.scene import CAMERA_NAMES, PingPongScene

_POSITION_MARGIN = 0.1  # agent_pos bounds: joint ranges widened by this, since soft limits overshoot slightly


class PingPongEnv(gym.Env):
    """
    ## Description
    A ball launcher on the far side of an ITTF table (2.74 x 1.525 m, top 0.76 m, net 15.25 cm) serves a
    40 mm, 2.7 g ball with random speed, direction, height and spin; it bounces once on the robot's half.
    The robot, a Unitree Z1 arm with a paddle on its flange, rides a 2-axis gantry behind its end line and
    must return the ball: touch it with the paddle so that its next landing is on the opponent's half.
    One episode is one serve. World frame: origin on the floor under the table centre, x towards the
    launcher, z up.

    Physics (MuJoCo, 0.5 ms steps): air drag with C_d = 0.5 (14 m/s^2 at 10 m/s), Magnus lift and spin
    decay on the ball; table restitution set so a 30 cm drop bounces to 23 cm; a paddle of normal
    restitution ~0.81-0.83 that a 20 m/s ball cannot tunnel through. Only the paddle, table, net and floor
    touch the ball; the robot collides with nothing.

    ## Action Space
    `Box(lower, upper, (8,), float32)`: absolute joint position targets, reached by the drives at the end
    of the control period (linear set-point ramps capped at the speed limits; see the robot MJCF).
    Targets outside the joint ranges are clipped to them; NaN/inf or a wrong shape raise ValueError.

    | Num | Action                          | Min     | Max    | Unit | Speed limit | MJCF joint |
    |-----|---------------------------------|---------|--------|------|-------------|------------|
    | 0   | gantry fore-aft position        | -0.35   | 0.35   | m    | 2.0 m/s     | gantry_x   |
    | 1   | gantry lateral position         | -0.8    | 0.8    | m    | 2.5 m/s     | gantry_y   |
    | 2   | Z1 base yaw                     | -2.618  | 2.618  | rad  | 3.14 rad/s  | joint1     |
    | 3   | Z1 shoulder pitch               | 0       | 2.967  | rad  | 3.14 rad/s  | joint2     |
    | 4   | Z1 elbow pitch                  | -2.880  | 0      | rad  | 3.14 rad/s  | joint3     |
    | 5   | Z1 wrist pitch                  | -1.518  | 1.518  | rad  | 3.14 rad/s  | joint4     |
    | 6   | Z1 wrist yaw                    | -1.344  | 1.344  | rad  | 3.14 rad/s  | joint5     |
    | 7   | Z1 wrist roll                   | -2.793  | 2.793  | rad  | 3.14 rad/s  | joint6     |

    The gantry_x origin is 1.95 m behind the table centre (x = -1.95) and gantry_y's is the table's
    centre line. Torque limits: 30 N m per Z1 joint (60 N m for joint2), 150 N / 250 N for the rails.

    ## Observation Space
    A `Dict`, depending on `obs_type`:

    | Key                            | Shape     | Type    | Meaning                                         |
    |--------------------------------|-----------|---------|-------------------------------------------------|
    | `pixels` / `<camera>`          | (H, W, 3) | uint8   | RGB image of each camera in `camera_names`      |
    | `agent_pos`                    | (8,)      | float64 | measured joint positions, action order (m, rad) |
    | `environment_state` (optional) | (7,)      | float64 | ball x, y, z (m), vx, vy, vz (m/s), valid (0/1) |

    `obs_type` is `"pixels_agent_pos"` (default), `"pixels_agent_pos_environment_state"` or
    `"environment_state_agent_pos"` (no rendering). Cameras: `front` (behind the robot, down the table)
    and `side` (from the robot's right); with `camera_zoom` > 1 each image is the window of the view
    around the hitting zone's centre, magnified.

    `environment_state` comes from a simulated stereo ball tracker
    (:class:`~lerobot_mate.envs.pingpong.ball_tracker.BallTracker`): the measured position with
    Gaussian noise, `tracker_latency_ms` old, the velocity estimated from the last two valid positions;
    in a drop-out step the last measurement is repeated with valid = 0. The measurements are seeded by
    the episode seed. With `ball_tracker=False` it is the simulator's exact position and velocity.

    ## Rewards
    1 on the step the return lands on the opponent's half, else 0.

    ## Starting State
    Robot at rest in its ready pose (gantry centred, paddle face 0.86 m up, towards the net, tilted 30 deg
    up). The ball is launched from the far side at reset; see :mod:`lerobot_mate.envs.pingpong.serve` for
    the ranges (launch x 1.4-1.8 m, y +-0.5 m, z 0.9-1.1 m; velocity x -7..-4, y +-0.6, z 1.2-2.8 m/s; spin
    +-60 rad/s per axis) and the acceptance tests that make every serve legal and returnable (it clears the
    net by 2 cm, bounces once on the robot's half at x in [-1.30, -0.10] m, |y| <= 0.70 m, then spends at
    least 30 ms in the robot's hitting zone). The same seed gives the same serve.

    ## Episode End
    Terminated with `info["is_success"] = True` when, after a paddle contact, the ball first lands on
    the opponent's half (x > 0). Terminated as a failure when the ball touches the floor, bounces a second
    time on the robot's half before being hit, lands on the robot's half after the hit, or the physics
    diverges (`info["sim_unstable"] = True`; the observation is then the last one before the blow-up).
    Truncated by the time limit (`max_episode_steps`, 250 steps = 2.5 s at 100 Hz).

    `info`: `is_success`, `paddle_hit` (the paddle has touched the ball), `sim_unstable`, `outcome` (one
    of `returned`, `no_contact`, `net`, `long`, `wide`, defined in
    :mod:`lerobot_mate.envs.pingpong.outcomes`; on the last step of an episode, terminated or
    truncated, it is the serve's class), and once the return has touched the table, `landing_position`
    ((x, y) of that first contact).

    ## Arguments
    - `obs_type`: see above.
    - `camera_names`: one or two of `("front", "side")`.
    - `observation_width`, `observation_height`: camera image size in pixels.
    - `visualization_width`, `visualization_height`: size of `render()` images.
    - `render_camera`: camera used by `render()` (always the whole view).
    - `camera_zoom`: magnification (>= 1) of the observation cameras around the hitting zone.
    - `ball_tracker`, `tracker_noise_std` (m), `tracker_latency_ms`, `tracker_dropout`: see above.
    - `control_hz`: control rate (Hz); `physics_timestep` must divide its period. Also `render_fps`.
    - `physics_timestep`: MuJoCo step (s), at most 1 ms.
    - `magnus`: Magnus lift on a spinning ball.
    - `serve`: a :class:`ServeDistribution`; `hitting_zone`: the :class:`HittingZone` every serve passes.
    - `render_mode`: only `"rgb_array"`.

    ## Version History
    - v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        obs_type: str = "pixels_agent_pos",
        camera_names: tuple[str, ...] | list[str] = ("front",),
        observation_width: int = 128,
        observation_height: int = 128,
        visualization_width: int = 640,
        visualization_height: int = 480,
        render_camera: str = "front",
        camera_zoom: float = 1.0,
        ball_tracker: bool = True,
        tracker_noise_std: float = BALL_TRACKER_NOISE_STD,
        tracker_latency_ms: float = BALL_TRACKER_LATENCY_MS,
        tracker_dropout: float = BALL_TRACKER_DROPOUT,
        control_hz: float = 100.0,
        physics_timestep: float = 0.0005,
        magnus: bool = True,
        serve: ServeDistribution | None = None,
        hitting_zone: HittingZone | None = None,
        render_mode: str = "rgb_array",
    ):
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
        camera_names = tuple(camera_names)
        unknown = [name for name in (*camera_names, render_camera) if name not in CAMERA_NAMES]
        if (
            unknown
            or not 1 <= len(camera_names) <= len(CAMERA_NAMES)
            or len(set(camera_names)) != len(camera_names)
        ):
            raise ValueError(
                f"camera_names must be one or two distinct names of {CAMERA_NAMES}, got {camera_names}"
            )
        for name, value in (
            ("observation_width", observation_width),
            ("observation_height", observation_height),
            ("visualization_width", visualization_width),
            ("visualization_height", visualization_height),
        ):
            if int(value) != value or value < 8:
                raise ValueError(f"{name} must be an integer >= 8 pixels, got {value}")
        if not camera_zoom >= 1:
            raise ValueError(f"camera_zoom must be >= 1 (1 = the whole view), got {camera_zoom}")
        if tracker_latency_ms < 0:
            raise ValueError(f"tracker_latency_ms must be >= 0, got {tracker_latency_ms}")
        if render_mode != "rgb_array":
            raise ValueError(f"render_mode must be 'rgb_array', got {render_mode!r}")
        if control_hz <= 0:
            raise ValueError(f"control_hz must be positive, got {control_hz}")
        substeps = 1.0 / (control_hz * physics_timestep)
        if abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
            raise ValueError(
                f"physics_timestep ({physics_timestep} s) must divide the control period 1/control_hz "
                f"({1.0 / control_hz} s) a whole number of times"
            )
        self.obs_type = obs_type
        self.camera_names = camera_names
        self.observation_width, self.observation_height = int(observation_width), int(observation_height)
        self.visualization_width, self.visualization_height = (
            int(visualization_width),
            int(visualization_height),
        )
        self.render_camera = render_camera
        self.camera_zoom = float(camera_zoom)
        self._zoom_windows: dict[str, tuple[int, int]] = {}
        self.render_mode = render_mode
        self.control_period = 1.0 / control_hz
        self.metadata = {**self.metadata, "render_fps": control_hz}
        self.serve_distribution = serve if serve is not None else ServeDistribution()
        self.hitting_zone = hitting_zone if hitting_zone is not None else HittingZone()
        self.task = TASK
        self.task_description = TASK_DESCRIPTION

        self.scene = PingPongScene(physics_timestep=physics_timestep, magnus=magnus)
        self._scene_closes_at_exit = False
        self.flight_model = BallFlightModel.identify(self.scene)
        self.limits = self.scene.limits
        self.tracker = (
            BallTracker(
                tracker_noise_std,
                round(tracker_latency_ms * 1e-3 * control_hz),
                tracker_dropout,
                self.control_period,
            )
            if ball_tracker
            else None
        )
        self.serve_count = 0
        """Number of resets so far; lets a stateful controller (the scripted expert) notice a new serve."""

        self.action_space = spaces.Box(
            low=self.limits.lower.astype(np.float32),
            high=self.limits.upper.astype(np.float32),
            dtype=np.float32,
        )
        observation_spaces: dict[str, spaces.Space] = {}
        if "pixels" in obs_type:
            image = spaces.Box(0, 255, (self.observation_height, self.observation_width, 3), dtype=np.uint8)
            observation_spaces["pixels"] = spaces.Dict({name: image for name in camera_names})
        observation_spaces["agent_pos"] = spaces.Box(
            self.limits.lower - _POSITION_MARGIN, self.limits.upper + _POSITION_MARGIN, dtype=np.float64
        )
        if "environment_state" in obs_type:
            observation_spaces["environment_state"] = spaces.Box(
                -np.inf, np.inf, (ENVIRONMENT_STATE_DIM,), dtype=np.float64
            )
        self.observation_space = spaces.Dict(observation_spaces)
        self._reset_episode_flags()

    def _reset_episode_flags(self) -> None:
        self.judge = ServeJudge(self.scene.table)
        self._unstable = False
        self._last_observation = None

    # The expert and the recorders read these; the judge keeps them.
    @property
    def paddle_hit(self) -> bool:
        return self.judge.paddle_hit

    @property
    def own_half_bounces(self) -> int:
        return self.judge.own_half_bounces

    @property
    def landing_position(self) -> np.ndarray | None:
        return self.judge.landing_position

    # --- gymnasium API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        serve = sample_serve(self.np_random, self.flight_model, self.serve_distribution, self.hitting_zone)
        self.scene.reset(self.limits.home_position, serve.position, serve.velocity, serve.spin)
        self.serve_count += 1
        self._reset_episode_flags()
        if self.tracker is not None:
            # Its own stream, spawned from the episode's: the same seed gives the same measurements, and the
            # serves do not depend on the tracker settings.
            self._last_measurement = self.tracker.reset(self.np_random.spawn(1)[0], serve.position)
        return self._observation(), self._info()

    def step(self, action):
        targets = self.limits.clamp_position(self.limits.validate(action, "action"))
        if self._unstable:  # stepped after a blow-up without reset: keep reporting the failure
            return self._last_observation, 0.0, True, False, self._info()
        events = self.scene.advance(targets, self.control_period)
        if self.scene.is_unstable():
            self._unstable = True
            return self._last_observation, 0.0, True, False, self._info()
        self.judge.update(events)
        if self.tracker is not None:
            self._last_measurement = self.tracker.measure(self.scene.ball_state()[0])
        observation = self._observation()
        return observation, float(self.judge.success), self.judge.done, False, self._info()

    def _info(self) -> dict:
        ball_position = (
            self._last_observation_ball if self._unstable else self.scene.ball_state()[0]
        )  # after a blow-up the ball's state is garbage: judge by where it was last seen
        info = {
            "is_success": self.judge.success,
            "paddle_hit": self.paddle_hit,
            "sim_unstable": self._unstable,
            "outcome": self.judge.outcome_at_end(ball_position),
        }
        if self.landing_position is not None:
            info["landing_position"] = self.landing_position.copy()
        return info

    def _observation(self) -> dict:
        observation: dict = {}
        if "pixels" in self.obs_type:
            observation["pixels"] = {
                name: self._render(name, self.observation_width, self.observation_height, self.camera_zoom)
                for name in self.camera_names
            }
        observation["agent_pos"] = self.scene.robot_positions()
        position, velocity, _ = self.scene.ball_state()
        if "environment_state" in self.obs_type:
            observation["environment_state"] = (
                self._last_measurement.copy()
                if self.tracker is not None
                else exact_ball_state(position, velocity)
            )
        self._last_observation = observation
        self._last_observation_ball = position
        return observation

    def render(self) -> np.ndarray:
        return self._render(self.render_camera, self.visualization_width, self.visualization_height)

    def _render(self, camera: str, width: int, height: int, zoom: float = 1.0) -> np.ndarray:
        if zoom == 1.0:
            image = self.scene.render(camera, width, height)
        else:
            left, top = self._zoom_window(camera)
            full = self.scene.render(camera, round(width * zoom), round(height * zoom))
            image = full[top : top + height, left : left + width].copy()
        if not self._scene_closes_at_exit:  # only now does a GL context exist (see close_before_gl_teardown)
            close_before_gl_teardown(self.scene)
            self._scene_closes_at_exit = True
        return image

    def _zoom_window(self, camera: str) -> tuple[int, int]:
        """(left, top) pixel of the observation window in the camera's ``camera_zoom``-times larger render:
        centred on the hitting zone's centre, kept inside the view. The cameras do not move, so it is fixed."""
        if camera not in self._zoom_windows:
            zone = self.hitting_zone
            centre = np.array([[np.mean(zone.x_range), 0.0, np.mean(zone.z_range)]])
            full_width = round(self.observation_width * self.camera_zoom)
            full_height = round(self.observation_height * self.camera_zoom)
            xy, _ = self.scene.project(camera, centre, full_width, full_height)
            u, v = xy[0]
            left = int(
                np.clip(
                    round(u * full_width - self.observation_width / 2), 0, full_width - self.observation_width
                )
            )
            top = int(
                np.clip(
                    round(v * full_height - self.observation_height / 2),
                    0,
                    full_height - self.observation_height,
                )
            )
            self._zoom_windows[camera] = (left, top)
        return self._zoom_windows[camera]

    def ball_pixel_diameters(self, camera: str, positions: np.ndarray) -> np.ndarray:
        """How many pixels the ball's diameter spans in this env's ``camera`` observation with its centre at
        each of ``positions`` ``(M, 3)``: the pinhole focal length (from the camera's MuJoCo ``fovy`` and the
        image height, times ``camera_zoom``) times the diameter over the depth along the optical axis."""
        camera_id = self.scene.model.camera(camera).id
        rotation = self.scene.data.cam_xmat[camera_id].reshape(3, 3)
        depth = -((np.asarray(positions) - self.scene.data.cam_xpos[camera_id]) @ rotation)[:, 2]
        fovy = np.deg2rad(self.scene.model.cam_fovy[camera_id])
        focal = 0.5 * self.observation_height * self.camera_zoom / np.tan(0.5 * fovy)
        return focal * 2 * self.scene.table.ball_radius / depth

    def close(self) -> None:
        self.scene.close()

    # --- ground truth for lerobot_mate.recording ---------------------------------------------------
    def ground_truth_points(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Image positions of the ball centre, the paddle face centre and 4 points on the paddle rim, per
        camera: ``{camera: (xy (6, 2) in [0, 1], visible (6,))}``; visible = inside the image and not hidden
        behind other geometry."""
        points = self.scene.ground_truth_points(
            self.camera_names, self.observation_width, self.observation_height
        )
        return {
            camera: self._to_observation_window(camera, xy, visible)
            for camera, (xy, visible) in points.items()
        }

    def project_to_observation(self, camera: str, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where world ``points`` ``(M, 3)`` appear in the ``camera`` observation (zoom included): xy ``(M, 2)``
        normalised by the image size, and whether each is in front of the camera and inside the image."""
        xy, inside = self.scene.project(camera, points, self.observation_width, self.observation_height)
        return self._to_observation_window(camera, xy, inside)

    def _to_observation_window(self, camera: str, xy: np.ndarray, visible: np.ndarray):
        if self.camera_zoom == 1.0:
            return xy, visible
        left, top = self._zoom_window(camera)
        origin = np.array([left / self.observation_width, top / self.observation_height])
        xy = xy * self.camera_zoom - origin  # in the window, still normalised by the observation size
        return xy, visible & np.all((xy >= 0) & (xy <= 1), axis=1)


class ExposeTask(gym.Wrapper, RecordConstructorArgs):
    """Outermost wrapper that exposes the env's ``task`` and ``task_description``.

    LeRobot's evaluation reads these with ``hasattr`` on the env returned by ``gym.make``; gymnasium 1.x
    wrappers do not forward attributes, so without this the policy would be given an empty task string.
    """

    def __init__(self, env: gym.Env):
        RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    @property
    def task(self) -> str:
        return self.env.unwrapped.task

    @property
    def task_description(self) -> str:
        return self.env.unwrapped.task_description


def make_pingpong_env(task: str = TASK, **env_kwargs) -> gym.Env:
    """``gym.make`` the registered env (time limit and task attributes included) with ``env_kwargs`` for
    :class:`PingPongEnv` (plus gym.make's ``max_episode_steps``); ``task`` must be :data:`TASK`, the only
    one, so this also fits :func:`lerobot_mate.recording.record_expert_datasets`' ``make_env(task)``."""
    if task != TASK:
        raise ValueError(f"task must be {TASK!r} (the ping-pong env has one task), got {task!r}")
    register_pingpong_env()
    return gym.make(GYM_ID, disable_env_checker=True, **env_kwargs)
