"""The benchmark grid on its toy profile, the report, and the pictures (routing, predicted tracks)."""

import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from test_mate_track import tiny_config

from bench.grid import (EVAL_SEED_START, PROFILES, VALIDATION_SEED_START, VARIANTS, Grid, Suite, _suites,
                        added_flags, checkpoint_every, evaluation_flags)
from bench.report import load_cells, load_track_models, load_track_reliance, render_report
from bench.routing_analysis import (
    MODALITIES,
    expert_share_by_modality,
    image_agreement_by_patch_change,
    plot_expert_share,
    plot_routing,
    routing_position_agreement,
)
from lerobot_mate.moe import MoEConfig
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy

REPO = Path(__file__).resolve().parents[1]


def test_toy_cell_writes_json_skips_on_rerun_and_renders(tmp_path):
    pytest.importorskip("metaworld")
    messages = []
    grid = Grid(work=tmp_path / "work", cells=tmp_path / "cells", log=messages.append)
    cell = grid.run_cell("metaworld", PROFILES["toy"], "mate", seed=0)
    path = grid.cell_path("metaworld", "toy", "mate", 0)
    saved = json.loads(path.read_text())
    assert saved == cell
    assert set(saved["per_task_success"]) == {"reach-v3"} and 0 <= saved["success"] <= 100
    assert saved["routing"]["route_load"] > 0 and saved["train_seconds"]["track_model"] > 0
    # per episode, on the shared evaluation seeds: success, and steps to success (None: never) within the horizon
    episode = saved["per_episode"]["reach-v3"]
    assert episode["seeds"] == [EVAL_SEED_START] and episode["success"][0] in (0, 1)
    assert 100 * episode["success"][0] == saved["per_task_success"]["reach-v3"]
    steps = episode["steps_to_success"][0]
    assert (steps is None) == (episode["success"][0] == 0) and (steps is None or 1 <= steps <= 10)
    # ... and its maximum reward, as lerobot-eval reported it
    (eval_info,) = (tmp_path / "work").glob("**/eval/reach-v3/eval_info.json")
    assert episode["max_reward"] == json.loads(eval_info.read_text())["per_task"][0]["metrics"]["max_rewards"]
    assert saved["track_moe"]["router"] == "cosine" and saved["eval_seeds"] == {"start": EVAL_SEED_START, "count": 1}
    # stage 1's direct metric: the trajectory model's track error on held-out videos, with its picture
    track_error = saved["track_error"]
    assert track_error["all"]["n_errors"] > 0 and 0 <= track_error["all"]["median_px"] <= track_error["all"]["p90_px"]
    assert Path(track_error["file"]).with_suffix(".png").is_file() and "heldout" in track_error["dataset_root"]

    stamp = path.stat().st_mtime_ns
    messages.clear()
    grid.run_cell("metaworld", PROFILES["toy"], "mate", seed=0)
    assert path.stat().st_mtime_ns == stamp and any("skipped" in m for m in messages)

    # each training seed has its own trajectory model (seed 0's is reused), so the seeds' spread includes stage 1's
    seed0_dir, _, _ = grid.track_model("metaworld", PROFILES["toy"], "mate", seed=0)
    seed1_dir, _, _ = grid.track_model("metaworld", PROFILES["toy"], "mate", seed=1)
    assert seed1_dir != seed0_dir and json.loads((seed1_dir / "train_config.json").read_text())["seed"] == 1
    weights = [load_file(str(d / "model.safetensors")) for d in (seed0_dir, seed1_dir)]
    assert any(not torch.equal(weights[0][k], weights[1][k]) for k in weights[0])

    report = render_report(load_cells(tmp_path / "cells"))
    assert "Table 2 layout" in report and "| mate |" in report and "59.67" in report and "paired protocol" in report
    assert "Trajectory models on held-out videos" in report and "| mate | " in report.split("held-out videos")[1]

    # a toy learning curve on the same recordings: a checkpoint per step, each on the validation seeds, resumable
    curve = replace(PROFILES["toy"], name="toy_curve", stage1_from="toy", curve_steps=(1, 2), validation_episodes=2)
    points = grid.run_curve("metaworld", curve, "bc", seed=0)
    assert [p["policy_steps"] for p in points] == [1, 2]
    assert points[0]["per_episode"]["reach-v3"]["seeds"] == [VALIDATION_SEED_START, VALIDATION_SEED_START + 1]
    assert 0 < points[0]["policy_minutes"] < points[1]["policy_minutes"]
    point_file = grid.curve_point_path("metaworld", "toy_curve", "bc", 0, 2)
    stamp = point_file.stat().st_mtime_ns
    assert grid.run_curve("metaworld", curve, "bc", seed=0) == points and point_file.stat().st_mtime_ns == stamp

    # a profile that evaluates another's stage-2 runs (as cpu_paired does cpu_curves'): no training of its own;
    # its evaluation-only flags reach lerobot-eval (cpu_curves_track_every4's)
    evaluator = replace(PROFILES["toy"], name="toy_eval", stage1_from="toy", policies_from="toy",
                        eval_policy_flags=("--policy.track_update_every=2",))
    messages.clear()
    evaluated = grid.run_cell("metaworld", evaluator, "mate", seed=0)
    assert evaluated["train_seconds"] == cell["train_seconds"] and evaluated["per_episode"]["reach-v3"]["success"]
    assert any("eval_episodes.py" in m and "--policy.track_update_every=2" in m for m in messages)
    assert not (tmp_path / "work" / "metaworld_toy_eval" / "cells" / "mate_seed0" / "train").exists()

    # a stage-1 arm (simulator labels, another learning rate): its trajectory model trained beside the preset's
    # on labels of its own, judged in the report's stage-1 table
    toy = PROFILES["toy"]
    arm = replace(toy, name="toy_sim", stage1_from="toy", track_arm="sim", tracker="sim",
                  track_flags=(*toy.track_flags, "--policy.optimizer_lr=0.001"))  # fmt: skip
    record = grid.run_track_model("metaworld", arm, "mate")
    assert record["changes"] == ["optimizer_lr=0.001", "labels lk -> sim"] and record["train_minutes"] > 0
    assert Path(record["track_error"]["file"]).parent.name == "mate_sim" and record["track_error"]["all"]["n_errors"]
    labels = tmp_path / "work" / "metaworld_toy" / "data" / "metaworld_videos_tracks_sim"
    assert (labels / "meta" / "info.json").is_file()
    assert grid.run_track_model("metaworld", arm, "mate") == record  # written once
    report = render_report([], track_models=load_track_models(tmp_path / "cells"))
    assert "trajectory models trained alone (stage 1 of `toy`" in report
    assert "| mate | `optimizer_lr=0.001`, `labels lk -> sim` | 2 |" in report
    with pytest.raises(ValueError, match="track_arm"):  # sim-labelled models must not overwrite the LK ones
        replace(arm, track_arm="")
    # an arm on LK labels with other settings (which points the pool keeps): labels and models of its own
    points = replace(toy, name="toy_points", stage1_from="toy", track_arm="points",
                     label_settings=(("n_random_queries", 16), ("min_motion", 0.05)))  # fmt: skip
    record = grid.run_track_model("metaworld", points, "mate")
    assert record["changes"] == ["labels n_random_queries=16", "labels min_motion=0.05"]
    assert Path(record["track_error"]["file"]).parent.name == "mate_points"
    assert (labels.parent / "metaworld_videos_tracks_n_random_queries16_min_motion0.05" / "meta" / "info.json").is_file()
    with pytest.raises(ValueError, match="track_arm"):
        replace(points, track_arm="")

    # the cell's policy, rolled out with its predicted tracks drawn: one video per camera and episode
    policy = tmp_path / "work" / "metaworld_toy" / "cells" / "mate_seed0" / "train" / "checkpoints" / "last"
    out = tmp_path / "tracks_video"
    flags = ["--env.type=mwsuite", "--env.task=reach-v3", "--env.image_size=32", "--env.episode_length=6"]
    subprocess.run([sys.executable, str(REPO / "scripts" / "render_policy_tracks.py"),
                    f"--policy.path={policy / 'pretrained_model'}", *flags, "--eval.n_episodes=1",
                    "--eval.batch_size=1", f"--output_dir={out}", "--scale=2"], check=True)  # fmt: skip
    assert json.loads((out / "render_tracks.json").read_text())["reach-v3_episode0"]["steps"] == 6
    for camera in ("corner", "gripper"):
        frames = iio.imread(out / f"reach-v3_episode0_{camera}.mp4")
        assert frames.shape == (6, 64, 64, 3)

    from bench.placements import placement, tool_and_object
    from lerobot_mate.envs.mw_suite import MWSuiteEnv

    # the same policy's approach to the object, step by step, beside the demos replayed from the recording's seeds
    # (checked against the recorded demos' lengths); three episodes in batches of two, on the grid's env seeds
    approach_file = tmp_path / "approach.json"
    subprocess.run([sys.executable, str(REPO / "scripts" / "probe_approach.py"),
                    f"--policy.path={policy / 'pretrained_model'}", *flags, "--eval.n_episodes=3",
                    "--eval.batch_size=2", f"--seed={EVAL_SEED_START}", "--n_demos=2",
                    f"--demos_root={tmp_path / 'work' / 'metaworld_toy' / 'data' / 'metaworld_demos'}",
                    f"--output={approach_file}"], check=True)  # fmt: skip
    probed = json.loads(approach_file.read_text())
    env = MWSuiteEnv(task="reach-v3", image_size=32, n_ground_truth_points=0)
    for offset, episode in enumerate(probed["episodes"]):  # each starts where a reset with its seed does (in mm)
        env.reset(seed=EVAL_SEED_START + offset)
        assert episode["seed"] == EVAL_SEED_START + offset
        assert episode["tool_and_object_m"][0] == pytest.approx(tool_and_object(env).tolist(), abs=5e-4)
        assert episode["goal_m"] == pytest.approx(placement(env.metaworld_obs)[2:].tolist(), abs=5e-4)
        assert episode["success"] or len(episode["tool_and_object_m"]) == 6 + 1  # the reset, then every step
        # reach's object stays put: every step, the last included, is this episode's, not the next one's reset
        start = episode["tool_and_object_m"][0][3:]
        assert all(step[3:] == pytest.approx(start, abs=2e-3) for step in episode["tool_and_object_m"])
    env.close()
    assert probed["summary"]["policy"]["episodes"] == 3 and probed["summary"]["demos"]["episodes"] == 2
    assert probed["summary"]["demos"]["success"]["percent"] == 100.0
    assert set(probed["placement_gain"]["policy"]["30"]) == {"x", "y"}
    assert probed["goal_gain"]["demos"]["median_end_to_goal_m"] >= 0.0 and "gain" in probed["goal_gain"]["policy"]["x"]


