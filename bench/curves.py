"""Learning curves of :meth:`bench.grid.Grid.run_curve`: validation success against training CPU-minutes.

Each point is one checkpoint of one training run (variant, seed), evaluated on the validation seeds; its
interval is the bootstrap of :func:`bench.stats.estimate` over that point's episodes (one training seed, so
the interval holds episode noise only, not seed noise).

    python scripts/plot_learning_curves.py --cells benchmarks/cells --out benchmarks/learning_curves.png
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.stats import Comparison, Estimate, compare, estimate


@dataclass(frozen=True)
class CurvePoint:
    policy_steps: int
    train_minutes: float  # trajectory model included
    policy_minutes: float
    episodes_per_task: int
    success: Estimate  # the task average
    tasks: tuple[str, ...]
    successes: np.ndarray  # (tasks, episodes) 0/1 in validation-seed order


def curves(points: list[dict]) -> dict[tuple[str, str, str, int], list[CurvePoint]]:
    """(suite, profile, variant, seed) -> its points in step order, each with the interval of its task average."""
    runs: dict[tuple[str, str, str, int], list[CurvePoint]] = {}
    for p in sorted(points, key=lambda p: p["policy_steps"]):
        tasks = sorted(p["per_episode"])
        lengths = {len(p["per_episode"][t]["success"]) for t in tasks}
        if len(lengths) != 1:
            raise ValueError(f"curve point {p['variant']} step {p['policy_steps']}: tasks differ in episodes {lengths}")
        x = np.asarray([[p["per_episode"][t]["success"] for t in tasks]], dtype=float)  # (1 seed, T, N)
        _, average = estimate(x)
        key = (p["suite"], p["profile"], p["variant"], p["seed"])
        runs.setdefault(key, []).append(CurvePoint(p["policy_steps"], p["train_minutes"], p["policy_minutes"],
                                                   lengths.pop(), average, tuple(tasks), x[0]))  # fmt: skip
    return runs


@dataclass(frozen=True)
class StudyRow:
    """One study arm (a profile that changes one thing in the reference profile) against the reference run of
    the same variant and seed, paired on the validation episodes: at the arm's largest budget, or, for an arm
    that runs longer than the reference (e.g. cheaper steps for the same minutes), the reference's largest."""

    suite: str
    variant: str
    seed: int
    arm: str
    policy_steps: int
    reference: str  # the reference profile
    arm_point: CurvePoint
    reference_point: CurvePoint
    comparison: Comparison  # arm - reference, claim "arm > reference"


def study_rows(points: list[dict], reference: str = "cpu_curves",
               references: dict[str, str] | None = None) -> list[StudyRow]:  # fmt: skip
    """Every arm whose reference run (same suite, variant and seed) has its budget, or ends below it. The
    reference profile is ``reference``, or the arm's own in ``references`` (e.g. the run an evaluation-only
    arm evaluates)."""
    runs = curves(points)
    rows = []
    for (suite, profile, variant, seed), run in sorted(runs.items()):
        against = (references or {}).get(profile, reference)
        base = {c.policy_steps: c for c in runs.get((suite, against, variant, seed), [])}
        arm = run[-1]
        if profile in (reference, against) or not base or (arm.policy_steps not in base and arm.policy_steps < max(base)):
            continue
        ref = base.get(arm.policy_steps, base[max(base)])
        if arm.tasks != ref.tasks:
            raise ValueError(f"{profile} and {against} ({variant}, seed {seed}) were evaluated on different tasks")
        comparison = compare(arm.successes[None], ref.successes[None], ">", paired=True)
        rows.append(StudyRow(suite, variant, seed, profile, arm.policy_steps, against, arm, ref, comparison))
    return rows


def plot_curves(points: list[dict], out: Path) -> Path:
    """One panel per suite: each run's validation success (95% band) against its stage-2 CPU-minutes, runs of
    the study's profiles (e.g. ``cpu_curves_chunks``) beside those of ``cpu_curves``. Evaluation-only arms
    (``policies_from``: another setting of a run already drawn, at its minutes) are in the study table instead."""
    from bench.grid import PROFILES
    from bench.routing_analysis import _pyplot

    evaluation_only = {name for name, profile in PROFILES.items() if profile.policies_from}
    runs = {key: run for key, run in curves(points).items() if key[1] not in evaluation_only}
    suites = sorted({suite for suite, _, _, _ in runs})
    if not suites:
        raise ValueError("no learning-curve points to plot")
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(suites), figsize=(10 * len(suites), 4.5), squeeze=False)
    for ax, suite in zip(axes[0], suites, strict=True):
        chosen = {key: run for key, run in sorted(runs.items()) if key[0] == suite}
        for (_, profile, variant, seed), run in chosen.items():
            minutes = [c.policy_minutes for c in run]
            label = f"{variant}, {profile} (seed {seed})"
            line = ax.plot(minutes, [c.success.mean for c in run], marker="o", label=label)[0]
            ax.fill_between(minutes, [c.success.low for c in run], [c.success.high for c in run],
                            color=line.get_color(), alpha=0.15)  # fmt: skip
        episodes = sorted({c.episodes_per_task for run in chosen.values() for c in run})
        ax.set_title(f"{suite}: validation seeds, {'/'.join(map(str, episodes))} episodes per task")
        ax.set_xlabel("stage-2 training minutes (one torch thread)")
        ax.set_ylabel("success, task average (%)")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
