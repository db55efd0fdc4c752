"""Track labelling: LK accuracy on a known motion, visibility, the labelled dataset, backends, drawing."""

import hashlib

import cv2
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_mate.feature_keys import track_vis_key, tracks_key
from lerobot_mate.recording import ground_truth_path
from lerobot_mate.tracks import (
    LKTracker,
    TrackLabelConfig,
    annotate_dataset,
    draw_tracks,
    load_episode_tracks,
    save_animation,
)
from lerobot_mate.tracks.backends import future_window_indices
from lerobot_mate.tracks.queries import double_grid, select_tracks

SIZE = 64
VELOCITY = np.array([1.5, 0.75])  # pixels per frame


def translating_video(n_frames: int, velocity=VELOCITY, size: int = SIZE, seed: int = 0) -> np.ndarray:
    """A smooth random texture sliding by ``velocity`` px per frame, (N, size, size, 3) uint8."""
    rng = np.random.default_rng(seed)
    margin = size
    canvas = cv2.resize(
        rng.uniform(0, 255, (3 * size // 4, 3 * size // 4)),
        (3 * size, 3 * size),
        interpolation=cv2.INTER_CUBIC,
    )
    canvas = np.clip(canvas, 0, 255).astype(np.uint8)
    frames = []
    for t in range(n_frames):
        shift = velocity * t - margin  # canvas point (x + margin) appears at x + velocity * t
        warp = np.array([[1, 0, shift[0]], [0, 1, shift[1]]], dtype=np.float64)
        frame = cv2.warpAffine(canvas, warp, (size, size), flags=cv2.INTER_CUBIC)
        frames.append(np.repeat(frame[..., None], 3, axis=-1))
    return np.stack(frames)


def make_dataset(root, n_episodes=2, n_frames=24, with_video=True) -> LeRobotDataset:
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (2,), "names": None},
        ACTION: {"dtype": "float32", "shape": (2,), "names": None},
    }
    if with_video:
        features["observation.images.front"] = {
            "dtype": "video",
            "shape": (SIZE, SIZE, 3),
            "names": ["height", "width", "channels"],
        }
    dataset = LeRobotDataset.create(
        "local/synthetic", fps=10, features=features, root=root, use_videos=with_video
    )
    for episode in range(n_episodes):
        video = translating_video(n_frames, seed=episode)
        for t in range(n_frames):
            frame = {
                OBS_STATE: np.array([episode, t], np.float32),
                ACTION: np.array([t, -t], np.float32),
                "task": "slide",
            }
            if with_video:
                frame["observation.images.front"] = video[t]
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return LeRobotDataset("local/synthetic", root=root)


def folder_digest(root) -> str:
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(str(path.relative_to(root)).encode() + path.read_bytes())
    return digest.hexdigest()


def test_lk_follows_a_known_motion_within_a_tenth_of_a_pixel():
    n_frames, horizon = 12, 8
    video = translating_video(n_frames)
    queries = [double_grid(3) * 0.6 + 0.1 for _ in range(n_frames)]  # stay inside the frame
    tracks, visible = LKTracker().track_windows(video, queries, horizon)
    start = 2
    expected = queries[start][:, None] + VELOCITY * np.arange(horizon)[None, :, None] / SIZE
    steps = n_frames - start  # window fits in the video
    assert visible[start].all()
    error_px = np.abs(tracks[start] - expected)[:, : min(horizon, steps)] * SIZE
    assert error_px.max() < 0.1


def test_visibility_goes_false_when_a_point_leaves_the_frame():
    horizon = 10
    video = translating_video(horizon, velocity=np.array([3.0, 0.0]))
    queries = [np.array([[0.8, 0.5], [0.3, 0.5]], np.float32)] + [np.zeros((0, 2), np.float32)] * (
        horizon - 1
    )
    tracks, visible = LKTracker().track_windows(video, queries, horizon)
    leaving, staying = visible[0]
    exit_step = int(np.ceil((1.0 - 0.8) * SIZE / 3.0))  # 13 px to the edge at 3 px per frame
    assert leaving[: exit_step - 1].all() and not leaving[exit_step + 1 :].any()
    assert staying.all()
    assert tracks[0].min() >= 0.0 and tracks[0].max() <= 1.0


