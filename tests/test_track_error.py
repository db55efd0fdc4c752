"""Stage 1's direct metric: a trajectory model's track error on held-out videos against ground truth."""

import json
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from test_mate_track import TINY_FLAGS, features, tiny_config

from bench.synthetic import make_synthetic_track_dataset
from bench.track_error import track_error_table
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy
from lerobot_mate.recording import ground_truth_path
from lerobot_mate.tracks.annotate import load_episode_tracks
from lerobot_mate.tracks.evaluate import (
    MOVING_MIN_PX,
    TrackErrorTally,
    evaluate_track_model,
    query_windows,
    window_errors,
)

REPO = Path(__file__).resolve().parents[1]
SIZE, HORIZON, POOL = 32, 16, 48


def test_window_errors_score_visible_steps_inside_the_episode_in_pixels():
    # 6 frames of 3 points on a 20 x 10 (width x height) video; point 2 is hidden at frames 2 and 3.
    xy = np.zeros((6, 3, 2), np.float32)
    visible = np.ones((6, 3), bool)
    visible[2:4, 2] = False
    predicted = np.zeros((4, 2, 2), np.float32)  # T = 4 steps of the queried points 0 and 2
    predicted[:, :, 0] = 3 / 20  # 3 px right
    predicted[:, :, 1] = 4 / 10  # 4 px down: 5 px off
    predicted[1, 1] = [0.9, 0.9]  # far off, but at a step where point 2 is hidden
    steps, error, truth_visible = window_errors(predicted, xy, visible, 1, np.array([0, 2]), (10, 20))
    np.testing.assert_array_equal(steps, [1, 2, 3])  # step 0 is the query; 4 steps fit in frames 1..5
    assert not truth_visible[0, 1] and not truth_visible[1, 1] and truth_visible[2, 1]
    np.testing.assert_allclose(error[truth_visible], 5.0, rtol=1e-6)
    # A window at the episode's last frames scores only the steps it has.
    assert window_errors(predicted, xy, visible, 4, np.array([0]), (10, 20))[0].tolist() == [1]

    tally = TrackErrorTally()
    tally.add(steps, error, np.zeros_like(error), truth_visible)
    tally.add(np.array([1]), np.array([[1.0, 2.0]]), np.array([[1.0, 1.0]]), np.array([[True, True]]), episode=1)
    summary = tally.summary()
    # errors 5, 5, 5, 5 (point 2 at step 3 only), 1, 2 -> median 5, mean 23 / 6; zero motion 0, 0, 0, 0, 1, 1;
    # step 1 holds 5, 1, 2
    assert summary["n_errors"] == 6 and summary["n_windows"] == 2
    assert summary["median_px"] == pytest.approx(5.0) and summary["mean_px"] == pytest.approx(23 / 6)
    assert summary["p90_px"] == pytest.approx(5.0) and summary["zero_motion_mean_px"] == pytest.approx(1 / 3)
    assert summary["per_step_median_px"] == {1: pytest.approx(2.0), 2: pytest.approx(5.0), 3: pytest.approx(5.0)}
    assert summary["per_episode_mean_px"] == {0: pytest.approx(5.0), 1: pytest.approx(1.5)}  # per video, paired unit


def test_moving_points_are_scored_apart_from_the_static_ones():
    """Zero motion's error is the true displacement: point-steps over MOVING_MIN_PX from the query form the
    moving subset, where a model that learned no motion cannot be exact."""
    tally = TrackErrorTally()
    moved = MOVING_MIN_PX + 1.0
    # video 0: a static point predicted exactly, a moving one predicted 1 px off; video 1: one moving, 3 px off
    tally.add(np.array([1]), np.array([[0.0, 1.0]]), np.array([[0.0, moved]]), np.array([[True, True]]))
    tally.add(np.array([1, 2]), np.array([[3.0], [9.0]]), np.array([[moved], [moved]]), np.array([[True], [False]]),
              episode=1)  # fmt: skip
    summary = tally.summary()
    assert summary["moving_min_px"] == MOVING_MIN_PX and summary["moving_fraction"] == pytest.approx(2 / 3)
    assert summary["moving_mean_px"] == pytest.approx(2.0) and summary["moving_zero_motion_mean_px"] == moved
    assert summary["per_episode_moving_mean_px"] == {0: pytest.approx(1.0), 1: pytest.approx(3.0)}
    assert summary["mean_px"] == pytest.approx(4 / 3)  # the overall mean keeps the static point
    static = TrackErrorTally()
    static.add(np.array([1]), np.array([[0.5]]), np.array([[0.5]]), np.array([[True]]))
    assert static.summary()["per_episode_moving_mean_px"] == {} and np.isnan(static.summary()["moving_mean_px"])


