"""Turn benchmark cells into ``benchmarks/RESULTS.md``: the paper's Table 1 and Table 2 layouts.

Every success figure is the mean over training seeds with a 95 % interval from a hierarchical bootstrap
(seeds, then episodes; :mod:`bench.stats`), and every ordering of the paper is judged on the paired
difference of the two rows. Cells are grouped by suite, profile and protocol: cells that record no
per-episode results are the old protocol (5 episodes on seeds tied to the training seed, before the
matched Table 2 presets) and are labelled so.
"""

import collections
import json
import re
from pathlib import Path

import numpy as np

from bench import stats
from bench.curves import curves, study_rows
from bench.moe_cost import cost_table
from bench.track_error import paired_difference, track_error_table

# The paper's averages over the four LIBERO suites (10 demos per task), for comparison only:
# a different benchmark (LIBERO, 128 px, 20 rollouts per task) and a far larger compute budget.
PAPER_TABLE1 = {"bc": 37.50, "baseline": 54.92, "mate": 59.67}
PAPER_TABLE2 = {"baseline": 54.92, "switch": 52.88, "switch_moe": 52.88, "cosine_moe": 53.25, "cosine_moe_tn": 54.0,
                "mm_moe": 52.75, "mate": 59.67}  # fmt: skip
PAPER_PINGPONG = {"baseline": 76.0, "mate": 85.0}
TABLE1_ROWS = ("bc", "act", "diffusion", "baseline", "mate")
# switch_moe: the old top-2 linear preset's name, in cells of the old protocol only
TABLE2_ROWS = ("baseline", "switch", "linear_moe", "switch_moe", "cosine_moe", "cosine_moe_tn", "mm_moe", "mate")
# The trajectory models' widths whose per-layer parameters and FLOPs RESULTS.md lists: cpu profiles, paper.
COST_WIDTHS = ((128, 512), (384, 1536))
OLD_PROTOCOL = ("old protocol: per-task rates only, 5 episodes on env seeds tied to the training seed, "
                "presets before the matched Table 2 rows (unmatched presets)")  # fmt: skip
PAIRED_PROTOCOL = "paired protocol: per-episode results on one shared list of evaluation seeds"
# The table-tennis comparisons of scripts/compare_action_execution.py (benchmarks/pingpong_execution_<purpose>.json)
_REEVALUATED = ("The trained policies above, each evaluated again with the `--policy.*` execution flags of the setting "
                "(nothing retrained). Settings are chosen on the validation serves, then evaluated once on the "
                "evaluation serves.")  # fmt: skip
EXECUTION_SECTIONS = {
    "validation": ("### Executing the chunks, validation serves (`scripts/compare_action_execution.py`)", "", _REEVALUATED),
    "evaluation": ("### Executing the chunks, evaluation serves (`scripts/compare_action_execution.py`)", "", _REEVALUATED),
    "demos": ("### Return rate against demonstrations (`scripts/compare_action_execution.py`)", "",
              "MATE-guided policies of the recipe trained on the first 10, 50, 200 or 400 recorded demos (the "
              "rest of the recipe unchanged: 12000 steps, so fewer demos are more epochs), executed with temporal "
              "ensembling (the 200- and 400-demo runs were trained before it became the recipe's default and are "
              "evaluated with its flags; nothing retrained)."),
}  # fmt: skip
FIGURES = {
    "routing_load.png": "Fig. 4 layout: route and processed load of the trajectory model over training, without "
    "(MM-MoE: linear router, tau = 1, no noise) and with (MATE: cosine router, learnable tau, noise) T/N.",
    "routing_load_noaux.png": "Fig. 4 layout without the load-balancing loss (aux_loss_coef = 0): cosine router "
    "without and with T/N, and MM-MoE vs MATE.",
    "expert_assignment.png": "Share of each modality's sub-token assignments that each expert of MATE's "
    "trajectory model receives (0.25 = no preference among 4 experts); `scripts/plot_expert_assignment.py` also "
    "prints how far routing follows content within a modality (MEASUREMENTS.md, position agreement).",
    "learning_curves.png": "Validation success (95% band over the episodes) against stage-2 training CPU-minutes "
    "(`cpu_curves`, `scripts/plot_learning_curves.py`).",
}


def load_cells(cells_dir: str | Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(Path(cells_dir).glob("*.json"))]


def protocol(cell: dict) -> str:
    return PAIRED_PROTOCOL if "per_episode" in cell else OLD_PROTOCOL


def _tasks(chosen: list[dict]) -> list[str]:
    return sorted({t for c in chosen for t in c["per_task_success"]})


def _table(chosen: list[dict], rows, paper: dict[str, float], expert: dict | None = None) -> list[str]:
    """One row per variant of ``rows`` among ``chosen`` (the cells of one suite, profile and protocol)."""
    tasks = _tasks(chosen)
    lines = ["| method | " + " | ".join(tasks) + " | average | seeds | train min (track + policy) | paper (LIBERO avg) |",
             "|---|" + "---|" * (len(tasks) + 4)]  # fmt: skip
    if expert is not None and set(tasks) <= set(expert["per_task"]):
        estimates, average = _expert_estimates(expert, tasks)
        per_task = [f"{e} (median {expert['per_task'][t]['steps_median']:g} steps)"
                    if expert["per_task"][t]["steps_median"] is not None else str(e)
                    for t, e in zip(tasks, estimates, strict=True)]  # fmt: skip
        lines.append("| scripted expert | " + " | ".join(per_task) + f" | {average} | - | - | |")
    for variant in rows:
        runs = _runs(chosen, variant)
        if not runs:
            continue
        per_task, average = stats.estimate(stats.success_array(runs, tasks))
        reference = f"{paper[variant]:.2f}" if variant in paper else ""
        track, policy = (np.mean([r["train_seconds"][k] for r in runs]) / 60 for k in ("track_model", "policy"))
        lines.append(f"| {variant} | " + " | ".join(map(str, per_task)) + f" | {average} | "
                     f"{len(runs)} | {track:.1f} + {policy:.1f} | {reference} |")  # fmt: skip
    return lines