def fake_suite(recorded: list[str], seconds: float = 0.0) -> Suite:
    """A suite whose recording writes empty datasets in ``seconds`` and notes the recording profile's name."""

    def record(root, name, tasks, profile):
        recorded.append(profile.name)
        time.sleep(seconds)
        for split in ("demos", "videos", "videos_tracks"):
            (root / f"{name}_{split}" / "meta").mkdir(parents=True)
            (root / f"{name}_{split}" / "meta" / "info.json").write_text("{}")

    return Suite("fake", ("task",), record, env_flags=lambda task, profile: [])


def test_grids_side_by_side_record_a_suite_once(tmp_path):
    """Two grid runs sharing a work folder (benchmarks/run_cpu_grid.sh): one records, the other waits and reuses."""
    recorded = []
    suite = fake_suite(recorded, seconds=0.5)  # long enough for the second grid to reach the same stage
    grids = [Grid(work=tmp_path, cells=tmp_path / "cells", log=lambda message: None) for _ in range(2)]
    with ThreadPoolExecutor(2) as pool:
        paths = list(pool.map(lambda grid: grid.datasets(suite, PROFILES["toy"]), grids))
    assert recorded == ["toy"] and paths[0] == paths[1]


def test_demo_runs_its_variants_side_by_side_and_prints_the_table(tmp_path):
    """The README's main job (``make demo``) on the toy profile: both variants' cells, their report and the table."""
    pytest.importorskip("metaworld")
    work = tmp_path / "demo"
    result = subprocess.run([sys.executable, str(REPO / "scripts" / "demo.py"), "--profile", "toy", "--work", str(work)],
                            capture_output=True, text=True, timeout=600)  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    rows = [line for line in result.stdout.splitlines() if line.startswith("| ")]
    assert [row.split(" | ")[0] for row in rows] == ["| variant", "| mate", "| bc"] and "reach-v3" in rows[0]
    assert "over 1 episodes per task (one episode = 100 points)" in result.stdout
    assert result.stdout.count("[grid] recording metaworld") == 1  # the variants share one recording
    assert {p.name for p in (work / "cells").glob("*.json")} == {"metaworld__toy__mate__seed0.json",
                                                               "metaworld__toy__bc__seed0.json"}
    assert "| mate |" in (work / "RESULTS.md").read_text()


