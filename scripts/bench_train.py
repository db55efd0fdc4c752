"""Training throughput of ``mate_track`` and ``mate`` on CPU: dense vs MoE trajectory model, cpu vs paper sizes.

Each variant runs in its own process (so its peak memory is its own) on a synthetic two-camera dataset
(``bench/synthetic.py``) through LeRobot's dataset, DataLoader and pre-processor, and reports frames/s
of whole steps and of compute alone, the time waiting for the loader (window reads and video decoding;
``--num-workers 0`` keeps it apart from compute), the trajectory model's share and the peak resident memory.
With ``--rounds`` > 1 the variants take turns and the medians of the step times over rounds are reported
(each round's frames/s stays in the JSON). ``--loading plugin lerobot`` also times each variant with
LeRobot's own data loading (rows ``<variant>+lerobot_loading``: per-key window reads and per-sample video
decoding, the plugin's ``dataset_reads`` and frame cache undone), in the same rounds; ``arrow_rows`` with the
plugin's loading minus its in-memory row store (``<variant>+arrow_rows_loading``). ``--arm NAME FIELD=VALUE ...``
adds rows ``<variant>+NAME`` with those config fields changed, in the same rounds (e.g. a decoder against the
default); ``--malloc plugin glibc`` rows ``<variant>+glibc_malloc`` with glibc's allocator as glibc leaves it
(the plugin's ``host_memory`` turned off). Prints a table, writes the JSON.

    .venv/bin/python scripts/bench_train.py --out benchmarks/bench_train.json
"""

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package

DEFAULT_BATCH = {"cpu": 32, "paper": 8}  # paper: ATM trains with 128, far too slow to time on 2 cores


def run_variant(args) -> None:
    """Child process: one variant, one JSON line on stdout."""
    import torch

    import lerobot_mate  # noqa: F401
    from bench.latency import machine, measure_training, train_policy_config
    from lerobot_mate import dataset_reads

    if args.loading == ["lerobot"]:  # one variant: --loading names one way
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        from lerobot_mate.frame_cache import FRAME_CACHE_ENV

        os.environ[FRAME_CACHE_ENV] = "0"
        LeRobotDataset.__getitem__ = dataset_reads._lerobot_getitem
        LeRobotDataset._query_hf_dataset = dataset_reads._lerobot_query_hf_dataset
    elif args.loading == ["arrow_rows"]:
        dataset_reads.ROW_STORE_MAX_BYTES = 0
    torch.set_num_threads(args.threads)
    track = Path(args.track_model) if args.track_model else None
    config = train_policy_config(args.policy, args.size, args.preset, track, json.loads(args.changes or "{}"))
    result = measure_training(config, Path(args.dataset), args.batch_size, args.steps, args.warmup, args.num_workers,
                              args.video_backend)  # fmt: skip
    print(json.dumps({**result, "loading": args.loading[0], "machine": machine()}))