def _expert_estimates(expert: dict, tasks: list[str]) -> tuple[list["stats.Estimate"], "stats.Estimate"]:
    """The scripted experts' success per task and on average, with intervals over their episodes (one "seed")."""
    return stats.estimate(np.asarray([[expert["per_task"][t]["success"] for t in tasks]], dtype=float))


def _runs(chosen: list[dict], variant: str) -> list[dict]:
    return sorted((c for c in chosen if c["variant"] == variant), key=lambda c: c["seed"])


def _average(chosen: list[dict], variant: str) -> float | None:
    values = [c["success"] for c in _runs(chosen, variant)]
    return float(np.mean(values)) if values else None


# The paper's claims per suite: (a, b, op, claim) reads "a op b".
CLAIMS = {
    "metaworld": [("mate", "baseline", ">", "MATE beats the dense trajectory-guided baseline (+4.75 in the paper)"),
                  ("switch", "baseline", "<", "a plain Switch-MoE does worse than the baseline"),
                  ("switch_moe", "baseline", "<", "the old top-2 linear row (`switch_moe`) does worse than the baseline"),
                  ("baseline", "bc", ">", "trajectory guidance beats plain BC"),
                  ("mate", "act", ">", "MATE beats ACT"),
                  ("mate", "diffusion", ">", "MATE beats Diffusion Policy")],
    "pingpong": [("mate", "baseline", ">", "MATE returns more serves than the dense baseline (85% vs 76% in the paper)")],
}  # fmt: skip
LEGACY_VARIANTS = {"switch_moe"}  # claims on them are listed only where their cells exist


def _orderings(chosen: list[dict], suite: str) -> list[str]:
    """The paper's claims on our cells, each judged on the paired difference a - b over the seeds both have."""
    lines, tasks = [], _tasks(chosen)
    for a, b, op, text in CLAIMS[suite]:
        runs_a, runs_b = _runs(chosen, a), _runs(chosen, b)
        seeds = sorted({c["seed"] for c in runs_a} & {c["seed"] for c in runs_b})
        if not seeds:
            if a not in LEGACY_VARIANTS:
                lines.append(f"- {text}: not measured yet ({a} or {b} missing, or no seed in common).")
            continue
        runs_a, runs_b = ([c for c in runs if c["seed"] in seeds] for runs in (runs_a, runs_b))
        paired = stats.is_paired(runs_a + runs_b)
        result = stats.compare(stats.success_array(runs_a, tasks), stats.success_array(runs_b, tasks),
                                    op, paired=paired)  # fmt: skip
        d = result.difference
        how = "paired episodes" if paired else "episodes unpaired (old protocol)"
        # one seed's interval holds the episodes' noise only, not the training-seed spread (about 5 points sd on
        # MetaWorld: `python -m bench.stats --cells benchmarks/cells`)
        caveat = "; one training seed, so the seed spread is not in the interval" if len(seeds) == 1 else ""
        lines.append(f"- {text}: **{result.verdict}** ({a} - {b} = {d.mean:+.1f} points, 95% interval "
                     f"[{d.low:+.1f}, {d.high:+.1f}]; {len(seeds)} seed(s) x {result.episodes} episodes per task, "
                     f"{how}{caveat}).")  # fmt: skip
    return lines


def _routing(chosen: list[dict]) -> list[str]:
    lines = ["| variant | route load | processed load |", "|---|---|---|"]
    seen = set()
    for cell in chosen:
        key = cell["variant"]
        if key in seen or not cell.get("routing"):
            continue
        seen.add(key)
        lines.append(f"| {key} | {cell['routing'].get('route_load', float('nan')):.3f} | "
                     f"{cell['routing'].get('processed_load', float('nan')):.3f} |")  # fmt: skip
    return lines if len(lines) > 2 else []


def _budgets(cells: list[dict]) -> list[str]:
    """Per suite run at several profiles of one protocol: each variant's success at every budget, over the seeds
    it has at all of them (a paired comparison: seed-to-seed spread is as large as the effects here)."""
    out = []
    for suite, label in sorted({(c["suite"], protocol(c)) for c in cells}):
        in_suite = [c for c in cells if c["suite"] == suite and protocol(c) == label]
        profiles = {c["profile"]["name"]: c["profile"]["policy_steps"] for c in in_suite}
        if len(profiles) < 2:
            continue
        names = sorted(profiles, key=lambda name: (profiles[name], name))
        rows = []
        for variant in dict.fromkeys(TABLE1_ROWS + TABLE2_ROWS):
            success = {(c["profile"]["name"], c["seed"]): c["success"] for c in in_suite if c["variant"] == variant}
            seeds = sorted(set.intersection(*({s for n, s in success if n == name} for name in names)))
            if seeds:
                means = [_mean_std([success[name, seed] for seed in seeds]) for name in names]
                rows.append(f"| {variant} | " + " | ".join(means) + f" | {', '.join(map(str, seeds))} |")
        if rows:
            header = " | ".join(f"`{name}` ({profiles[name]} policy steps)" for name in names)
            out += [f"## {suite}: the same variants and seeds at each training budget ({label})", "",
                    "Mean ± std over the seeds.", "",
                    f"| variant | {header} | seeds |", "|---|" + "---|" * (len(names) + 1), *rows, ""]  # fmt: skip
    return out