def test_eval_workers_evaluate_a_cells_tasks_side_by_side_and_keep_their_order(tmp_path):
    """With eval_workers=2 two tasks' evaluations run at once (each is its own lerobot-eval process); the
    results come back keyed by task in the suite's order, whichever finishes first."""
    running, at_once = [], []

    class TimedGrid(Grid):
        def evaluate(self, policy_dir, suite, task, profile, seed_start, episodes, out):
            running.append(task)
            time.sleep(0.3 if task == "first" else 0.1)
            at_once.append(len(running))
            running.remove(task)
            return {"success": [task == "first"], "out": str(out)}

    grid = TimedGrid(work=tmp_path, cells=tmp_path / "cells", log=lambda message: None, eval_workers=2)
    results = grid.evaluate_tasks(Path("policy"), None, ("first", "second"), PROFILES["toy"], 0, 1, tmp_path / "eval")
    assert list(results) == ["first", "second"] and results["first"]["success"] == [True]
    assert results["second"]["out"] == str(tmp_path / "eval" / "second") and max(at_once) == 2


def test_evaluation_only_flags_go_to_mate_checkpoints_not_to_act_or_diffusion(tmp_path):
    """cpu_paired_track_every4 may evaluate every row: ACT and Diffusion have no track_update_every field, so
    lerobot-eval would refuse the flag; they are evaluated as they are."""
    profile = PROFILES["cpu_paired_track_every4"]
    for policy_type, expected in (("mate", ("--policy.track_update_every=4",)), ("act", ()), ("diffusion", ())):
        (tmp_path / policy_type).mkdir()
        (tmp_path / policy_type / "config.json").write_text(json.dumps({"type": policy_type}))
        assert evaluation_flags(tmp_path / policy_type, profile) == expected


