"""Stage 1: the ``mate_track`` trajectory model as a LeRobot policy."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.utils import dataset_to_policy_features

import lerobot_mate  # noqa: F401  (registers the policy types)
from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate.feature_keys import OBS_LANGUAGE_EMBEDDING
from lerobot_mate.moe import MoEConfig
from lerobot_mate.policies.mate_track.configuration_mate_track import MATETrackConfig, TrackTransformerConfig
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy
from lerobot_mate.policies.mate_track.processor_mate_track import make_mate_track_pre_post_processors
from lerobot_mate.presets import preset_moe, preset_names

REPO = Path(__file__).resolve().parents[1]
PRESETS = preset_names()
TINY = {"dim": 32, "depth": 2, "heads": 2, "dim_head": 16, "ffn_hidden_dim": 64, "image_size": 32, "patch_size": 8}
TINY_FLAGS = [f"--policy.track_transformer.{k}={v}" for k, v in TINY.items()]


def features(cameras=("front",), size: int | tuple[int, int] = 32, horizon=16, pool=40) -> dict[str, PolicyFeature]:
    """Stage-1 features of ``cameras``, frames ``size`` (square) or (height, width) pixels."""
    height, width = size if isinstance(size, tuple) else (size, size)
    out = {}
    for cam in cameras:
        out[f"observation.images.{cam}"] = PolicyFeature(FeatureType.VISUAL, (3, height, width))
        out[f"observation.tracks.{cam}"] = PolicyFeature(FeatureType.STATE, (horizon, pool, 2))
        out[f"observation.track_vis.{cam}"] = PolicyFeature(FeatureType.STATE, (horizon, pool))
    return out


def tiny_config(moe: MoEConfig | None = None, **kwargs) -> MATETrackConfig:
    transformer = TrackTransformerConfig(**TINY, **({"moe": moe} if moe else {}))
    return MATETrackConfig(
        device="cpu", input_features=kwargs.pop("input_features", features()), track_transformer=transformer, **kwargs
    )


def random_batch(config: MATETrackConfig, batch_size=3) -> dict[str, torch.Tensor]:
    batch = {OBS_LANGUAGE_EMBEDDING: torch.randn(batch_size, config.track_transformer.text_embed_dim)}
    for key, feature in config.input_features.items():
        batch[key] = torch.rand(batch_size, *feature.shape)
    return batch


def test_presets_exist_for_every_table2_row():
    names = set(PRESETS)
    assert names >= {"baseline", "switch", "linear_moe", "cosine_moe", "cosine_moe_tn", "mm_moe", "mate"}


@pytest.mark.parametrize("preset", PRESETS)
def test_every_preset_trains_forward_backward(preset):
    policy = MATETrackPolicy(tiny_config(preset_moe(preset)))
    policy.train()
    loss, info = policy(random_batch(policy.config))
    assert torch.isfinite(loss)
    loss.backward()
    assert all(p.grad is not None for n, p in policy.named_parameters() if "patch_embed" in n or "track_head" in n)
    if policy.config.track_transformer.moe.routed:
        assert 0.0 <= info["route_load"] <= 1.0 and 0.0 <= info["processed_load"] <= 1.0
    else:
        assert "route_load" not in info


def test_predict_tracks_shapes_and_camera_handling():
    config = tiny_config(input_features=features(cameras=("a", "b")))
    policy = MATETrackPolicy(config).eval()
    images = {"observation.images.a": torch.rand(2, 3, 64, 64), "observation.images.b": torch.rand(2, 3, 64, 64)}
    queries = torch.rand(5, 2)
    tracks = policy.predict_tracks(images, ["slide the squares right"] * 2, queries)
    assert tracks.shape == (2, 2, 16, 5, 2)
    # Permuting the query points permutes their tracks: there is no per-point id embedding.
    perm = torch.randperm(5)
    again = policy.predict_tracks(images, ["slide the squares right"] * 2, queries[perm])
    torch.testing.assert_close(again, tracks[:, :, :, perm], atol=1e-5, rtol=1e-5)


def test_missing_track_features_are_a_clear_error():
    bad = {"observation.images.front": PolicyFeature(FeatureType.VISUAL, (3, 32, 32))}
    with pytest.raises(ValueError, match="observation.tracks.front.*annotate_tracks"):
        MATETrackPolicy(tiny_config(input_features=bad))


def test_track_pool_smaller_than_query_count_is_an_error():
    with pytest.raises(ValueError, match="num_track_points"):
        MATETrackPolicy(tiny_config(input_features=features(pool=8)))


def test_processor_embeds_task_strings():
    config = tiny_config()
    preprocessor, _ = make_mate_track_pre_post_processors(config)
    sample = {key: torch.rand(*f.shape) for key, f in config.input_features.items()}
    out = preprocessor({**sample, "task": "slide the squares left"})
    assert out[OBS_LANGUAGE_EMBEDDING].shape == (1, 384)


def tree_digest(root: Path) -> str:
    """One hash of every file's path and bytes under ``root``: equal before and after = untouched."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if path.is_file():
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _train(dataset_root: Path, output_dir: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [
        str(Path(sys.executable).with_name("lerobot-train")),
        "--policy.type=mate_track",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--dataset.repo_id=local/synthetic_tracks",
        f"--dataset.root={dataset_root}",
        f"--output_dir={output_dir}",
        "--batch_size=4",
        "--num_workers=0",
        "--log_freq=1",
        "--policy.telemetry_every=1",
        "--save_freq=2",
        "--wandb.enable=false",
        *TINY_FLAGS,
        *extra,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def test_lerobot_train_checkpoint_loads_predicts_and_resumes(tmp_path):
    dataset_root = tmp_path / "data"
    make_synthetic_track_dataset(dataset_root, num_episodes=2, episode_length=12, image_size=32, pool_size=40)
    before = tree_digest(dataset_root)
    output_dir = tmp_path / "run"

    run = _train(dataset_root, output_dir, "--steps=2", "--config_path=" + str(REPO / "configs/policy/mate.json"))
    assert run.returncode == 0, run.stderr[-3000:]
    assert "route_load" in run.stdout + run.stderr  # telemetry reaches the training log
    assert tree_digest(dataset_root) == before, "training modified the user's dataset"

    checkpoint = output_dir / "checkpoints" / "last" / "pretrained_model"
    policy = MATETrackPolicy.from_pretrained(checkpoint)
    assert policy.config.track_transformer.cameras == ["front"]
    assert policy.config.track_transformer.moe == preset_moe("mate")
    dataset = LeRobotDataset("local/synthetic_tracks", root=dataset_root)
    frame = dataset[0]
    queries = frame["observation.tracks.front"][0, :8]
    tracks = policy.predict_tracks(frame["observation.images.front"][None], frame["task"], queries)
    assert tracks.shape == (1, 1, 16, 8, 2) and torch.isfinite(tracks).all()

    resumed = _train(
        dataset_root,
        output_dir,
        "--steps=4",
        "--resume=true",
        f"--config_path={checkpoint / 'train_config.json'}",
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert (output_dir / "checkpoints" / "000004").is_dir()
    assert json.loads((output_dir / "checkpoints/last/training_state/training_step.json").read_text())["step"] == 4


def test_dataset_feature_types_reach_the_policy(tmp_path):
    dataset = make_synthetic_track_dataset(tmp_path / "d", num_episodes=1, episode_length=4, image_size=32, pool_size=40)
    policy_features = dataset_to_policy_features(dataset.meta.features)
    config = tiny_config(input_features={k: v for k, v in policy_features.items() if v.type is not FeatureType.ACTION})
    policy = MATETrackPolicy(config)
    assert set(policy.config.track_features) == {"observation.images.front"}
