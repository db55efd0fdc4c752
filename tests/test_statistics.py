"""bench/stats.py: hierarchical-bootstrap intervals, paired verdicts with known answers, and the power estimate."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench import stats
from bench.report import execution_table, render_report

REPO = Path(__file__).resolve().parents[1]
TASKS = ["button-press-v3", "drawer-open-v3"]


def bernoulli(p: float, shape=(3, 2, 50), seed=0) -> np.ndarray:
    return (np.random.default_rng(seed).random(shape) < p).astype(float)


def test_a_difference_too_large_to_miss_holds_and_its_mirror_is_reversed():
    ones, zeros = np.ones((3, 2, 50)), np.zeros((3, 2, 50))
    result = stats.compare(ones, zeros, ">", paired=True)
    assert result.verdict == "holds" and (result.difference.low, result.difference.high) == (100.0, 100.0)
    assert stats.compare(ones, zeros, "<", paired=True).verdict == "reversed"
    assert stats.compare(bernoulli(0.2), bernoulli(0.8, seed=1), ">", paired=True).verdict == "reversed"


def test_an_identical_pair_is_not_resolved_with_a_zero_width_paired_interval():
    x = bernoulli(0.5)
    result = stats.compare(x, x.copy(), ">", paired=True)
    assert result.verdict == "not resolved"
    assert (result.difference.mean, result.difference.low, result.difference.high) == (0.0, 0.0, 0.0)
    unpaired = stats.compare(x, x.copy(), ">", paired=False)  # the same data with its pairing ignored
    assert unpaired.verdict == "not resolved" and unpaired.difference.low < -3 and unpaired.difference.high > 3


def test_pairing_resolves_a_gap_that_the_same_episodes_unpaired_cannot():
    """Both variants solve the easy placements; a solves 3 more of 50 per task: a 6-point gap on every seed."""
    a, b = np.zeros((3, 2, 50)), np.zeros((3, 2, 50))
    a[:, :, :28], b[:, :, :25] = 1, 1
    paired, unpaired = (stats.compare(a, b, ">", paired=p) for p in (True, False))
    assert paired.difference.mean == pytest.approx(6.0)
    assert paired.verdict == "holds" and unpaired.verdict == "not resolved"


def test_the_interval_widens_with_seed_variance_not_only_episode_variance():
    """Same overall rate (50 %), once spread evenly over seeds and once all in one seed of two."""
    even = bernoulli(0.5, shape=(2, 2, 50))
    split = np.stack([np.ones((2, 50)), np.zeros((2, 50))])
    _, even_avg = stats.estimate(even)
    _, split_avg = stats.estimate(split)
    assert split_avg.mean == 50.0 and split_avg.low == 0.0 and split_avg.high == 100.0
    assert even_avg.high - even_avg.low < 25


def test_old_cells_expand_their_rates_into_episodes_and_bad_shapes_name_the_variant():
    old = {"variant": "mate", "per_task_success": {"reach-v3": 40.0}, "eval_episodes_per_task": 5}
    assert stats.episode_successes(old, "reach-v3").tolist() == [1, 1, 0, 0, 0]
    other = {**old, "eval_episodes_per_task": 10}
    with pytest.raises(ValueError, match="'mate'.*episodes per task"):
        stats.success_array([old, other], ["reach-v3"])


def test_detectable_gap_shrinks_with_seeds_and_episodes_and_seeds_needed_agrees():
    spread = stats.Spread(seed_sd=0.05, episode_var=0.25, groups=1)
    gaps = [stats.detectable_gap(spread, s, 50, 5) for s in (3, 10, 30)]
    assert gaps[0] > gaps[1] > gaps[2]
    assert stats.detectable_gap(spread, 3, 100, 5) < stats.detectable_gap(spread, 3, 20, 5)
    needed = stats.seeds_needed(spread, 5.0, 50, 5)
    assert stats.detectable_gap(spread, needed, 50, 5) <= 5.0 < stats.detectable_gap(spread, needed - 1, 50, 5)
    # no seed spread: only the episode term, 2.80 * sqrt(2 * 0.25 / (seeds * tasks * episodes))
    assert stats.detectable_gap(stats.Spread(0.0, 0.25, 1), 1, 50, 5) == pytest.approx(100 * 2.8016 * 0.04472, rel=1e-3)


def test_spread_from_cells_removes_the_episode_noise():
    """Cells whose seeds differ only by binomial noise around one rate have (almost) no seed spread."""
    rng = np.random.default_rng(0)
    cells = [paired_cell("bc", seed, rng.random((2, 200)) < 0.5) for seed in range(4)]
    spread = stats.spread_from_cells(cells)
    assert spread.seed_sd < 0.03 and spread.episode_var == pytest.approx(0.25, abs=0.01)


def paired_cell(variant: str, seed: int, success: np.ndarray) -> dict:
    """A cell of the paired protocol: ``success`` (tasks, episodes) on the shared evaluation seeds."""
    per_episode = {t: {"success": [int(s) for s in row], "steps_to_success": [None] * len(row),
                       "seeds": list(range(1000, 1000 + len(row)))} for t, row in zip(TASKS, success)}  # fmt: skip
    per_task = {t: 100 * float(np.mean(r["success"])) for t, r in per_episode.items()}
    return {"suite": "metaworld", "profile": {"name": "cpu_paired", "policy_steps": 400, "episode_length": 150},
            "variant": variant, "seed": seed, "per_task_success": per_task, "success": float(np.mean(list(per_task.values()))),
            "per_episode": per_episode, "eval_seeds": {"start": 1000, "count": success.shape[1]},
            "eval_episodes_per_task": success.shape[1], "train_seconds": {"track_model": 60.0, "policy": 60.0},
            "routing": {}, "machine": {}, "command": "grid"}  # fmt: skip


def test_two_cells_compare_paired_on_their_episodes_and_unpairable_ones_are_refused(tmp_path):
    """One policy under two settings: 3 of 50 more successes per task is +6 points, and an identical cell 0 with a
    zero-width interval; cells on other env seeds cannot be paired."""
    base = np.zeros((2, 50), dtype=bool)
    base[:, :25] = True
    better = base.copy()
    better[:, 25:28] = True
    a, b = paired_cell("mate", 0, better), paired_cell("mate", 0, base)
    result = stats.compare_cells(a, b)
    assert result.difference.mean == pytest.approx(6.0) and result.verdict == "holds" and result.paired
    same = stats.compare_cells(b, paired_cell("mate", 0, base))
    assert (same.difference.mean, same.difference.low, same.difference.high) == (0.0, 0.0, 0.0)
    elsewhere = paired_cell("mate", 0, base)
    elsewhere["per_episode"][TASKS[0]]["seeds"] = list(range(5000, 5050))
    with pytest.raises(ValueError, match="different env seeds"):
        stats.compare_cells(a, elsewhere)


def test_cell_pairs_of_several_seeds_pool_into_one_paired_difference():
    """Per-seed pairs (a user's `--compare A0 B0 --compare A1 B1`): a +6 seed and a -2 seed pool to +2, which the
    seed spread leaves unresolved though the +6 seed alone holds; pairs of other episode counts are refused."""
    base = np.zeros((2, 50), dtype=bool)
    base[:, :25] = True
    ahead, behind = base.copy(), base.copy()
    ahead[:, 25:28] = True
    behind[:, 24] = False
    seed0 = (paired_cell("mate", 0, ahead), paired_cell("baseline", 0, base))
    seed1 = (paired_cell("mate", 1, behind), paired_cell("baseline", 1, base))
    assert stats.compare_cell_pairs([seed0]).verdict == "holds"
    pooled = stats.compare_cell_pairs([seed0, seed1])
    assert pooled.difference.mean == pytest.approx(2.0) and pooled.seeds == 2 and pooled.verdict == "not resolved"
    shorter = tuple(paired_cell(v, 1, base[:, :20]) for v in ("mate", "baseline"))
    with pytest.raises(ValueError, match="differ in episodes per task"):
        stats.compare_cell_pairs([seed0, shorter])


def test_cells_of_one_variant_pool_over_seeds_and_other_tasks_are_refused():
    """`--pool S0 S1`: seeds at 50% and 70% average 60% with an interval spanning the seed spread."""
    half, more = np.zeros((2, 50), dtype=bool), np.zeros((2, 50), dtype=bool)
    half[:, :25], more[:, :35] = True, True
    pooled, episodes = stats.pool_cells([paired_cell("bc", 0, half), paired_cell("bc", 1, more)])
    assert episodes == 50 and pooled.mean == pytest.approx(60.0) and pooled.low < 55 and pooled.high > 65
    other = paired_cell("bc", 2, half)
    other["per_task_success"] = {"reach-v3": 50.0, TASKS[1]: 50.0}
    with pytest.raises(ValueError, match=r"'bc' \(seed 2\) covers the tasks"):
        stats.pool_cells([paired_cell("bc", 0, half), other])


def test_stats_command_line_names_a_missing_cell_and_refuses_unpairable_ones_without_a_traceback(tmp_path):
    """`python -m bench.stats --compare A B` as a user types it: a mistyped path or cells of other env seeds end
    with one line that names the problem, not a traceback; `--pool` reads curve points as well as cells."""
    half = np.zeros((2, 50), dtype=bool)
    half[:, :25] = True
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(paired_cell("mate", 0, half)))
    elsewhere = paired_cell("baseline", 0, half)
    elsewhere["per_episode"][TASKS[0]]["seeds"] = list(range(5000, 5050))
    b.write_text(json.dumps(elsewhere))
    stats_cli = [sys.executable, "-m", "bench.stats"]
    for args, message in (([str(a), str(tmp_path / "typo.json")], "typo.json"), ([str(a), str(b)], "different env seeds")):
        run = subprocess.run([*stats_cli, "--compare", *args], capture_output=True, text=True, cwd=REPO, check=False)
        assert run.returncode != 0 and message in run.stderr and "Traceback" not in run.stderr, run.stderr
    same = subprocess.run([*stats_cli, "--compare", str(a), str(a)], capture_output=True, text=True, cwd=REPO, check=True)
    assert "A - B = 0.0 [0.0, 0.0] points" in same.stdout
    point = paired_cell("bc", 0, half)  # a learning-curve point: the keys of a cell but its episode count's
    del point["eval_episodes_per_task"]
    a.write_text(json.dumps(point))
    pooled = subprocess.run([*stats_cli, "--pool", str(a)], capture_output=True, text=True, cwd=REPO, check=True)
    assert pooled.stdout.startswith("bc: 50.0 [") and "(1 seed(s), 50 episodes per task)" in pooled.stdout
    old = {"variant": "bc", "seed": 0, "per_task_success": {"reach-v3": 40.0}, "eval_episodes_per_task": 5}
    a.write_text(json.dumps(old))  # a cell of the old protocol: per-task rates, no per-episode results or seeds
    pooled = subprocess.run([*stats_cli, "--pool", str(a)], capture_output=True, text=True, cwd=REPO, check=True)
    assert pooled.stdout.startswith("bc: 40.0 [") and "(1 seed(s), 5 episodes per task)" in pooled.stdout


def test_report_prints_paired_verdicts_with_intervals_from_per_episode_cells():
    easy = np.zeros((2, 50), dtype=bool)
    easy[:, :30] = True
    mate = [paired_cell("mate", s, np.ones((2, 50), dtype=bool)) for s in range(3)]
    baseline = [paired_cell("baseline", s, easy) for s in range(3)]
    bc = [paired_cell("bc", s, easy) for s in range(3)]
    report = render_report(mate + baseline + bc)
    assert "paired protocol" in report and "old protocol" not in report
    assert re.search(r"MATE beats the dense trajectory-guided baseline \(\+4\.75 in the paper\): \*\*holds\*\* "
                     r"\(mate - baseline = \+40\.0 points, 95% interval \[\+[23]\d\.\d, \+[45]\d\.\d\]; 3 seed\(s\) x 50 "
                     r"episodes per task, paired episodes\)\.", report)
    assert "trajectory guidance beats plain BC: **not resolved** (baseline - bc = +0.0 points" in report
    assert "| mate | 100.0 [100.0, 100.0] | 100.0 [100.0, 100.0] | 100.0 [100.0, 100.0] |" in report


def test_pingpong_section_reports_rates_misses_and_the_paired_verdict():
    """Two policies on the same 100 serves: 80 vs 50 returns, the misses counted per class; an earlier recipe's
    pair (40 vs 50, the same first serves returned) is its own rows and verdict."""
    def run(track_model, returned, miss, recipe):
        outcomes = ["returned"] * returned + [miss] * (100 - returned)
        return {"track_model": track_model, "demos": 400, "seed": 0, "train_seconds": 600.0, "eval_seed_start": 0,
                "success": [int(o == "returned") for o in outcomes], "outcomes": outcomes, **recipe}  # fmt: skip

    newest = {"steps": 6000, "policy": {"n_obs_steps": 5, "n_image_steps": 1, "stem_channels": 32, "dropout": 0.0,
                                        "chunk_size": 10, "n_action_steps": 1, "temporal_ensemble_coeff": 0.01}}
    earlier = {"steps": 3000, "policy": {"n_obs_steps": 5, "n_image_steps": None, "stem_channels": 64, "dropout": 0.1,
                                         "chunk_size": 10, "n_action_steps": 5, "temporal_ensemble_coeff": None}}
    runs = {"policies": [run("mate", 80, "net", newest), run("baseline", 50, "no_contact", newest),
                         run("mate", 40, "wide", earlier), run("baseline", 50, "wide", earlier)],
            "track_models": []}  # fmt: skip
    lines = render_report([], pingpong={"runs": runs})
    recipe = r"newest 1 frame\(s\) of 5, stem 32, 6000 steps, dropout 0, 10-step chunks ensembled \(0\.01\)"
    assert re.search(rf"\| `mate`, mate trajectory model \| {recipe} \| 400 \| 1 \| 80\.0 \[\S+, \S+\] \| 0 \| 20 \| 0 \| 0 \| 10 \|", lines)
    assert re.search(rf"\| `mate`, baseline trajectory model \| {recipe} \| 400 \| 1 \| 50\.0 \[\S+, \S+\] \| 50 \| 0 \| 0 \| 0 \|", lines)
    assert re.search(rf"MATE-guided > dense-guided \({recipe}, 400 demos\): \*\*holds\*\* \(mate - baseline = \+30\.0 points", lines)
    assert re.search(r"\| `mate`, mate trajectory model \| every step's frame of 5, stem 64, 3000 steps, dropout 0.1, 10-step chunks executed 5 at a time \| 400 \| "
                     r"1 \| 40\.0 \[\S+, \S+\] \| 0 \| 0 \| 0 \| 60 \|", lines)  # fmt: skip
    assert re.search(r"\(every step's frame of 5, stem 64, 3000 steps, dropout 0.1, 10-step chunks executed 5 at a time, 400 demos\): \*\*reversed\*\* \(mate - "
                     r"baseline = -10\.0 points", lines)  # fmt: skip


def test_execution_table_groups_seeds_and_judges_settings_and_recipes_paired():
    """Two recipes x 2 seeds x 2 execution settings on the same 10 episodes: ensembling returns 2 more serves
    than chunks for every mate seed (holds against the reference), nothing changes for the baseline (not
    resolved: a zero-width paired interval), and mate leads the baseline by 30 points under ensembling."""
    def result(returned):
        return {"success": [1] * returned + [0] * (10 - returned), "eval_s": 60.0,
                "outcomes": ["returned"] * returned + ["net"] * (10 - returned)}  # fmt: skip

    runs = {f"policy_mate_d400_s{seed}": {"chunks": result(6), "ensemble": result(8)} for seed in (0, 1)}
    runs |= {f"policy_baseline_d400_s{seed}": {"chunks": result(5), "ensemble": result(5)} for seed in (0, 1)}
    data = {"command": "python scripts/compare_action_execution.py ...", "seed": 200, "episodes": 10,
            "settings": {"chunks": [], "ensemble": ["--policy.temporal_ensemble_coeff=0.01"]},
            "versus": ["policy_mate_d400", "policy_baseline_d400"], "runs": runs}  # fmt: skip
    table = "\n".join(execution_table(data))
    assert "env seeds 200-209" in table
    assert re.search(r"\| policy_mate_d400 \| ensemble \(`--policy.temporal_ensemble_coeff=0.01`\) \| 2 \| 80\.0 "
                     r"\[\S+, \S+\] \| 80 / 80 \| net 4 \| \+20\.0 \[\+\d+\.\d, \+\d+\.\d\] holds \| 1\.0 \|", table)
    assert re.search(r"\| policy_baseline_d400 \| ensemble \(.*\) \| 2 \| 50\.0 \[\S+, \S+\] \| 50 / 50 \| net 10 \| "
                     r"\+0\.0 \[\+0\.0, \+0\.0\] not resolved \|", table)
    assert "| policy_mate_d400 | chunks (`as trained`) | 2 | 60.0" in table
    assert "policy_mate_d400 > policy_baseline_d400, ensemble: **holds** (policy_mate_d400 - policy_baseline_d400 = +30.0" in table


def _curve_point(variant: str, step: int, minutes: float, successes: dict[str, list[int]]) -> dict:
    return {"suite": "metaworld", "profile": "cpu_curves", "variant": variant, "seed": 0, "policy_steps": step,
            "train_minutes": minutes + 5.0, "policy_minutes": minutes,
            "per_episode": {t: {"success": s} for t, s in successes.items()}}  # fmt: skip


def test_learning_curves_give_each_checkpoint_its_average_and_interval_in_step_order(tmp_path):
    from bench.curves import curves, plot_curves

    points = [  # written out of order, as the files of two runs are listed
        _curve_point("mate", 400, 20.0, {TASKS[0]: [1] * 20, TASKS[1]: [1] * 10 + [0] * 10}),  # 75%
        _curve_point("mate", 200, 10.0, {TASKS[0]: [1] * 5 + [0] * 15, TASKS[1]: [0] * 20}),  # 12.5%
        _curve_point("bc", 200, 8.0, {TASKS[0]: [0] * 20, TASKS[1]: [0] * 20}),
    ]
    runs = curves(points)
    mate = runs[("metaworld", "cpu_curves", "mate", 0)]
    assert [c.policy_steps for c in mate] == [200, 400] and [c.success.mean for c in mate] == [12.5, 75.0]
    assert all(c.success.low < c.success.mean < c.success.high for c in mate) and mate[0].episodes_per_task == 20
    bc = runs[("metaworld", "cpu_curves", "bc", 0)][0].success
    assert (bc.mean, bc.low, bc.high) == (0.0, 0.0, 0.0)
    table = render_report([], curve_points=points)  # curves are reported before any cell has finished
    assert f"| mate, 0 | {mate[0].success} (10 min) | {mate[1].success} (20 min) |" in table
    assert "| bc, 0 | 0.0 [0.0, 0.0] (8 min) |  |" in table and "20 episodes per task" in table
    assert plot_curves(points, tmp_path / "curves.png").stat().st_size > 0
    with pytest.raises(ValueError, match="bc step 200: tasks differ in episodes"):
        curves([_curve_point("bc", 200, 8.0, {TASKS[0]: [0] * 20, TASKS[1]: [0] * 19})])


def test_study_judges_each_arm_against_its_reference_run_paired_on_the_validation_episodes():
    from bench.curves import study_rows

    reference = {TASKS[0]: [1] * 10 + [0] * 10, TASKS[1]: [0] * 20}  # 25%
    better = {TASKS[0]: [1] * 20, TASKS[1]: [1] * 10 + [0] * 10}  # the same successes and 20 more: 75%
    points = [_curve_point("mate", 200, 10.0, reference), _curve_point("mate", 400, 20.0, reference),
              {**_curve_point("mate", 400, 21.0, better), "profile": "cpu_curves_chunks"},
              {**_curve_point("bc", 400, 9.0, better), "profile": "cpu_curves_chunks"}]  # no bc reference: left out
    (row,) = study_rows(points)
    assert (row.arm, row.variant, row.policy_steps) == ("cpu_curves_chunks", "mate", 400)
    # an arm that trains longer (cheaper steps, the same minutes) is judged against the reference's full run
    longer = {**_curve_point("mate", 800, 20.0, better), "profile": "cpu_curves_history1_steps6400"}
    (_, long_row) = study_rows([*points, longer])
    assert (long_row.policy_steps, long_row.reference_point.policy_steps) == (800, 400)
    assert "| `cpu_curves_history1_steps6400`: `n_obs_steps=1`, `steps 3200 -> 6400` | mate, 0 | 800 / 400 | 75.0 [" in (
        render_report([], curve_points=[*points, longer]))
    # an arm that evaluates another arm's policies is judged against that arm, not the reference profile
    probe = {**_curve_point("mate", 800, 21.0, better), "profile": "probe"}
    (probe_row,) = [r for r in study_rows([*points, longer, probe], references={"probe": longer["profile"]})
                    if r.arm == "probe"]  # fmt: skip
    assert probe_row.reference == longer["profile"] and probe_row.comparison.difference.mean == 0
    assert row.comparison.difference.mean == pytest.approx(50.0) and row.comparison.verdict == "holds"
    assert row.comparison.difference.low > 30  # paired: only the 20 episodes that differ vary
    table = render_report([], curve_points=points)
    assert "what each change buys" in table
    assert ("| `cpu_curves_chunks`: `chunk_size=10`, `n_action_steps=1`, `temporal_ensemble_coeff=0.01` | mate, 0 | "
            "400 | 75.0 [") in table and "| 21 / 20 |" in table and "+50.0 [" in table


def test_the_coverage_split_sees_success_that_falls_with_distance_and_none_where_it_does_not():
    from bench.placements import near_far

    distance = np.linspace(0.0, 0.1, 60)
    falling = np.tile((distance < 0.05).astype(float), (3, 1))  # success only near the demos
    split = near_far(falling, distance)
    assert (split["near"], split["far"]) == (100.0, 0.0) and split["low"] > 0
    # each third's interval: a third that always succeeds (or never) has nothing to resample
    assert (split["near_low"], split["near_high"], split["far_low"], split["far_high"]) == (100.0, 100.0, 0.0, 0.0)
    flat = bernoulli(0.5, shape=(3, 60))
    flat_split = near_far(flat, distance)
    assert flat_split["low"] < 0 < flat_split["high"]
    assert flat_split["near_low"] < flat_split["near"] < flat_split["near_high"]
    assert flat_split["far_low"] < flat_split["far"] < flat_split["far_high"]
    with pytest.raises(ValueError, match="placements"):
        near_far(falling, distance[:10])


def test_the_approach_summary_says_who_came_within_reach_when_and_where_the_rest_stopped_short():
    from bench.placements import approach

    toward = np.array([[0.10, 0.0, 0.0], [0.05, 0.0, 0.0], [0.01, 0.0, 0.0]])  # within 2 cm at step 2, then ends
    short = np.array([[0.10, 0.0, 0.10], [0.03, 0.0, 0.04], [0.06, 0.0, 0.08], [0.09, 0.0, 0.12]])  # 5 cm, above
    def trace(offsets, object_xyz=(0.1, 0.6, 0.02)):  # the tool at offset from a still object
        return np.hstack([np.asarray(offsets) + object_xyz, np.tile(object_xyz, (len(offsets), 1))])

    toward, short = trace(toward), trace(short)
    row = approach([toward, short], [True, False], reach_m=0.02, at_steps=(0, 1, 3, 9))
    assert (row["episodes"], row["success"]["percent"], row["reached"]["percent"]) == (2, 50.0, 50.0)
    assert row["reached"]["low"] == 0.0 and row["reached"]["high"] == 100.0  # two episodes: the interval says so
    assert row["median_first_step_within"] == 2
    # the ended episode keeps its last distance; a step past every episode's end reads the last row
    assert row["median_distance_m_at_step"][3] == pytest.approx((0.01 + 0.15) / 2)
    assert row["median_distance_m_at_step"][9] == row["median_distance_m_at_step"][3]
    assert row["missed"] == 1 and row["missed_median_closest_m"] == pytest.approx(0.05)
    assert row["missed_median_offset_m"] == pytest.approx([0.03, 0.0, 0.04])
    assert approach([toward], [True])["missed_median_closest_m"] is None


def test_the_placement_gain_is_one_for_a_gripper_that_follows_the_object_and_lower_for_one_that_averages():
    from bench.placements import placement_gain

    rng = np.random.default_rng(0)
    objects = np.column_stack([rng.uniform(-0.1, 0.1, 40), rng.uniform(0.6, 0.7, 40), np.full(40, 0.02)])

    def traces(gain, noise=0.0):  # the gripper starts at the origin and is, from step 1 on, at gain * object + c
        out = []
        for obj in objects:
            tool = np.array([gain * obj[0] + rng.normal(0, noise), gain * obj[1] + 0.2 + rng.normal(0, noise), 0.05])
            out.append(np.vstack([np.concatenate([[0.0, 0.6, 0.2], obj]), *[np.concatenate([tool, obj])] * 3]))
        return out

    follows = placement_gain(traces(1.0), at_steps=(2,))[2]
    assert follows["x"]["gain"] == pytest.approx(1.0) and follows["y"]["gain"] == pytest.approx(1.0)
    assert follows["x"]["residual_sd_m"] == pytest.approx(0.0, abs=1e-9)
    averages = placement_gain(traces(0.5, noise=0.01), at_steps=(2, 9))  # step 9: past the end, the last position
    assert averages[2]["x"]["low"] < 0.5 < averages[2]["x"]["high"] < 1.0 and averages[9] == averages[2]
    assert averages[2]["x"]["residual_sd_m"] == pytest.approx(0.01, rel=0.3)


def test_the_goal_gain_is_one_for_an_object_carried_to_each_goal_and_zero_for_one_left_in_one_place():
    from bench.placements import goal_gain

    rng = np.random.default_rng(0)
    goals = np.column_stack([rng.uniform(-0.1, 0.1, 40), rng.uniform(0.8, 0.9, 40), rng.uniform(0.05, 0.3, 40)])

    def traces(carried):  # the object starts at (0, 0.6) and ends at its goal or at (0, 0.85)
        return [np.array([[0.0, 0.6, 0.2, 0.0, 0.6, 0.02],
                          [0.0, 0.6, 0.2, *(goal[:2] if carried else (0.0, 0.85)), 0.02]]) for goal in goals]  # fmt: skip

    carried, left = goal_gain(traces(True), goals), goal_gain(traces(False), goals)
    assert carried["x"]["gain"] == pytest.approx(1.0) and carried["y"]["gain"] == pytest.approx(1.0)
    assert carried["median_end_to_goal_m"] == pytest.approx(0.0, abs=1e-9)
    assert left["x"]["gain"] == pytest.approx(0.0, abs=1e-9) and left["y"]["high"] < 0.5
    expected = np.median(np.linalg.norm(goals[:, :2] - [0.0, 0.85], axis=1))
    assert left["median_end_to_goal_m"] == pytest.approx(expected)