def test_profiles_share_stage1_and_stage2_runs_only_when_they_train_alike(tmp_path):
    """cpu_curves trains on cpu_paired's recordings and trajectory models; cpu_paired evaluates the curve runs'
    final checkpoints; a profile that trains otherwise cannot claim another's runs."""
    cpu, curves = PROFILES["cpu_paired"], PROFILES["cpu_curves"]
    assert curves.stage1_name == "cpu_paired" and Grid.training_profile(cpu) is curves
    assert Grid.training_profile(curves) is curves and curves.policy_steps == max(curves.curve_steps)
    with pytest.raises(ValueError, match="policy_steps"):
        Grid.training_profile(replace(cpu, policy_steps=400))
    for profile in PROFILES.values():  # each profile that evaluates another's runs trains as that one does
        assert Grid.training_profile(profile).policies_from is None, profile.name
    recorded = []
    suite = fake_suite(recorded)
    grid = Grid(work=tmp_path, cells=tmp_path / "cells", log=lambda message: None)
    with pytest.raises(ValueError, match="train differently: policy_steps"):  # before anything is recorded
        grid.train_policy(suite, replace(cpu, policy_steps=400), VARIANTS["mate"], seed=0)
    assert recorded == []
    toy_long = replace(PROFILES["toy"], name="toy_long", stage1_from="toy")
    assert grid.datasets(suite, PROFILES["toy"]) == grid.datasets(suite, toy_long)
    assert recorded == ["toy"]
    assert grid.track_model_dir(suite, toy_long, "mate") == grid.track_model_dir(suite, PROFILES["toy"], "mate")
    assert grid.cell_path("fake", "toy_long", "mate", 0) != grid.cell_path("fake", "toy", "mate", 0)


def test_study_arms_set_each_policy_field_once_and_train_on_their_stage1_arm(tmp_path):
    """An arm that changes a field its base profile sets replaces that flag (two values of one field would leave
    the run's setting to flag order); a stage-2 arm on a stage-1 arm trains on that arm's trajectory models."""
    for profile in PROFILES.values():
        for flags in (profile.policy_flags, profile.track_flags):
            fields = [flag.split("=", 1)[0] for flag in flags]
            assert len(fields) == len(set(fields)), (profile.name, fields)
    history = PROFILES["cpu_curves_history1_steps6400"]
    assert added_flags(history.policy_flags, PROFILES["cpu_curves"].policy_flags) == ["n_obs_steps=1"]
    grid = Grid(work=tmp_path, cells=tmp_path / "cells", log=lambda message: None)
    suite = fake_suite([])
    on_arm, arm = PROFILES["cpu_curves_track_lr1e3_steps1600"], PROFILES["cpu_track_lr1e3_steps1600"]
    assert grid.track_model_dir(suite, on_arm, "baseline") == grid.track_model_dir(suite, arm, "baseline")
    assert grid.track_model_dir(suite, on_arm, "baseline") != grid.track_model_dir(suite, PROFILES["cpu_curves"], "baseline")
    assert Grid.training_profile(PROFILES["cpu_curves_track_lr1e3_steps1600_track_every150"]) is on_arm