def _mean_std(values: list[float]) -> str:
    return f"{np.mean(values):.1f} ± {np.std(values):.1f}" if len(values) > 1 else f"{values[0]:.1f}"


def load_curve_points(cells_dir: str | Path) -> list[dict]:
    """The learning-curve points of :meth:`bench.grid.Grid.run_curve` (``<cells>/curves/*.json``)."""
    return [json.loads(p.read_text()) for p in sorted((Path(cells_dir) / "curves").glob("*.json"))]


def _curves(points: list[dict]) -> list[str]:
    """Validation success against training minutes, one table per (suite, profile)."""
    out = []
    runs = curves(points)
    for suite, profile in sorted({(suite, profile) for suite, profile, _, _ in runs}):
        chosen = {(v, seed): run for (s, p, v, seed), run in runs.items() if (s, p) == (suite, profile)}
        steps = sorted({c.policy_steps for run in chosen.values() for c in run})
        episodes = sorted({c.episodes_per_task for run in chosen.values() for c in run})
        out += [f"## {suite}: learning curves (profile `{profile}`, validation seeds)", "",
                f"Task-average success in % on the validation seeds ({'/'.join(map(str, episodes))} episodes per task) "
                "at each policy-step budget, its 95% interval over the episodes (one training seed: seed noise is not "
                "in it), and in parentheses the stage-2 training wall minutes that checkpoint took (one torch thread, "
                "another run beside it on the 2 cores).", "",
                "| variant, seed | " + " | ".join(map(str, steps)) + " |", "|---|" + "---|" * len(steps)]  # fmt: skip
        for (variant, seed), run in sorted(chosen.items()):
            at = {c.policy_steps: c for c in run}
            row = [f"{at[s].success} ({at[s].policy_minutes:.0f} min)" if s in at else "" for s in steps]
            out.append(f"| {variant}, {seed} | " + " | ".join(row) + " |")
        out.append("")
    return out


def load_track_models(cells_dir: str | Path) -> list[dict]:
    """The stage-1 records of :meth:`bench.grid.Grid.run_track_model` (``<cells>/track_models/*.json``)."""
    return [json.loads(p.read_text()) for p in sorted((Path(cells_dir) / "track_models").glob("*.json"))]


def load_track_reliance(folder: str | Path) -> list[dict]:
    """The runs of ``scripts/probe_track_reliance.py`` in ``folder`` (one JSON each), named by their file."""
    return [{"name": p.stem, **json.loads(p.read_text())} for p in sorted(Path(folder).glob("*.json"))]


def _track_reliance(probes: list[dict]) -> list[str]:
    """Action loss of trained policies with their tracks and with them replaced: do they read them?"""
    if not probes:
        return []
    out = ["## metaworld: does a guided policy read its tracks? (action loss with the tracks replaced)", "",
           "`scripts/probe_track_reliance.py`: each trained policy's action loss (MSE in its normalised units, eval mode) "
           "on its own training demos, scored batch by batch with the tracks its trajectory model predicts, with every "
           "point left at its query for the whole horizon (zero motion) and with another sample's tracks; the change "
           "against the predicted tracks with a 95% bootstrap interval over the batches, and how far each replacement "
           "moves the tracks (mean pixels per point and step). A policy that reads its tracks scores worse without "
           "them; a replacement that barely moves them tests little.", "",
           "| policy (run, checkpoint) | samples | predicted: MSE | zero motion: tracks moved px; MSE, change | "
           "other sample: tracks moved px; MSE, change |",
           "|---|---|---|---|---|"]  # fmt: skip
    for run in probes:
        rows = {row["condition"]: row for row in run["rows"]}
        reference = rows["predicted"]["action_mse"]
        out.append(f"| `{run['name']}` | {run['samples']} | {reference:.4f} | "
                   f"{_reliance_cell(rows['zero motion'], reference)} | {_reliance_cell(rows['other sample'], reference)} |")
    commands = sorted({run["command"] for run in probes if "command" in run})
    return [*out, "", *[f"- command: `{command}`" for command in commands], ""]


def _reliance_cell(row: dict, reference: float) -> str:
    """One replaced-tracks condition: how far it moved the tracks, its loss and the change against ``reference``."""
    mean, low, high = row["change"]
    moved = f"{row['tracks_moved_px']:.2f} px; " if "tracks_moved_px" in row else ""
    return f"{moved}{row['action_mse']:.4f}, {mean:+.4f} [{low:+.4f}, {high:+.4f}] ({100 * mean / reference:+.0f}%)"


