"""Episodes per second of one MetaWorld task's evaluation: one episode at a time, LeRobot's batched evaluation
(in one process, or with each env in its own process), and policies that act in chunks.

For each ``--n_action_steps`` A, trains a cpu-profile-sized ``mate`` policy predicting A-step chunks
(``chunk_size`` = ``n_action_steps`` = A) for 2 steps on 1 demo (an untrained policy rarely succeeds, so every
episode runs the full ``episode_length``: the slowest case), then evaluates it with the grid's evaluation at
each ``--batch_sizes`` (``--eval.batch_size``) and ``--async_envs`` (``--eval.use_async_envs``) setting, and with
the trajectory model run on every k-th step for each ``--track_update_every`` k. Also
times the two cameras' renders with and without MuJoCo's reflections in the same process, as the env renders
them (``MWSuiteEnv`` turns reflections off):

    python scripts/bench_eval_speed.py --episodes 10 --batch_sizes 1 10 --async_envs false true \\
        --n_action_steps 1 5 --out benchmarks/eval_speed.json
    python scripts/bench_eval_speed.py --episodes 10 --batch_sizes 10 --track_update_every 1 4 8 \\
        --out benchmarks/eval_speed_track_every.json
"""

import argparse
import itertools
import json
import os
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
from bench.grid import EVAL_SEED_START, PROFILES, VARIANTS, Grid, _suites, machine  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CELL_EPISODES = 5 * 50  # a cpu_paired cell: 5 tasks x 50 episodes


def render_ms(task: str, image_size: int, calls: int = 100) -> dict[str, float]:
    """Milliseconds for one step's renders (every camera of the env), reflections off (as the env renders) and
    on, interleaved call by call so both see the same machine load."""
    import mujoco
    import numpy as np

    from lerobot_mate.envs.mw_suite import MWSuiteEnv

    env = MWSuiteEnv(task, image_size=image_size, n_ground_truth_points=0)
    env.reset(seed=0)
    flags = env.renderer.scene.flags
    seconds = {"reflections_off": [], "reflections_on": []}
    try:
        for _ in range(calls):
            for name, flag in (("reflections_off", 0), ("reflections_on", 1)):
                flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = flag
                started = time.perf_counter()
                for camera in env.camera_names:
                    env._render(camera)
                seconds[name].append(time.perf_counter() - started)
    finally:
        env.close()
    return {name: 1e3 * float(np.median(values)) for name, values in seconds.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="button-press-v3")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--batch_sizes", type=int, nargs="+", default=[1, 10])
    parser.add_argument("--async_envs", nargs="+", default=["false"], choices=["false", "true"])
    parser.add_argument("--n_action_steps", type=int, nargs="+", default=[1])
    parser.add_argument("--track_update_every", type=int, nargs="+", default=[1],
                        help="run the trajectory model on every k-th step (--policy.track_update_every)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of each run (OMP_NUM_THREADS)")
    parser.add_argument("--work", type=Path, default=REPO / "outputs" / "eval_speed")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "eval_speed.json")
    args = parser.parse_args()
    base = replace(PROFILES["cpu_paired"], name="eval_speed", n_demos=1, n_videos=1, track_steps=2, policy_steps=2,
                   tasks={"metaworld": (args.task,)}, policies_from=None)  # fmt: skip
    grid = Grid(work=args.work, cells=args.work / "cells", threads=args.threads)
    suite = _suites()["metaworld"]
    os.environ["LP_NUM_THREADS"] = str(args.threads)  # as the grid's runs render
    renders = render_ms(args.task, base.image_size)
    print(f"renders of one step: {renders['reflections_off']:.1f} ms without reflections, "
          f"{renders['reflections_on']:.1f} ms with")  # fmt: skip
    load_before = os.getloadavg()
    rows = []
    for actions in args.n_action_steps:
        # chunked policies share the 1-step profile's data and trajectory model
        profile = base if actions == 1 else replace(
            base, name=f"eval_speed_a{actions}", stage1_from=base.name,
            policy_flags=(*base.policy_flags, f"--policy.chunk_size={actions}", f"--policy.n_action_steps={actions}"),
        )  # fmt: skip
        policy_dir, _, _, _ = grid.train_policy(suite, profile, VARIANTS["mate"], seed=0)
        for every, batch, async_envs in itertools.product(args.track_update_every, args.batch_sizes, args.async_envs):
            out = args.work / "eval" / f"a{actions}_every{every}_batch{batch}_async{async_envs}"
            shutil.rmtree(out, ignore_errors=True)  # an earlier run's result would be read, not timed
            started = time.perf_counter()
            setting = replace(profile, eval_batch_size=batch, eval_async_envs=async_envs == "true",
                              eval_policy_flags=(f"--policy.track_update_every={every}",))
            result = grid.evaluate(policy_dir, suite, args.task, setting, EVAL_SEED_START, args.episodes, out)
            seconds = time.perf_counter() - started
            rate = args.episodes / seconds
            rows.append({"n_action_steps": actions, "track_update_every": every, "batch_size": batch,
                         "async_envs": async_envs == "true", "episodes": args.episodes, "seconds": seconds,
                         "episodes_per_second": rate, "cell_minutes": CELL_EPISODES / rate / 60,
                         "successes": sum(result["success"])})  # fmt: skip
            print(f"n_action_steps {actions}, track_update_every {every}, batch {batch}, async {async_envs}: "
                  f"{args.episodes} episodes in {seconds:.1f} s = {rate:.3f} episodes/s, a 5 x 50 cell in "
                  f"{CELL_EPISODES / rate / 60:.1f} min")  # fmt: skip
    report = {"task": args.task, "episode_length": base.episode_length, "image_size": base.image_size,
              "threads": args.threads, "load_average_before": load_before, "load_average_after": os.getloadavg(),
              "machine": machine(), "renders_ms": renders, "rows": rows,
              "command": " ".join(["python", "scripts/bench_eval_speed.py", *sys.argv[1:]])}  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(args.out)


if __name__ == "__main__":
    main()
