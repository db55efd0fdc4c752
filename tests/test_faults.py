"""Bad input never costs a user data: each case hashes its inputs before and after, and asserts the error type
and that the message names the file or field (issue 16, data and scripts side)."""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate.dataset_check import DatasetError, check_dataset
from lerobot_mate.publish import InvalidCheckpointError, publish_checkpoint
from lerobot_mate.recording import atomic_output_dir
from lerobot_mate.tracks import TrackLabelConfig, annotate_dataset
from lerobot_mate.training_runs import finished_run_message

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
LABELS = TrackLabelConfig(horizon=4, n_points=8, grid_size=2, n_random_queries=8)
VIDEO = "videos/observation.images.front/chunk-000/file-000.mp4"
TINY_TRACK_MODEL = [
    f"--policy.track_transformer.{key}={value}"
    for key, value in {"dim": 32, "depth": 2, "heads": 2, "dim_head": 16, "ffn_hidden_dim": 64, "image_size": 32,
                       "patch_size": 8}.items()
]  # fmt: skip


def digest(root: Path) -> str:
    """Every file's relative path and bytes under ``root``."""
    sha = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        sha.update(str(path.relative_to(root)).encode() + path.read_bytes())
    return sha.hexdigest()


def siblings(path: Path) -> list[str]:
    """What lies next to ``path``: a failed write must leave no partial folder behind."""
    return sorted(p.name for p in path.parent.iterdir())


def tiny_dataset(root: Path, **kwargs) -> Path:
    make_synthetic_track_dataset(root, **{"num_episodes": 2, "episode_length": 8, "image_size": 32, "pool_size": 40,
                                          **kwargs})  # fmt: skip
    return root


def video_dataset(root: Path, with_video: bool = True) -> Path:
    """2 episodes of 8 frames of a sliding texture with state and action, without track labels."""
    features = {key: {"dtype": "float32", "shape": (2,), "names": None} for key in ("observation.state", "action")}
    if with_video:
        features["observation.images.front"] = {"dtype": "video", "shape": (32, 32, 3),
                                                "names": ["height", "width", "channels"]}  # fmt: skip
    dataset = LeRobotDataset.create("local/plain", fps=10, features=features, root=root, use_videos=with_video)
    texture = np.random.default_rng(0).integers(0, 255, (32, 64, 3), dtype=np.uint8)
    for episode in range(2):
        for t in range(8):
            frame = {"observation.state": np.array([episode, t], np.float32), "action": np.ones(2, np.float32),
                     "task": "slide"}  # fmt: skip
            if with_video:
                frame["observation.images.front"] = np.ascontiguousarray(texture[:, t : t + 32])
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return root


