"""``select_action`` latency of the ``mate`` policy on CPU, for the project's env shapes and trajectory models.

Every (env, size, preset) is one randomly initialised policy: size "paper" is ATM's (the config defaults),
"cpu" the ``bench.grid`` cpu profile. The variants run interleaved, one control step each in
turn, through LeRobot's pipelines as lerobot-eval calls them (pre-processor -> select_action ->
post-processor). Prints a Markdown table and writes the JSON.

    .venv/bin/python scripts/bench_inference.py --out benchmarks/bench_inference.json
    .venv/bin/python scripts/bench_inference.py --envs pingpong --sizes paper --compile  # + torch.compile
    .venv/bin/python scripts/bench_inference.py --envs --policy_paths outputs/run/checkpoints/last/pretrained_model

``--policy_paths`` times trained checkpoints as they are (their config, trajectory model and inputs), each
named by its path, with ``--policy_overrides`` set as ``lerobot-eval --policy.FIELD=VALUE`` would; ``--envs``
with no value leaves out the randomly initialised variants.
"""

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import torch
from lerobot.configs.policies import PreTrainedConfig

import lerobot_mate  # noqa: F401  (registers the policies and envs)

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
from bench.latency import (  # noqa: E402
    InferenceVariant,
    env_features,
    inference_policy,
    machine,
    measure_latency,
    profile_overrides,
    raw_observations,
)
from lerobot_mate.policies.mate.modeling_mate import MATEPolicy  # noqa: E402
from lerobot_mate.presets import preset_moe  # noqa: E402


def parse_override(text: str) -> tuple[str, object]:
    field, sep, value = text.partition("=")
    if not sep:
        raise SystemExit(f"--policy_overrides entries are FIELD=VALUE, got {text!r}")
    try:
        return field, json.loads(value)
    except json.JSONDecodeError:
        return field, value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="*", default=["pingpong", "metaworld"],
                        choices=["pingpong", "pingpong2", "metaworld"])
    parser.add_argument("--sizes", nargs="+", default=["paper", "cpu"], choices=["paper", "cpu"])
    parser.add_argument("--presets", nargs="+", default=["baseline", "mate"], help="configs/policy/<name>.json")
    parser.add_argument("--calls", type=int, default=200, help="timed control steps per variant")
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--compile", action="store_true",
                        help="also time each variant with its trajectory model under torch.compile")
    parser.add_argument("--policy_paths", nargs="+", default=[], help="trained mate checkpoints to time as well")
    parser.add_argument("--policy_overrides", nargs="+", default=[], metavar="FIELD=VALUE",
                        help="config fields set on every --policy_paths checkpoint, as lerobot-eval's --policy.FIELD "
                        "(e.g. n_action_steps=1 temporal_ensemble_coeff=0.01); values are JSON")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/bench_inference.json"))
    args = parser.parse_args()  # fmt: skip
    torch.set_num_threads(args.threads)

    variants = []
    for env in args.envs:
        inputs, outputs = env_features(env)
        for size in args.sizes:
            for preset in args.presets:
                for compiled in (False, True) if args.compile else (False,):
                    name = f"{env}/{size}/{preset}" + ("/compiled" if compiled else "")
                    policy = inference_policy(inputs, outputs, preset_moe(preset), **profile_overrides(size))
                    if compiled:
                        # Measured, not offered by the policy: it did not beat eager on 2 CPU cores, and the
                        # MoE's data-dependent expert counts make dynamo recompile until its limit.
                        policy.track_model.predict = torch.compile(
                            policy.track_model.predict, dynamic=False, options={"freezing": True}
                        )
                    variants.append(InferenceVariant(name, policy, raw_observations(inputs, count=8)))
    overrides = dict(parse_override(text) for text in args.policy_overrides)
    for path in args.policy_paths:
        config = dataclasses.replace(PreTrainedConfig.from_pretrained(path), **overrides)  # validated as on load
        policy = MATEPolicy.from_pretrained(path, config=config).eval()
        name = " ".join([path, *args.policy_overrides])
        variants.append(InferenceVariant(name, policy, raw_observations(policy.config.input_features, count=8)))
    if not variants:
        parser.error("nothing to time: name --envs or --policy_paths")
    before = machine()
    results = measure_latency(variants, calls=args.calls, warmup=args.warmup)
    report = {"machine": before, "load_average_1min_after": machine()["load_average_1min"], "results": results}

    print(f"threads={before['threads']} load(1 min)={before['load_average_1min']} -> "
          f"{report['load_average_1min_after']}, {args.calls} calls after {args.warmup} warm-up")
    print("| env / size / trajectory model | select_action p50 / p90 / p99 (ms) | with pre/post-processor "
          "p50 / p90 / p99 (ms) | pre-processor p50 (ms) | select_action CPU p50 (ms) | in trajectory model |")
    print("|---|---|---|---|---|---|")
    for name, r in results.items():
        sel, pipe = r["select_action_ms"], r["pipeline_ms"]
        print(f"| {name} | {sel['p50']} / {sel['p90']} / {sel['p99']} | {pipe['p50']} / {pipe['p90']} / {pipe['p99']} "
              f"| {r['preprocessor_ms']['p50']} | {r['select_action_cpu_ms']['p50']} | {r['track_model_share']:.0%} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
