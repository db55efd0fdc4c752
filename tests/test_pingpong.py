"""Table-tennis env: ITTF physics, gymnasium/LeRobot API, serves, the scripted expert, bad input."""

import functools

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.envs.factory import make_env, make_env_pre_post_processors
from lerobot.envs.utils import preprocess_observation
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from lerobot.scripts.lerobot_eval import rollout
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from bench.pingpong_calibration import (
    drag_deceleration,
    drop_bounce_height,
    paddle_impact,
    simulate_ball,
    theoretical_drag_deceleration,
)
from lerobot_mate.envs.pingpong import GYM_ID, PingPongEnvConfig
from lerobot_mate.envs.pingpong.ball_flight import BallFlightModel
from lerobot_mate.envs.pingpong.expert import PingPongExpert, evaluate_expert
from lerobot_mate.envs.pingpong.pingpong import TASK, TASK_DESCRIPTION, PingPongEnv, make_pingpong_env
from lerobot_mate.recording import load_ground_truth, record_expert_datasets
from lerobot_mate.sim.scene import PingPongScene


@pytest.fixture(scope="module")
def scene():
    scene = PingPongScene()
    yield scene
    scene.close()


def test_drop_from_30_cm_bounces_to_23_cm(scene):
    # ITTF law 2.1.3: a ball dropped from 30 cm bounces about 23 cm.
    assert 0.21 <= drop_bounce_height(scene, 0.30) <= 0.25


def test_drag_deceleration_at_10_m_s_matches_cd_05(scene):
    theory = theoretical_drag_deceleration(scene, 10.0)
    assert 14.0 < theory < 14.5  # C_d 0.5, rho 1.225, 40 mm, 2.7 g
    assert abs(drag_deceleration(scene, 10.0) - theory) / theory < 0.15


def test_paddle_stops_a_20_m_s_ball(scene):
    penetration, rebound = paddle_impact(scene, 20.0)
    assert penetration < 0.04  # the collision cylinder is 4 cm thick
    assert 0.7 < rebound < 0.95  # bounced back like a racket (normal restitution ~0.83)


def test_flight_model_predicts_the_simulated_serve(scene):
    model = BallFlightModel.identify(scene)
    position, velocity = np.array([1.6, 0.1, 1.0]), np.array([-6.0, -0.3, 1.7])
    simulated, _ = simulate_ball(scene, position, velocity, 0.6)  # crosses the net and bounces at ~0.4 s
    flight = model.predict(position, velocity, np.zeros(3), 0.6)
    assert np.linalg.norm(flight.positions[-1, 0] - simulated[-1]) < 0.02
    assert flight.bounce_positions[0, 0] < 0 and flight.net_clearance[0] > 0


@pytest.fixture(scope="module")
def env():
    env = PingPongEnv(
        obs_type="pixels_agent_pos_environment_state",
        camera_names=("front", "side"),
        observation_width=48,
        observation_height=32,
        visualization_width=64,
        visualization_height=48,
    )
    yield env
    env.close()


def test_check_env_passes(env):
    check_env(env, skip_render_check=False)


def test_observation_and_render_shapes(env):
    observation, info = env.reset(seed=0)
    assert set(observation) == {"pixels", "agent_pos", "environment_state"}
    assert {name: image.shape for name, image in observation["pixels"].items()} == {
        "front": (32, 48, 3),
        "side": (32, 48, 3),
    }
    assert observation["agent_pos"].shape == (8,) and observation["environment_state"].shape == (7,)  # ball x y z vx vy vz valid
    assert env.render().shape == (48, 64, 3)
    assert info["is_success"] is False
    assert env.metadata["render_fps"] == 100


def test_same_seed_same_serve(env):
    first, _ = env.reset(seed=7)
    again, _ = env.reset(seed=7)
    other, _ = env.reset(seed=8)
    np.testing.assert_array_equal(first["environment_state"], again["environment_state"])
    np.testing.assert_array_equal(first["pixels"]["front"], again["pixels"]["front"])
    assert not np.allclose(first["environment_state"], other["environment_state"])


def test_serves_are_legal_in_the_simulator(scene):
    # The launcher's acceptance test uses the flight model; check its serves against MuJoCo itself.
    env = PingPongEnv(obs_type="environment_state_agent_pos")
    table = scene.table
    try:
        for seed in range(5):
            env.reset(seed=seed)
            position, velocity, spin = env.scene.ball_state()
            scene.reset(scene.limits.home_position, position, velocity, spin)
            scene.command(scene.limits.home_position, 1.0)
            crossed_net = False
            while True:
                ball_before = scene.ball_state()[0]
                events = scene.step(1)
                ball = scene.ball_state()[0]
                if ball_before[0] > 0 >= ball[0]:
                    assert ball[2] - table.ball_radius > table.net_top_height, f"seed {seed} hits the net"
                    crossed_net = True
                if events:
                    first = events[0]
                    assert first.surface == "table" and crossed_net, (seed, first)
                    assert -table.half_length < first.position[0] < 0, (seed, first.position)
                    break
    finally:
        env.close()


def test_registered_env_has_time_limit_and_task():
    env = gym.make(GYM_ID, obs_type="environment_state_agent_pos")
    try:
        assert env.spec.max_episode_steps == 250
        assert env.task_description == TASK_DESCRIPTION  # visible on the outermost wrapper, for lerobot-eval
    finally:
        env.close()