def test_windows_past_the_episode_end_repeat_the_last_frame():
    assert future_window_indices(4, 3).tolist() == [[0, 1, 2], [1, 2, 3], [2, 3, 3], [3, 3, 3]]
    video = translating_video(5)
    queries = [np.array([[0.5, 0.5]], np.float32)] * 5
    tracks, visible = LKTracker().track_windows(video, queries, 4)
    np.testing.assert_array_equal(tracks[4][0], np.repeat(tracks[4][0, :1], 4, axis=0))
    np.testing.assert_array_equal(tracks[3][0, 1], tracks[3][0, 3])


def test_selection_keeps_the_grid_then_moving_points():
    grid = double_grid(1)  # 2 points
    static = np.repeat(np.array([[0.5, 0.5]]), 4, axis=0)
    candidates = np.stack(
        [
            np.repeat(grid[0][None], 4, 0),
            np.repeat(grid[1][None], 4, 0),
            static,
            static + np.linspace(0, 0.2, 4)[:, None],
        ]
    )
    visible = np.ones((4, 4), dtype=bool)
    chosen = select_tracks(
        candidates, visible, grid, n_points=3, min_motion=0.01, rng=np.random.default_rng(0)
    )
    assert chosen.tolist() == [0, 1, 3]
    visible[3, 0] = False  # not visible at the query frame: never chosen first-hand
    chosen = select_tracks(
        candidates, visible, grid, n_points=4, min_motion=0.01, rng=np.random.default_rng(0)
    )
    assert 3 not in chosen and sorted(set(chosen)) == [0, 1, 2]


def test_labelled_dataset_keeps_the_original_and_follows_the_motion(tmp_path):
    source = make_dataset(tmp_path / "source")
    before = folder_digest(tmp_path / "source")
    config = TrackLabelConfig(horizon=6, n_points=16, grid_size=2, n_random_queries=32)
    labelled = annotate_dataset("local/synthetic", tmp_path / "source", tmp_path / "labelled", config=config)

    assert folder_digest(tmp_path / "source") == before  # the input is never modified
    assert set(source.meta.features) <= set(labelled.meta.features)
    assert labelled.meta.features[tracks_key("front")]["shape"] == (6, 16, 2)
    assert labelled.meta.features[track_vis_key("front")]["shape"] == (6, 16)
    reloaded = LeRobotDataset("local/synthetic_tracks", root=tmp_path / "labelled")
    item, original = reloaded[30], source[30]
    for key in (OBS_STATE, ACTION, "observation.images.front"):
        assert torch_equal(item[key], original[key])
    assert item[tracks_key("front")].dtype == item[track_vis_key("front")].dtype == original[OBS_STATE].dtype
    for key in (tracks_key("front"), track_vis_key("front")):
        assert reloaded.meta.stats[key]["count"][0] == source.meta.total_frames
    assert reloaded.meta.stats[tracks_key("front")]["mean"].shape == (2,)

    tracks, visible = load_episode_tracks(reloaded, 1, "front")  # (N, T, P, 2), (N, T, P)
    assert tracks.min() >= 0.0 and tracks.max() <= 1.0 and set(np.unique(visible)) <= {0.0, 1.0}
    steps = np.arange(6)
    expected = tracks[:, :1] + VELOCITY[None, None, None] * steps[None, :, None, None] / SIZE
    inside = (future_window_indices(len(tracks), 6) == np.arange(len(tracks))[:, None] + steps)[..., None]
    error_px = np.abs(tracks - expected) * SIZE
    tracked = (visible > 0) & inside
    assert tracked.mean() > 0.5
    # AV1 compression blurs the texture, hence a looser bound than on raw frames.
    assert np.median(error_px[tracked]) < 0.5


def torch_equal(a, b) -> bool:
    return bool((a == b).all())


