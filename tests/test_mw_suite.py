"""The MetaWorld few-demo env: gymnasium API, real seeding, experts, ground-truth points, LeRobot config."""

import json
import os
import signal
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lerobot_mate  # noqa: F401  (registers the env config and gym ids)
from lerobot_mate.envs.mw_suite import GYM_NAMESPACE, MWSuiteEnv, MWSuiteEnvConfig, make_mw_expert

IMAGE_SIZE = 64


@pytest.fixture(scope="module")
def env():
    env = gym.make(f"{GYM_NAMESPACE}/button-press-v3", image_size=IMAGE_SIZE, n_ground_truth_points=32)
    yield env
    env.close()


def test_check_env_passes(env):
    check_env(env, skip_render_check=False)


def test_same_seed_gives_same_first_observation(env):
    first, _ = env.reset(seed=7)
    again, _ = env.reset(seed=7)
    other, _ = env.reset(seed=8)
    for cam in env.camera_names:
        assert first["pixels"][cam].shape == (IMAGE_SIZE, IMAGE_SIZE, 3)
        np.testing.assert_array_equal(first["pixels"][cam], again["pixels"][cam])
    np.testing.assert_array_equal(first["agent_pos"], again["agent_pos"])
    # Another seed moves the objects, so the corner view differs.
    assert not np.array_equal(first["pixels"]["corner"], other["pixels"]["corner"])


def test_expert_succeeds(env):
    expert = make_mw_expert(env)
    observation, _ = env.reset(seed=0)
    for _ in range(env._max_episode_steps):
        observation, _, terminated, truncated, info = env.step(expert(observation))
        if terminated or truncated:
            break
    assert info["is_success"] and terminated


def test_ground_truth_points_follow_the_arm(env):
    observation, _ = env.reset(seed=1)
    before = env.ground_truth_points()
    expert = make_mw_expert(env)
    for _ in range(10):
        observation, *_ = env.step(expert(observation))
    after = env.ground_truth_points()
    for cam in env.camera_names:
        xy, visible = before[cam]
        assert xy.shape == (32, 2) and xy.dtype == np.float32 and visible.shape == (32,)
        assert xy.min() >= 0.0 and xy.max() <= 1.0
    # The points were drawn from pixels the cameras see, so most are visible at once.
    assert before["corner"][1].mean() > 0.5
    moved = np.linalg.norm(after["corner"][0] - before["corner"][0], axis=1)
    assert moved.max() > 1.0 / IMAGE_SIZE  # the arm moved, and its points with it


def test_gym_make_exposes_task_and_time_limit():
    env = gym.make(f"{GYM_NAMESPACE}/door-open-v3", image_size=IMAGE_SIZE, n_ground_truth_points=0)
    # No wrappers, so LeRobot's add_envs_task and eval loop see the env's attributes.
    assert isinstance(env, MWSuiteEnv)
    assert env.task == "door-open-v3" and env.task_description
    assert env.get_wrapper_attr("_max_episode_steps") == 400
    assert env.metadata["render_fps"] == 80
    env.reset(seed=0)
    assert env.render().shape == (IMAGE_SIZE, IMAGE_SIZE, 3)
    env.close()


def test_lerobot_env_config_builds_the_env():
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env

    config = MWSuiteEnvConfig(task="reach-v3", image_size=IMAGE_SIZE)
    assert EnvConfig.get_choice_class("mwsuite") is MWSuiteEnvConfig
    assert "metaworld" not in config.type and "libero" not in config.type
    assert config.features_map["pixels/corner"] == "observation.images.corner"
    assert config.features["pixels/gripper"].shape == (IMAGE_SIZE, IMAGE_SIZE, 3)
    envs = make_env(config, n_envs=1)
    vec_env = envs["mwsuite"][0]
    observation, _ = vec_env.reset(seed=0)
    assert observation["pixels"]["corner"].shape == (1, IMAGE_SIZE, IMAGE_SIZE, 3)
    assert vec_env.call("task_description") == ("Reach a goal position",)
    vec_env.close()


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="push-v2"):
        MWSuiteEnv("push-v2")
    with pytest.raises(ValueError, match="cameras"):
        MWSuiteEnv("push-v3", cameras=("top",))


def test_a_vector_env_seeded_as_lerobot_eval_does_meets_the_single_env_placements():
    """The paired protocol's premise: episode i of ``lerobot-eval --seed s`` (any ``--eval.batch_size``) starts
    where a lone env reset with seed s + i starts, which is where the expert row is measured."""
    from lerobot.envs.factory import make_env

    config = MWSuiteEnvConfig(task="button-press-v3", image_size=16, episode_length=10)
    vector = make_env(config, n_envs=3)["mwsuite"][0]
    try:
        vector.reset(seed=[1000, 1001, 1002])  # lerobot_eval.eval_policy: seeds start + b * n_envs + i
        batched = [np.asarray(state) for state in vector.call("metaworld_obs")]
    finally:
        vector.close()
    lone = MWSuiteEnv(task="button-press-v3", image_size=16, episode_length=10, n_ground_truth_points=0)
    try:
        for i, state in enumerate(batched):
            lone.reset(seed=1000 + i)
            np.testing.assert_array_equal(lone.metaworld_obs, state)
    finally:
        lone.close()
    assert not np.array_equal(batched[0], batched[1])