def readme_recipe_commands() -> tuple[str, list[str]]:
    """The grid profile the README's 10-demo recipe names, and the recipe's shell commands (continuations joined)."""
    text = (REPO / "README.md").read_text()
    section = text[text.index("**Train the measured 10-demo recipe**"):text.index("## Table tennis")]
    (profile,) = {word for word in section.split() if word.startswith("cpu_paired")}
    commands = [line.strip() for block in section.split("```bash")[1:] for line in
                block.split("```")[0].replace("\\\n", " ").splitlines() if line.strip()]  # fmt: skip
    return profile, commands


def flag_values(words) -> dict[str, float | str]:
    """``--name=value`` words as name -> value (a number where the value reads as one: 0 and 0.0 are the same)."""
    values = {}
    for word in words:
        if word.startswith("--") and "=" in word:
            name, value = word[2:].split("=", 1)
            try:
                values[name] = float(value)
            except ValueError:
                values[name] = value
    return values


def test_the_readme_recipe_trains_and_evaluates_as_the_grid_cell_it_names():
    """A user who copies the README's recipe gets the runs behind its quoted success figure."""
    name, commands = readme_recipe_commands()
    profile = PROFILES[name]
    record, _, stage1, stage2, evaluate = commands[:5]
    recorded = flag_values(record.split())
    assert {"n_demos": profile.n_demos, "n_videos": profile.n_videos, "image_size": profile.image_size}.items() \
        <= recorded.items()
    assert "lerobot_mate.presets mate)" in stage1
    expected_stage1 = flag_values([*profile.track_flags, f"--steps={profile.track_steps}",
                                   f"--batch_size={profile.batch_size}"])  # fmt: skip
    stage1_flags = flag_values(stage1.split())
    assert expected_stage1.items() <= stage1_flags.items()
    expected_stage2 = flag_values([*profile.policy_flags, f"--steps={profile.policy_steps}",
                                   f"--batch_size={profile.batch_size}"])  # fmt: skip
    trained = flag_values(stage2.split())
    assert expected_stage2.items() <= trained.items() and trained["policy.type"] == "mate"
    assert trained["policy.track_model_path"].startswith(stage1_flags["output_dir"] + "/")
    evaluated = flag_values(evaluate.split())
    expected_eval = flag_values([*profile.eval_policy_flags, f"--env.image_size={profile.image_size}",
                                 f"--env.episode_length={profile.episode_length}", f"--seed={EVAL_SEED_START}",
                                 f"--eval.n_episodes={profile.eval_episodes}",
                                 f"--eval.batch_size={profile.eval_batch_size}", "--env.type=mwsuite"])
    assert evaluated["policy.path"].startswith(trained["output_dir"] + "/")
    assert expected_eval.items() <= evaluated.items()


def cell(variant: str, seed: int, success: float, profile: str = "cpu", policy_steps: int = 400) -> dict:
    """A finished MetaWorld cell with the fields the report reads."""
    return {
        "suite": "metaworld", "profile": {"name": profile, "policy_steps": policy_steps}, "variant": variant,
        "seed": seed,
        "per_task_success": {"reach-v3": success}, "success": success, "eval_episodes_per_task": 5,
        "train_seconds": {"track_model": 60.0, "policy": 60.0}, "routing": {}, "machine": {}, "command": "grid",
    }  # fmt: skip


def test_report_judges_old_protocol_cells_on_their_rates_and_labels_them():
    """Cells with per-task rates only still load: their episodes are rebuilt from the rates, drawn unpaired."""

    def report(mate: tuple[float, ...], baseline: tuple[float, ...]) -> str:
        return render_report([*(cell("mate", s, v) for s, v in enumerate(mate)),
                              *(cell("baseline", s, v) for s, v in enumerate(baseline))])  # fmt: skip

    close = report(mate=(20.0, 40.0), baseline=(0.0, 20.0))
    assert "profile `cpu` (old protocol" in close and "unmatched presets" in close
    assert "**not resolved** (mate - baseline = +20.0 points, 95% interval [" in close
    assert "2 seed(s) x 5 episodes per task, episodes unpaired (old protocol))" in close
    assert "**holds** (mate - baseline = +100.0 points, 95% interval [+100.0, +100.0]" in report(
        mate=(100.0, 100.0), baseline=(0.0, 0.0))
    one_seed = report(mate=(100.0,), baseline=(0.0, 0.0))
    assert "1 seed(s) x 5 episodes per task, episodes unpaired (old protocol); one training seed, so the seed " \
           "spread is not in the interval)" in one_seed
    assert "training seed, so the seed spread" not in close