def _stage1(models: list[dict]) -> list[str]:
    """Held-out track error of every trajectory model trained alone: presets and stage-1 arms side by side."""
    out = []
    for suite, stage1 in sorted({(m["suite"], m["stage1"]) for m in models}):
        chosen = sorted((m for m in models if (m["suite"], m["stage1"]) == (suite, stage1)),
                        key=lambda m: (m["preset"], m["track_steps"], m["track_arm"]))  # fmt: skip
        cameras = sorted({c for m in chosen for c, row in m["track_error"].items() if isinstance(row, dict)} - {"all"})
        columns = [*cameras, "all"]
        out += [f"## {suite}: trajectory models trained alone (stage 1 of `{stage1}`, held-out videos)", "",
                "Track prediction error in pixels on the held-out action-free videos (`scripts/eval_track_model.py`: "
                "truly visible steps 1..T-1 of windows queried with the simulator's ground-truth points), one training "
                "seed each; zero motion leaves every point at its query, so a model above it has not learned motion. "
                "Arms change one thing in the stage-1 training of "
                f"`{stage1}` (`python scripts/benchmark_fewdemo.py --track_models_only --profile <arm>`). Each "
                "change is judged against the same preset without it, each preset against the dense baseline with "
                "the same change: the difference of mean pixel error per held-out video (same windows and query "
                "points), 95% bootstrap interval over the videos; lower is better.", "",
                "| preset | change | steps | train min | " + " | ".join(f"{c}: median / p90" for c in columns)
                + " | zero motion (all): median / p90 | all: mean (zero motion) | the change: mean px - unchanged "
                "[95% interval] | the preset: mean px - baseline with the same change |",
                "|---|---|---|---|" + "---|" * (len(columns) + 4)]  # fmt: skip
        unchanged = {m["preset"]: m for m in chosen if not m["track_arm"]}
        baseline = {m["track_arm"]: m for m in chosen if m["preset"] == "baseline"}
        for m in chosen:
            error = m["track_error"]
            values = [f"{error[c]['median_px']:.2f} / {error[c]['p90_px']:.2f}" if c in error else "" for c in columns]
            every = error["all"]
            zero_mean = f"{every['zero_motion_mean_px']:.2f}" if "zero_motion_mean_px" in every else "-"
            out.append(f"| {m['preset']} | {_change_label(m)} | {m['track_steps']} | {m['train_minutes']:.0f} | "
                       + " | ".join(values) + f" | {every['zero_motion_median_px']:.2f} / "
                       f"{every['zero_motion_p90_px']:.2f} | {every['mean_px']:.2f} ({zero_mean}) | "
                       + " | ".join(_pairings(m, unchanged, baseline, "per_episode_mean_px")) + " |")  # fmt: skip
        out += ["", *_stage1_moving(chosen, columns, unchanged, baseline)]
    return out


def _stage1_moving(chosen: list[dict], columns: list[str], unchanged: dict, baseline: dict) -> list[str]:
    """The stage-1 table again over the moving point-steps only: where a model must predict motion to score."""
    scored = [m for m in chosen if "moving_mean_px" in m["track_error"]["all"]]
    if not scored:
        return []
    threshold = scored[0]["track_error"]["all"]["moving_min_px"]
    out = [f"On the moving point-steps only (the truth over {threshold:g} px from the query; zero motion's error "
           "there is the true displacement): the same models, changes and pairings.", "",
           "| preset | change | " + " | ".join(f"{c}: moving share, mean (zero motion)" for c in columns)
           + " | all: median / p90 (zero motion) | grid: frame spread / motion px | the change: moving mean px - "
           "unchanged | the preset: moving mean px - baseline with the same change |",
           "|---|---|" + "---|" * (len(columns) + 4)]  # fmt: skip
    for m in scored:
        error, every = m["track_error"], m["track_error"]["all"]
        values = [f"{100 * error[c]['moving_fraction']:.0f}%, {error[c]['moving_mean_px']:.2f} "
                  f"({error[c]['moving_zero_motion_mean_px']:.2f})" if "moving_mean_px" in error.get(c, {}) else ""
                  for c in columns]  # fmt: skip
        out.append(f"| {m['preset']} | {_change_label(m)} | " + " | ".join(values)
                   + f" | {every['moving_median_px']:.2f} / {every['moving_p90_px']:.2f} "
                   f"({every['moving_zero_motion_median_px']:.2f} / {every['moving_zero_motion_p90_px']:.2f}) | "
                   + _grid_spread(every) + " | "
                   + " | ".join(_pairings(m, unchanged, baseline, "per_episode_moving_mean_px")) + " |")  # fmt: skip
    return [*out, "", "Grid: the tracks a `mate` policy's query grid gets, the mean distance between those from two frames "
            "of one held-out video (frame spread: what a guided policy can read; 0 when the tracks ignore the frame) "
            "and from the queries (motion); '-' for records made before it was measured.", ""]


def _grid_spread(error: dict) -> str:
    if "grid_frame_spread_px" not in error:
        return "-"
    return f"{error['grid_frame_spread_px']:.2f} / {error['grid_motion_px']:.2f}"


def _change_label(model: dict) -> str:
    return ", ".join(f"`{c}`" for c in model["changes"]) or "none"


def _pairings(model: dict, unchanged: dict, baseline: dict, per_video: str) -> tuple[str, str]:
    """The stage-1 tables' two comparisons of ``model``: against the same preset without its change (an arm
    only), and against the dense baseline with the same change (a non-baseline preset only)."""
    return (_against(model, unchanged.get(model["preset"]) if model["track_arm"] else None, per_video),
            _against(model, baseline.get(model["track_arm"]) if model["preset"] != "baseline" else None, per_video))


def _against(model: dict, reference: dict | None, per_video: str) -> str:
    """The model's mean pixel error minus its reference's, paired over the held-out videos, and its verdict;
    then the same per camera. ``per_video``: the per-video means compared (all or moving point-steps)."""
    if reference is None:
        return ""
    cameras = [c for c, row in model["track_error"].items() if isinstance(row, dict) and c != "all"]
    parts = []
    for camera in ["all", *sorted(cameras)]:
        a, b = (m["track_error"].get(camera, {}).get(per_video) for m in (model, reference))
        if not a or not b:
            continue
        d, low, high, videos = paired_difference(a, b)
        interval = f"{d:+.2f} [{low:+.2f}, {high:+.2f}]"
        if camera == "all":
            verdict = "lower" if high < 0 else "higher" if low > 0 else "not resolved"
            parts.append(f"{interval} ({videos} videos): {verdict}")
        else:
            parts.append(f"{camera} {interval}")
    return "; ".join(parts)


