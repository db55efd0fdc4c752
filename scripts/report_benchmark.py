"""Render the benchmark cells as benchmarks/RESULTS.md (Table 1 / Table 2 layouts, paper numbers beside).

    python scripts/report_benchmark.py [--cells benchmarks/cells] [--out benchmarks/RESULTS.md]
        [--expert benchmarks/expert_metaworld.json]
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package

from bench.report import (  # noqa: E402
    EXECUTION_SECTIONS,
    load_cells,
    load_curve_points,
    load_track_models,
    load_track_reliance,
    render_report,
)

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", type=Path, default=REPO / "benchmarks" / "cells")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "RESULTS.md")
    parser.add_argument("--expert", type=Path, default=REPO / "benchmarks" / "expert_metaworld.json",
                        help="the expert row (scripts/eval_mw_expert.py); left out when the file is missing")
    parser.add_argument("--pingpong", type=Path, default=REPO / "benchmarks" / "pingpong_policy.json",
                        help="the table-tennis runs (scripts/collect_pingpong_runs.py); left out when missing")
    args = parser.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    expert = json.loads(args.expert.read_text()) if args.expert.is_file() else None
    benchmarks = REPO / "benchmarks"
    pingpong = {name: json.loads(path.read_text()) if path.is_file() else None
                for name, path in (("runs", args.pingpong), ("probe", benchmarks / "pingpong_probe.json"),
                                   ("expert", benchmarks / "pingpong_expert_eval_seeds.json"))}  # fmt: skip
    pingpong["execution"] = {purpose: json.loads(path.read_text()) for purpose in EXECUTION_SECTIONS
                             if (path := benchmarks / f"pingpong_execution_{purpose}.json").is_file()}  # fmt: skip
    report = render_report(load_cells(args.cells), figures_dir=args.out.parent, expert=expert,
                           curve_points=load_curve_points(args.cells), pingpong=pingpong,
                           track_models=load_track_models(args.cells),
                           track_reliance=load_track_reliance(benchmarks / "track_reliance"))
    args.out.write_text(report)
    print(args.out)


if __name__ == "__main__":
    main()
