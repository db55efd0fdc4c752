"""Bad input to the two policies fails early with an error that names the file or field, and never touches
the user's files: each test hashes its inputs (dataset, checkpoint directories) before and after."""

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.utils import DEFAULT_TASKS_PATH
from lerobot.policies.factory import make_policy as lerobot_make_policy
from lerobot.processor import PolicyProcessorPipeline
from lerobot.utils.constants import OBS_STATE
from test_mate_policy import POLICY, TRACK, observation, policy_features, save_track_model, training_batch
from test_mate_policy import make_policy as make_mate_policy
from test_mate_track import features as track_features
from test_mate_track import tiny_config, tree_digest

from bench.latency import unit_stats
from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate.policies.mate.configuration_mate import MATEConfig
from lerobot_mate.policies.mate.modeling_mate import MATEPolicy
from lerobot_mate.policies.mate.processor_mate import make_mate_pre_post_processors
from lerobot_mate.policies.mate_track.configuration_mate_track import MATETrackConfig, TrackTransformerConfig
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy
from lerobot_mate.policies.mate_track.processor_mate_track import make_mate_track_pre_post_processors

pytestmark = pytest.mark.usefixtures("one_thread")  # tiny models: see conftest.py
BIN = Path(sys.executable).parent
CAMERAS = ("corner", "gripper")  # the project's MetaWorld env


def save_checkpoint(directory: Path, track_dir: Path, cameras=CAMERAS, state_dim=4, action_dim=4) -> Path:
    """A `mate` checkpoint as lerobot-train writes it: config, weights and both processor pipelines."""
    inputs, outputs = policy_features(cameras, state_dim, action_dim)
    config = MATEConfig(
        device="cpu", input_features=inputs, output_features=outputs, track_model_path=str(track_dir), **POLICY
    )
    policy = MATEPolicy(config)
    policy.save_pretrained(directory)
    for pipeline in make_mate_pre_post_processors(config, unit_stats({**inputs, **outputs})):
        pipeline.save_pretrained(directory)
    return directory


@pytest.fixture
def checkpoint(tmp_path) -> Path:
    return save_checkpoint(tmp_path / "ckpt", save_track_model(tmp_path / "track", CAMERAS))


def load_preprocessor(checkpoint: Path) -> PolicyProcessorPipeline:
    return PolicyProcessorPipeline.from_pretrained(checkpoint, config_filename="policy_preprocessor.json")


def env_observation(cameras=("corner",), state_dim=4) -> dict:
    """One observation as lerobot-eval hands it to the pre-processor."""
    obs = {f"observation.images.{cam}": torch.rand(1, 3, 32, 32) for cam in cameras}
    return obs | {OBS_STATE: torch.randn(1, state_dim), "task": ["reach the goal"]}


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:40])


