"""Intervals, paired verdicts and a power estimate for benchmark cells.

A variant's result on one suite is a (seeds, tasks, episodes) array of 0/1 successes: one row per training
seed, the episodes of every task in evaluation-seed order. Both sources of noise enter every interval
through a **hierarchical bootstrap**: each replicate draws the training seeds with replacement, then, within
each drawn seed and task, the episodes with replacement; the interval is the 2.5 and 97.5 percentiles of
the replicates' mean (in success points, 0-100).

A comparison of two variants is made on their **paired** difference: both are resampled with the same
drawn seeds and, where the cells record per-episode results on the same evaluation seeds, the same drawn
episodes, so that the object placements both met cancel. Cells of the old protocol (per-task rates only)
are expanded into that many successes and failures per task and their episodes are drawn independently
(unpaired). The verdict on a claim "a > b" (or "a < b") is "holds" when the interval of a - b lies on the
claimed side of 0, "reversed" when it lies on the other side, "not resolved" when it contains 0.

    python -m bench.stats --cells benchmarks/cells   # the power note of RESULTS.md
    python -m bench.stats --compare A.json B.json    # two cells (or curve points) paired: A - B, its interval
    python -m bench.stats --compare A0 B0 --compare A1 B1   # one pair per training seed: A - B over the seeds
    python -m bench.stats --pool S0.json S1.json S2.json     # one variant's cells, a seed each: the average
"""

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

BOOTSTRAP_REPLICATES = 4000
Z_95, Z_POWER_80 = 1.959964, 0.841621  # two-sided 95 % interval; 80 % power


def episode_successes(cell: dict, task: str) -> np.ndarray:
    """0/1 successes of one cell's task in evaluation-seed order; from the per-task rate for old cells."""
    per_episode = cell.get("per_episode")
    if per_episode is not None:
        return np.asarray(per_episode[task]["success"], dtype=float)
    n = cell["eval_episodes_per_task"]
    successes = round(cell["per_task_success"][task] * n / 100)
    return np.repeat([1.0, 0.0], [successes, n - successes])


def is_paired(cells: list[dict]) -> bool:
    """Whether every cell records per-episode results on one shared list of evaluation seeds."""
    starts = {(c.get("eval_seeds") or {}).get("start") for c in cells}
    return all("per_episode" in c for c in cells) and len(starts) == 1 and None not in starts


def success_array(cells: list[dict], tasks: list[str]) -> np.ndarray:
    """(seeds, tasks, episodes) successes of one variant's cells, in the cells' order."""
    rows = [[episode_successes(c, t) for t in tasks] for c in cells]
    lengths = {len(episodes) for row in rows for episodes in row}
    if len(lengths) != 1:
        raise ValueError(f"cells of variant {cells[0]['variant']!r} differ in episodes per task: {sorted(lengths)}")
    return np.asarray(rows)


def _resample(x: np.ndarray, seed_draw: np.ndarray, episode_draw: np.ndarray) -> np.ndarray:
    """(replicates, tasks) means of x (S, T, N) over the drawn seeds (R, S) and episodes (R, S, T, N)."""
    tasks = np.arange(x.shape[1])[None, None, :, None]
    return x[seed_draw[:, :, None, None], tasks, episode_draw].mean(axis=(1, 3))


def _draws(rng: np.random.Generator, shape: tuple[int, int, int], replicates: int):
    S, T, N = shape
    return rng.integers(S, size=(replicates, S)), rng.integers(N, size=(replicates, S, T, N))


@dataclass
class Estimate:
    """A mean in success points with its 95 % hierarchical-bootstrap interval."""

    mean: float
    low: float
    high: float

    def __str__(self) -> str:
        return f"{self.mean:.1f} [{self.low:.1f}, {self.high:.1f}]"


def _estimate(point: float, replicates: np.ndarray) -> Estimate:
    low, high = np.percentile(replicates, [2.5, 97.5])
    return Estimate(100 * point, 100 * float(low), 100 * float(high))


