"""Stage 2's training-time cache of predicted tracks: equal to fresh predictions under every LeRobot data option."""

import logging
from pathlib import Path

import pytest
import torch
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata, MultiLeRobotDataset
from lerobot.datasets.transforms import ImageTransforms, ImageTransformsConfig
from test_mate_policy import make_policy, save_track_model, training_batch

from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate.policies.mate.processor_mate import make_mate_pre_post_processors
from lerobot_mate.text_encoder import load_text_encoder

pytestmark = pytest.mark.usefixtures("one_thread")  # tiny models: see conftest.py
CAMERA = "observation.images.front"
REPO_ID = "local/synthetic_tracks"


@pytest.fixture
def policy(tmp_path):
    return make_policy(save_track_model(tmp_path / "track")).train()


def synthetic(root, repo_id=REPO_ID, seed=0):
    make_synthetic_track_dataset(root, repo_id, num_episodes=2, episode_length=6, image_size=32, pool_size=40, seed=seed)


def windows(policy, meta, dataset_cls, *args, **kwargs):
    """The dataset as lerobot-train reads it for ``policy``: history windows, shuffled batches."""
    delta = resolve_delta_timestamps(policy.config, meta)
    dataset = dataset_cls(*args, delta_timestamps=delta, video_backend="pyav", **kwargs)
    return dataset, torch.utils.data.DataLoader(dataset, batch_size=4, shuffle=True, generator=torch.Generator().manual_seed(0))


def single_dataset(policy, root: Path, **kwargs):
    synthetic(root)
    meta = LeRobotDatasetMetadata(REPO_ID, root=root)
    return windows(policy, meta, LeRobotDataset, REPO_ID, root=root, **kwargs)


def train(policy, loader, preprocessor, epochs=1, keep=()) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """Training steps over ``loader``'s batches (``keep``: keys the pre-processor drops to pass through);
    returns (frames, text, tracks used) of every step."""
    calls, predict_windows = [], policy.track_model.predict_windows

    def recorded(images, text, keys):
        tracks = predict_windows(images, text, keys)
        calls.append((images, text, tracks))
        return tracks

    policy.track_model.predict_windows = recorded
    for _epoch in range(epochs):
        for batch in loader:
            policy(preprocessor(batch) | {key: batch[key] for key in keep})
    return calls


def fresh_tracks(policy, images, text):
    """What the trajectory model predicts for these (B, H, V, ...) windows, without the cache."""
    b, h = images.shape[:2]
    with torch.no_grad():
        return policy.track_model.predict_grid(images.flatten(0, 1), text.repeat_interleave(h, 0)).unflatten(0, (b, h))


def assert_tracks_were_fresh(policy, calls):
    for images, text, tracks in calls:
        torch.testing.assert_close(tracks, fresh_tracks(policy, images, text), rtol=1e-4, atol=1e-5)


def test_cache_equals_fresh_predictions_and_says_once_what_it_holds(policy, tmp_path, caplog):
    dataset, loader = single_dataset(policy, tmp_path / "data")
    preprocessor, _ = make_mate_pre_post_processors(policy.config, dataset.meta.stats)
    with caplog.at_level(logging.INFO):
        calls = train(policy, loader, preprocessor, epochs=3)
    assert sorted(policy.track_model.cache.entries) == [(0, i) for i in range(len(dataset))]
    assert_tracks_were_fresh(policy, calls)
    held = [r.getMessage() for r in caplog.records if "track cache holds" in r.getMessage()]
    assert len(held) == 1 and f"holds {len(dataset)} frames" in held[0], held


def test_with_image_transforms_predictions_follow_the_transformed_frames(policy, tmp_path, caplog):
    transforms = ImageTransforms(ImageTransformsConfig(enable=True))
    dataset, loader = single_dataset(policy, tmp_path / "data", image_transforms=transforms)
    preprocessor, _ = make_mate_pre_post_processors(policy.config, dataset.meta.stats)
    with caplog.at_level(logging.WARNING):
        calls = train(policy, loader, preprocessor, epochs=2)
    assert not policy.track_model.cache.enabled and len(policy.track_model.cache) == 0
    assert any("--dataset.image_transforms.enable" in r.getMessage() for r in caplog.records)
    assert_tracks_were_fresh(policy, calls)


def test_two_datasets_with_overlapping_indices_do_not_share_entries(policy, tmp_path):
    for name, seed in (("a", 0), ("b", 1)):  # same length: every frame index is in both
        synthetic(tmp_path / "local" / name, f"local/{name}", seed=seed)
    meta = LeRobotDatasetMetadata("local/a", root=tmp_path / "local" / "a")
    dataset, loader = windows(policy, meta, MultiLeRobotDataset, ["local/a", "local/b"], root=tmp_path)
    preprocessor, _ = make_mate_pre_post_processors(policy.config, dataset.stats)
    # MultiLeRobotDataset tells its datasets apart by `dataset_index`, which LeRobot's pre-processor drops.
    train(policy, loader, preprocessor, keep=("dataset_index",))
    entries = policy.track_model.cache.entries
    assert sorted(entries) == [(d, i) for d in (0, 1) for i in range(len(dataset) // 2)]
    cfg = policy.config.track_transformer
    text = load_text_encoder(cfg.text_encoder, cfg.text_pooling)(["slide the squares right"])
    for d, sub in enumerate(dataset._datasets):
        frame = sub[0][CAMERA][-1]  # episode 0 (task "slide the squares right"), frame 0
        fresh = fresh_tracks(policy, frame[None, None, None], text)[0, 0]
        torch.testing.assert_close(entries[(d, 0)][0], fresh, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(entries[(0, 0)][0], entries[(1, 0)][0])

    # Without `dataset_index` (through the pre-processor alone) the frames' fingerprints tell them apart.
    policy = make_policy(save_track_model(tmp_path / "track2")).train()
    calls = train(policy, loader, preprocessor)
    assert not policy.track_model.cache.enabled
    assert_tracks_were_fresh(policy, calls)


def test_cache_bound_keeps_host_memory_in_check_and_results_exact(tmp_path, caplog):
    policy = make_policy(save_track_model(tmp_path / "track"), track_cache_max_frames=4).train()
    batch = training_batch(policy)  # 2 windows of 3 distinct frames
    with caplog.at_level(logging.INFO):
        calls = train(policy, [batch, batch], lambda b: b)
    assert len(policy.track_model.cache) == 4
    assert_tracks_were_fresh(policy, calls)
    assert [r.getMessage().split(" (")[0] for r in caplog.records if "track cache holds" in r.getMessage()] == [
        "MATE track cache holds 4 frames"
    ]
