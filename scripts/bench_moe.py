"""Forward+backward time of each MoE variant against a dense FFN of equal active FLOPs, at ATM's shape.

The input is ATM's track-transformer batch: x = (64, 193, 384) (batch 64, 193 tokens, d = 384), in training
mode (noise, capacity and dropout on). The variants are the paper's Table 2 rows as the presets hold them:
the ``policy.track_transformer.moe`` block of ``configs/policy/<name>.json`` (``baseline`` is ATM's dense
FFN of width 4 d).

FLOP matching. The active multiply-accumulates per token of one forward (``MoEFFN.active_macs_per_token``,
read from the built weights), counting matrix products only (biases, activations, normalisation, softmax,
sort and gather are not counted), are

* dense FFN of hidden width H: ``2 d H``;
* MoE: ``2 d^2`` for ``W_mh`` and ``W_merge`` when h > 1, plus the router on each of the h sub-tokens
  (``(d/h) E``, or ``(d/h) p + p E`` with a cosine projection of width p), plus the k experts each of the h
  sub-tokens runs, ``h k 2 (d/h) H_e``, as if capacity dropped nothing.

Each variant is timed against a dense FFN (Linear -> GELU -> Dropout -> Linear -> Dropout) of width
``H = round(MoE MACs / (2 d))``. A variant and its dense twin are timed as a pair, back to back, in an
order that rotates every repeat, so that load from other processes hits both sides alike; the table shows
the medians over the repeats, and each ratio is the median of the per-repeat ratios. The 1-minute load
average before and after is printed and saved: with more runnable processes than cores, every parallel
op waits for a descheduled thread, and the many small ops of the MoE suffer far more than the dense FFN's
six large ones (``--threads 1`` is immune to that).

    python scripts/bench_moe.py --out benchmarks/bench_moe.json

The last line printed is ``mate_moe/dense_ffn fwd+bwd ratio: <x>``, <x> being the ``mate`` preset's ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import asdict
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package

from bench.moe_cost import TABLE2_PRESETS  # noqa: E402
from lerobot_mate.moe import MoEConfig, MoEFFN  # noqa: E402
from lerobot_mate.presets import preset_moe  # noqa: E402

TABLE_2 = TABLE2_PRESETS


def time_fwd_bwd(module: torch.nn.Module, x: torch.Tensor, grad: torch.Tensor) -> float:
    """Seconds for one forward + backward, the MoE's aux loss included."""
    module.zero_grad(set_to_none=True)
    x.grad = None
    start = time.perf_counter()
    out = module(x)
    outputs, grads = [out], [grad]
    if module.last_routing is not None:
        outputs.append(module.last_routing.aux_loss)
        grads.append(torch.ones_like(outputs[-1]))
    torch.autograd.backward(outputs, grads)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--tokens", type=int, default=193)
    parser.add_argument("--dim", type=int, default=384)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/bench_moe.json"))
    args = parser.parse_args()

    torch.manual_seed(0)
    torch.set_num_threads(args.threads)
    x = torch.randn(args.batch, args.tokens, args.dim, requires_grad=True)
    grad = torch.randn_like(x)
    pairs = {}
    for name in TABLE_2:
        moe = MoEFFN(args.dim, preset_moe(name)).train()
        macs = moe.active_macs_per_token()
        hidden = round(macs / (2 * args.dim))
        twin = MoEConfig(router="none", expert_hidden_dim=hidden, dropout=moe.config.dropout)
        pairs[name] = (moe, MoEFFN(args.dim, twin).train(), macs, hidden)

    times = {name: ([], []) for name in pairs}
    names = list(pairs)
    load_before = os.getloadavg()[0]
    for r in range(args.warmup + args.repeats):
        for i in range(len(names)):
            name = names[(i + r) % len(names)]  # rotate the order every repeat
            moe, dense, _, _ = pairs[name]
            t_moe, t_dense = time_fwd_bwd(moe, x, grad), time_fwd_bwd(dense, x, grad)
            if r >= args.warmup:
                times[name][0].append(t_moe)
                times[name][1].append(t_dense)

    rows = []
    for name, (moe_t, dense_t) in times.items():
        moe, _, macs, hidden = pairs[name]
        rows.append(
            dict(
                variant=name,
                config=asdict(moe.config),
                active_mmacs_per_token=macs / 1e6,
                matched_dense_hidden=hidden,
                moe_ms=1e3 * statistics.median(moe_t),
                dense_ms=1e3 * statistics.median(dense_t),
                ratio=statistics.median(m / d for m, d in zip(moe_t, dense_t)),
            )
        )
    load = (load_before, os.getloadavg()[0])
    header = f"{'variant':<15}{'MMAC/token':>11}{'dense H':>9}{'moe ms':>9}{'dense ms':>10}{'ratio':>7}"
    print(f"x = ({args.batch}, {args.tokens}, {args.dim}), {args.threads} threads, torch {torch.__version__}, "
          f"median of {args.repeats} fwd+bwd after {args.warmup} warm-up, 1-min load average "
          f"{load[0]:.1f} -> {load[1]:.1f} on {os.cpu_count()} CPUs")
    print(header)
    for row in rows:
        print(f"{row['variant']:<15}{row['active_mmacs_per_token']:>11.3f}{row['matched_dense_hidden']:>9}"
              f"{row['moe_ms']:>9.1f}{row['dense_ms']:>10.1f}{row['ratio']:>7.2f}")
    mate_ratio = next(row["ratio"] for row in rows if row["variant"] == "mate")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(
        shape=[args.batch, args.tokens, args.dim], threads=args.threads, repeats=args.repeats,
        warmup=args.warmup, torch=torch.__version__, machine=platform.processor() or platform.machine(),
        cpus=os.cpu_count(), load_average=load, rows=rows, mate_ratio=mate_ratio), indent=2) + "\n")
    print(f"mate_moe/dense_ffn fwd+bwd ratio: {mate_ratio:.3f}")


if __name__ == "__main__":
    main()
