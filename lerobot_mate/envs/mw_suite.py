"""MetaWorld few-demo suite: a fast two-camera gymnasium env over ``metaworld==3.0.0`` and its LeRobot config.

The env wraps one MT50 task (``*-v3``) with the goal observable to the scripted experts, renders
with shadows, MSAA and reflections off (several times faster on a CPU's software renderer), seeds for real
(MetaWorld 3.0's ``SawyerXYZEnv.reset`` ignores its ``seed`` argument, "Ignored, use `seed()`
instead") and can report exact simulator point tracks for measuring trackers. The type name ``mwsuite``
avoids the substrings "metaworld" and "libero", on which LeRobot's ``make_env`` routes to its own envs.
"""

from __future__ import annotations

import atexit
import importlib.resources
import json
import warnings
import weakref
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import gymnasium as gym
import numpy as np
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

GYM_NAMESPACE = "gym_mwsuite"
# Our camera name -> (MetaWorld camera, whether its image must be rotated by 180 degrees).
# corner2 renders upside down and mirrored; LeRobot undoes it with np.flip(img, (0, 1)) too.
CAMERAS = {"corner": ("corner2", True), "gripper": ("gripperPOV", False)}
# A small, quick, mixed suite (a button, articulated objects, pushing, pick-and-place): with 0.1 action
# noise the experts solved 15 of 15 episodes in 57-112 steps.
FEW_DEMO_TASKS = ("button-press-v3", "door-open-v3", "drawer-open-v3", "push-v3", "pick-place-v3")


@cache
def _lerobot_metaworld_tables() -> dict[str, dict[str, str]]:
    """LeRobot's MetaWorld tables (task descriptions, expert class names), read without metaworld."""
    text = importlib.resources.files("lerobot.envs").joinpath("metaworld_config.json").read_text()
    return json.loads(text)


def mt50_tasks() -> list[str]:
    """The 50 MetaWorld MT50 task names (``assembly-v3``, ...)."""
    return list(_lerobot_metaworld_tables()["TASK_DESCRIPTIONS"])


def task_description(task: str) -> str:
    """The natural-language instruction LeRobot uses for a MetaWorld task."""
    return _lerobot_metaworld_tables()["TASK_DESCRIPTIONS"][task]


def _check_task(task: str) -> None:
    if task not in _lerobot_metaworld_tables()["TASK_DESCRIPTIONS"]:
        raise ValueError(
            f"Unknown MetaWorld task {task!r}: expected one of the MT50 '*-v3' names {mt50_tasks()}"
        )


def close_before_gl_teardown(resource: Any) -> None:
    """Call ``resource.close()`` at interpreter exit (if it still exists) while the GL library still works.

    An env that is never closed (an evaluation that failed mid-rollout) otherwise leaves its renderers to
    mujoco's ``__del__``, which runs after mujoco's own atexit ``eglTerminate`` and prints EGL tracebacks
    after the real error. Atexit handlers run last-in first-out, so call this once a GL context exists.
    """
    atexit.register(_close_if_alive, weakref.ref(resource))


def _close_if_alive(resource: weakref.ref) -> None:
    if (alive := resource()) is not None:
        alive.close()