def lerobot_train(dataset: Path, output_dir: Path, *flags: str) -> subprocess.CompletedProcess:
    cmd = [str(BIN / "lerobot-train"), "--policy.device=cpu", "--policy.push_to_hub=false",
           "--dataset.repo_id=local/synthetic_tracks", f"--dataset.root={dataset}", f"--output_dir={output_dir}",
           "--batch_size=2", "--num_workers=0", "--save_freq=2", "--log_freq=1", "--wandb.enable=false", *flags]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One tiny dataset and a 2-step stage-1 run on it, shared by the checkpoint cases."""
    root = tmp_path_factory.mktemp("faults")
    dataset = tiny_dataset(root / "data")
    before = digest(dataset)
    done = lerobot_train(dataset, root / "run", "--policy.type=mate_track", "--steps=2", *TINY_TRACK_MODEL)
    assert done.returncode == 0, done.stderr[-3000:]
    assert digest(dataset) == before, "training modified the dataset"
    return dataset, root / "run"


def copy_tree(source: Path, target: Path) -> Path:
    shutil.copytree(source, target, symlinks=True)  # checkpoints/last is a relative link
    return target


# --- labelling ------------------------------------------------------------------------------------------


@pytest.fixture
def labelled(tmp_path):
    """An input dataset and an existing labelled copy holding a file the user keeps there."""
    source = video_dataset(tmp_path / "source")
    output = tmp_path / "labelled"
    annotate_dataset("local/plain", source, output, config=LABELS)
    (output / "notes.txt").write_text("my notes")
    return source, output


def test_overwrite_with_a_truncated_input_video_keeps_the_old_labels(labelled):
    source, output = labelled
    video = source / VIDEO
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    inputs, previous = digest(source), digest(output)
    with pytest.raises(DatasetError, match=f"{video}.*truncated"):
        annotate_dataset("local/plain", source, output, config=LABELS, overwrite=True)
    assert digest(source) == inputs and digest(output) == previous
    assert (output / "notes.txt").read_text() == "my notes"
    assert siblings(output) == ["labelled", "source"]


def test_a_failure_while_labelling_leaves_no_partial_output_and_the_old_one_intact(labelled):
    source, output = labelled
    inputs, previous = digest(source), digest(output)
    # The sim backend reads a ground-truth sidecar this dataset lacks: it fails inside the labelling loop.
    with pytest.raises(FileNotFoundError, match="ground_truth_tracks"):
        annotate_dataset("local/plain", source, output, config=TrackLabelConfig(backend="sim"), overwrite=True)
    assert digest(source) == inputs and digest(output) == previous
    assert siblings(output) == ["labelled", "source"]


def test_overwrite_replaces_only_after_success(labelled):
    source, output = labelled
    inputs = digest(source)
    relabelled = annotate_dataset(
        "local/plain", source, output, config=TrackLabelConfig(**{**vars(LABELS), "seed": 1}), overwrite=True
    )
    assert relabelled.root == output and not (output / "notes.txt").exists()
    assert relabelled.meta.total_episodes == 2 and digest(source) == inputs
    assert siblings(output) == ["labelled", "source"]


def test_state_only_dataset_and_output_inside_the_input_are_refused(tmp_path, labelled):
    source, _ = labelled
    inputs = digest(source)
    with pytest.raises(ValueError, match="outside the input"):
        annotate_dataset("local/plain", source, source / "labelled", config=LABELS)
    assert digest(source) == inputs

    state_only = video_dataset(tmp_path / "state", with_video=False)
    inputs = digest(state_only)
    with pytest.raises(ValueError, match="no video features"):
        annotate_dataset("local/plain", state_only, tmp_path / "state_tracks", config=LABELS)
    assert digest(tmp_path / "state") == inputs and not (tmp_path / "state_tracks").exists()


# --- the dataset check ------------------------------------------------------------------------------------


def test_a_whole_dataset_passes_and_is_summarised(tmp_path):
    summary = check_dataset(video_dataset(tmp_path / "data"), decode=True)
    assert (summary.episodes, summary.frames, summary.video_keys) == (2, 16, ("observation.images.front",))


@pytest.mark.parametrize(
    "damage, error, names",
    [
        (lambda root: (root / VIDEO).unlink(), FileNotFoundError, VIDEO),
        (lambda root: (root / "data/chunk-000/file-000.parquet").unlink(), FileNotFoundError, "data/chunk-000"),
        (lambda root: (root / "meta/info.json").write_text("{ truncated"), DatasetError, "meta/info.json"),
        (lambda root: (root / "meta/info.json").unlink(), FileNotFoundError, "meta/info.json"),
        (lambda root: (root / "meta/tasks.parquet").write_bytes(b"PAR1"), DatasetError, "meta/tasks.parquet"),
        (lambda root: (root / "meta/episodes/chunk-000/file-000.parquet").write_bytes(b"x"), DatasetError,
         "meta/episodes/chunk-000/file-000.parquet"),
        (lambda root: (root / VIDEO).write_bytes(b"not a video"), DatasetError, VIDEO),
    ],
    ids=["missing-video", "missing-data", "corrupt-info", "missing-info", "corrupt-tasks", "corrupt-episodes",
         "foreign-video"],
)  # fmt: skip
def test_a_damaged_dataset_names_the_file(tmp_path, damage, error, names):
    root = video_dataset(tmp_path / "data")
    damage(root)
    inputs = digest(root)
    with pytest.raises(error, match=str(root / names)):
        check_dataset(root)
    # Our labelling runs the check first, instead of LeRobot's "Cached dataset doesn't contain all requested
    # episodes" and a hub download.
    with pytest.raises(error, match=str(root / names)):
        annotate_dataset("local/plain", root, tmp_path / "out", config=LABELS)
    assert digest(root) == inputs and not (tmp_path / "out").exists()


def test_check_script_names_a_missing_root_and_exits_nonzero(tmp_path):
    missing = tmp_path / "no_such_dataset"
    done = subprocess.run([sys.executable, str(REPO / "scripts/check_dataset.py"), str(missing)],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1].startswith(f"error: No dataset folder at {missing}")
    assert "Traceback" not in done.stderr and "huggingface" not in done.stderr.lower()


# --- publishing -------------------------------------------------------------------------------------------


def test_a_truncated_checkpoint_is_not_published(run, tmp_path):
    _, output_dir = run
    source = copy_tree(output_dir / "checkpoints/last/pretrained_model", tmp_path / "ckpt")
    weights = source / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:-100])
    inputs = digest(source)
    with pytest.raises(InvalidCheckpointError, match=str(weights)):
        publish_checkpoint(source, tmp_path / "published")
    assert digest(source) == inputs and siblings(tmp_path / "published") == ["ckpt"]


def test_a_missing_eval_info_fails_before_copying_and_the_retry_succeeds(run, tmp_path):
    _, output_dir = run
    source = output_dir / "checkpoints/last/pretrained_model"
    inputs = digest(source)
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "eval_info.json")):
        publish_checkpoint(source, tmp_path / "published", tmp_path / "eval_info.json")
    assert not (tmp_path / "published").exists() and siblings(tmp_path / "published") == []
    (tmp_path / "eval_info.json").write_text(json.dumps({"overall": {"pc_success": 40.0, "n_episodes": 5}}))
    published = publish_checkpoint(source, tmp_path / "published", tmp_path / "eval_info.json")
    assert "pc_success: 40.0" in (published / "README.md").read_text()
    assert {"model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"} <= {
        path.name for path in published.iterdir()
    }
    assert digest(source) == inputs
    with pytest.raises(FileExistsError, match="not empty"):  # a non-empty target is never overwritten
        publish_checkpoint(source, published)
    assert "pc_success: 40.0" in (published / "README.md").read_text()


def test_publish_script_reports_a_bad_eval_info_without_traceback(run, tmp_path):
    _, output_dir = run
    (tmp_path / "eval_info.json").write_text("[1, 2")
    done = subprocess.run([sys.executable, str(REPO / "scripts/push_to_dir.py"),
                           str(output_dir / "checkpoints/last/pretrained_model"), str(tmp_path / "published"),
                           "--eval-info", str(tmp_path / "eval_info.json")], capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert f"--eval-info {tmp_path / 'eval_info.json'} is not valid JSON" in done.stderr
    assert not (tmp_path / "published").exists()


def test_the_deprecated_hub_module_still_publishes(run, tmp_path):
    sys.modules.pop("lerobot_mate.hub", None)
    with pytest.warns(DeprecationWarning, match="lerobot_mate.publish"):
        from lerobot_mate.hub import publish_checkpoint as old_publish
    assert old_publish is publish_checkpoint


# --- training ---------------------------------------------------------------------------------------------


def test_nan_in_the_data_is_an_error_naming_the_feature(tmp_path):
    root = video_dataset(tmp_path / "data")
    data = root / "data/chunk-000/file-000.parquet"
    table = pq.read_table(data)
    actions = table.column("action").to_pylist()
    actions[3] = [float("nan"), 0.0]
    column = table.schema.get_field_index("action")
    pq.write_table(table.set_column(column, table.schema.field(column), pa.array(actions, table.schema.field(column).type)), data)
    inputs = digest(root)
    done = lerobot_train(root, tmp_path / "run", "--policy.type=mate", "--policy.use_tracks=false", "--steps=8",
                         "--policy.image_size=32", "--policy.patch_size=8", "--policy.n_obs_steps=2")  # fmt: skip
    assert done.returncode != 0
    assert "`action` contains NaN or inf values" in done.stderr
    assert digest(root) == inputs


def test_interrupted_training_resumes_and_a_finished_run_says_so(run, tmp_path):
    dataset, first_run = run
    output_dir = copy_tree(first_run, tmp_path / "run")
    inputs = digest(dataset)
    config = output_dir / "checkpoints/last/pretrained_model/train_config.json"
    assert finished_run_message(output_dir, 4) is None  # step 2 of 4: resuming trains
    resumed = lerobot_train(dataset, output_dir, f"--config_path={config}", "--resume=true", "--steps=4")
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert json.loads((output_dir / "checkpoints/last/training_state/training_step.json").read_text())["step"] == 4
    message = finished_run_message(output_dir, 4)
    assert message and "step 4" in message and "--steps=4" in message and str(output_dir) in message
    # resuming the finished run through plain lerobot-train says so in its log, and trains nothing
    finished = output_dir / "checkpoints/last/training_state/training_step.json"
    before = finished.stat().st_mtime_ns
    again = lerobot_train(dataset, output_dir, f"--config_path={config}", "--resume=true", "--steps=4")
    assert again.returncode == 0, again.stderr[-3000:]
    assert "already finished" in again.stdout + again.stderr and "--steps=4" in again.stdout + again.stderr
    assert finished.stat().st_mtime_ns == before
    assert digest(dataset) == inputs


# --- output folders and env teardown -----------------------------------------------------------------------


def test_atomic_output_dir_keeps_the_previous_folder_on_failure(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    (target / "meta").mkdir()
    (target / "meta" / "info.json").write_text("{}")
    previous = digest(target)
    with pytest.raises(RuntimeError, match="boom"), atomic_output_dir(target, overwrite=True) as staging:
        staging.mkdir()
        (staging / "half").write_text("partial")
        raise RuntimeError("boom")
    assert digest(target) == previous and siblings(target) == ["out"]


def test_a_failed_evaluation_ends_with_our_error_not_egl_teardown(tmp_path):
    """Envs left open by an exception close before mujoco terminates EGL, so the error is the last output."""
    script = (
        "from lerobot_mate.envs.mw_suite import MWSuiteEnv\n"
        "from lerobot_mate.envs.pingpong.pingpong import make_pingpong_env\n"
        "pingpong = make_pingpong_env(observation_width=16, observation_height=16)\n"
        "pingpong.reset(seed=0)\n"
        "suite = MWSuiteEnv('reach-v3', image_size=16, n_ground_truth_points=0)\n"
        "suite.reset(seed=0)\n"
        "raise KeyError('observation.images.gripper')\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env={**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO)})  # fmt: skip
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1] == "KeyError: 'observation.images.gripper'"
    assert "EGL" not in done.stderr and "Exception ignored" not in done.stderr