def test_two_camera_policy_on_a_one_camera_env_fails_before_the_first_step(checkpoint, tmp_path):
    pytest.importorskip("metaworld")
    before = tree_digest(checkpoint)
    run = subprocess.run(
        [
            str(BIN / "lerobot-eval"), f"--policy.path={checkpoint}", f"--output_dir={tmp_path / 'eval'}",
            "--env.type=mwsuite", "--env.task=reach-v3", "--env.cameras=[corner]", "--env.image_size=32",
            "--env.episode_length=5", "--eval.n_episodes=1", "--eval.batch_size=1",
        ],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode != 0
    assert "ValueError: The observation does not match the policy's inputs" in run.stderr, run.stderr[-3000:]
    assert "missing cameras ['observation.images.gripper']" in run.stderr
    assert "KeyError" not in run.stderr
    assert tree_digest(checkpoint) == before


def test_missing_camera_is_named_also_without_the_pipeline_check(checkpoint):
    """Checkpoints saved before the pre-processor checked inputs reach the policy with the camera missing."""
    before = tree_digest(checkpoint)
    policy = MATEPolicy.from_pretrained(checkpoint)
    obs = {k: v for k, v in observation(policy).items() if k != "observation.images.gripper"}
    obs[OBS_STATE] = torch.randn(1, 4)
    with pytest.raises(ValueError, match=r"missing cameras \['observation.images.gripper'\]"):
        policy.select_action(obs)
    assert tree_digest(checkpoint) == before


def test_state_of_another_shape_names_the_feature_and_both_shapes(checkpoint):
    before = tree_digest(checkpoint)
    with pytest.raises(ValueError, match=r"`observation.state` has shape \(3,\), the policy's is \(4,\)"):
        load_preprocessor(checkpoint)(env_observation(CAMERAS, state_dim=3))
    policy = MATEPolicy.from_pretrained(checkpoint).train()
    batch = training_batch(policy)
    batch[OBS_STATE] = torch.randn(2, policy.config.n_obs_steps, 3)
    with pytest.raises(ValueError, match=r"`observation.state` has shape \(3,\), the policy's is \(4,\)"):
        policy(batch)
    assert tree_digest(checkpoint) == before


def test_fine_tuning_on_a_dataset_with_another_action_shape_names_both(checkpoint, tmp_path):
    dataset = tmp_path / "data"
    make_synthetic_track_dataset(dataset, num_episodes=1, episode_length=4, image_size=32, cameras=CAMERAS, state_dim=3)
    before = tree_digest(checkpoint), tree_digest(dataset)
    config = PreTrainedConfig.from_pretrained(checkpoint)
    config.pretrained_path = checkpoint  # as --policy.path sets it
    with pytest.raises(ValueError, match=r"outputs `action` of shape \(4,\).*`action` of shape \(3,\)"):
        lerobot_make_policy(config, ds_meta=LeRobotDatasetMetadata("local/synthetic_tracks", root=dataset))
    assert (tree_digest(checkpoint), tree_digest(dataset)) == before


def test_truncated_stage1_weights_name_the_file_and_the_field(tmp_path):
    track_dir = save_track_model(tmp_path / "track")
    truncate(track_dir / "model.safetensors")
    before = tree_digest(track_dir)
    with pytest.raises(ValueError, match=rf"`track_model_path`.*{track_dir / 'model.safetensors'}.*truncated"):
        make_mate_policy(track_dir)
    assert tree_digest(track_dir) == before


def test_truncated_policy_weights_name_the_file(checkpoint):
    truncate(checkpoint / "model.safetensors")
    before = tree_digest(checkpoint)
    # What lerobot-eval and lerobot-train call for --policy.path.
    with pytest.raises(ValueError, match=rf"{checkpoint / 'model.safetensors'}.*truncated"):
        MATEPolicy.from_pretrained(checkpoint)
    assert tree_digest(checkpoint) == before


@pytest.mark.parametrize("policy_type", ["mate_track", "mate"])
def test_empty_task_string_is_an_error_at_training_start(policy_type, tmp_path):
    dataset = tmp_path / "data"
    make_synthetic_track_dataset(dataset, num_episodes=2, episode_length=4, image_size=32, pool_size=40)
    tasks = pd.read_parquet(dataset / DEFAULT_TASKS_PATH)
    tasks.index = ["" if i == 0 else task for i, task in enumerate(tasks.index)]
    tasks.to_parquet(dataset / DEFAULT_TASKS_PATH)
    track_dir = save_track_model(tmp_path / "track")
    before = tree_digest(dataset)
    if policy_type == "mate_track":
        config = MATETrackConfig(device="cpu", track_transformer=TrackTransformerConfig(**TRACK))
    else:
        config = MATEConfig(device="cpu", track_model_path=str(track_dir), **POLICY)
    with pytest.raises(ValueError, match=rf"empty task string \(task_index \[0\] in {dataset / DEFAULT_TASKS_PATH}\)"):
        lerobot_make_policy(config, ds_meta=LeRobotDatasetMetadata("local/synthetic_tracks", root=dataset))
    assert tree_digest(dataset) == before


def test_query_grid_or_horizon_disagreeing_with_the_trajectory_model_names_both_fields(tmp_path):
    track_dir = save_track_model(tmp_path / "track", num_track_points=32)
    before = tree_digest(track_dir)
    with pytest.raises(ValueError, match=r"`query_grid`=2 .* 8 points.*`num_track_points`=32"):
        make_mate_policy(track_dir)
    horizon = TrackTransformerConfig(**TRACK, num_track_ts=8)
    with pytest.raises(ValueError, match=r"`track_transformer.num_track_ts` is 8.*`track_transformer.num_track_ts`=16"):
        make_mate_policy(track_dir, query_grid=4, track_transformer=horizon)
    assert tree_digest(track_dir) == before


def test_stage1_resizes_square_and_non_square_cameras_to_its_image_size(tmp_path):
    """Stage 1 adapts to the dataset's cameras as stage 2 and LeRobot's own policies do."""
    dataset = tmp_path / "data"
    make_synthetic_track_dataset(dataset, num_episodes=1, episode_length=4, image_size=48, pool_size=40)
    before = tree_digest(dataset)
    config = MATETrackConfig(device="cpu", track_transformer=TrackTransformerConfig(**TRACK))  # 32 px
    meta = LeRobotDatasetMetadata("local/synthetic_tracks", root=dataset)
    policy = lerobot_make_policy(config, ds_meta=meta).train()
    preprocessor, _ = make_mate_track_pre_post_processors(config)
    frames = LeRobotDataset("local/synthetic_tracks", root=dataset, video_backend="pyav")
    frames = torch.utils.data.default_collate([frames[0], frames[1]])
    batch = preprocessor(frames)
    assert batch["observation.images.front"].shape == (2, 3, 32, 32)
    assert torch.isfinite(policy(batch)[0])
    assert tree_digest(dataset) == before

    wide = tiny_config(input_features=track_features(size=(24, 40)))
    raw = {key: torch.rand(2, *f.shape) for key, f in wide.input_features.items()} | {"task": ["a", "b"]}
    batch = make_mate_track_pre_post_processors(wide)[0](raw)
    assert batch["observation.images.front"].shape == (2, 3, 32, 32)
    # Tracks are x / width and y / height: resizing the frame leaves them valid, and untouched.
    torch.testing.assert_close(batch["observation.tracks.front"], raw["observation.tracks.front"])
    assert torch.isfinite(MATETrackPolicy(wide).train()(batch)[0])
