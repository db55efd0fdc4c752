"""Z1-on-gantry robot: one source of limits, the sim round trip, clamping, the sdk backend's error."""

import importlib.util
import time

import mujoco
import numpy as np
import pytest
from lerobot.datasets.utils import build_dataset_frame, dataset_to_policy_features
from lerobot.envs.utils import env_to_policy_features
from lerobot.robots.utils import make_robot_from_config
from lerobot.utils.constants import OBS_STR

from lerobot_mate.envs.pingpong import PingPongEnvConfig
from lerobot_mate.envs.pingpong.pingpong import PingPongEnv
from lerobot_mate.robots import Z1GantryConfig
from lerobot_mate.robots.z1_gantry import SDK_MODULE, Z1Gantry, z1_gantry_dataset_features
from lerobot_mate.sim.scene import PingPongScene
from lerobot_mate.sim.z1_gantry_model import Z1GantryKinematics, robot_model, z1_gantry_limits

JOINT_KEYS = [f"{name}.pos" for name in z1_gantry_limits().joint_names]


def _robot(tmp_path, **overrides) -> Z1Gantry:
    config = Z1GantryConfig(calibration_dir=tmp_path, sim_camera_width=32, sim_camera_height=24, **overrides)
    return make_robot_from_config(config)


def test_limits_come_from_the_robot_mjcf_shared_with_the_scene():
    limits = z1_gantry_limits()
    assert limits.joint_names == (
        "gantry_x",
        "gantry_y",
        "joint1",
        "joint2",
        "joint3",
        "joint4",
        "joint5",
        "joint6",
    )
    # Z1 ranges, axes and speed limit as in Unitree's description (mujoco_menagerie unitree_z1).
    np.testing.assert_allclose(limits.lower[2:], [-2.61799, 0.0, -2.87979, -1.51844, -1.3439, -2.79253])
    np.testing.assert_allclose(limits.upper[2:], [2.61799, 2.96706, 0.0, 1.51844, 1.3439, 2.79253])
    np.testing.assert_allclose(limits.max_velocity[2:], 3.1415)
    np.testing.assert_allclose(limits.max_effort[2:], [30, 60, 30, 30, 30, 30])
    model = robot_model()
    axes = [tuple(model.joint(name).axis) for name in limits.joint_names[2:]]
    assert axes == [(0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 0)]
    scene = PingPongScene()
    env = PingPongEnv(obs_type="environment_state_agent_pos")
    try:
        for field in ("lower", "upper", "max_velocity", "max_effort", "home_position"):
            np.testing.assert_array_equal(getattr(scene.limits, field), getattr(limits, field))
        np.testing.assert_array_equal(env.action_space.high, limits.upper.astype(np.float32))
        # Same kinematics: the scene's paddle where the robot model's forward kinematics puts it.
        scene.reset(limits.home_position, (1, 0, 2), np.zeros(3), np.zeros(3))
        position, normal = Z1GantryKinematics().paddle_pose(limits.home_position)
        np.testing.assert_allclose(scene.paddle_pose()[0], position, atol=1e-9)
        np.testing.assert_allclose(scene.paddle_pose()[1], normal, atol=1e-9)
    finally:
        scene.close()
        env.close()


def test_inverse_kinematics_reaches_a_hitting_pose():
    kinematics = Z1GantryKinematics()
    target, normal = np.array([-1.55, 0.4, 1.0]), np.array([0.9, -0.1, 0.42])
    q, residual = kinematics.solve_ik(target, normal, kinematics.limits.home_position)
    position, reached_normal = kinematics.paddle_pose(q)
    assert residual < 1e-3
    np.testing.assert_allclose(position, target, atol=2e-3)
    assert reached_normal @ (normal / np.linalg.norm(normal)) > 0.999
    assert np.all(q >= kinematics.limits.lower) and np.all(q <= kinematics.limits.upper)


def test_sim_round_trip_moves_towards_the_target_and_clamps(tmp_path):
    robot = _robot(tmp_path, sim_realtime=False)
    assert isinstance(robot, Z1Gantry)
    robot.connect()
    try:
        observation = robot.get_observation()
        assert set(observation) == {*JOINT_KEYS, "front"}
        assert observation["front"].shape == (24, 32, 3) and observation["front"].dtype == np.uint8
        start = np.array([observation[key] for key in JOINT_KEYS])
        target = dict(zip(JOINT_KEYS, start, strict=True))
        target["joint1.pos"] += 0.4
        target["gantry_y.pos"] = 5.0  # far outside the +-0.8 m rail
        sent = robot.send_action(target)
        assert sent["gantry_y.pos"] == pytest.approx(0.8)
        assert sent["joint1.pos"] == pytest.approx(start[2] + 0.4)
        for _ in range(10):  # 11 commands = 0.11 s at 100 Hz
            robot.send_action(target)
        moved = robot.get_observation()["joint1.pos"] - start[2]
        # 0.4 rad at the 3.14 rad/s limit takes 0.13 s: partway there, and no faster than the limit allows.
        assert 0.2 < moved < 0.11 * 3.1415 + 0.01, moved
        for _ in range(60):
            robot.send_action(target)
        settled = robot.get_observation()
        assert settled["joint1.pos"] == pytest.approx(start[2] + 0.4, abs=0.01)
        assert 0.75 < settled["gantry_y.pos"] <= 0.82
    finally:
        robot.disconnect()
    assert not robot.is_connected