def test_report_compares_budgets_over_the_seeds_run_at_each():
    long = {"profile": "cpu_long", "policy_steps": 1600}
    cells = [cell("bc", 0, 20.0), cell("bc", 1, 40.0), cell("bc", 0, 30.0, **long), cell("mate", 0, 10.0)]
    report = render_report(cells)
    assert "| variant | `cpu` (400 policy steps) | `cpu_long` (1600 policy steps) | seeds |" in report
    assert "| bc | 20.0 | 30.0 | 0 |" in report  # seed 1 ran at one budget only
    assert "| mate | 10.0 |" not in report.split("each training budget")[1]


def track_model_record(preset: str, arm: str, per_video: list[float], changes: tuple[str, ...] = (),
                       moving: list[float] | None = None) -> dict:  # fmt: skip
    """A stage-1 record of Grid.run_track_model with the fields the report reads: held-out error over all cameras
    (``per_video``; ``moving``: over the moving point-steps) and of its one camera, 1 px below it on every video."""
    corner = [e - 1.0 for e in per_video]
    error = {"median_px": 1.0, "p90_px": 2.0, "mean_px": float(np.mean(per_video)), "zero_motion_median_px": 0.5,
             "zero_motion_p90_px": 3.0, "zero_motion_mean_px": 1.5, "n_errors": 10,
             "per_episode_mean_px": dict(enumerate(per_video))}  # fmt: skip
    if moving is not None:
        error.update({"moving_min_px": 2.0, "moving_fraction": 0.25, "moving_median_px": 4.0, "moving_p90_px": 6.0,
                      "moving_mean_px": float(np.mean(moving)), "moving_zero_motion_median_px": 3.5,
                      "moving_zero_motion_p90_px": 5.5, "moving_zero_motion_mean_px": 4.5,
                      "per_episode_moving_mean_px": dict(enumerate(moving))})  # fmt: skip
    return {"suite": "metaworld", "stage1": "cpu_paired", "preset": preset, "track_arm": arm, "track_steps": 400,
            "changes": list(changes), "train_minutes": 9.0,
            "track_error": {"all": error, "corner": {**error, "per_episode_mean_px": dict(enumerate(corner))},
                            "dataset_root": "heldout", "file": "track_error.json"}}  # fmt: skip


def test_stage1_table_pairs_each_model_with_its_reference_over_the_held_out_videos():
    lr = ("optimizer_lr=0.001",)
    baseline = track_model_record("baseline", "", [2.0, 3.0, 4.0, 5.0])
    faster = track_model_record("baseline", "lr1e3", [1.0, 2.0, 3.0, 4.0], lr)  # 1 px better on every video
    mate = track_model_record("mate", "", [2.5, 2.0, 4.5, 5.0])  # +0.5, -1, +0.5, 0: no consistent sign
    mate_faster = track_model_record("mate", "lr1e3", [1.5, 2.5, 3.5, 4.5], lr)  # +0.5 over the faster baseline
    report = render_report([], track_models=[mate_faster, mate, faster, baseline])

    def row(prefix: str) -> str:
        return next(line for line in report.splitlines() if line.startswith(prefix))

    assert row("| baseline | none | 400 | 9 |").endswith("|  |  |")  # the reference of both columns
    assert row("| baseline | `optimizer_lr=0.001` |").endswith(
        "| -1.00 [-1.00, -1.00] (4 videos): lower; corner -1.00 [-1.00, -1.00] |  |")  # all cameras, then each
    assert row("| mate | none |").endswith(
        "|  | +0.00 [-0.62, +0.50] (4 videos): not resolved; corner +0.00 [-0.62, +0.50] |")
    # the change against mate unchanged (-0.5 on average, mixed), the preset against the baseline with the same change
    changed, preset = row("| mate | `optimizer_lr=0.001` |").split(" | ")[-2:]
    assert changed.startswith("-0.50 [") and "(4 videos): not resolved; corner -0.50 [" in changed
    assert preset == "+0.50 [+0.50, +0.50] (4 videos): higher; corner +0.50 [+0.50, +0.50] |"


