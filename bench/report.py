"""Turn benchmark cells into ``benchmarks/RESULTS.md``: the paper's Table 1 and Table 2 layouts."""

import json
from pathlib import Path

import numpy as np

# The paper's averages over the four LIBERO suites (10 demos per task), for comparison only:
# a different benchmark (LIBERO, 128 px, 20 rollouts per task) and a far larger compute budget.
PAPER_TABLE1 = {"bc": 37.50, "baseline": 54.92, "mate": 59.67}
PAPER_TABLE2 = {"baseline": 54.92, "switch_moe": 52.88, "cosine_moe": 53.25, "cosine_moe_tn": 54.0, "mm_moe": 52.75, "mate": 59.67}
PAPER_PINGPONG = {"baseline": 76.0, "mate": 85.0}
TABLE1_ROWS = ("bc", "act", "diffusion", "baseline", "mate")
TABLE2_ROWS = ("baseline", "switch_moe", "cosine_moe", "cosine_moe_tn", "mm_moe", "mate")
FIGURES = {
    "routing_load.png": "Fig. 4 layout: route and processed load of the trajectory model over training, without "
    "(MM-MoE: linear router, tau = 1, no noise) and with (MATE: cosine router, learnable tau, noise) T/N.",
    "expert_assignment.png": "Share of each modality's sub-token assignments that each expert of MATE's "
    "trajectory model receives (0.25 = no preference among 4 experts).",
}


def load_cells(cells_dir: str | Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(Path(cells_dir).glob("*.json"))]


def _mean_std(values: list[float]) -> str:
    if not values:
        return "-"
    return f"{np.mean(values):.1f} ± {np.std(values):.1f}" if len(values) > 1 else f"{values[0]:.1f}"


def _table(chosen: list[dict], rows, paper: dict[str, float]) -> list[str]:
    """One row per variant of ``rows`` among ``chosen`` (the cells of one suite and profile)."""
    tasks = sorted({t for c in chosen for t in c["per_task_success"]})
    lines = ["| method | " + " | ".join(tasks) + " | average | seeds | train min (track + policy) | paper (LIBERO avg) |",
             "|---|" + "---|" * (len(tasks) + 4)]  # fmt: skip
    for variant in rows:
        runs = _runs(chosen, variant)
        if not runs:
            continue
        per_task = [_mean_std([r["per_task_success"][t] for r in runs if t in r["per_task_success"]]) for t in tasks]
        reference = f"{paper[variant]:.2f}" if variant in paper else ""
        track, policy = (np.mean([r["train_seconds"][k] for r in runs]) / 60 for k in ("track_model", "policy"))
        lines.append(f"| {variant} | " + " | ".join(per_task) + f" | {_mean_std([r['success'] for r in runs])} | "
                     f"{len(runs)} | {track:.1f} + {policy:.1f} | {reference} |")  # fmt: skip
    return lines


def _runs(chosen: list[dict], variant: str) -> list[dict]:
    return [c for c in chosen if c["variant"] == variant]


def _successes(chosen: list[dict], variant: str) -> list[float]:
    return [c["success"] for c in _runs(chosen, variant)]


def _average(chosen: list[dict], variant: str) -> float | None:
    values = _successes(chosen, variant)
    return float(np.mean(values)) if values else None


# The paper's claims per suite: (a, b, op, claim) reads "a op b".
CLAIMS = {
    "metaworld": [("mate", "baseline", ">", "MATE beats the dense trajectory-guided baseline (+4.75 in the paper)"),
                  ("switch_moe", "baseline", "<", "a plain Switch-MoE does worse than the baseline"),
                  ("baseline", "bc", ">", "trajectory guidance beats plain BC")],
    "pingpong": [("mate", "baseline", ">", "MATE returns more serves than the dense baseline (85% vs 76% in the paper)")],
}  # fmt: skip