def test_sim_follows_the_wall_clock(tmp_path):
    robot = _robot(tmp_path, sim_cameras=[])
    robot.connect()
    try:
        observation = robot.get_observation()
        target = {key: observation[key] for key in JOINT_KEYS}
        target["gantry_x.pos"] = 0.2
        robot.send_action(target)
        time.sleep(0.4)
        assert robot.get_observation()["gantry_x.pos"] == pytest.approx(0.2, abs=0.02)
    finally:
        robot.disconnect()


def test_max_relative_target_caps_each_command(tmp_path):
    robot = _robot(tmp_path, sim_realtime=False, max_relative_target=0.05)
    robot.connect()
    try:
        observation = robot.get_observation()
        target = {key: observation[key] for key in JOINT_KEYS}
        target["joint4.pos"] += 1.0
        sent = robot.send_action(target)
        assert sent["joint4.pos"] == pytest.approx(observation["joint4.pos"] + 0.05, abs=1e-6)
    finally:
        robot.disconnect()


def test_bad_actions_name_the_problem(tmp_path):
    robot = _robot(tmp_path, sim_realtime=False)
    robot.connect()
    try:
        observation = robot.get_observation()
        target = {key: observation[key] for key in JOINT_KEYS}
        with pytest.raises(ValueError, match="missing \\['joint6.pos'\\]"):
            robot.send_action({key: value for key, value in target.items() if key != "joint6.pos"})
        with pytest.raises(ValueError, match="unknown \\['gripper.pos'\\]"):
            robot.send_action({**target, "gripper.pos": 0.0})
        with pytest.raises(ValueError, match="non-finite.*joint2"):
            robot.send_action({**target, "joint2.pos": float("nan")})
    finally:
        robot.disconnect()


def test_config_rejects_bad_values(tmp_path):
    with pytest.raises(ValueError, match="backend"):
        Z1GantryConfig(calibration_dir=tmp_path, backend="ros")
    with pytest.raises(ValueError, match="sim_cameras"):
        _robot(tmp_path, sim_cameras=["ceiling"]).connect()


@pytest.mark.skipif(
    importlib.util.find_spec(SDK_MODULE) is not None, reason="Unitree's binding is installed here"
)
def test_sdk_backend_names_the_missing_binding(tmp_path):
    robot = _robot(tmp_path, backend="sdk", gantry_driver="my_gantry:Driver")
    with pytest.raises(ImportError, match=SDK_MODULE):
        robot.connect()
    assert not robot.is_connected


def test_mujoco_scene_has_no_shadows_or_msaa():
    model = PingPongScene().model
    assert model.vis.quality.shadowsize == 0 and model.vis.quality.offsamples == 0
    assert model.opt.timestep <= 1e-3
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


@pytest.mark.parametrize("obs_type", ["pixels_agent_pos", "pixels_agent_pos_environment_state"])
def test_sim_robot_features_match_the_env_a_policy_is_trained_on(tmp_path, obs_type):
    """A policy made from the env's features finds the same keys and shapes in the robot's frames."""
    env_config = PingPongEnvConfig(obs_type=obs_type, observation_width=32, observation_height=24)
    env_features = env_to_policy_features(env_config)
    robot = _robot(tmp_path, sim_realtime=False, sim_environment_state="environment_state" in obs_type)
    dataset_features = z1_gantry_dataset_features(robot)
    robot_features = dataset_to_policy_features(dataset_features)
    assert {key: (ft.type, ft.shape) for key, ft in robot_features.items()} == {
        key: (ft.type, ft.shape) for key, ft in env_features.items()
    }
    robot.connect()
    try:
        frame = build_dataset_frame(dataset_features, robot.get_observation(), prefix=OBS_STR)
        for key, feature in dataset_features.items():
            if key.startswith(OBS_STR):
                assert frame[key].shape == tuple(feature["shape"]), key
    finally:
        robot.disconnect()


def test_sim_robot_measures_the_ball_like_the_env(tmp_path):
    exact = _robot(tmp_path, sim_realtime=False, sim_environment_state=True, sim_ball_tracker=False)
    tracked = _robot(
        tmp_path, sim_realtime=False, sim_environment_state=True, sim_tracker_noise_std=0.0,
        sim_tracker_latency_ms=20.0, sim_tracker_dropout=0.0,
    )  # fmt: skip
    for robot in (exact, tracked):
        robot.connect()
    try:
        names = [f"ball.{axis}" for axis in ("x", "y", "z", "vx", "vy", "vz", "valid")]
        history = {"exact": [], "tracked": []}
        for _ in range(6):
            for name, robot in (("exact", exact), ("tracked", tracked)):
                observation = robot.get_observation()
                history[name].append([observation[key] for key in names])
                robot.send_action({key: observation[key] for key in JOINT_KEYS})
        exact_states, tracked_states = np.array(history["exact"]), np.array(history["tracked"])
        assert np.all(exact_states[:, 6] == 1) and np.all(tracked_states[:, 6] == 1)
        # Same cell, same commands: without noise the tracker shows the exact position 20 ms = 2 steps late.
        np.testing.assert_allclose(tracked_states[2:, :3], exact_states[:-2, :3], atol=1e-12)
        np.testing.assert_allclose(tracked_states[:2, :3], exact_states[:1, :3].repeat(2, axis=0), atol=1e-12)
    finally:
        for robot in (exact, tracked):
            robot.disconnect()
    with pytest.raises(ValueError, match="sim_environment_state"):
        Z1GantryConfig(calibration_dir=tmp_path, backend="sdk", sim_environment_state=True)
