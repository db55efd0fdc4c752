"""How trained ``mate`` policies execute their action chunks, compared on one list of evaluation seeds.

Each ``--settings`` entry is a name and the ``--policy.*`` overrides ``lerobot-eval`` applies to the saved
config at load time (nothing is retrained), e.g. chunks as trained, every step, ACT's temporal ensembling.
Every (policy, setting) is one ``bench/eval_episodes.py`` run on episodes ``--seed`` ... ``--seed +
--episodes - 1``, two at a time on one torch thread each; a run whose ``eval_info.json`` exists is not run
again. Policies are grouped by run name less its ``_s<seed>`` suffix (the seeds of one recipe); per group and
setting the table gives success with a 95% bootstrap interval (seeds, then episodes), the miss classes where
the env reports them, and the paired difference to the first setting (same seeds, same episodes).

Choose a setting on validation seeds (not the final evaluation's), then evaluate it once on those:

    .venv/bin/python scripts/compare_action_execution.py \\
        --policy_paths outputs/pingpong/policy_mate_d400_s0/checkpoints/last/pretrained_model \\
        --settings "as_trained=" "every_step=--policy.n_action_steps=1" \\
            "ensemble_0.01=--policy.n_action_steps=1 --policy.temporal_ensemble_coeff=0.01" \\
        --seed 200000 --episodes 100 --output_dir outputs/pingpong/execution --out benchmarks/x.json \\
        -- --env.type=pingpong --env.obs_type=pixels_agent_pos_environment_state ...

Arguments after ``--`` are passed to every evaluation (the env's flags).
"""

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.eval_episodes import OUTCOMES_FILE  # noqa: E402
from bench.report import execution_table  # noqa: E402


def parse_setting(text: str) -> tuple[str, list[str]]:
    name, sep, flags = text.partition("=")
    if not sep or not name:
        raise SystemExit(f"--settings entries are NAME=FLAGS (FLAGS may be empty), got {text!r}")
    return name, shlex.split(flags)


def run_name(policy_path: str) -> str:
    """The training run's folder name (``.../RUN/checkpoints/last/pretrained_model`` -> ``RUN``)."""
    parts = Path(policy_path).parts
    return parts[-4] if len(parts) >= 4 and parts[-3] == "checkpoints" else Path(policy_path).name


def evaluate(policy_path: str, flags: list[str], output_dir: Path, args, env_flags: list[str]) -> dict:
    """One evaluation (skipped when it already finished): per-episode success, outcome and its wall seconds."""
    info = output_dir / "eval_info.json"
    if not info.exists():
        output_dir.parent.mkdir(parents=True, exist_ok=True)
        command = [sys.executable, "bench/eval_episodes.py", f"--policy.path={policy_path}", f"--output_dir={output_dir}",
                   f"--eval.n_episodes={args.episodes}", f"--eval.batch_size={args.batch_size}", f"--seed={args.seed}",
                   *env_flags, *flags]  # fmt: skip
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        log = output_dir.parent / f"{output_dir.name}.log"
        with open(log, "w") as handle:
            done = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT, env=env)
        if done.returncode:
            raise SystemExit(f"evaluation failed ({done.returncode}), see {log}")
    result = json.loads(info.read_text())
    (task,) = result["per_task"]
    outcomes = output_dir / OUTCOMES_FILE
    return {"success": [int(bool(s)) for s in task["metrics"]["successes"]],
            "outcomes": json.loads(outcomes.read_text()) if outcomes.is_file() else None,
            "eval_s": result["overall"]["eval_s"]}  # fmt: skip


def main() -> None:
    argv = sys.argv[1:]
    env_flags = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy_paths", nargs="+", required=True)
    parser.add_argument("--settings", nargs="+", required=True, help="NAME=--policy.x=... (first: the reference)")
    parser.add_argument("--seed", type=int, required=True, help="first episode's env seed")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--batch_size", type=int, default=10)
    parser.add_argument("--versus", nargs=2, metavar=("GROUP_A", "GROUP_B"),
                        help="also judge group A > group B per setting, paired by training seed")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--output_dir", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    settings = dict(parse_setting(text) for text in args.settings)

    cells = [(path, name) for name in settings for path in args.policy_paths]
    started = time.time()
    with ThreadPoolExecutor(args.jobs) as pool:
        results = pool.map(lambda cell: evaluate(cell[0], settings[cell[1]],
                                                 args.output_dir / run_name(cell[0]) / cell[1], args, env_flags), cells)  # fmt: skip
        runs: dict[str, dict[str, dict]] = {}
        for (path, name), result in zip(cells, results):
            runs.setdefault(run_name(path), {})[name] = result
    data = {"command": shlex.join(["python", "scripts/compare_action_execution.py", *sys.argv[1:]]),
            "seed": args.seed, "episodes": args.episodes, "settings": settings, "versus": args.versus,
            "runs": runs, "wall_minutes": (time.time() - started) / 60}  # fmt: skip
    print("\n".join(execution_table(data)))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