def parse_fields(fields: list[str], parser: argparse.ArgumentParser) -> dict:
    """``["chunk_size=10", "action_decoder=queries"]`` -> ``{"chunk_size": 10, "action_decoder": "queries"}``."""
    changes = {}
    for field in fields:
        key, sep, value = field.partition("=")
        if not sep or not key:
            parser.error(f"--arm: {field!r} is not FIELD=VALUE")
        try:
            changes[key] = json.loads(value)
        except json.JSONDecodeError:
            changes[key] = value
    return changes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policies", nargs="+", default=["mate_track", "mate"], choices=["mate_track", "mate"])
    parser.add_argument("--sizes", nargs="+", default=["cpu", "paper"], choices=["cpu", "paper"])
    parser.add_argument("--presets", nargs="+", default=["baseline", "mate"], help="trajectory model presets")
    parser.add_argument("--steps", type=int, default=6, help="timed steps per variant and round")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps first (they also fill mate's track cache)")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--batch-size", type=int, default=None, help=f"default per size: {DEFAULT_BATCH}")
    parser.add_argument("--num-workers", type=int, default=0)
    parser.add_argument("--video-backend", default=None, help="default: LeRobot's (torchcodec where it loads)")
    parser.add_argument("--loading", nargs="+", default=["plugin"], choices=["plugin", "arrow_rows", "lerobot"],
                        help="data loading as the installed plugin does it, as it does without its in-memory row "
                             "store (rows read from Arrow once per sample), and/or as LeRobot 0.4.4 alone does it")
    parser.add_argument("--malloc", nargs="+", default=["plugin"], choices=["plugin", "glibc"],
                        help="glibc's allocator as the plugin sets it on import (freed blocks reused) and/or as glibc "
                             "leaves it (LEROBOT_MATE_MALLOC_THRESHOLD_MB=0), as rows <variant>+glibc_malloc")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--arm", nargs="+", action="append", default=[], metavar="NAME FIELD=VALUE",
                        help="also time each variant with these config fields changed (values read as JSON where "
                             "they parse), as rows <variant>+NAME; repeatable")
    parser.add_argument("--work-dir", type=Path, default=Path(tempfile.gettempdir()) / "mate_bench_train")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/bench_train.json"))
    # internal: run one variant in this process
    for name in ("policy", "size", "preset", "dataset", "track_model", "changes"):
        parser.add_argument(f"--{name.replace('_', '-')}", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()  # fmt: skip
    if args.policy:
        run_variant(args)
        return
    arms = {"": {}, **{name: parse_fields(fields, parser) for name, *fields in args.arm}}

    import lerobot_mate  # noqa: F401
    from bench.latency import bench_dataset, save_track_checkpoint, throughput
    from lerobot_mate.host_memory import MALLOC_THRESHOLD_ENV

    jobs = []
    for size in args.sizes:
        dataset = bench_dataset(args.work_dir, size)
        for policy in args.policies:
            for preset in args.presets:
                track = save_track_checkpoint(args.work_dir / f"track_{size}_{preset}", size, preset, dataset) \
                    if policy == "mate" else None  # fmt: skip
                for loading, malloc, (arm, changes) in itertools.product(args.loading, args.malloc, arms.items()):
                    name = (f"{policy}/{size}/{preset}" + ("" if loading == "plugin" else f"+{loading}_loading")
                            + ("" if malloc == "plugin" else "+glibc_malloc") + (f"+{arm}" if arm else ""))  # fmt: skip
                    jobs.append((name, policy, size, preset, dataset, track, loading, malloc, changes))
    runs: dict[str, list[dict]] = {name: [] for name, *_ in jobs}
    for _ in range(args.rounds):
        for name, policy, size, preset, dataset, track, loading, malloc, changes in jobs:
            cmd = [sys.executable, __file__, f"--policy={policy}", f"--size={size}", f"--preset={preset}",
                   f"--loading={loading}", f"--dataset={dataset}", f"--changes={json.dumps(changes)}",
                   f"--batch-size={args.batch_size or DEFAULT_BATCH[size]}", f"--steps={args.steps}",
                   f"--warmup={args.warmup}", f"--num-workers={args.num_workers}", f"--threads={args.threads}",
                   *([f"--track-model={track}"] if track else []),
                   *([f"--video-backend={args.video_backend}"] if args.video_backend else [])]  # fmt: skip
            env = {**os.environ, **({MALLOC_THRESHOLD_ENV: "0"} if malloc == "glibc" else {})}
            done = subprocess.run(cmd, capture_output=True, text=True, env=env)
            if done.returncode != 0:
                sys.exit(f"{name} failed:\n{done.stderr[-3000:]}")
            runs[name].append(json.loads(done.stdout.strip().splitlines()[-1]))
            print(f"{name}: {runs[name][-1]['samples_per_s']} frames/s", file=sys.stderr)

    results = {}
    for name, rounds in runs.items():
        medians = {k: round(float(np.median([r[k] for r in rounds])), 4) for k in rounds[0]
                   if k.endswith("_s") and not k.endswith("per_s")}  # fmt: skip
        medians["compute_page_faults"] = int(np.median([r["compute_page_faults"] for r in rounds]))
        peak = max(r["peak_rss_mb"] for r in rounds)
        results[name] = {**rounds[0], **medians, **throughput(rounds[0]["batch_size"], medians), "peak_rss_mb": peak,
                         "per_round_samples_per_s": [r["samples_per_s"] for r in rounds]}  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": " ".join(sys.argv), "results": results}, indent=2) + "\n")

    print("| policy / size / trajectory model | batch | frames/s (whole step) | frames/s (compute only) "
          "| loader s/step | compute s/step | compute CPU s/step | of which trajectory model | page faults/step "
          "| peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        print(f"| {name} | {r['batch_size']} | {r['samples_per_s']} | {r['compute_samples_per_s']} "
              f"| {r['loader_s']:.3f} | {r['compute_s']:.3f} | {r['compute_cpu_s']:.3f} | {r['track_model_s']:.3f} s "
              f"| {r['compute_page_faults']} | {r['peak_rss_mb']} |")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
