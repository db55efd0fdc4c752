"""Stage 2's training-time cache of predicted tracks: equal to fresh predictions under every LeRobot data option."""

import logging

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


@pytest.fixture
def policy(tmp_path):
    return make_policy(save_track_model(tmp_path / "track")).train()


def synthetic(root, repo_id="local/synthetic_tracks", seed=0):
    make_synthetic_track_dataset(root, repo_id, num_episodes=2, episode_length=6, image_size=32, pool_size=40, seed=seed)


def windows(policy, meta, dataset_cls, *args, **kwargs):
    """The dataset as lerobot-train reads it for ``policy``: history windows, shuffled batches."""
    delta = resolve_delta_timestamps(policy.config, meta)
    dataset = dataset_cls(*args, delta_timestamps=delta, video_backend="pyav", **kwargs)
    return dataset, torch.utils.data.DataLoader(dataset, batch_size=4, shuffle=True, generator=torch.Generator().manual_seed(0))


def record_track_calls(policy) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """(frames, text, tracks used) of every training step."""
    calls, predict_windows = [], policy.track_model.predict_windows

    def recorded(images, text, keys):
        tracks = predict_windows(images, text, keys)
        calls.append((images, text, tracks))
        return tracks

    policy.track_model.predict_windows = recorded
    return calls


def fresh_tracks(policy, images, text):
    """What the trajectory model predicts for these (B, H, V, ...) windows, without the cache."""
    b, h = images.shape[:2]
    with torch.no_grad():
        return policy.track_model.predict_grid(images.flatten(0, 1), text.repeat_interleave(h, 0)).unflatten(0, (b, h))


def test_cache_equals_fresh_predictions_and_says_once_what_it_holds(policy, tmp_path, caplog):
    synthetic(tmp_path / "data")
    meta = LeRobotDatasetMetadata("local/synthetic_tracks", root=tmp_path / "data")
    dataset, loader = windows(policy, meta, LeRobotDataset, "local/synthetic_tracks", root=tmp_path / "data")
    preprocessor, _ = make_mate_pre_post_processors(policy.config, dataset.meta.stats)
    calls = record_track_calls(policy)
    with caplog.at_level(logging.INFO):
        for _epoch in range(3):
            for batch in loader:
                policy(preprocessor(batch))
    cache = policy.track_model.cache
    assert sorted(cache.entries) == [(0, i) for i in range(len(dataset))]
    for images, text, tracks in calls:
        torch.testing.assert_close(tracks, fresh_tracks(policy, images, text), rtol=1e-4, atol=1e-5)
    held = [r.getMessage() for r in caplog.records if "track cache holds" in r.getMessage()]
    assert len(held) == 1 and f"holds {len(dataset)} frames" in held[0], held


def test_with_image_transforms_predictions_follow_the_transformed_frames(policy, tmp_path, caplog):
    synthetic(tmp_path / "data")
    transforms = ImageTransforms(ImageTransformsConfig(enable=True))
    meta = LeRobotDatasetMetadata("local/synthetic_tracks", root=tmp_path / "data")
    dataset, loader = windows(
        policy, meta, LeRobotDataset, "local/synthetic_tracks", root=tmp_path / "data", image_transforms=transforms
    )
    preprocessor, _ = make_mate_pre_post_processors(policy.config, dataset.meta.stats)
    calls = record_track_calls(policy)
    with caplog.at_level(logging.WARNING):
        for _epoch in range(2):
            for batch in loader:
                policy(preprocessor(batch))
    assert not policy.track_model.cache.enabled and len(policy.track_model.cache) == 0
    assert any("--dataset.image_transforms.enable" in r.getMessage() for r in caplog.records)
    for images, text, tracks in calls:
        torch.testing.assert_close(tracks, fresh_tracks(policy, images, text), rtol=1e-4, atol=1e-5)


def test_two_datasets_with_overlapping_indices_do_not_share_entries(policy, tmp_path):
    for name, seed in (("a", 0), ("b", 1)):  # same length: every frame index is in both
        synthetic(tmp_path / "local" / name, f"local/{name}", seed=seed)
    meta = LeRobotDatasetMetadata("local/a", root=tmp_path / "local" / "a")
    dataset, loader = windows(policy, meta, MultiLeRobotDataset, ["local/a", "local/b"], root=tmp_path)
    preprocessor, _ = make_mate_pre_post_processors(policy.config, dataset.stats)
    for batch in loader:
        # MultiLeRobotDataset tells its datasets apart by `dataset_index`, which LeRobot's pre-processor drops.
        policy(preprocessor(batch) | {"dataset_index": batch["dataset_index"]})
    entries = policy.track_model.cache.entries
    assert sorted(entries) == [(d, i) for d in (0, 1) for i in range(len(dataset) // 2)]
    cfg = policy.config.track_transformer
    text = load_text_encoder(cfg.text_encoder, cfg.text_pooling)(["slide the squares right"])
    for d, sub in enumerate(dataset._datasets):
        frame = sub[0]  # episode 0: task "slide the squares right"
        fresh = fresh_tracks(policy, frame[CAMERA][-1][None, None, None], text)[0, 0]
        torch.testing.assert_close(entries[(d, 0)][0], fresh, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(entries[(0, 0)][0], entries[(1, 0)][0])

    # Without `dataset_index` (through the pre-processor alone) the frames' fingerprints tell them apart.
    policy = make_policy(save_track_model(tmp_path / "track2")).train()
    calls = record_track_calls(policy)
    for batch in loader:
        policy(preprocessor(batch))
    assert not policy.track_model.cache.enabled
    for images, text, tracks in calls:
        torch.testing.assert_close(tracks, fresh_tracks(policy, images, text), rtol=1e-4, atol=1e-5)


def test_cache_bound_keeps_host_memory_in_check_and_results_exact(tmp_path, caplog):
    policy = make_policy(save_track_model(tmp_path / "track"), track_cache_max_frames=4).train()
    batch = training_batch(policy)  # 2 windows of 3 distinct frames
    calls = record_track_calls(policy)
    with caplog.at_level(logging.INFO):
        policy(batch)
        policy(batch)
    assert len(policy.track_model.cache) == 4
    for images, text, tracks in calls:
        torch.testing.assert_close(tracks, fresh_tracks(policy, images, text), rtol=1e-4, atol=1e-5)
    assert [r.getMessage().split(" (")[0] for r in caplog.records if "track cache holds" in r.getMessage()] == [
        "MATE track cache holds 4 frames"
    ]