@pytest.fixture
def served_env():
    """A camera-less env right after a serve, and the robot's ready pose."""
    env = make_pingpong_env(obs_type="environment_state_agent_pos")
    env.reset(seed=0)
    yield env, env.unwrapped.limits.home_position
    env.close()


def test_bad_actions_raise_or_clip(served_env):
    env, home = served_env
    with pytest.raises(ValueError, match="action must have shape"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="non-finite.*joint3"):
        env.step(np.where(np.arange(8) == 4, np.nan, home))
    beyond = home.copy()
    beyond[1] = 5.0  # gantry_y is limited to +-0.8 m
    for _ in range(60):
        observation, *_ = env.step(beyond)
    assert 0.7 < observation["agent_pos"][1] < 0.82


def test_simulation_blow_up_ends_the_episode_as_a_failure(served_env):
    env, home = served_env
    env.step(home)
    data = env.unwrapped.scene.data
    data.qacc_warmstart[:] = 1e30  # garbage solver state: MuJoCo flags bad accelerations
    data.qvel[:] = 1e30
    _, reward, terminated, truncated, info = env.step(home)
    assert terminated and not truncated and reward == 0.0
    assert info["sim_unstable"] and not info["is_success"]
    _, _, terminated, _, info = env.step(home)  # stepping on without a reset keeps reporting the failure
    assert terminated and info["sim_unstable"]


def test_expert_returns_at_least_90_percent_of_30_serves():
    outcomes = evaluate_expert(n_serves=30, seed=1000)
    return_rate = np.mean([outcome.returned for outcome in outcomes])
    assert return_rate >= 0.9, [outcome for outcome in outcomes if not outcome.returned]
    assert all((outcome.outcome == "returned") == outcome.returned for outcome in outcomes)
    landed = np.array([outcome.landing_position for outcome in outcomes if outcome.returned])
    assert np.all(landed[:, 0] > 0)


class _ExpertPolicy(torch.nn.Module):
    """Plays the scripted expert in each sub-env of a LeRobot vector env (a real policy, to test eval)."""

    def __init__(self, vector_env):
        super().__init__()
        self.experts = [PingPongExpert(sub_env) for sub_env in vector_env.envs]
        self.seen_tasks = set()

    def reset(self):
        pass

    def select_action(self, batch):
        self.seen_tasks.update(batch["task"])
        actions = [expert(None) for expert in self.experts]
        return torch.from_numpy(np.stack(actions))


def test_lerobot_eval_rollout_counts_returns():
    config = PingPongEnvConfig(observation_width=32, observation_height=32)
    assert config.features_map == {
        "action": "action",
        "agent_pos": OBS_STATE,
        "pixels/front": f"{OBS_IMAGES}.front",
    }
    vector_env = make_env(config, n_envs=2)["pingpong"][0]
    try:
        observation, _ = vector_env.reset(seed=[0, 1])
        assert set(preprocess_observation(observation)) == {f"{OBS_IMAGES}.front", OBS_STATE}
        env_pre, env_post = make_env_pre_post_processors(config, None)
        identity = PolicyProcessorPipeline(steps=[])
        actions_identity = PolicyProcessorPipeline(
            steps=[], to_transition=policy_action_to_transition, to_output=transition_to_policy_action
        )
        policy = _ExpertPolicy(vector_env)
        data = rollout(vector_env, policy, env_pre, env_post, identity, actions_identity, seeds=[0, 1])
    finally:
        vector_env.close()
    assert policy.seen_tasks == {TASK_DESCRIPTION}
    # As lerobot-eval's pc_success: a success up to each env's first done (later steps are a new serve).
    first_done = torch.argmax(data["done"].to(int), dim=1)
    up_to_done = torch.arange(data["success"].shape[1])[None] <= first_done[:, None]
    returned = (data["success"] & up_to_done).any(dim=1).tolist()
    assert returned == [outcome.returned for outcome in evaluate_expert(n_serves=2, seed=0)]


def test_recorded_dataset_has_returns_and_ground_truth_tracks(tmp_path):
    make_env = functools.partial(make_pingpong_env, observation_width=32, observation_height=32)
    datasets = record_expert_datasets(
        make_env=make_env,
        make_expert=PingPongExpert,
        tasks=[TASK],
        root=tmp_path,
        name="pingpong",
        n_demos=1,
        n_videos=1,
        action_noise=0.003,
        fps=100,
        robot_type="z1_gantry",
    )
    demos = LeRobotDataset("local/pingpong_demos", root=tmp_path / "pingpong_demos", video_backend="pyav")
    assert demos.meta.total_episodes == 1 and demos.meta.fps == 100
    assert demos.meta.features[ACTION]["shape"] == (8,)
    assert demos[0]["task"] == TASK_DESCRIPTION
    assert ACTION not in datasets["videos"].meta.features
    tracks = load_ground_truth(tmp_path / "pingpong_demos", 0)
    xy, visible = tracks["front"]
    assert xy.shape == (demos.meta.total_frames, 6, 2) and visible.shape == (demos.meta.total_frames, 6)
    assert visible[:, 0].mean() > 0.5  # the ball is in view most of the time
