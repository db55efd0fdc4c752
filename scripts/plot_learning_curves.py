"""The learning-curve figure of benchmarks/RESULTS.md: validation success against stage-2 CPU-minutes.

    python scripts/plot_learning_curves.py --cells benchmarks/cells --out benchmarks/learning_curves.png

Reads the points that ``scripts/benchmark_fewdemo.py --curves`` wrote under ``<cells>/curves/``.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package

from bench.curves import plot_curves  # noqa: E402
from bench.report import load_curve_points  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", type=Path, default=Path("benchmarks/cells"))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/learning_curves.png"))
    args = parser.parse_args()
    points = load_curve_points(args.cells)
    if not points:
        parser.error(f"no learning-curve points under {args.cells / 'curves'}: run benchmark_fewdemo.py --curves")
    print(plot_curves(points, args.out))


if __name__ == "__main__":
    main()