class MWSuiteEnv(gym.Env):
    """One MetaWorld MT50 task (Sawyer arm), observed by two cameras and the hand state.

    ## Description
    The MetaWorld 3.0.0 task named by ``task`` with its goal observable to the scripted expert
    (``metaworld.policies``), as in MetaWorld's MT1 benchmark. Object and goal positions are
    re-drawn at every reset from the seeded generator, so equal seeds give equal episodes.

    ## Action Space
    ``Box(-1, 1, (4,), float32)``:

    | index | meaning                                          | min | max |
    |-------|--------------------------------------------------|-----|-----|
    | 0-2   | hand (mocap) displacement, x 1 cm per unit       | -1  | 1   |
    | 3     | gripper effort (-1 opens, 1 closes)              | -1  | 1   |

    ## Observation Space
    ``Dict(pixels=Dict({camera: Box(0, 255, (image_size, image_size, 3), uint8)}), agent_pos=Box(4,))``:

    | key                | meaning                                                      | unit |
    |--------------------|--------------------------------------------------------------|------|
    | ``pixels/corner``  | third-person view, MetaWorld's ``corner2`` turned upright    | RGB  |
    | ``pixels/gripper`` | view from the gripper (``gripperPOV``)                       | RGB  |
    | ``agent_pos[0:3]`` | hand position                                                | m    |
    | ``agent_pos[3]``   | finger opening, normalised to [0, 1]                         | -    |

    ## Rewards
    MetaWorld's v2 dense reward (0-10).

    ## Starting State
    MetaWorld's per-task random object and goal placement, drawn from the seeded generator.

    ## Episode End
    Terminated on success (``info["is_success"]``), truncated after ``episode_length`` steps.

    ## Ground-truth point tracks
    ``ground_truth_points()`` returns, for each camera, where a fixed set of ``n_ground_truth_points``
    3-D surface points on the moving (robot and object) geoms appear in the latest observation, and
    whether they are visible there (in the frame and not occluded, tested against a depth render).
    The points are drawn on the first call after each reset, from pixels of moving geoms seen by the
    cameras, so they lie exactly on rendered surfaces.

    ## Arguments
    - ``task``: MT50 task name, e.g. ``"door-open-v3"``.
    - ``image_size``: side of the square camera images in pixels.
    - ``cameras``: which of ``"corner"`` and ``"gripper"`` to render, in observation order.
    - ``episode_length``: steps before truncation (MetaWorld allows at most 500).
    - ``n_ground_truth_points``: size of the ground-truth point set drawn at each reset (0: none,
      ``ground_truth_points()`` returns ``{}`` and no depth is rendered).
    - ``occlusion_tolerance``: a point counts as visible while it is at most this fraction of its
      depth behind the rendered surface at its pixel (absorbs the half-pixel sampling offset).
    - ``render_mode``: only ``"rgb_array"``; ``render()`` returns the first camera's latest image.

    ## Version History
    - v0: initial version (MetaWorld 3.0.0, LeRobot 0.4.4).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(
        self,
        task: str = "door-open-v3",
        image_size: int = 128,
        cameras: tuple[str, ...] = ("corner", "gripper"),
        episode_length: int = 400,
        n_ground_truth_points: int = 256,
        occlusion_tolerance: float = 0.02,
        render_mode: str = "rgb_array",
    ):
        import metaworld  # deferred: importing lerobot_mate must stay cheap
        import mujoco

        _check_task(task)
        unknown = [cam for cam in cameras if cam not in CAMERAS]
        if unknown or not cameras:
            raise ValueError(f"cameras must be a non-empty subset of {list(CAMERAS)}, got {list(cameras)}")
        if not 1 <= episode_length <= 500:
            raise ValueError(
                f"episode_length must be in [1, 500] (MetaWorld's max_path_length), got {episode_length}"
            )
        if render_mode != "rgb_array":
            raise ValueError(f"render_mode must be 'rgb_array', got {render_mode!r}")
        self.task = task
        self.task_description = task_description(task)
        self.camera_names = tuple(cameras)
        self.image_size = image_size
        self.n_ground_truth_points = n_ground_truth_points
        self.occlusion_tolerance = occlusion_tolerance
        self.render_mode = render_mode
        # Read by LeRobot's eval loop; the env truncates itself so gym.make adds no TimeLimit wrapper
        # (wrappers would hide task_description from LeRobot's add_envs_task).
        self._max_episode_steps = episode_length

        self._mw = metaworld.ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{task}-goal-observable"]()
        # MetaWorld's reset(seed) is ignored; drawing the random vector from the env's own seeded
        # generator (re-seeded at every reset) is the documented workaround.
        self._mw._freeze_rand_vec = False
        self._mw.seeded_rand_vec = True
        model = self._mw.model
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._mw.dt)}  # 80 Hz control
        # Must be set before the render context exists: MuJoCo allocates the offscreen buffers with it.
        model.vis.quality.shadowsize = 0
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, image_size)
        model.vis.global_.offheight = max(model.vis.global_.offheight, image_size)
        self._renderer: mujoco.Renderer | None = None  # made at the first render: see renderer
        self._camera_ids = {cam: model.camera(CAMERAS[cam][0]).id for cam in self.camera_names}
        self._is_moving_geom = model.body_weldid[model.geom_bodyid] != 0

        state_space = self._mw.sawyer_observation_space
        self._agent_pos_low = state_space.low[:4].astype(np.float32)
        self._agent_pos_high = state_space.high[:4].astype(np.float32)
        image_space = gym.spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Dict({cam: image_space for cam in self.camera_names}),
                "agent_pos": gym.spaces.Box(self._agent_pos_low, self._agent_pos_high, dtype=np.float32),
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)

        self.metaworld_obs: np.ndarray | None = None  # the raw 39-D state the scripted experts read
        self._pixels: dict[str, np.ndarray] = {}
        self._steps = 0
        self._gt_rng = np.random.default_rng()
        self._gt_geoms: np.ndarray | None = None  # (M,) geom id of each ground-truth point
        self._gt_local: np.ndarray | None = None  # (M, 3) its position in that geom's frame

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(2**31 - 1))
        self._mw.seed(episode_seed)
        self._gt_rng = np.random.default_rng(episode_seed)
        self._gt_geoms = self._gt_local = None
        self.metaworld_obs, _ = self._mw.reset()
        # MetaWorld moves the goal's marker (a site) after its last forward pass, so without this the reset frame
        # draws the marker at a stale position, not this episode's goal; the frames after a step are right.
        import mujoco

        mujoco.mj_forward(self._mw.model, self._mw.data)
        self._steps = 0
        return self._observation(), {"is_success": False}

    def step(self, action: np.ndarray):
        action = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
        self.metaworld_obs, reward, _, _, mw_info = self._mw.step(action)
        self._steps += 1
        is_success = bool(mw_info["success"])
        truncated = self._steps >= self._max_episode_steps
        return self._observation(), float(reward), is_success, truncated, {"is_success": is_success}

    @property
    def tool_center(self) -> np.ndarray:
        """The gripper's tool centre (m), between its finger pads: the point MetaWorld's rewards measure the object
        from (the state's hand position is the hand body's, 4.5 cm above it)."""
        return np.asarray(self._mw.unwrapped.tcp_center, dtype=np.float64)

    @property
    def goal_range(self) -> tuple[np.ndarray, np.ndarray]:
        """The box (low, high; m) this task draws each episode's goal from, uniformly."""
        space = self._mw.goal_space
        return np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)

    def render(self) -> np.ndarray:
        if not self._pixels:
            raise RuntimeError("Call reset() before render().")
        return self._pixels[self.camera_names[0]].copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        self._mw.close()

    @property
    def renderer(self):
        """The env's ``mujoco.Renderer``, made at the first render, not in ``__init__``: gymnasium's
        ``AsyncVectorEnv`` builds (and closes) one env in the parent process before it forks the workers, and a
        worker forked from a process that had opened EGL hangs when it opens its own."""
        if self._renderer is None:
            import mujoco

            self._renderer = mujoco.Renderer(self._mw.model, height=self.image_size, width=self.image_size)
            # The reflective floor and walls draw the scene twice: about half of every render on a CPU's
            # software renderer, for 0.5% of the corner camera's pixels (none of the gripper camera's).
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            close_before_gl_teardown(self._renderer)
        return self._renderer

    def _observation(self) -> dict[str, Any]:
        self._pixels = {cam: self._render(cam) for cam in self.camera_names}
        agent_pos = np.clip(
            self.metaworld_obs[:4].astype(np.float32), self._agent_pos_low, self._agent_pos_high
        )
        return {"pixels": {cam: img.copy() for cam, img in self._pixels.items()}, "agent_pos": agent_pos}

    def _render(self, cam: str, mode: str = "rgb") -> np.ndarray:
        """Render one camera as MuJoCo draws it (not yet turned upright): rgb, depth (m) or segmentation."""
        renderer = self.renderer
        renderer.update_scene(self._mw.data, camera=self._camera_ids[cam])
        if mode == "depth":
            renderer.enable_depth_rendering()
        elif mode == "segmentation":
            renderer.enable_segmentation_rendering()
        try:
            image = renderer.render()
        finally:
            renderer.disable_depth_rendering()
            renderer.disable_segmentation_rendering()
        if mode == "rgb" and CAMERAS[cam][1]:
            image = np.ascontiguousarray(image[::-1, ::-1])
        return image

    # ground-truth point tracks

    def ground_truth_points(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per camera: ``(xy, visible)`` of the ground-truth points in the latest observation.

        ``xy`` is float32 ``(M, 2)`` in [0, 1] (x / width, y / height, of the upright image; clipped
        when a point is outside the frame), ``visible`` is bool ``(M,)``. Empty when the env was made
        with ``n_ground_truth_points=0``.
        """
        if self.n_ground_truth_points <= 0:
            return {}
        if self.metaworld_obs is None:
            raise RuntimeError("Call reset() before ground_truth_points().")
        if self._gt_geoms is None:
            self._sample_ground_truth_points()
        data = self._mw.data
        geom_pos = data.geom_xpos[self._gt_geoms]  # (M, 3)
        geom_mat = data.geom_xmat[self._gt_geoms].reshape(-1, 3, 3)  # (M, 3, 3)
        world = geom_pos + np.einsum("mij,mj->mi", geom_mat, self._gt_local)
        points = {}
        for cam in self.camera_names:
            pixel_xy, depth = self._project(cam, world)
            depth_image = self._render(cam, "depth")
            size = self.image_size
            inside = (depth > 0) & np.all((pixel_xy >= 0) & (pixel_xy < size), axis=1)
            cols, rows = np.clip(pixel_xy.astype(int), 0, size - 1).T
            surface_depth = depth_image[rows, cols]
            visible = inside & (depth <= surface_depth * (1.0 + self.occlusion_tolerance))
            xy = np.clip(pixel_xy / size, 0.0, 1.0)
            if CAMERAS[cam][1]:
                xy = 1.0 - xy
            points[cam] = (xy.astype(np.float32), visible)
        return points

    def _camera_pose(self, cam: str) -> tuple[np.ndarray, np.ndarray, float]:
        """Camera position, orientation (columns = camera axes in world) and focal length in pixels."""
        cam_id = self._camera_ids[cam]
        fovy = np.deg2rad(self._mw.model.cam_fovy[cam_id])
        focal = 0.5 * self.image_size / np.tan(0.5 * fovy)
        return self._mw.data.cam_xpos[cam_id], self._mw.data.cam_xmat[cam_id].reshape(3, 3), focal

    def _project(self, cam: str, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (M, 3) -> pixel coordinates (M, 2) in the rendered image and depth (M,) in m."""
        position, orientation, focal = self._camera_pose(cam)
        in_camera = (world - position) @ orientation  # MuJoCo cameras look along -z, y up
        depth = -in_camera[:, 2]
        safe_depth = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
        half = 0.5 * self.image_size
        pixel_x = half + focal * in_camera[:, 0] / safe_depth
        pixel_y = half - focal * in_camera[:, 1] / safe_depth
        return np.stack([pixel_x, pixel_y], axis=1), depth

    def _sample_ground_truth_points(self) -> None:
        """Draw the point set from pixels of moving geoms, splitting it evenly between the cameras."""
        import mujoco

        n_total = self.n_ground_truth_points
        quotas = [
            n_total // len(self.camera_names) + (i < n_total % len(self.camera_names))
            for i in range(len(self.camera_names))
        ]
        geoms, world_points, leftover = [], [], 0
        for cam, quota in zip(self.camera_names, quotas, strict=True):
            segmentation = self._render(cam, "segmentation")
            depth_image = self._render(cam, "depth")
            object_id, object_type = segmentation[..., 0], segmentation[..., 1]
            on_moving_geom = (object_type == int(mujoco.mjtObj.mjOBJ_GEOM)) & self._is_moving_geom[
                object_id.clip(0)
            ]
            rows, cols = np.nonzero(on_moving_geom)
            # A camera that sees too few moving pixels hands its remaining quota to the next one.
            n_take = min(quota + leftover, len(rows))
            leftover = quota + leftover - n_take
            chosen = self._gt_rng.choice(len(rows), size=n_take, replace=False)
            rows, cols = rows[chosen], cols[chosen]
            depth = depth_image[rows, cols]
            position, orientation, focal = self._camera_pose(cam)
            half = 0.5 * self.image_size
            in_camera = np.stack(
                [(cols + 0.5 - half) / focal * depth, -(rows + 0.5 - half) / focal * depth, -depth], axis=1
            )
            world_points.append(position + in_camera @ orientation.T)
            geoms.append(object_id[rows, cols])
        geoms, world = np.concatenate(geoms), np.concatenate(world_points)
        if len(geoms) == 0:
            raise RuntimeError(
                f"No moving geom is visible in cameras {self.camera_names} of task {self.task!r}."
            )
        if leftover:  # fewer moving pixels than points overall: repeat some points
            extra = self._gt_rng.choice(len(geoms), size=leftover, replace=True)
            geoms, world = np.concatenate([geoms, geoms[extra]]), np.concatenate([world, world[extra]])
        data = self._mw.data
        geom_mat = data.geom_xmat[geoms].reshape(-1, 3, 3)
        self._gt_geoms = geoms
        self._gt_local = np.einsum("mji,mj->mi", geom_mat, world - data.geom_xpos[geoms])


def make_mw_expert(env: gym.Env, goal: np.ndarray | None = None):
    """The MetaWorld scripted expert for ``env``'s task, as a function of the observation.

    The expert reads the simulator state (``env.unwrapped.metaworld_obs``), not the pixels. ``goal`` (x, y, z),
    where given, replaces the episode's goal in what it reads: an expert that cannot see the goal.
    """
    from metaworld import policies

    # The experts' proportional gains overshoot [-1, 1] routinely and MetaWorld warns each time; the env clips
    # every action to the action space anyway, so the warning only buries the recording's progress bar.
    warnings.filterwarnings("ignore", message=r"Constant\(s\) may be too high", module=r"metaworld\.policies")
    unwrapped = env.unwrapped
    expert = getattr(policies, _lerobot_metaworld_tables()["TASK_POLICY_MAPPING"][unwrapped.task])()

    def act(observation: dict[str, Any]) -> np.ndarray:
        state = unwrapped.metaworld_obs
        if goal is not None:
            state = np.concatenate([state[:36], goal])  # the 39-D state ends with the goal
        return expert.get_action(state).astype(np.float32)

    return act


def register_mw_suite_envs() -> None:
    """Register ``gym_mwsuite/<task>`` for every MT50 task (idempotent)."""
    for task in mt50_tasks():
        gym_id = f"{GYM_NAMESPACE}/{task}"
        if gym_id not in gym.registry:
            # No order enforcer, checker or TimeLimit: LeRobot must see the env's own attributes.
            gym.register(
                id=gym_id,
                entry_point=MWSuiteEnv,
                kwargs={"task": task},
                order_enforce=False,
                disable_env_checker=True,
            )


@EnvConfig.register_subclass("mwsuite")
@dataclass
class MWSuiteEnvConfig(EnvConfig):
    """LeRobot config for :class:`MWSuiteEnv` (``--env.type=mwsuite --env.task=door-open-v3``).

    Most likely changed: ``task``, ``image_size``. ``cameras`` must match the policy's image keys
    (``observation.images.<camera>``). Evaluates one task per run.
    """

    task: str | None = "door-open-v3"
    fps: int = 80
    episode_length: int = 400
    image_size: int = 128
    cameras: tuple[str, ...] = ("corner", "gripper")
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(4,)),
        }
    )
    features_map: dict[str, str] = field(default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE})

    def __post_init__(self):
        _check_task(self.task)
        for cam in self.cameras:
            self.features[f"pixels/{cam}"] = PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3)
            )
            self.features_map[f"pixels/{cam}"] = f"{OBS_IMAGES}.{cam}"

    @property
    def gym_kwargs(self) -> dict:
        # Evaluation needs no ground-truth points; skipping them saves the depth renders.
        return {
            "image_size": self.image_size,
            "cameras": tuple(self.cameras),
            "episode_length": self.episode_length,
            "n_ground_truth_points": 0,
        }
