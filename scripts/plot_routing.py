"""Fig. 4 of the paper: route-load and processed-load scores over training, one line per run.

    python scripts/plot_routing.py --run "MM-MoE (no T/N)=cells/a/telemetry.jsonl" \
        --run "MATE (T/N)=cells/b/telemetry.jsonl" --out benchmarks/routing_load.png

Each file is a ``--policy.telemetry_path`` JSONL log; the score is the mean over MoE layers. Higher is
more balanced (1 = every expert gets the same number of assignments).
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package

from bench.routing_analysis import plot_routing  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", action="append", required=True, help="LABEL=telemetry.jsonl (repeatable)")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/routing_load.png"))
    parser.add_argument("--window", type=int, default=5, help="moving-average window in log rows")
    args = parser.parse_args()
    runs = {}
    for item in args.run:
        label, sep, path = item.rpartition("=")
        if not sep or not label:
            parser.error(f"--run expects LABEL=PATH, got {item!r}")
        runs[label] = Path(path)
    print(plot_routing(runs, args.out, args.window))


if __name__ == "__main__":
    main()
