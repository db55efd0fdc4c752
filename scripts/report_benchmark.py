"""Render the benchmark cells as benchmarks/RESULTS.md (Table 1 / Table 2 layouts, paper numbers beside).

    python scripts/report_benchmark.py [--cells benchmarks/cells] [--out benchmarks/RESULTS.md]
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package

from bench.report import load_cells, render_report  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", type=Path, default=REPO / "benchmarks" / "cells")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "RESULTS.md")
    args = parser.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(render_report(load_cells(args.cells), figures_dir=args.out.parent))
    print(args.out)


if __name__ == "__main__":
    main()