def test_grid_spread_compares_frames_of_one_video_and_never_two_cameras():
    """A guided policy can only read what changes with the frame: the distance between the grid's tracks from
    two frames of a video, not between videos (task and scene differ) or cameras."""
    front, side = TrackErrorTally(), TrackErrorTally()
    for offset in (0.0, 2.0):  # video 0: two frames whose grid tracks lie 2 px apart
        front.add_grid(np.full((3, 4, 2), [offset, 0.0]), episode=0)
    front.add_grid(np.full((3, 4, 2), [0.0, 9.0]), episode=1)  # another video, alone: pairs with nothing
    side.add_grid(np.full((3, 4, 2), [30.0, 0.0]), episode=0)
    side.add_grid(np.full((3, 4, 2), [30.0, 0.0]), episode=0)
    assert front.grid_spread()["grid_frame_spread_px"] == pytest.approx(2.0)
    assert front.grid_spread()["grid_motion_px"] == pytest.approx((0 + 2 + 9) / 3)
    both = front.merged(side).summary()
    assert both["grid_frame_spread_px"] == pytest.approx(1.0)  # 2 px on the front video, 0 on the side one
    assert np.isnan(TrackErrorTally().grid_spread()["grid_frame_spread_px"])


def test_query_windows_pick_points_visible_at_the_start():
    visible = np.array([[1, 1, 0], [0, 0, 0], [0, 1, 1], [1, 0, 0]], bool)
    windows = query_windows(visible, 2, 1, np.random.default_rng(0))
    assert [start for start, _ in windows] == [0, 2]
    assert all(len(ids) == 1 and visible[start, ids[0]] for start, ids in windows)