def test_stage1_table_on_moving_points_pairs_the_moving_means():
    baseline = track_model_record("baseline", "", [2.0, 3.0], moving=[5.0, 6.0])
    mate = track_model_record("mate", "", [2.0, 3.0], moving=[4.0, 5.0])  # the same overall, 1 px better moving
    mate["track_error"]["all"].update(grid_frame_spread_px=0.25, grid_motion_px=1.5)
    report = render_report([], track_models=[mate, baseline])
    moving = report.split("On the moving point-steps only (the truth over 2 px")[1]
    row = next(line for line in moving.splitlines() if line.startswith("| mate | none |"))
    assert "| 25%, 4.50 (4.50) |" in row and "| 4.00 / 6.00 (3.50 / 5.50) | 0.25 / 1.50 |" in row
    assert "| 4.00 / 6.00 (3.50 / 5.50) | - |" in next(line for line in moving.splitlines()
                                                      if line.startswith("| baseline | none |"))  # measured before it
    assert row.endswith("| -1.00 [-1.00, -1.00] (2 videos): lower; corner -1.00 [-1.00, -1.00] |")
    older = track_model_record("baseline", "", [2.0, 3.0])  # records from before the moving metric
    assert "On the moving point-steps" not in render_report([], track_models=[older])


def test_report_without_cells_says_so():
    assert "No finished cells yet" in render_report([])


def test_report_shows_each_track_reliance_probe_with_its_change_and_command(tmp_path):
    """scripts/probe_track_reliance.py's JSONs (benchmarks/track_reliance/) as a table: one row per probed policy."""
    rows = [{"condition": "predicted", "action_mse": 0.02, "change": [0.0, 0.0, 0.0]},
            {"condition": "zero motion", "action_mse": 0.03, "change": [0.01, 0.005, 0.015], "tracks_moved_px": 1.5},
            {"condition": "other sample", "action_mse": 0.02, "change": [0.0, -0.001, 0.001]}]
    (tmp_path / "mate_step3200.json").write_text(json.dumps({"samples": 640, "rows": rows, "command": "probe it"}))
    report = render_report([], track_reliance=load_track_reliance(tmp_path))
    assert ("| `mate_step3200` | 640 | 0.0200 | 1.50 px; 0.0300, +0.0100 [+0.0050, +0.0150] (+50%) | "
            "0.0200, +0.0000 [-0.0010, +0.0010] (+0%) |") in report
    assert "- command: `probe it`" in report and "does a guided policy read its tracks" in report
    assert "read its tracks" not in render_report([])


