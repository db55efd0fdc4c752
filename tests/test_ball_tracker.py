"""What a table-tennis policy observes: the simulated ball tracker, the hitting-zone zoom, the miss
classes, and a train + eval run on that observation."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lerobot_mate.envs.pingpong.ball_tracker import BallTracker
from lerobot_mate.envs.pingpong.outcomes import ServeJudge
from lerobot_mate.envs.pingpong.pingpong import PingPongEnv
from lerobot_mate.recording import record_pingpong
from lerobot_mate.sim.scene import BallEvent, TableGeometry

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[1]
STATE = "pixels_agent_pos_environment_state"


def _flight(n_steps: int) -> np.ndarray:
    """A ball path (n_steps, 3) sampled at 100 Hz: 5 m/s towards the robot, falling."""
    t = np.arange(n_steps)[:, None] * 0.01
    return np.array([1.5, 0.2, 1.0]) + t * np.array([-5.0, 0.3, 1.0]) + 0.5 * t**2 * np.array([0, 0, -9.81])


def _measure(tracker: BallTracker, path: np.ndarray, seed: int = 0) -> np.ndarray:
    first = tracker.reset(np.random.default_rng(seed), path[0])
    return np.stack([first] + [tracker.measure(position) for position in path[1:]])


def test_tracker_noise_has_the_configured_std():
    path = _flight(4000)
    measured = _measure(BallTracker(noise_std=0.003, latency_steps=0, dropout=0.0, control_period=0.01), path)
    error = measured[:, :3] - path
    assert np.all(np.abs(error.mean(axis=0)) < 3e-4)
    np.testing.assert_allclose(error.std(axis=0), 0.003, rtol=0.08)
    assert np.all(measured[:, 6] == 1)


def test_tracker_latency_is_an_exact_lag_of_the_true_position():
    path = _flight(50)
    measured = _measure(BallTracker(noise_std=0.0, latency_steps=3, dropout=0.0, control_period=0.01), path)
    np.testing.assert_array_equal(measured[3:, :3], path[:-3])
    np.testing.assert_array_equal(measured[:3, :3], np.repeat(path[:1], 3, axis=0))  # still in the launcher
    # The velocity is the difference of consecutive measured positions over the period.
    np.testing.assert_allclose(measured[5:, 3:6], (path[2:-3] - path[1:-4]) / 0.01)


def test_tracker_dropouts_hold_the_last_measurement_and_are_flagged():
    path = _flight(5000)
    measured = _measure(BallTracker(noise_std=0.001, latency_steps=0, dropout=0.2, control_period=0.01), path)
    valid = measured[1:, 6] == 1
    assert 0.78 < valid.mean() < 0.82
    held = np.flatnonzero(~valid) + 1
    np.testing.assert_array_equal(measured[held, :6], measured[held - 1, :6])
    # After a gap, the velocity spans the time since the last valid measurement.
    gap_end = next(i for i in held + 1 if measured[i, 6] == 1 and measured[i - 1, 6] == 0)
    last_valid = max(i for i in range(gap_end) if measured[i, 6] == 1)
    expected = (measured[gap_end, :3] - measured[last_valid, :3]) / ((gap_end - last_valid) * 0.01)
    np.testing.assert_allclose(measured[gap_end, 3:6], expected)


def test_tracker_rejects_bad_settings():
    with pytest.raises(ValueError, match="noise_std"):
        BallTracker(noise_std=-1.0, latency_steps=0, dropout=0.0, control_period=0.01)
    with pytest.raises(ValueError, match="dropout"):
        BallTracker(noise_std=0.0, latency_steps=0, dropout=1.0, control_period=0.01)
    with pytest.raises(ValueError, match="tracker_latency_ms"):
        PingPongEnv(obs_type="environment_state_agent_pos", tracker_latency_ms=-5)


def _env_rollout(env: PingPongEnv, seed: int, n_steps: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """(environment_state, true ball position and velocity) per step, the robot holding its ready pose."""
    observation, _ = env.reset(seed=seed)
    states, truth = [observation["environment_state"]], [np.concatenate(env.scene.ball_state()[:2])]
    for _ in range(n_steps):
        observation, *_ = env.step(env.limits.home_position)
        states.append(observation["environment_state"])
        truth.append(np.concatenate(env.scene.ball_state()[:2]))
    return np.stack(states), np.stack(truth)


def test_env_measurements_are_seeded_by_the_episode_and_lag_by_the_latency():
    env = PingPongEnv(obs_type="environment_state_agent_pos", tracker_latency_ms=30.0, tracker_dropout=0.1)
    try:
        first, truth = _env_rollout(env, seed=3)
        again, _ = _env_rollout(env, seed=3)
        other, _ = _env_rollout(env, seed=4)
        np.testing.assert_array_equal(first, again)
        assert not np.allclose(first[:, :3], other[:, :3])
        valid = first[3:, 6] == 1
        error = first[3:, :3][valid] - truth[:-3, :3][valid]  # 30 ms = 3 control periods at 100 Hz
        assert np.abs(error).max() < 5 * 0.003
    finally:
        env.close()
    exact = PingPongEnv(obs_type="environment_state_agent_pos", ball_tracker=False)
    try:
        state, truth = _env_rollout(exact, seed=3, n_steps=5)
        np.testing.assert_array_equal(state[:, :6], truth)
        assert np.all(state[:, 6] == 1)
    finally:
        exact.close()


# --- miss classes ------------------------------------------------------------------------------------
TABLE = TableGeometry(
    surface_height=0.76, half_length=1.37, half_width=0.7625, net_top_height=0.9125, net_half_width=0.9,
    ball_radius=0.02,
)  # fmt: skip


def _event(surface: str, x: float, y: float = 0.0, z: float = 0.76) -> BallEvent:
    return BallEvent(surface, np.array([x, y, z]), 0.0)


SERVE_BOUNCE = _event("table", -0.6)
HIT = _event("paddle", -1.5, z=1.0)


@pytest.mark.parametrize(
    ("events", "outcome"),
    [
        ([SERVE_BOUNCE, HIT, _event("table", 0.8)], "returned"),
        ([SERVE_BOUNCE, HIT, _event("net", 0.0, z=0.85), _event("table", 0.1)], "returned"),  # net cord
        ([SERVE_BOUNCE, _event("floor", -2.2, z=0.0)], "no_contact"),
        ([SERVE_BOUNCE, _event("table", -1.2)], "no_contact"),  # second bounce on the robot's half
        ([SERVE_BOUNCE, HIT, _event("net", 0.0, z=0.85), _event("table", -0.05)], "net"),
        ([SERVE_BOUNCE, HIT, _event("table", -0.4)], "net"),
        ([SERVE_BOUNCE, HIT, _event("floor", -1.9, y=0.3, z=0.0)], "net"),  # hit down behind the robot
        ([SERVE_BOUNCE, HIT, _event("floor", 2.3, y=0.2, z=0.0)], "long"),
        ([SERVE_BOUNCE, HIT, _event("floor", 2.0, y=1.1, z=0.0)], "long"),  # past the end line counts first
        ([SERVE_BOUNCE, HIT, _event("floor", 0.9, y=-1.0, z=0.0)], "wide"),
        ([SERVE_BOUNCE, HIT, _event("floor", -1.0, y=1.0, z=0.0)], "wide"),
    ],
)
def test_serve_judge_classifies_scripted_serves(events, outcome):
    judge = ServeJudge(TABLE)
    judge.update(events)
    assert judge.done and judge.outcome == outcome
    assert judge.success == (outcome == "returned")
    judge.update([_event("table", 0.5), _event("floor", 3.0, z=0.0)])  # after the decision: ignored
    assert judge.outcome == outcome


def test_serve_judge_outcome_when_time_runs_out():
    judge = ServeJudge(TABLE)
    judge.update([SERVE_BOUNCE])
    assert not judge.done and judge.outcome_at_end(np.array([-1.6, 0.0, 1.0])) == "no_contact"
    judge.update([HIT])
    assert judge.outcome_at_end(np.array([2.5, 0.0, 1.5])) == "long"  # still flying over the end line
    assert judge.outcome_at_end(np.array([-1.3, 0.0, 2.0])) == "net"  # popped up, never crossed


def test_env_reports_the_outcome_at_episode_end():
    env = PingPongEnv(obs_type="environment_state_agent_pos")
    try:
        env.reset(seed=0)
        terminated, steps = False, 0
        while not terminated and steps < 250:
            _, _, terminated, _, info = env.step(env.limits.home_position)  # never swings
            steps += 1
        assert terminated and info["outcome"] == "no_contact" and not info["paddle_hit"]
    finally:
        env.close()


# --- camera zoom -------------------------------------------------------------------------------------
BALL_RGB = np.array([255, 140, 26])  # rgba 1 0.55 0.1 in the scene


def _ball_width_in_pixels(image: np.ndarray) -> int:
    mask = np.all(np.abs(image.astype(int) - BALL_RGB) < 60, axis=-1)
    columns = np.flatnonzero(mask.any(axis=0))
    return 0 if columns.size == 0 else int(columns[-1] - columns[0] + 1)


@pytest.mark.parametrize(("size", "zoom"), [(128, 1.0), (64, 2.0)])
def test_ball_spans_three_pixels_in_the_hitting_zone(size, zoom):
    env = PingPongEnv(obs_type=STATE, observation_width=size, observation_height=size, camera_zoom=zoom)
    try:
        env.reset(seed=0)
        ball = np.array([-1.45, 0.15, 1.05])  # in the hitting zone, clear of the paddle at the ready pose
        env.scene.reset(env.limits.home_position, ball, np.zeros(3), np.zeros(3))
        image = env._observation()["pixels"]["front"]
        predicted = env.ball_pixel_diameters("front", ball[None])[0]
        assert predicted >= 3
        assert abs(_ball_width_in_pixels(image) - predicted) <= 1.0
        (u, v), in_view = (array[0] for array in env.project_to_observation("front", ball[None]))
        assert in_view and _ball_width_in_pixels(image[int(v * size) - 1 : int(v * size) + 2]) > 0
        tracked, visible = env.ground_truth_points()["front"]
        np.testing.assert_allclose(tracked[0], (u, v))
        assert visible[0]
    finally:
        env.close()


# --- train and evaluate on the tracker observation --------------------------------------------------
def test_lerobot_train_and_eval_on_the_tracker_observation(tmp_path):
    datasets = record_pingpong(tmp_path, "pp", n_demos=1, n_videos=0, image_size=32, obs_type=STATE)
    demos = datasets["demos"]
    assert demos.meta.features["observation.environment_state"]["shape"] == (7,)
    assert demos[0]["observation.environment_state"][6] == 1
    run = tmp_path / "run"
    env_flags = [
        "--env.type=pingpong", f"--env.obs_type={STATE}", "--env.observation_width=32",
        "--env.observation_height=32", "--env.episode_length=10",
    ]  # fmt: skip
    train = subprocess.run(
        [
            str(BIN / "lerobot-train"), "--policy.type=mate", "--policy.use_tracks=false", "--policy.device=cpu",
            "--policy.push_to_hub=false", "--policy.image_size=32", "--policy.patch_size=8",
            "--policy.n_obs_steps=2", "--policy.n_image_steps=1", "--policy.stem_channels=16",
            "--policy.use_robot_state=false", "--policy.chunk_size=4",
            "--policy.n_action_steps=2", "--dataset.repo_id=local/pp_demos", f"--dataset.root={demos.root}",
            f"--output_dir={run}", "--steps=2", "--batch_size=2", "--num_workers=0", "--save_freq=2",
            "--wandb.enable=false",
        ],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert train.returncode == 0, train.stderr[-3000:]
    checkpoint = run / "checkpoints" / "last" / "pretrained_model"
    evaluation = subprocess.run(
        [
            str(BIN / "lerobot-eval"), f"--policy.path={checkpoint}", f"--output_dir={tmp_path / 'eval'}",
            "--eval.n_episodes=1", "--eval.batch_size=1", *env_flags,
            # how the chunks are executed is chosen at evaluation time, on the trained checkpoint
            "--policy.n_action_steps=1", "--policy.temporal_ensemble_coeff=0.01",
        ],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert evaluation.returncode == 0, evaluation.stderr[-3000:]
    assert "'temporal_ensemble_coeff': 0.01" in evaluation.stdout + evaluation.stderr  # the config lerobot-eval logs
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["pc_success"] == 0.0  # 10 steps end before the serve arrives
    saved = json.loads((checkpoint / "config.json").read_text())
    assert "observation.state" not in saved["input_features"]
    assert "observation.environment_state" in saved["input_features"]
    assert (saved["n_image_steps"], saved["stem_channels"]) == (1, 16)  # the table-tennis recipe's layout
    # the benchmark's evaluation keeps each episode's miss class
    episodes = tmp_path / "episodes"
    evaluation = subprocess.run(
        [
            sys.executable, str(REPO / "bench" / "eval_episodes.py"), f"--policy.path={checkpoint}",
            f"--output_dir={episodes}", "--eval.n_episodes=2", "--eval.batch_size=2", "--seed=5", *env_flags,
        ],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert evaluation.returncode == 0, evaluation.stderr[-3000:]
    assert json.loads((episodes / "episode_outcomes.json").read_text()) == ["no_contact", "no_contact"]
    # the same episodes with each env in its own process (LeRobot 0.4.4's rollout alone needs a SyncVectorEnv)
    async_episodes = tmp_path / "async_episodes"
    evaluation = subprocess.run(
        [
            sys.executable, str(REPO / "bench" / "eval_episodes.py"), f"--policy.path={checkpoint}",
            f"--output_dir={async_episodes}", "--eval.n_episodes=2", "--eval.batch_size=2", "--seed=5",
            "--eval.use_async_envs=true", *env_flags,
        ],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert evaluation.returncode == 0, evaluation.stderr[-3000:]
    for name in ("episode_outcomes.json", "episode_steps.json"):
        assert (async_episodes / name).read_text() == (episodes / name).read_text()
    sync_info, async_info = (json.loads((out / "eval_info.json").read_text())["per_task"][0]["metrics"]
                             for out in (episodes, async_episodes))  # fmt: skip
    assert async_info["sum_rewards"] == sync_info["sum_rewards"]