def heldout_videos(root: Path, seed: int = 1, static_only: bool = False) -> Path:
    """A synthetic held-out set with a ground-truth sidecar made from its exact tracks; ``static_only``
    keeps the background points only (the moving squares' points are dropped from the truth)."""
    make_synthetic_track_dataset(root, num_episodes=2, episode_length=12, image_size=SIZE, pool_size=POOL,
                                 horizon=HORIZON, seed=seed)  # fmt: skip
    dataset = LeRobotDataset("local/heldout", root=root)
    for episode in range(dataset.meta.total_episodes):
        tracks, vis = load_episode_tracks(dataset, episode, "front")  # (N, T, P, 2): frame t's window
        xy, visible = tracks[:, 0], vis[:, 0] > 0
        if static_only:
            xy, visible = xy[:, POOL // 2 :], visible[:, POOL // 2 :]
        path = ground_truth_path(root, episode)
        path.parent.mkdir(exist_ok=True)
        np.savez(path, **{"front.xy": xy, "front.visible": visible})
    return root


def offset_model(dx_px: float, dy_px: float) -> MATETrackPolicy:
    """A real tiny trajectory model whose track head predicts every point moving by a constant (dx, dy)
    pixels at every step: weights zeroed, the offset in the bias."""
    policy = MATETrackPolicy(tiny_config(input_features=features(size=SIZE, horizon=HORIZON, pool=POOL)))
    head = policy.model.track_head  # (p c) outputs: x, y per step of a track token
    with torch.no_grad():
        head.weight.zero_()
        head.bias.copy_(torch.tensor([dx_px / SIZE, dy_px / SIZE]).repeat(head.out_features // 2))
    return policy


def test_a_model_predicting_the_truth_scores_zero_and_an_offset_one_its_offset(tmp_path):
    root = heldout_videos(tmp_path / "heldout", static_only=True)  # the truth: points that do not move
    exact = evaluate_track_model(offset_model(0.0, 0.0), "local/heldout", root)
    assert exact["front"]["image_size"] == [SIZE, SIZE]
    assert exact["all"]["n_errors"] > 0 and exact["all"]["p90_px"] < 1e-4
    shifted = evaluate_track_model(offset_model(3.0, 4.0), "local/heldout", root)["all"]
    assert shifted["median_px"] == pytest.approx(5.0, abs=1e-3) and shifted["p90_px"] == pytest.approx(5.0, abs=1e-3)
    # 12-frame episodes: a window has at most 11 steps ahead inside its episode
    assert set(shifted["per_step_median_px"]) == set(range(1, 12)) and shifted["zero_motion_p90_px"] < 1e-4
    # The policy's query grid moves by the same 5 px from every frame: motion, but nothing frame-specific to read.
    assert shifted["grid_motion_px"] == pytest.approx(5.0, abs=1e-3)
    assert shifted["grid_frame_spread_px"] == pytest.approx(0.0, abs=1e-3)
    with pytest.raises(ValueError, match="cameras.*no video for"):
        other = MATETrackPolicy(tiny_config(input_features=features(cameras=("side",), size=SIZE, pool=POOL)))
        evaluate_track_model(other, "local/heldout", root)


def test_script_scores_a_trained_model_on_heldout_videos_end_to_end(tmp_path):
    train = tmp_path / "train"
    make_synthetic_track_dataset(train, num_episodes=2, episode_length=12, image_size=SIZE, pool_size=POOL, seed=0)
    run = subprocess.run(
        [str(Path(sys.executable).with_name("lerobot-train")), "--policy.type=mate_track", "--policy.device=cpu",
         "--policy.push_to_hub=false", "--dataset.repo_id=local/train", f"--dataset.root={train}",
         f"--output_dir={tmp_path / 'run'}", "--batch_size=4", "--num_workers=0", "--steps=2", "--save_freq=2",
         "--wandb.enable=false", f"--config_path={REPO / 'configs/policy/mate.json'}", *TINY_FLAGS],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    checkpoint = tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"
    heldout = heldout_videos(tmp_path / "heldout")
    output, plot = tmp_path / "out" / "track_error.json", tmp_path / "out" / "tracks.png"
    script = [sys.executable, str(REPO / "scripts" / "eval_track_model.py"), f"--policy.path={checkpoint}",
              f"--dataset.root={heldout}", f"--output={output}", f"--plot={plot}", f"--max_points={POOL}"]  # fmt: skip
    done = subprocess.run(script, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "zero_motion" not in done.stdout and "0-motion med" in done.stdout and "front" in done.stdout

    results = json.loads(output.read_text())
    row = results["accuracy"]["all"]
    assert results["horizon"] == HORIZON and results["max_points_per_window"] == POOL
    # Every pool point is visible and queried, so the zero-motion reference is exactly the truth's own motion.
    truth = [np.load(ground_truth_path(heldout, e))["front.xy"] for e in range(2)]
    motion = [np.linalg.norm((xy[t + s] - xy[t]) * SIZE, axis=-1) for xy in truth
              for t in range(0, len(xy), 4) for s in range(1, min(HORIZON, len(xy) - t))]  # fmt: skip
    assert row["n_errors"] == sum(map(len, motion)) == POOL * sum(len(m) // POOL for m in motion)
    assert row["zero_motion_median_px"] == pytest.approx(float(np.median(np.concatenate(motion))), rel=1e-4)
    moving = np.concatenate(motion)[np.concatenate(motion) > MOVING_MIN_PX]  # the squares' points
    assert len(moving) and row["moving_fraction"] == pytest.approx(len(moving) / row["n_errors"])
    assert row["moving_zero_motion_mean_px"] == pytest.approx(float(moving.mean()), rel=1e-4)
    assert np.isfinite(row["median_px"]) and row["p90_px"] >= row["median_px"] >= 0
    picture = iio.imread(plot)
    assert picture.shape == (2 * 4 * SIZE, 4 * 4 * SIZE, 3) and picture.std() > 0  # 2 rows x 4 windows, x4 scale

    stage2 = subprocess.run([*script[:2], f"--policy.path={tmp_path}", *script[3:]], capture_output=True, text=True)
    assert stage2.returncode != 0 and "config.json does not exist" in stage2.stderr


def test_report_gives_each_trajectory_model_a_row_and_a_shared_one_a_single_row():
    """Seeds with their own trajectory model get a row each; older cells whose seeds shared seed 0's model
    (the same track-error file) get that model's row once."""

    def cell(preset: str, seed: int, file: str, median: float) -> dict:
        error = {"median_px": median, "p90_px": 2 * median, "zero_motion_median_px": 1.0, "zero_motion_p90_px": 3.0,
                 "n_errors": 10}  # fmt: skip
        return {"track_preset": preset, "seed": seed, "track_error": {"all": error, "corner": error, "file": file}}

    cells = [cell("mate", 1, "mate_seed1/track_error.json", 1.5), cell("mate", 0, "mate/track_error.json", 1.25),
             cell("baseline", 0, "baseline/track_error.json", 1.0), cell("baseline", 1, "baseline/track_error.json", 1.0),
             {"track_preset": None, "seed": 0, "track_error": None}]  # fmt: skip
    rows = track_error_table(cells, ("baseline", "mate"))[2:]
    assert [row.split(" | ")[:3] for row in rows] == [["| baseline", "0", "1.00 / 2.00"], ["| mate", "0", "1.25 / 2.50"],
                                                      ["| mate", "1", "1.50 / 3.00"]]  # fmt: skip