def _orderings(chosen: list[dict], suite: str) -> list[str]:
    """The paper's claims, checked on our cells: held, did not hold, a tie, or not measured yet."""
    lines = []
    for a, b, op, text in CLAIMS[suite]:
        runs_a, runs_b = _successes(chosen, a), _successes(chosen, b)
        if not runs_a or not runs_b:
            lines.append(f"- {text}: not measured yet ({a} or {b} missing).")
            continue
        avg_a, avg_b = float(np.mean(runs_a)), float(np.mean(runs_b))
        held = avg_a > avg_b if op == ">" else avg_a < avg_b
        verdict = "tie" if avg_a == avg_b else "holds" if held else "does not hold"
        line = f"- {text}: **{verdict}** here ({a} {avg_a:.1f} vs {b} {avg_b:.1f})"
        spread = max(np.std(runs_a), np.std(runs_b))
        if min(len(runs_a), len(runs_b)) < 2:
            line += "; one seed: no seed spread to weigh the gap against"
        elif avg_a != avg_b and abs(avg_a - avg_b) <= spread:  # one seed more could flip it
            line += f", but the gap is within the seed spread (std up to {spread:.1f})"
        lines.append(line + ".")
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
    """Per suite run at several profiles: each variant's success at every budget, over the seeds it has at all
    of them (a paired comparison: seed-to-seed spread is as large as the effects here)."""
    out = []
    for suite in sorted({c["suite"] for c in cells}):
        in_suite = [c for c in cells if c["suite"] == suite]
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
            out += [f"## {suite}: the same variants and seeds at each training budget", "",
                    f"| variant | {header} | seeds |", "|---|" + "---|" * (len(names) + 1), *rows, ""]  # fmt: skip
    return out


def render_report(cells: list[dict], figures_dir: Path | None = None) -> str:
    out = ["# Few-demo benchmark results", "",
           "Success rates in % (mean ± std over seeds) from `scripts/benchmark_fewdemo.py`; the paper's LIBERO averages "
           "are shown beside ours for orientation only (different benchmark, compute and protocol).", ""]  # fmt: skip
    if not cells:
        return "\n".join([*out, "No finished cells yet.", ""])
    for suite, profile in sorted({(c["suite"], c["profile"]["name"]) for c in cells}):
        chosen = [c for c in cells if c["suite"] == suite and c["profile"]["name"] == profile]
        example = chosen[0]
        episodes = example["eval_episodes_per_task"]
        out += [f"## {suite}, profile `{profile}`", "",
                f"Profile: {json.dumps({k: v for k, v in example['profile'].items() if not k.endswith('flags')})}", "",
                f"Each seed's per-task rate is over {episodes} episodes: one episode moves it by {100 / episodes:g} points.", ""]  # fmt: skip
        if suite == "pingpong":
            rates = {v: _average(chosen, v) for v in dict.fromkeys(TABLE1_ROWS + TABLE2_ROWS)}
            out += ["### Ping-pong return rate", "", "| variant | ours (% of serves) | seeds | paper (real robot, 100 serves) |",
                    "|---|---|---|---|"]  # fmt: skip
            out += [f"| {v} | {r:.1f} | {len(_runs(chosen, v))} | {PAPER_PINGPONG.get(v, '')} |"
                    for v, r in rates.items() if r is not None]  # fmt: skip
            out.append("")
        else:
            out += ["### Table 1 layout: methods", "", *_table(chosen, TABLE1_ROWS, PAPER_TABLE1), "",
                    "### Table 2 layout: routing designs", "", *_table(chosen, TABLE2_ROWS, PAPER_TABLE2), ""]  # fmt: skip
        out += ["### The paper's orderings on this suite", "", *_orderings(chosen, suite), ""]
        routing = _routing(chosen)
        if routing:
            out += ["### Expert balance of the trajectory models (end of training)", "", *routing, ""]
        commands = sorted({c["command"] for c in chosen})
        out += ["### Machine and commands", "", f"- machine: `{json.dumps(example['machine'])}`",
                *[f"- command: `{command}`" for command in commands], ""]  # fmt: skip
    out += _budgets(cells)
    if figures_dir is not None:
        present = {name: caption for name, caption in FIGURES.items() if (figures_dir / name).is_file()}
        for gif in sorted(figures_dir.glob("tracks_*.gif")):  # scripts/render_policy_tracks.py
            present[gif.name] = (f"A `mate` policy's rollout ({gif.stem.removeprefix('tracks_')}) with the tracks "
                                 "its trajectory model predicts at each step drawn over the frame.")  # fmt: skip
        if present:
            out += ["## Figures", ""]
            for name, caption in present.items():
                out += [f"![{name}]({name})", "", caption, ""]
    return "\n".join(out)
