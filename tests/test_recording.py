"""Recording expert rollouts as LeRobotDatasets: the tiny MetaWorld suite, determinism, overwrite safety,
atomic outputs."""

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_mate.envs.mw_suite import MWSuiteEnv, make_mw_expert
from lerobot_mate.recording import (
    check_output_dir,
    episode_seed,
    load_ground_truth,
    record_expert_datasets,
    rollout,
)

REPO = Path(__file__).resolve().parents[1]
TASK = "button-press-v3"
make_env = functools.partial(MWSuiteEnv, image_size=64, n_ground_truth_points=16)


@pytest.fixture(scope="module")
def tiny_suite(tmp_path_factory):
    root = tmp_path_factory.mktemp("suite")
    record = functools.partial(
        record_expert_datasets, make_env, make_mw_expert, [TASK], root, "tiny", n_demos=2, n_videos=2
    )
    return root, record, record()


def test_tiny_suite_loads_back(tiny_suite):
    root, _, _ = tiny_suite
    demos = LeRobotDataset("local/tiny_demos", root=root / "tiny_demos")
    videos = LeRobotDataset("local/tiny_videos", root=root / "tiny_videos")
    assert demos.meta.total_episodes == 2 and videos.meta.total_episodes == 2
    assert demos.fps == 80  # the env's control rate
    assert ACTION in demos.meta.features
    assert ACTION not in videos.meta.features  # stage 1 cannot read actions it does not have
    frame = demos[0]
    assert frame["observation.images.corner"].shape == (3, 64, 64)
    assert frame["observation.images.gripper"].shape == (3, 64, 64)
    assert frame[OBS_STATE].shape == (4,) and frame[ACTION].shape == (4,)
    assert frame["task"] == "Press a button"
    # Ground truth: one row per frame, in the documented sidecar layout.
    episode = videos.meta.episodes[1]
    ground_truth = load_ground_truth(videos.root, 1)
    assert sorted(ground_truth) == ["corner", "gripper"]
    xy, visible = ground_truth["corner"]
    assert xy.shape == (episode["length"], 16, 2) and visible.shape == (episode["length"], 16)


def test_existing_datasets_are_not_overwritten(tiny_suite):
    root, record, _ = tiny_suite
    with pytest.raises(FileExistsError, match="tiny_demos"):
        record()


def test_overwrite_refuses_folders_that_are_not_datasets(tmp_path):
    (tmp_path / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a LeRobotDataset"):
        check_output_dir(tmp_path, overwrite=True)
    assert (tmp_path / "notes.txt").exists()


def test_rollouts_are_deterministic():
    env = make_env(TASK)
    expert = make_mw_expert(env)
    episodes = [rollout(env, expert, episode_seed(3, TASK, "demos", 0), 0.1, TASK, True) for _ in range(2)]
    other = rollout(env, expert, episode_seed(3, TASK, "demos", 1), 0.1, TASK, True)
    env.close()
    first, again = episodes
    assert first.success and len(first.frames) == len(again.frames)
    for a, b in zip(first.frames, again.frames, strict=True):
        np.testing.assert_array_equal(a[ACTION], b[ACTION])
        np.testing.assert_array_equal(a["observation.images.corner"], b["observation.images.corner"])
    # Another attempt number is another seed: the button starts elsewhere.
    assert not np.array_equal(
        first.frames[0]["observation.images.corner"], other.frames[0]["observation.images.corner"]
    )


@pytest.mark.parametrize(
    "script, flags",
    [
        ("make_metaworld_dataset.py", ["--tasks", "reach-v3", "--image_size", "32", "--n_ground_truth_points", "0"]),
        ("make_pingpong_dataset.py", ["--image_size", "32"]),
    ],
)
def test_recording_scripts_write_and_summarise_the_datasets(tmp_path, script, flags):
    """The README's dataset commands, end to end: one demo, no videos."""
    done = subprocess.run(
        [sys.executable, str(REPO / "scripts" / script), f"--root={tmp_path}", "--name=cli",
         "--n_demos=1", "--n_videos=0", *flags],
        capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"demos: {tmp_path / 'cli_demos'} (1 episodes," in done.stdout
    assert (tmp_path / "cli_demos" / "meta" / "info.json").is_file()
    # Known-harmless third-party lines stay out of the progress bar; no staging folder is left behind.
    for noise in ("moov atom", "Constant(s) may be too high", "EGL"):
        assert noise not in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cli_demos"]


def test_a_failed_recording_keeps_the_previous_datasets(tiny_suite):
    root, record, _ = tiny_suite
    def contents():
        return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}

    before = contents()

    def broken_expert(env):
        raise RuntimeError("expert crashed")

    with pytest.raises(RuntimeError, match="expert crashed"):
        record_expert_datasets(make_env, broken_expert, [TASK], root, "tiny", n_demos=2, n_videos=2, overwrite=True)
    assert contents() == before and sorted(p.name for p in root.iterdir()) == ["tiny_demos", "tiny_videos"]


def test_the_placement_check_replays_the_recorded_demos_and_refuses_other_settings(tiny_suite, tmp_path, monkeypatch):
    """scripts/placement_coverage.py reads where each demo started by replaying the recording; it checks the replay
    against the dataset and names the dataset when the recording's settings were different."""
    import runpy

    root, _, _ = tiny_suite
    seeds = list(range(1000, 1006))
    cell = tmp_path / "cell.json"
    cell.write_text(json.dumps({"per_episode": {TASK: {"seeds": seeds, "success": [1, 1, 0, 1, 0, 0]}}}))
    output = tmp_path / "placements.json"

    def run(*flags):
        monkeypatch.setattr(sys, "argv", ["placement_coverage.py", "--cells", str(cell), "--n_demos=2",
                                          f"--demos_root={root / 'tiny_demos'}", f"--output={output}", *flags])
        runpy.run_path(str(REPO / "scripts" / "placement_coverage.py"), run_name="__main__")

    run()
    result = json.loads(output.read_text())["tasks"][TASK]
    demos = LeRobotDataset("local/tiny_demos", root=root / "tiny_demos")
    assert result["demo_lengths"] == [demos.meta.episodes[i]["length"] for i in range(2)]
    placements = np.array(result["demo_placements"])
    assert placements.shape == (2, 5) and not np.array_equal(placements[0], placements[1])
    assert len(result["nearest_demo_m"]) == len(seeds) and len(result["groups"]) == 1
    with pytest.raises(SystemExit, match="tiny_demos: the replay does not reproduce"):
        run("--record_seed=1")
