"""Which table-tennis observations carry the return: a cheap behaviour-cloning probe without cameras.

    python scripts/probe_pingpong_observations.py --output benchmarks/pingpong_probe.json

Records expert returns on the ball-tracker observation (no rendering: ~0.25 s per serve), then for each
probe row trains a small MLP from a window of ``environment_state`` (optionally with the joint positions
``agent_pos``) to a chunk of joint targets and plays it on seeded serves that no demo used. Rows differ in
one setting each: the joint state as an input, the length of the ball-tracker history, the demo count. It
prints the return rate (95% bootstrap interval over serves) and the miss breakdown per row; ``--output`` adds
the rows to the JSON, replacing earlier rows of the same name and training steps. The probe is no
policy of this package: it tells which inputs and how many demos the ``mate`` policy's table-tennis recipe
needs, at a few CPU-minutes per row instead of an hour.
"""

import argparse
import collections
import json
import os
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/

from bench.stats import estimate  # noqa: E402
from lerobot_mate.envs.pingpong.expert import PingPongExpert  # noqa: E402
from lerobot_mate.envs.pingpong.outcomes import MISSES, OUTCOMES  # noqa: E402
from lerobot_mate.envs.pingpong.pingpong import make_pingpong_env  # noqa: E402
from lerobot_mate.recording import PINGPONG_ACTION_NOISE  # noqa: E402

EVAL_SEED_START = 100_000  # far from the demos' seeds 0, 1, ...


@dataclass(frozen=True)
class ProbeRow:
    name: str
    demos: int
    history: int  # environment_state steps in the input window
    joint_state: bool  # agent_pos of the current step as an input
    chunk: int = 10  # joint targets predicted per query
    executed: int = 5  # of which this many are executed before the next query


ROWS = (
    ProbeRow("joint state + ball, 10 steps", 400, 10, True),
    ProbeRow("ball, 10 steps", 400, 10, False),
    ProbeRow("ball, 5 steps", 400, 5, False),
    ProbeRow("ball, 2 steps", 400, 2, False),
    ProbeRow("ball, 5 steps, 1000 demos", 1000, 5, False),
    ProbeRow("ball, 5 steps, 200 demos", 200, 5, False),
    ProbeRow("ball, 5 steps, 50 demos", 50, 5, False),
    ProbeRow("ball, 5 steps, 10 demos", 10, 5, False),
)