def test_sim_backend_stores_windows_of_the_recorded_ground_truth(tmp_path):
    make_dataset(tmp_path / "source", n_episodes=1, n_frames=10)
    n_frames, n_recorded = 10, 8
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 1, (n_frames, n_recorded, 2)).astype(np.float32)
    visible = rng.uniform(size=(n_frames, n_recorded)) > 0.3
    path = ground_truth_path(tmp_path / "source", 0)
    path.parent.mkdir()
    np.savez(path, **{"front.xy": xy, "front.visible": visible})
    config = TrackLabelConfig(backend="sim", horizon=4, n_points=4, grid_size=1)
    labelled = annotate_dataset("local/synthetic", tmp_path / "source", tmp_path / "labelled", config=config)
    tracks, stored_visible = load_episode_tracks(labelled, 0, "front")
    windows = future_window_indices(n_frames, 4)
    for t in range(n_frames):
        truth = xy[windows[t]].transpose(1, 0, 2)  # (M, T, 2)
        for point in range(4):
            match = np.abs(truth - tracks[t][:, point]).max(axis=(1, 2)).argmin()
            np.testing.assert_array_equal(truth[match], tracks[t][:, point])
            np.testing.assert_array_equal(visible[windows[t], match], stored_visible[t][:, point] > 0)
            assert visible[t, match]  # queries are visible where their window starts


def test_clear_errors(tmp_path):
    make_dataset(tmp_path / "no_video", n_episodes=1, n_frames=3, with_video=False)
    with pytest.raises(ValueError, match="no video features"):
        annotate_dataset("local/x", tmp_path / "no_video", tmp_path / "out")
    with pytest.raises(FileNotFoundError, match="info.json"):
        annotate_dataset("local/x", tmp_path / "missing", tmp_path / "out")
    make_dataset(tmp_path / "video", n_episodes=1, n_frames=3)
    with pytest.raises(ValueError, match="outside the input"):
        annotate_dataset("local/x", tmp_path / "video", tmp_path / "video" / "labelled")
    with pytest.raises(FileNotFoundError, match="CoTracker checkpoint"):
        annotate_dataset(
            "local/x", tmp_path / "video", tmp_path / "out", config=TrackLabelConfig(backend="cotracker")
        )
    with pytest.raises(FileNotFoundError, match="ground-truth"):
        annotate_dataset(
            "local/x", tmp_path / "video", tmp_path / "out", config=TrackLabelConfig(backend="sim")
        )
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "file").write_text("x")
    with pytest.raises(FileExistsError, match="already exists"):
        annotate_dataset("local/x", tmp_path / "video", tmp_path / "taken")


def test_draw_tracks_and_save(tmp_path):
    frames = np.zeros((3, 16, 16, 3), np.uint8)
    tracks = np.tile(np.array([[0.25, 0.25], [0.75, 0.75]], np.float32), (3, 4, 1, 1))
    tracks[:, :, 0, 0] += np.linspace(0, 0.5, 4)
    vis = np.ones((3, 4, 2))
    drawn = draw_tracks(frames, tracks, vis, scale=4)
    assert drawn.shape == (3, 64, 64, 3) and drawn.dtype == np.uint8 and drawn.any()
    single = draw_tracks(frames[0], tracks[0], vis[0] * 0, scale=2)  # invisible: hollow start circles only
    assert single.shape == (32, 32, 3) and single.any()
    # visibility left out means all visible, for one frame as for many
    assert np.array_equal(draw_tracks(frames[0], tracks[0], scale=2), draw_tracks(frames[0], tracks[0], vis[0], scale=2))
    # a frame without any visible point (the ball out of view) is the frame, enlarged
    empty = draw_tracks(frames[0], tracks[0][:, :0], vis[0][:, :0], scale=2)
    assert empty.shape == (32, 32, 3) and not empty.any()
    with pytest.raises(ValueError, match="Shapes do not match"):
        draw_tracks(frames, tracks[:2], vis)
    for name in ("tracks.gif", "tracks.mp4"):
        assert save_animation(tmp_path / name, drawn, fps=5).stat().st_size > 0