ASYNC_RESET = """
import json, numpy as np
import lerobot_mate
from lerobot.envs.factory import make_env
from lerobot_mate.envs.mw_suite import MWSuiteEnvConfig
vector = make_env(MWSuiteEnvConfig(task="button-press-v3", image_size=16, episode_length=10), n_envs=2,
                  use_async_envs=True)["mwsuite"][0]
observation, _ = vector.reset(seed=[1000, 1001])
vector.step(np.zeros((2, 4), np.float32))
print(json.dumps([np.asarray(state).tolist() for state in vector.call("metaworld_obs")]))
vector.close()
"""


def test_async_vector_env_as_lerobot_eval_makes_it_does_not_hang(tmp_path):
    """``lerobot-eval --eval.use_async_envs=true``: gymnasium builds one env in the parent before forking the
    workers; the workers must still render (a fresh process, as lerobot-eval is, run with a time limit)."""
    process = subprocess.Popen([sys.executable, "-c", ASYNC_RESET], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env={**os.environ, "MUJOCO_GL": "egl"}, start_new_session=True)  # fmt: skip
    try:
        stdout, stderr = process.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)  # the workers too: they hold the pipes open
        pytest.fail("the async vector env hung (its workers never answered)")
    assert process.returncode == 0, stderr[-2000:]
    after_one_step = [np.asarray(state) for state in json.loads(stdout.strip().splitlines()[-1])]
    lone = MWSuiteEnv(task="button-press-v3", image_size=16, episode_length=10, n_ground_truth_points=0)
    try:
        for i, state in enumerate(after_one_step):
            lone.reset(seed=1000 + i)
            lone.step(np.zeros(4, np.float32))
            np.testing.assert_allclose(lone.metaworld_obs, state, rtol=1e-6, atol=1e-6)
    finally:
        lone.close()


def test_expert_row_records_success_and_steps_per_seed():
    from bench.expert import evaluate_mw_expert

    result = evaluate_mw_expert("button-press-v3", [1000, 1001], episode_length=150)
    assert result["seeds"] == [1000, 1001] and result["success"] == [1, 1]
    assert all(1 <= steps <= 150 for steps in result["steps_to_success"])
    short = evaluate_mw_expert("button-press-v3", [1000], episode_length=min(result["steps_to_success"]) - 1)
    assert short["success"] == [0] and short["steps_to_success"] == [None]


def test_a_goal_blind_expert_pushes_the_puck_to_the_middle_of_the_goal_range_whatever_the_goal():
    from bench.expert import evaluate_mw_expert

    env = MWSuiteEnv(task="push-v3", image_size=16, cameras=("corner",), n_ground_truth_points=0)
    middle = sum(env.goal_range) / 2
    act = make_mw_expert(env, goal=middle)
    try:
        observation, _ = env.reset(seed=1000)
        goal = env.metaworld_obs[36:39].copy()
        low, high = env.goal_range
        assert np.all(low <= goal) and np.all(goal <= high)
        assert np.linalg.norm(goal[:2] - middle[:2]) > 0.05  # this seed's goal lies outside push's 5 cm of the middle
        for _ in range(150):
            observation, _, _, _, info = env.step(act(observation))
        assert np.linalg.norm(env.metaworld_obs[4:6] - middle[:2]) < 0.05 and not info["is_success"]
    finally:
        env.close()
    blind = evaluate_mw_expert("push-v3", [1000], episode_length=150, goal_blind=True)
    assert blind["success"] == [0] and evaluate_mw_expert("push-v3", [1000], episode_length=150)["success"] == [1]


@pytest.mark.parametrize("task", ["push-v3", "pick-place-v3"])
def test_the_reset_frame_draws_the_goal_where_the_episode_puts_it(task):
    """The goal marker is the only sign of push's and pick-place's goal in the images: the first frame of an
    episode must show this episode's goal, not a stale position."""
    import mujoco

    env = MWSuiteEnv(task=task, image_size=16, cameras=("corner",), n_ground_truth_points=0)
    try:
        goal = mujoco.mj_name2id(env._mw.model, mujoco.mjtObj.mjOBJ_SITE, "goal")
        for seed in (1000, 1001):
            env.reset(seed=seed)
            np.testing.assert_allclose(env._mw.data.site_xpos[goal], env.metaworld_obs[-3:], atol=1e-6)
    finally:
        env.close()