def record_demos(n_demos: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Returned serves of the expert (plus the recordings' action noise) on serve seeds ``seed, seed + 1, ...``."""
    env = make_pingpong_env(obs_type="environment_state_agent_pos")
    expert, rng, episodes, serve = PingPongExpert(env), np.random.default_rng(seed), [], seed
    try:
        while len(episodes) < n_demos:
            observation, _ = env.reset(seed=serve)
            serve += 1
            steps, done, info = collections.defaultdict(list), False, {}
            while not done:
                action = expert(observation)
                action = action + rng.normal(0.0, PINGPONG_ACTION_NOISE, action.shape)
                steps["ball"].append(observation["environment_state"])
                steps["joints"].append(observation["agent_pos"])
                steps["action"].append(action)
                observation, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            if info["is_success"]:
                episodes.append({key: np.asarray(value, np.float32) for key, value in steps.items()})
    finally:
        env.close()
    return episodes


class Probe:
    """MLP: normalised window of ball measurements (+ joints) -> a chunk of min-max normalised joint targets."""

    def __init__(self, row: ProbeRow, episodes: list[dict[str, np.ndarray]], width: int = 512):
        self.row = row
        stack = {key: np.concatenate([e[key] for e in episodes]) for key in ("ball", "joints", "action")}
        self.ball_mean, self.ball_std = stack["ball"].mean(0), stack["ball"].std(0) + 1e-3
        self.joint_mean, self.joint_std = stack["joints"].mean(0), stack["joints"].std(0) + 1e-3
        self.action_low, self.action_range = stack["action"].min(0), np.ptp(stack["action"], 0) + 1e-6
        inputs = row.history * stack["ball"].shape[1] + (stack["joints"].shape[1] if row.joint_state else 0)
        self.action_dim = stack["action"].shape[1]
        self.net = nn.Sequential(
            nn.Linear(inputs, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(), nn.Linear(width, width),
            nn.ReLU(), nn.Linear(width, row.chunk * self.action_dim),
        )  # fmt: skip

    def features(self, ball: np.ndarray, joints: np.ndarray, t: int) -> np.ndarray:
        window = np.clip(np.arange(t - self.row.history + 1, t + 1), 0, None)  # episode start repeats
        x = ((ball[window] - self.ball_mean) / self.ball_std).reshape(-1)
        return np.concatenate([x, (joints[t] - self.joint_mean) / self.joint_std]) if self.row.joint_state else x

    def fit(self, episodes: list[dict[str, np.ndarray]], steps: int, batch_size: int = 256) -> float:
        xs, ys, masks = [], [], []
        for e in episodes:
            n = len(e["action"])
            target = 2 * (e["action"] - self.action_low) / self.action_range - 1
            for t in range(n):
                xs.append(self.features(e["ball"], e["joints"], t))
                future = np.arange(t, t + self.row.chunk)
                ys.append(target[np.minimum(future, n - 1)].reshape(-1))
                masks.append(np.repeat(future < n, self.action_dim))
        x, y, mask = (torch.tensor(np.asarray(a), dtype=torch.float32) for a in (xs, ys, masks))
        optimizer = torch.optim.AdamW(self.net.parameters(), 1e-3, weight_decay=1e-4)
        schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, steps)
        generator = torch.Generator().manual_seed(0)
        started = time.process_time()
        for _ in range(steps):
            batch = torch.randint(0, len(x), (batch_size,), generator=generator)
            loss = (((self.net(x[batch]) - y[batch]) ** 2) * mask[batch]).sum() / mask[batch].sum()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            schedule.step()
        return time.process_time() - started

    @torch.no_grad()
    def play(self, n_serves: int) -> list[str]:
        """Outcome of each serve on seeds EVAL_SEED_START, EVAL_SEED_START + 1, ..."""
        env = make_pingpong_env(obs_type="environment_state_agent_pos")
        outcomes = []
        try:
            for serve in range(EVAL_SEED_START, EVAL_SEED_START + n_serves):
                observation, _ = env.reset(seed=serve)
                ball, joints, queue, done, info = [], [], collections.deque(), False, {}
                while not done:
                    ball.append(observation["environment_state"])
                    joints.append(observation["agent_pos"])
                    if not queue:
                        x = torch.tensor(self.features(np.asarray(ball), np.asarray(joints), len(ball) - 1))
                        chunk = self.net(x.float()[None])[0].numpy().reshape(self.row.chunk, self.action_dim)
                        queue.extend(((chunk + 1) / 2 * self.action_range + self.action_low)[: self.row.executed])
                    observation, _, terminated, truncated, info = env.step(queue.popleft())
                    done = terminated or truncated
                outcomes.append(info["outcome"])
        finally:
            env.close()
        return outcomes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="training steps per row (batch 256)")
    parser.add_argument("--n_serves", type=int, default=100, help="evaluation serves per row")
    parser.add_argument("--seed", type=int, default=0, help="demo serve seeds start here; torch seed")
    parser.add_argument("--rows", nargs="+", default=None, help="row names to run (default: all)")
    parser.add_argument("--output", type=Path, default=None, help="JSON file of the rows")
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    rows = [row for row in ROWS if args.rows is None or row.name in args.rows]
    demos = record_demos(max(row.demos for row in rows), args.seed)
    results = []
    print(f"| probe row | return rate, {args.n_serves} serves (95% CI) | " + " | ".join(MISSES) + " | train CPU-s |")
    print("|---|---|" + "---|" * (len(MISSES) + 1))
    for row in rows:
        probe = Probe(row, demos[: row.demos])
        cpu_seconds = probe.fit(demos[: row.demos], args.steps)
        outcomes = probe.play(args.n_serves)
        returned = np.array([outcome == "returned" for outcome in outcomes], dtype=float)
        _, rate = estimate(returned[None, None, :])
        counts = collections.Counter(outcomes)
        misses = " | ".join(str(counts.get(name, 0)) for name in MISSES)
        print(f"| {row.name} | {rate.mean:.0f}% [{rate.low:.0f}, {rate.high:.0f}] | {misses} | {cpu_seconds:.0f} |",
              flush=True)  # fmt: skip
        results.append({**asdict(row), "steps": args.steps, "return_rate": round(rate.mean, 1),
                        "interval": [round(rate.low, 1), round(rate.high, 1)], "n_serves": args.n_serves,
                        "outcomes": {name: counts.get(name, 0) for name in OUTCOMES},
                        "train_cpu_seconds": round(cpu_seconds, 1)})  # fmt: skip
    if args.output is not None:
        write_rows(args.output, results, shlex.join(["scripts/probe_pingpong_observations.py", *sys.argv[1:]]))


def write_rows(output: Path, rows: list[dict], command: str) -> None:
    """Adds ``rows`` to the JSON at ``output``; a row of the same name and steps is replaced."""
    earlier = json.loads(output.read_text()) if output.is_file() else {"commands": [], "rows": []}
    new = {(row["name"], row["steps"]) for row in rows}
    kept = [row for row in earlier["rows"] if (row["name"], row["steps"]) not in new]
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps({"commands": [*earlier["commands"], command], "rows": kept + rows}, indent=2) + "\n")
    print(f"wrote {len(rows)} rows to {output}")


if __name__ == "__main__":
    main()