def test_plot_routing_draws_both_scores(tmp_path):
    for name, drift in (("with", 0.0), ("without", 0.2)):
        rows = [{"step": 10 * i, "route_load": 0.9 - drift * i / 20, "processed_load": 0.85 - drift * i / 20} for i in range(20)]
        (tmp_path / f"{name}.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    out = plot_routing({"T/N": tmp_path / "with.jsonl", "no T/N": tmp_path / "without.jsonl"}, tmp_path / "load.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_expert_share_by_modality_sums_to_one_per_modality(tmp_path):
    policy = MATETrackPolicy(tiny_config(MoEConfig(router="cosine", num_experts=4, top_k=2, sub_tokens=2)))
    shares = expert_share_by_modality(policy, torch.rand(3, 3, 32, 32), torch.randn(3, 384), torch.rand(3, 8, 2))
    assert shares.shape == (2, len(MODALITIES), 4)
    np.testing.assert_allclose(shares.sum(-1), 1.0, rtol=1e-6)
    assert plot_expert_share(shares, tmp_path / "experts.png").is_file()


def test_routing_position_agreement_is_one_when_every_frame_is_the_same_and_at_least_the_largest_share_otherwise():
    policy = MATETrackPolicy(tiny_config(MoEConfig(router="cosine", num_experts=4, top_k=2, sub_tokens=2)))
    same = routing_position_agreement(policy, torch.rand(1, 3, 32, 32).expand(6, -1, -1, -1),
                                      torch.randn(1, 384).expand(6, -1), torch.rand(1, 8, 2).expand(6, -1, -1))
    np.testing.assert_allclose(same, 1.0)
    inputs = torch.rand(6, 3, 32, 32), torch.randn(6, 384), torch.rand(6, 8, 2)
    agreement, shares = routing_position_agreement(policy, *inputs), expert_share_by_modality(policy, *inputs)
    assert agreement.shape == (2, len(MODALITIES)) and (agreement <= 1.0 + 1e-6).all()
    assert (agreement >= shares.max(-1) - 1e-6).all()  # per slot the modal expert holds at least the average share


def test_image_agreement_by_patch_change_bins_the_patches_that_differ_from_their_slots_usual_content():
    policy = MATETrackPolicy(tiny_config(MoEConfig(router="cosine", num_experts=4, top_k=2, sub_tokens=2)))
    images = torch.zeros(6, 3, 32, 32)
    images[0] = 1.0  # every patch of frame 0 differs by 1.0 from its slot's median (0)
    agreement, counts = image_agreement_by_patch_change(policy, images, torch.randn(1, 384).expand(6, -1),
                                                        torch.rand(1, 8, 2).expand(6, -1, -1))
    patches = policy.model.cfg.num_image_tokens
    assert counts.tolist() == [5 * patches, 0, 0, patches]
    np.testing.assert_allclose(agreement[:, 0], 1.0)  # five identical frames: the slot's usual expert every time
    assert np.isnan(agreement[:, 1:3]).all() and agreement.shape == (2, 4)


def test_toy_pingpong_cell_reports_the_return_rate(tmp_path):
    grid = Grid(work=tmp_path / "work", cells=tmp_path / "cells", log=lambda message: None)
    cell = grid.run_cell("pingpong", PROFILES["toy"], "bc", seed=0)
    assert list(cell["per_task_success"]) == ["pingpong_return"] and cell["eval_episodes_per_task"] == 1
    assert "Ping-pong return rate" in render_report([cell])


def test_every_stage2_run_checkpoints_each_curve_point_and_each_quarter_so_a_stopped_arm_resumes():
    """An arm evaluated at its full budget only (curve_steps = (3200,)) saved nothing before its end, so a stopped
    one started over; every run now has a checkpoint at least each quarter, and at every point of its curve."""
    assert checkpoint_every(3200, (3200,)) == 800
    assert checkpoint_every(3200, (200, 400, 800, 1600, 3200)) == 200 and checkpoint_every(6400, (3200, 6400)) == 1600
    for profile in PROFILES.values():
        every = checkpoint_every(profile.policy_steps, profile.curve_steps)
        assert every <= max(1, profile.policy_steps // 4) and all(step % every == 0 for step in profile.curve_steps)


def test_an_interrupted_training_resumes_and_its_seconds_include_the_part_before(tmp_path):
    """A grid stopped mid-training (the user's Ctrl-C, a lost machine) resumes from the last checkpoint, and the
    run's training minutes count the first part too: the curves and the equal-CPU-minutes peers rely on them."""
    pytest.importorskip("metaworld")
    import os
    import signal

    grid = Grid(work=tmp_path / "work", cells=tmp_path / "cells", log=lambda message: None)
    profile = PROFILES["toy"]
    demos, _ = grid.datasets(_suites()["metaworld"], profile)
    out, steps = tmp_path / "run" / "train", 6
    first = subprocess.Popen(  # the same call in a child process, killed once its second checkpoint is on disk
        [sys.executable, "-c", "import sys; from pathlib import Path; from bench.grid import Grid, PROFILES; "
         f"Grid(work=Path(sys.argv[1]), cells=Path(sys.argv[1])).train('mate', Path(sys.argv[2]), Path(sys.argv[3]), "
         f"{steps}, PROFILES['toy'], 0, ['--policy.use_tracks=false'], save_freq=1)", str(tmp_path / "work"),
         str(demos), str(out)], cwd=REPO, start_new_session=True, stdout=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 300
    while not (out / "checkpoints" / "000002" / "pretrained_model" / "train_config.json").is_file():
        assert first.poll() is None and time.monotonic() < deadline, "the first launch ended before its checkpoint"
        time.sleep(0.05)
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    timing = out.parent / "train_seconds.json"
    assert not timing.exists() and not (out / "checkpoints" / f"{steps:06d}").exists()
    launched = json.loads((out.parent / "train_launched.json").read_text())["launched"]
    before = (out / "checkpoints" / "last" / "pretrained_model" / "train_config.json").stat().st_mtime - launched

    started = time.perf_counter()
    checkpoint, seconds = grid.train("mate", demos, out, steps, profile, 0, ["--policy.use_tracks=false"], save_freq=1)
    resumed_part = time.perf_counter() - started
    assert (checkpoint.parent.resolve().name, json.loads(timing.read_text())["resumed"]) == (f"{steps:06d}", True)
    assert before > 0 and seconds == pytest.approx(before + resumed_part, abs=0.5)
    log = (out.parent / "train.log").read_text()  # both launches' output, the first not overwritten
    assert log.count("Start offline training") == 2

    # stopped after its last step but before its seconds were written: timed to its last checkpoint (both launches,
    # less the exit after it), not retrained
    timing.unlink()
    assert before + 0.5 * resumed_part < grid.train("mate", demos, out, steps, profile, 0, [], save_freq=1)[1] <= seconds
    record = json.loads(timing.read_text())
    assert (record["resumed"], record["from_checkpoint_time"]) == (True, True)
    assert (out.parent / "train.log").read_text().count("Start offline training") == 2