def estimate(x: np.ndarray, rng: np.random.Generator | None = None, replicates: int = BOOTSTRAP_REPLICATES):
    """Per task and for the task average: the mean over seeds and episodes, with its interval.

    Returns ``(per_task, average)``: a list of :class:`Estimate`, one per task, and one :class:`Estimate`.
    """
    rng = rng or np.random.default_rng(0)
    means = _resample(x, *_draws(rng, x.shape, replicates))  # (R, T)
    per_task = [_estimate(float(x[:, t].mean()), means[:, t]) for t in range(x.shape[1])]
    return per_task, _estimate(float(x.mean()), means.mean(axis=1))


VERDICTS = ("holds", "reversed", "not resolved")


@dataclass
class Comparison:
    """The paired difference a - b of the task averages, its interval, and the verdict on "a op b"."""

    difference: Estimate
    verdict: str
    seeds: int
    episodes: int
    paired: bool


def mean_difference(a, b, replicates: int = 10_000) -> tuple[float, float, float]:
    """Mean of ``a - b`` over paired units (held-out videos, batches), with a 95% bootstrap interval over the
    units: ``(difference, low, high)``."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    draws = np.random.default_rng(0).integers(len(d), size=(replicates, len(d)))
    low, high = np.percentile(d[draws].mean(axis=1), [2.5, 97.5])
    return float(d.mean()), float(low), float(high)


def verdict(low: float, high: float, op: str) -> str:
    """"holds" / "reversed" / "not resolved" for the claim "a op b" given the interval of a - b."""
    if op not in (">", "<"):
        raise ValueError(f"op must be '>' or '<', got {op!r}")
    sign = 1 if op == ">" else -1
    low, high = sorted((sign * low, sign * high))
    return "holds" if low > 0 else "reversed" if high < 0 else "not resolved"


def compare(x_a: np.ndarray, x_b: np.ndarray, op: str, paired: bool, rng: np.random.Generator | None = None,
            replicates: int = BOOTSTRAP_REPLICATES) -> Comparison:  # fmt: skip
    """Claim "a op b" judged on the difference of task averages; x_a, x_b are (S, T, N) on the same seeds.

    ``paired``: the episodes are the same initial states in both (drawn together); else drawn apart.
    """
    if x_a.shape[:2] != x_b.shape[:2]:
        raise ValueError(f"a and b must cover the same seeds and tasks, got {x_a.shape[:2]} and {x_b.shape[:2]}")
    if paired and x_a.shape != x_b.shape:
        raise ValueError(f"paired episodes need equal shapes, got {x_a.shape} and {x_b.shape}")
    rng = rng or np.random.default_rng(0)
    seed_draw, episodes_a = _draws(rng, x_a.shape, replicates)
    episodes_b = episodes_a if paired else _draws(rng, x_b.shape, replicates)[1]
    diff = _resample(x_a, seed_draw, episodes_a).mean(axis=1) - _resample(x_b, seed_draw, episodes_b).mean(axis=1)
    difference = _estimate(float(x_a.mean() - x_b.mean()), diff)
    return Comparison(difference, verdict(difference.low, difference.high, op), x_a.shape[0], x_a.shape[2], paired)


def compare_cells(a: dict, b: dict) -> Comparison:
    """The paired difference a - b of two cells' (or curve points') task averages, e.g. one policy under two
    evaluation settings; both must hold per-episode results of the same tasks on the same env seeds."""
    return compare_cell_pairs([(a, b)])


def compare_cell_pairs(pairs: list[tuple[dict, dict]]) -> Comparison:
    """The paired difference a - b over several training seeds, one (a, b) pair of cells per seed: the seeds are
    drawn, then the episodes within each, for both rows together. Every pair must hold per-episode results of the
    same tasks on the same env seeds, with one episode count for all."""
    tasks = sorted(pairs[0][0].get("per_episode") or {})
    for a, b in pairs:
        if not tasks or sorted(a.get("per_episode") or {}) != tasks or sorted(b.get("per_episode") or {}) != tasks:
            raise ValueError(f"the cells must all have per_episode results of the same tasks, got "
                             f"{sorted(a.get('per_episode') or {})} and {sorted(b.get('per_episode') or {})}")  # fmt: skip
        differ = [t for t in tasks if a["per_episode"][t]["seeds"] != b["per_episode"][t]["seeds"]]
        if differ:
            raise ValueError(f"the cells {_cell_name(a)} and {_cell_name(b)} were evaluated on different env seeds "
                             f"for {differ}: they cannot be paired")  # fmt: skip
    x_a, x_b = (success_array([pair[side] for pair in pairs], tasks) for side in (0, 1))
    return compare(x_a, x_b, ">", paired=True)


def pool_cells(cells: list[dict]) -> tuple[Estimate, int]:
    """One variant's task average over its cells, one per training seed (which may come from different
    evaluation profiles of the same episodes), with the hierarchical-bootstrap interval over seeds and episodes;
    and the episodes per task it rests on (from the cells' results, so old-protocol cells count too)."""
    tasks = sorted(cells[0]["per_task_success"])
    for cell in cells:
        if sorted(cell["per_task_success"]) != tasks:
            raise ValueError(f"the cell {_cell_name(cell)} covers the tasks {sorted(cell['per_task_success'])}, "
                             f"not {tasks}: cells pooled over seeds must cover the same tasks")  # fmt: skip
    x = success_array(cells, tasks)
    return estimate(x)[1], x.shape[2]


def _cell_name(cell: dict) -> str:
    return f"{cell.get('variant')!r} (seed {cell.get('seed')})"


# Power: how many seeds x episodes resolve a gap


@dataclass
class Spread:
    """Noise of a cell's task-average success, as fractions: between training seeds and between episodes."""

    seed_sd: float  # sd across training seeds of one variant's task average, episode noise removed
    episode_var: float  # p (1 - p) of one episode, pooled over variants, tasks and seeds
    groups: int  # (suite, profile, variant) groups with >= 2 seeds that the estimate pools


def spread_from_cells(cells: list[dict]) -> Spread:
    """Pool the seed and episode spread of every (suite, profile, variant) with at least two seeds."""
    groups: dict[tuple, list[dict]] = {}
    for c in cells:
        groups.setdefault((c["suite"], c["profile"]["name"], c["variant"]), []).append(c)
    seed_vars, episode_vars = [], []
    for group in groups.values():
        if len(group) < 2:
            continue
        tasks = sorted(group[0]["per_task_success"])
        x = success_array(group, tasks)  # (S, T, N)
        p = x.mean(axis=2)  # (S, T)
        noise = (p * (1 - p)).mean() / (x.shape[1] * max(x.shape[2] - 1, 1))  # episode part of the average's variance
        seed_vars.append(max(0.0, float(p.mean(axis=1).var(ddof=1) - noise)))
        episode_vars.append(float((p * (1 - p)).mean()))
    if not seed_vars:
        raise ValueError("the spread needs at least one variant with two or more seeds")
    return Spread(math.sqrt(float(np.mean(seed_vars))), float(np.mean(episode_vars)), len(seed_vars))


def detectable_gap(spread: Spread, seeds: int, episodes: int, tasks: int) -> float:
    """Smallest true gap (points) that a paired comparison of two variants resolves with 80 % power at 95 %.

    The difference of two task averages over ``seeds`` seeds has variance ``2 seed_sd^2 / seeds +
    2 episode_var / (seeds tasks episodes)``; the episode term assumes no correlation between the pair's
    episodes, so pairing can only make the gap smaller than this.
    """
    variance = 2 * spread.seed_sd**2 / seeds + 2 * spread.episode_var / (seeds * tasks * episodes)
    return 100 * (Z_95 + Z_POWER_80) * math.sqrt(variance)


def seeds_needed(spread: Spread, gap: float, episodes: int, tasks: int, max_seeds: int = 1000) -> int | None:
    """Fewest training seeds at which :func:`detectable_gap` is at most ``gap`` points (None beyond max_seeds)."""
    return next((s for s in range(2, max_seeds + 1) if detectable_gap(spread, s, episodes, tasks) <= gap), None)


def power_table(spread: Spread, tasks: int, seeds=(3, 5, 10, 20), episodes=(5, 20, 50, 100)) -> list[str]:
    """Markdown: :func:`detectable_gap` for each seeds x episodes-per-task."""
    lines = ["| seeds \\ episodes per task | " + " | ".join(map(str, episodes)) + " |", "|---|" + "---|" * len(episodes)]
    for s in seeds:
        lines.append(f"| {s} | " + " | ".join(f"{detectable_gap(spread, s, n, tasks):.1f}" for n in episodes) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", default="benchmarks/cells")
    parser.add_argument("--suite", default="metaworld")
    parser.add_argument("--tasks", type=int, default=5)
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"), action="append",
                        help="two cell (or curve-point) JSONs of the same tasks and env seeds: the paired A - B; "
                             "repeat it, one pair per training seed, for the difference over the seeds")  # fmt: skip
    parser.add_argument("--pool", nargs="+", type=Path, metavar="CELL",
                        help="one variant's cell (or curve-point) JSONs, one per training seed: their average with its "
                             "interval")  # fmt: skip
    args = parser.parse_args()
    # A missing cell, or cells that cannot be paired or pooled: one line naming it (lerobot_mate's
    # exit_on_bad_input would import torch, which the statistics do not need).
    try:
        _run(args)
    except (FileNotFoundError, ValueError) as error:
        raise SystemExit(f"error: {error}") from None


def _run(args: argparse.Namespace) -> None:
    if args.pool:
        cells = [json.loads(path.read_text()) for path in args.pool]
        average, episodes = pool_cells(cells)
        print(f"{cells[0]['variant']}: {average} ({len(cells)} seed(s), {episodes} episodes per task)")
        return
    if args.compare:
        pairs = [tuple(json.loads(path.read_text()) for path in pair) for pair in args.compare]
        result = compare_cell_pairs(pairs)
        same = sum(x == y for a, b in pairs for t in a["per_episode"]
                   for x, y in zip(a["per_episode"][t]["success"], b["per_episode"][t]["success"]))  # fmt: skip
        total = sum(len(a["per_episode"][t]["success"]) for a, _ in pairs for t in a["per_episode"])
        mean_a, mean_b = (float(np.mean([pair[side]["success"] for pair in pairs])) for side in (0, 1))
        print(f"A {mean_a:.1f}, B {mean_b:.1f}: A - B = {result.difference} points ({len(pairs)} seed(s), "
              f"{result.episodes} episodes per task, paired), "
              f"{'not resolved' if result.verdict == 'not resolved' else 'resolved'}; "
              f"{same} of {total} episodes end alike")  # fmt: skip
        return
    from bench.report import load_cells  # it imports torch (seconds), which --compare and --pool do not need

    spread = spread_from_cells([c for c in load_cells(args.cells) if c["suite"] == args.suite])
    print(f"seed sd {100 * spread.seed_sd:.1f} points, episode p(1-p) {spread.episode_var:.3f}, "
          f"pooled over {spread.groups} variant groups")  # fmt: skip
    print("\n".join(power_table(spread, args.tasks)))
    for episodes in (20, 50, 100):
        print(f"a 5-point gap needs {seeds_needed(spread, 5.0, episodes, args.tasks)} seeds at {episodes} episodes per task")


if __name__ == "__main__":
    main()