def _profile_summary(profile: dict) -> dict:
    """A cell's profile without its long training-flag lists; evaluation-only flags kept where set."""
    return {k: v for k, v in profile.items() if not k.endswith("flags") or (k == "eval_policy_flags" and v)}


def _arm_change(arm: str, reference: str) -> str:
    """The policy flags (training or evaluation) an arm's profile sets beyond its reference's: what it changes."""
    from bench.grid import PROFILES, added_flags

    if arm not in PROFILES:
        return f"`{arm}`"
    a, r = PROFILES[arm], PROFILES[reference]
    extra = [*added_flags(a.policy_flags, r.policy_flags),
             *(f"{flag} (stage 1)" for flag in added_flags(a.track_flags, r.track_flags)),
             *([f"stage-1 steps {r.track_steps} -> {a.track_steps}"] if a.track_steps != r.track_steps else []),
             *a.label_changes(r),
             *([f"steps {r.policy_steps} -> {a.policy_steps}"] if a.policy_steps != r.policy_steps else []),
             *(f"{flag} (evaluation only)" for flag in added_flags(a.eval_policy_flags, r.eval_policy_flags))]
    return f"`{arm}`: " + ", ".join(f"`{flag}`" for flag in extra)


def _study(points: list[dict], reference: str = "cpu_curves") -> list[str]:
    """The policy-quality study: each arm against the reference run at the arm's largest budget, paired; an arm
    that evaluates another arm's policies (``policies_from``) against that arm."""
    from bench.grid import PROFILES

    references = {name: p.policies_from for name, p in PROFILES.items() if p.curve_steps and p.policies_from}
    rows = study_rows(points, reference, references)
    out = []
    for suite in sorted({r.suite for r in rows}):
        out += [f"## {suite}: what each change buys (learning-curve harness, validation seeds)", "",
                f"Each arm changes one thing in `{reference}` (an arm that evaluates another arm's policies: in that "
                "arm, named in the reference column); both runs at the same policy-step budget (an arm that "
                "trains longer, against the reference's full run: steps arm / reference), paired on the same "
                "validation episodes (95% interval of the difference over the episodes, one training seed).", "",
                "| change | variant, seed | steps | success % | reference % | change - reference | stage-2 min (arm / "
                "reference) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in (r for r in rows if r.suite == suite):
            steps = sorted({r.policy_steps, r.reference_point.policy_steps}, reverse=True)
            named = "" if r.reference == reference else f" (`{r.reference}`)"
            out.append(f"| {_arm_change(r.arm, r.reference)} | {r.variant}, {r.seed} | {' / '.join(map(str, steps))} | "
                       f"{r.arm_point.success} | {r.reference_point.success}{named} | {_signed(r.comparison.difference)}, "
                       f"{r.comparison.verdict} | {r.arm_point.policy_minutes:.0f} / "
                       f"{r.reference_point.policy_minutes:.0f} |")  # fmt: skip
        out.append("")
    return out


def _presets_cost() -> list[str]:
    out = ["## Parameters and active FLOPs per FFN layer of each Table 2 row", "",
           "Counted from the layers the presets build (`python -m bench.moe_cost --dim D --ffn_hidden_dim H`): "
           "multiply-adds of the matrix products one token goes through, the k chosen experts of each sub-token "
           "included; the experts are sized (`dense_flops_ratio = 4`) to match the dense FFN.", ""]  # fmt: skip
    for dim, hidden in COST_WIDTHS:
        out += [*cost_table(dim, hidden), ""]
    return out


def _power(cells: list[dict]) -> list[str]:
    metaworld = [c for c in cells if c["suite"] == "metaworld"]
    try:
        spread = stats.spread_from_cells(metaworld)
    except ValueError:
        return []
    tasks = len(_tasks(metaworld))
    needed = stats.seeds_needed(spread, 5.0, 50, tasks)
    return ["## Power: how many seeds x episodes resolve a 5-point gap", "",
            f"From the MetaWorld cells here (`python -m bench.stats --cells benchmarks/cells`): the 5-task "
            f"average varies by {100 * spread.seed_sd:.1f} points (sd) between training seeds once episode noise is "
            f"removed, and an episode's success has variance p(1-p) = {spread.episode_var:.3f} (pooled over "
            f"{spread.groups} variant groups). The smallest gap a paired comparison of two variants resolves with "
            "80% power at 95% (no credit taken for the pairing of episodes):", "",
            *stats.power_table(spread, tasks), "",
            f"At 50 episodes per task a 5-point gap needs {needed} training seeds: beyond 50 episodes the seed "
            "variance dominates, so more seeds, not more episodes, is what resolves it.", ""]  # fmt: skip


def _return_rate(successes: list[list[int]]) -> "stats.Estimate":
    """Return rate over the serves of one or more training seeds (one list of 0/1 per seed), with its interval."""
    _, rate = stats.estimate(np.asarray(successes, dtype=float)[:, None, :])
    return rate


def _paired_by_seed(a: dict[int, list[int]], b: dict[int, list[int]]) -> "stats.Comparison":
    """"a > b" judged on per-episode successes (one list per training seed) of the seeds both have, paired."""
    seeds = sorted(a.keys() & b.keys())
    x_a, x_b = (np.asarray([group[seed] for seed in seeds], float)[:, None, :] for group in (a, b))
    return stats.compare(x_a, x_b, ">", paired=True)


def _signed(e: "stats.Estimate") -> str:
    """A difference and its interval, signed: "+3.0 [-3.0, +9.0]"."""
    return f"{e.mean:+.1f} [{e.low:+.1f}, {e.high:+.1f}]"


def _judged(d: "stats.Comparison", a: str, b: str, episodes: str) -> str:
    """The verdict of "a > b" with the difference, its interval and what it rests on."""
    mean, interval = _signed(d.difference).split(" ", 1)
    return (f"**{d.verdict}** ({a} - {b} = {mean} points, 95% interval {interval}; {d.seeds} seed(s) x "
            f"{d.episodes} {episodes}, paired)")  # fmt: skip


def _misses(counts: dict[str, int]) -> str:
    """The miss-class columns of a table-tennis row from its outcome counts."""
    from lerobot_mate.envs.pingpong.outcomes import MISSES

    return " | ".join(str(counts.get(name, 0)) for name in MISSES)


def _execution(policy: dict) -> str:
    """How a policy executes its chunks at evaluation."""
    if policy.get("temporal_ensemble_coeff") is not None:
        return f"{policy['chunk_size']}-step chunks ensembled ({policy['temporal_ensemble_coeff']:g})"
    return f"{policy['chunk_size']}-step chunks executed {policy['n_action_steps']} at a time"


def _pingpong_recipe(run: dict) -> str:
    """What tells two table-tennis recipes apart: frames encoded per sample, stem width, steps, dropout, and how
    the chunks are executed."""
    policy = run["policy"]
    window = policy["n_obs_steps"]
    frames = policy["n_image_steps"] or window
    seen = "every step's frame" if frames == window else f"newest {frames} frame(s)"
    return (f"{seen} of {window}, stem {policy['stem_channels']}, {run['steps']} steps, dropout {policy['dropout']:g}, "
            f"{_execution(policy)}")  # fmt: skip


def pingpong_section(runs: dict, probe: dict | None = None, expert: dict | None = None) -> list[str]:
    """The table-tennis recipe (``benchmarks/run_pingpong.sh``, collected by ``scripts/collect_pingpong_runs.py``):
    return rates on the same 100 serves with bootstrap intervals, miss classes, the paired difference of the
    MATE-guided and dense-guided policies, the trajectory models' held-out track error and the probe rows."""
    policies = runs["policies"]
    serves = "seeded serves"
    if policies:
        start, count = policies[0]["eval_seed_start"], len(policies[0]["success"])
        serves = f"the same {count} seeded serves (seeds {start}-{start + count - 1})"
    out = ["## Table tennis on the ball tracker (`benchmarks/run_pingpong.sh`)", "",
           "`mate` policies trained by `lerobot-train` on expert returns seen through the 64 px `front` camera "
           "zoomed 2x on the hitting zone plus the simulated ball tracker (`observation.environment_state`), without "
           "the joint state (`use_robot_state=false`) and a 5-step history of the tracker; evaluated by "
           f"`lerobot-eval --env.type=pingpong` on {serves}. Recipe: the frames each training sample encodes, the "
           "patch encoder's stem channels, the training steps (batch 64), dropout, and how the action chunks are "
           "executed. Intervals: 95% bootstrap over serves (and training seeds where there are several).", "",
           "| policy | recipe | demos | seeds | return rate % [95% interval] | no_contact | net | long | wide | "
           "stage-2 min |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    if expert is not None:
        played = expert["serves"]
        out.append(f"| scripted expert (seeds {expert['seed']}-{expert['seed'] + len(played) - 1}) | - | - | - | "
                   f"{_return_rate([[int(s['returned']) for s in played]])} | {_misses(expert['outcomes'])} | - |")  # fmt: skip
    groups: dict[tuple[str, str, int], list[dict]] = {}
    for run in policies:
        groups.setdefault((_pingpong_recipe(run), run["track_model"], run["demos"]), []).append(run)
    for (recipe, track_model, demos), group in sorted(groups.items()):
        minutes = np.mean([run["train_seconds"] for run in group]) / 60
        counts = collections.Counter(o for run in group for o in run["outcomes"])
        out.append(f"| `mate`, {track_model} trajectory model | {recipe} | {demos} | {len(group)} | "
                   f"{_return_rate([run['success'] for run in group])} | {_misses(counts)} | {minutes:.0f} |")  # fmt: skip
    out.append("")
    for recipe, demos in sorted({(recipe, demos) for recipe, _, demos in groups}):
        mate, base = groups.get((recipe, "mate", demos)), groups.get((recipe, "baseline", demos))
        if not mate or not base:
            continue
        d = _paired_by_seed(*({r["seed"]: r["success"] for r in group} for group in (mate, base)))
        out.append(f"- MATE-guided > dense-guided ({recipe}, {demos} demos): {_judged(d, 'mate', 'baseline', 'serves')}.")
    if runs.get("track_models"):
        out += ["", "Trajectory models (LK labels of the action-free videos), error against the simulator's ball and "
                "paddle tracks on 10 held-out videos (`scripts/eval_track_model.py`):", "",
                "| trajectory model | seed | median px | p90 px | zero motion: median / p90 px | training min |",
                "|---|---|---|---|---|---|"]  # fmt: skip
        for model in runs["track_models"]:
            error = model["track_error"]["accuracy"]["all"]
            out.append(f"| {model['name']} | {model['seed']} | {error['median_px']:.2f} | {error['p90_px']:.2f} | "
                       f"{error['zero_motion_median_px']:.2f} / {error['zero_motion_p90_px']:.2f} | "
                       f"{model['train_seconds'] / 60:.0f} |")  # fmt: skip
    if probe is not None:
        out += ["", "What the observations carry, without cameras (`scripts/probe_pingpong_observations.py`: an MLP "
                "from the tracker window to 10-step chunks, trained for the given steps of batch 256, 100 serves each):",
                "", "| probe row | demos | steps | return rate % [95% interval] | no_contact | net | long | wide | "
                "train CPU-s |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for row in sorted(probe["rows"], key=lambda row: row["steps"]):
            out.append(f"| {row['name']} | {row['demos']} | {row['steps']} | {row['return_rate']:.0f} "
                       f"[{row['interval'][0]:.0f}, {row['interval'][1]:.0f}] | {_misses(row['outcomes'])} | "
                       f"{row['train_cpu_seconds']:.0f} |")  # fmt: skip
        out += [""] + [f"- command: `{command}`" for command in probe["commands"]]
    return [*out, ""]


def _seed_groups(runs: dict[str, dict]) -> dict[str, dict[int, dict]]:
    """Run names ``<recipe>_s<seed>`` -> {recipe: {seed: run}}; a name without the suffix is its own recipe."""
    groups: dict[str, dict[int, dict]] = {}
    for name, run in runs.items():
        recipe, sep, seed = name.rpartition("_s")
        if not (sep and seed.isdigit()):
            recipe, seed = name, "0"
        groups.setdefault(recipe, {})[int(seed)] = run
    return groups


def _natural(name: str) -> list:
    """Sort key that puts policy_mate_d50 before policy_mate_d200."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def execution_table(data: dict) -> list[str]:
    """The table of ``scripts/compare_action_execution.py``: per recipe (run name less ``_s<seed>``) and execution
    setting, success over its seeds with a 95% bootstrap interval (seeds, then episodes), the miss classes, and
    paired differences to the first setting and, with ``versus``, between two recipes."""
    settings = list(data["settings"])
    reference = settings[0]
    groups = _seed_groups(data["runs"])
    end = data["seed"] + data["episodes"] - 1
    out = [f"Episodes: env seeds {data['seed']}-{end}, the same for every row.", "",
           f"| recipe | setting | seeds | success % [95% interval] | per seed | misses | vs {reference} (paired) | "
           "eval min |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    def successes(group: dict[int, dict], setting: str) -> dict[int, list[int]]:
        return {seed: run[setting]["success"] for seed, run in group.items()}

    for recipe, group in sorted(groups.items(), key=lambda item: _natural(item[0])):
        seeds = sorted(group)
        for setting in settings:
            results = [group[seed][setting] for seed in seeds]
            rate = _return_rate([r["success"] for r in results])
            misses = collections.Counter(o for r in results for o in (r["outcomes"] or []) if o != "returned")
            versus = "-"
            if setting != reference:
                d = _paired_by_seed(successes(group, setting), successes(group, reference))
                versus = f"{_signed(d.difference)} {d.verdict}"
            per_seed = " / ".join(f"{100 * np.mean(r['success']):.0f}" for r in results)
            minutes = np.mean([r["eval_s"] for r in results]) / 60
            out.append(f"| {recipe} | {setting} (`{' '.join(data['settings'][setting]) or 'as trained'}`) | "
                       f"{len(seeds)} | {rate} | {per_seed} | "
                       f"{', '.join(f'{k} {v}' for k, v in sorted(misses.items())) or '-'} | {versus} | {minutes:.1f} |")  # fmt: skip
    if data.get("versus"):
        a, b = data["versus"]
        out.append("")
        for setting in settings:
            d = _paired_by_seed(successes(groups[a], setting), successes(groups[b], setting))
            out.append(f"- {a} > {b}, {setting}: {_judged(d, a, b, 'episodes')}.")
    return [*out, "", f"- command: `{data['command']}`"]


def render_report(cells: list[dict], figures_dir: Path | None = None, expert: dict | None = None,
                  curve_points: list[dict] | None = None, pingpong: dict | None = None,
                  track_models: list[dict] | None = None, track_reliance: list[dict] | None = None) -> str:  # fmt: skip
    """RESULTS.md from the cells; ``expert``: the row of ``scripts/eval_mw_expert.py``; ``curve_points``:
    :func:`load_curve_points`; ``track_models``: :func:`load_track_models`; ``track_reliance``:
    :func:`load_track_reliance`; ``pingpong``: ``{"runs": ...,
    "probe": ..., "expert": ...}`` for :func:`pingpong_section`, and ``"execution"``: ``{purpose: data}`` for
    :func:`execution_table`."""
    out = ["# Few-demo benchmark results", "",
           "Success rates in % from `scripts/benchmark_fewdemo.py`: the mean over training seeds and, in brackets, its "
           "95% interval from a hierarchical bootstrap (resample the training seeds, then the episodes within each "
           "seed and task; `bench/stats.py`). The paper's LIBERO averages are shown beside ours for orientation "
           "only (different benchmark, compute and protocol). Speed, tool and run-history measurements: "
           "[MEASUREMENTS.md](MEASUREMENTS.md).", ""]  # fmt: skip
    table_tennis = (pingpong_section(pingpong["runs"], pingpong.get("probe"), pingpong.get("expert"))
                    if pingpong and pingpong.get("runs") else [])  # fmt: skip
    for purpose, data in (pingpong or {}).get("execution", {}).items():
        table_tennis += [*EXECUTION_SECTIONS[purpose], "", *execution_table(data), ""]
    if not cells:
        return "\n".join([*out, "No finished cells yet.", "", *_curves(curve_points or []), *_study(curve_points or []),
                          *_stage1(track_models or []), *_track_reliance(track_reliance or []), *table_tennis])
    for suite, profile, label in sorted({(c["suite"], c["profile"]["name"], protocol(c)) for c in cells}):
        chosen = [c for c in cells if c["suite"] == suite and c["profile"]["name"] == profile and protocol(c) == label]
        example = chosen[0]
        episodes = example["eval_episodes_per_task"]
        out += [f"## {suite}, profile `{profile}` ({label})", "",
                f"Profile: {json.dumps(_profile_summary(example['profile']))}", "",
                f"Each seed's per-task rate is over {episodes} episodes: one episode moves it by {100 / episodes:g} points.", ""]  # fmt: skip
        if suite == "pingpong":
            rates = {v: _average(chosen, v) for v in dict.fromkeys(TABLE1_ROWS + TABLE2_ROWS)}
            out += ["### Ping-pong return rate", "", "| variant | ours (% of serves) | seeds | paper (real robot, 100 serves) |",
                    "|---|---|---|---|"]  # fmt: skip
            out += [f"| {v} | {r:.1f} | {len(_runs(chosen, v))} | {PAPER_PINGPONG.get(v, '')} |"
                    for v, r in rates.items() if r is not None]  # fmt: skip
            out.append("")
        else:
            row = expert if expert and expert["episode_length"] == example["profile"]["episode_length"] else None
            out += ["### Table 1 layout: methods", "", *_table(chosen, TABLE1_ROWS, PAPER_TABLE1, row), "",
                    "### Table 2 layout: routing designs", "", *_table(chosen, TABLE2_ROWS, PAPER_TABLE2), ""]  # fmt: skip
        out += ["### The paper's orderings on this suite", "",
                "Each judged on the difference a - b of the task averages over the seeds both rows have: **holds** / "
                "**reversed** when its 95% interval excludes 0, **not resolved** when it contains 0.", "",
                *_orderings(chosen, suite), ""]  # fmt: skip
        track_error = track_error_table(chosen, TABLE2_ROWS)
        if track_error:
            out += ["### Trajectory models on held-out videos (track prediction error)", "",
                    "Pixel error of each trajectory model's predicted tracks against the simulator's ground truth on "
                    "action-free videos recorded with another seed (`scripts/eval_track_model.py`), at the truly visible "
                    "steps 1..T-1 of windows queried with ground-truth points; zero motion = every point left at its "
                    "query. One row per trajectory model: each training seed trains its own (cells from before that "
                    "used seed 0's, which is then their row).", "",
                    *track_error, ""]  # fmt: skip
        routing = _routing(chosen)
        if routing:
            out += ["### Expert balance of the trajectory models (end of training)", "", *routing, ""]
        commands = sorted({c["command"] for c in chosen})
        out += ["### Machine and commands", "", f"- machine: `{json.dumps(example['machine'])}`",
                *[f"- command: `{command}`" for command in commands], ""]  # fmt: skip
    out += _budgets(cells)
    out += _curves(curve_points or [])
    out += _study(curve_points or [])
    out += _stage1(track_models or [])
    out += _track_reliance(track_reliance or [])
    out += table_tennis
    if expert is not None:
        seeds = expert["eval_seeds"]
        out += ["## Scripted experts on the evaluation seeds", "",
                f"`python scripts/eval_mw_expert.py`: MetaWorld's scripted expert of each task, action noise "
                f"{expert['action_noise']:g}, on the env seeds {seeds['start']}-{seeds['start'] + seeds['count'] - 1} "
                f"at episode_length {expert['episode_length']}.", "",
                "| task | success % [95% interval] | episodes | steps to success: median | max | seconds |",
                "|---|---|---|---|---|---|",
                *[f"| {t} | {e} | {len(r['success'])} | {r['steps_median']} | {r['steps_max']} | {r['seconds']:.1f} |"
                  for (t, r), e in zip(expert["per_task"].items(), _expert_estimates(expert, list(expert["per_task"]))[0],
                                       strict=True)], ""]  # fmt: skip
    out += _presets_cost()
    out += _power(cells)
    if figures_dir is not None:
        present = {name: caption for name, caption in FIGURES.items() if (figures_dir / name).is_file()}
        rendered = figures_dir / "tracks_render.json"  # benchmarks/render_track_videos.sh: policy, seed, outcome
        episodes = json.loads(rendered.read_text()) if rendered.is_file() else {}
        for gif in sorted(figures_dir.glob("tracks_*.gif")):  # scripts/render_policy_tracks.py
            present[gif.name] = (f"A `mate` policy's rollout ({gif.stem.removeprefix('tracks_')}) with the tracks "
                                 "its trajectory model predicts at each step drawn over the frame.")  # fmt: skip
            task = gif.stem.removeprefix("tracks_").rsplit("_", 1)[0]
            if (episode := episodes.get(f"{task}_episode0")) and "policy" in episode:
                steps = episode["steps"]
                outcome = f"success in {steps} steps" if episode["success"] else f"failure ({steps} steps)"
                policy = episode["policy"]
                policy = policy[policy.index("outputs/") :] if "outputs/" in policy else policy  # repo-relative
                present[gif.name] += f" Policy `{policy}`, env seed {episode['seed']}: {outcome}."
        if present:
            out += ["## Figures", ""]
            for name, caption in present.items():
                out += [f"![{name}]({name})", "", caption, ""]
    return "\n".join(out)
