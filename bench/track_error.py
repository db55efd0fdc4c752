"""The benchmark grid's stage-1 metric: each trajectory model's track error on held-out videos.

:meth:`bench.grid.Grid.track_error` records a held-out video set per suite and profile (seed
``HELDOUT_RECORD_SEED``, the training videos use seed 0), runs ``scripts/eval_track_model.py`` on each
trained trajectory model and keeps :func:`cell_summary` of its JSON in every cell that uses the model;
:func:`track_error_table` renders those in ``benchmarks/RESULTS.md`` beside the success tables.
"""

import json
from pathlib import Path

from bench.stats import mean_difference

HELDOUT_RECORD_SEED = 1
TRACK_ERROR_FILE = "track_error.json"  # in the trajectory model's folder, with track_error.png beside it
SUMMARY_KEYS = ("median_px", "p90_px", "mean_px", "zero_motion_median_px", "zero_motion_p90_px",
                "zero_motion_mean_px", "n_errors", "per_episode_mean_px", "moving_min_px", "moving_fraction",
                "moving_median_px", "moving_p90_px", "moving_mean_px", "moving_zero_motion_median_px",
                "moving_zero_motion_p90_px", "moving_zero_motion_mean_px", "per_episode_moving_mean_px",
                "grid_frame_spread_px", "grid_motion_px")


def cell_summary(path: Path) -> dict:
    """The part of ``scripts/eval_track_model.py``'s JSON a cell keeps: per camera and ``all``, the error
    percentiles, the zero-motion reference and the count; plus the held-out set and where the full file is."""
    results = json.loads(Path(path).read_text())
    return {
        "dataset_root": results["dataset_root"], "file": str(path),
        **{camera: {key: row[key] for key in SUMMARY_KEYS if key in row}  # older files lack the later keys
           for camera, row in results["accuracy"].items()},
    }  # fmt: skip


def track_error_table(cells: list[dict], rows: tuple[str, ...]) -> list[str]:
    """One row per trajectory model among ``cells`` (the cells of one suite and profile), presets in ``rows``
    order, then by training seed: median / p90 pixel error per camera and over all, beside zero motion's. A model
    is its track-error file; cells that share one (seeds that used seed 0's model) give one row, seed 0's."""
    models = {}
    for cell in sorted(cells, key=lambda c: c["seed"]):
        if cell.get("track_error"):
            models.setdefault(cell["track_error"]["file"], (cell["track_preset"], cell["seed"], cell["track_error"]))
    if not models:
        return []
    cameras = sorted({key for _, _, s in models.values() for key, row in s.items() if isinstance(row, dict)})
    cameras.remove("all")
    columns = [*cameras, "all"]
    header = " | ".join(f"{c}: median / p90 px" for c in columns)
    lines = [f"| trajectory model | training seed | {header} | zero motion (all): median / p90 px | errors scored |",
             "|---|---|" + "---|" * (len(columns) + 2)]  # fmt: skip

    def order(model: tuple[str, int, dict]) -> tuple:
        return rows.index(model[0]) if model[0] in rows else len(rows), model[0], model[1]

    for preset, seed, summary in sorted(models.values(), key=order):
        values = [f"{summary[c]['median_px']:.2f} / {summary[c]['p90_px']:.2f}" if c in summary else ""
                  for c in columns]  # fmt: skip
        every = summary["all"]
        lines.append(f"| {preset} | {seed} | " + " | ".join(values) + f" | {every['zero_motion_median_px']:.2f} / "
                     f"{every['zero_motion_p90_px']:.2f} | {every['n_errors']} |")  # fmt: skip
    return lines


def paired_difference(a: dict, b: dict, replicates: int = 10_000) -> tuple[float, float, float, int]:
    """Mean pixel error of model a minus model b over the held-out videos both were scored on (the same
    windows and query points), with a 95% bootstrap interval over the videos: ``(difference, low, high,
    videos)``. ``a`` and ``b`` are ``per_episode_mean_px`` maps (video index -> mean error)."""
    videos = sorted(set(a) & set(b), key=int)
    if not videos:
        raise ValueError("the two trajectory models share no scored held-out video")
    return (*mean_difference([a[v] for v in videos], [b[v] for v in videos], replicates), len(videos))
