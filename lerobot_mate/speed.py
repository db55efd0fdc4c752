"""Latency and throughput measurement behind ``scripts/bench_inference.py`` and ``scripts/bench_train.py``.

A shared CPU makes every timing noisy, so the inference helpers interleave the variants call by call
(a burst of load hits all of them alike) and report percentiles; each result records the load average
it was measured under. Policies are randomly initialised: latency and throughput do not depend on the
weights, except that a trained router may spread the tokens over its experts differently.
"""

import functools
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.utils import env_to_policy_features

from lerobot_mate.moe import MoEConfig
from lerobot_mate.policies.mate.configuration_mate import MATEConfig
from lerobot_mate.policies.mate.modeling_mate import MATEPolicy
from lerobot_mate.policies.mate.processor_mate import make_mate_pre_post_processors
from lerobot_mate.policies.mate_track.configuration_mate_track import TrackTransformerConfig, camera_name

PRESETS = Path(__file__).resolve().parents[1] / "configs" / "policy"
TASK = "return the ball to the opponent's half"


def preset_moe(name: str) -> MoEConfig:
    """The trajectory model's FFN of the preset ``configs/policy/<name>.json`` (e.g. "baseline", "mate")."""
    return MoEConfig(**json.loads((PRESETS / f"{name}.json").read_text())["policy"]["track_transformer"]["moe"])


def env_features(env: str) -> tuple[dict[str, PolicyFeature], dict[str, PolicyFeature]]:
    """(input, output) policy features of the project's envs, from their LeRobot env configs:
    "pingpong" (its default camera ``front``, 8-D), "pingpong2" (``front`` and ``side``) and "metaworld"
    (``corner`` and ``gripper``, 4-D), all at 128 px."""
    from lerobot_mate.envs.mw_suite import MWSuiteEnvConfig
    from lerobot_mate.envs.pingpong import PingPongEnvConfig

    configs = {
        "pingpong": PingPongEnvConfig,
        "pingpong2": lambda: PingPongEnvConfig(camera_names=["front", "side"]),
        "metaworld": MWSuiteEnvConfig,
    }
    features = env_to_policy_features(configs[env]())
    outputs = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
    return {k: f for k, f in features.items() if k not in outputs}, outputs


def unit_stats(features: dict[str, PolicyFeature]) -> dict[str, dict[str, torch.Tensor]]:
    """Mean 0 / std 1 / range [-1, 1] stats for the state and action, so the normalisers do their real work."""
    return {
        key: {"mean": torch.zeros(f.shape), "std": torch.ones(f.shape), "min": -torch.ones(f.shape),
              "max": torch.ones(f.shape)}
        for key, f in features.items()
        if f.type in (FeatureType.STATE, FeatureType.ACTION)
    }  # fmt: skip


def inference_policy(
    inputs: dict[str, PolicyFeature], outputs: dict[str, PolicyFeature], moe: MoEConfig, **overrides
) -> MATEPolicy:
    """A ``mate`` policy in eval mode at the default (ATM) sizes unless ``overrides`` say otherwise
    (``track_transformer`` takes a dict of ``TrackTransformerConfig`` fields), with a ``moe`` trajectory model."""
    cameras = sorted(camera_name(k) for k, f in inputs.items() if f.type is FeatureType.VISUAL)
    track = TrackTransformerConfig(moe=moe, cameras=cameras, **overrides.pop("track_transformer", {}))
    config = MATEConfig(device="cpu", input_features=inputs, output_features=outputs, track_transformer=track, **overrides)
    return MATEPolicy(config).eval()


def raw_observations(inputs: dict[str, PolicyFeature], count: int, seed: int = 0) -> list[dict]:
    """``count`` observations as lerobot-eval hands them to the pre-processor: batched float frames in
    [0, 1], the state and the task strings."""
    generator = torch.Generator().manual_seed(seed)
    return [
        {**{key: torch.rand(1, *f.shape, generator=generator) for key, f in inputs.items()}, "task": [TASK]}
        for _ in range(count)
    ]


class Stopwatch:
    """Adds up the wall time spent in the functions it wraps (``seconds``, set back to 0 by the caller)."""

    def __init__(self):
        self.seconds = 0.0

    def wrap(self, fn):
        @functools.wraps(fn)
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start

        return timed


@dataclass
class InferenceVariant:
    """One policy under test with its pipelines and the observations it is fed in turn."""

    name: str
    policy: MATEPolicy
    observations: list[dict]
    samples: dict[str, list[float]] = field(default_factory=dict)

    def __post_init__(self):
        stats = unit_stats({**self.policy.config.input_features, **self.policy.config.output_features})
        self.preprocessor, self.postprocessor = make_mate_pre_post_processors(self.policy.config, stats)
        self.track_watch = Stopwatch()
        if self.policy.track_model is not None:
            self.policy._predict_tracks = self.track_watch.wrap(self.policy._predict_tracks)

    def step(self, observation: dict, record: bool) -> None:
        """One control step as lerobot-eval makes it: pre-process, select_action, post-process.

        Besides wall time it records the CPU time of select_action (summed over threads): on a shared
        machine that is what the call costs, while wall time also counts the waits for a free core."""
        self.track_watch.seconds = 0.0
        start = time.perf_counter()
        batch = self.preprocessor(observation)
        selecting, cpu_start = time.perf_counter(), time.process_time()
        action = self.policy.select_action(batch)
        selected, cpu_end = time.perf_counter(), time.process_time()
        self.postprocessor(action)
        end = time.perf_counter()
        if record:
            for key, seconds in (("pipeline", end - start), ("select_action", selected - selecting),
                                 ("select_action_cpu", cpu_end - cpu_start), ("preprocessor", selecting - start),
                                 ("track_model", self.track_watch.seconds)):
                self.samples.setdefault(key, []).append(seconds)  # fmt: skip


def measure_latency(variants: list[InferenceVariant], calls: int, warmup: int) -> dict[str, dict]:
    """Runs every variant ``warmup + calls`` steps, interleaved step by step; per variant the p50/p90/p99
    (ms) of the whole pipeline and of select_action alone, and the median share of select_action spent
    in the trajectory model."""
    for v in variants:
        v.policy.reset()
    for i in range(warmup + calls):
        for v in variants:
            v.step(v.observations[i % len(v.observations)], record=i >= warmup)
    results = {}
    for v in variants:
        s = {k: np.asarray(x) * 1e3 for k, x in v.samples.items()}
        results[v.name] = {
            "pipeline_ms": percentiles(s["pipeline"]),
            "select_action_ms": percentiles(s["select_action"]),
            "select_action_cpu_ms": percentiles(s["select_action_cpu"]),
            "preprocessor_ms": percentiles(s["preprocessor"]),
            "track_model_ms": percentiles(s["track_model"]),
            "track_model_share": float(np.median(s["track_model"] / s["select_action"])),
            "calls": calls,
        }
    return results


def profile_overrides(name: str) -> dict:
    """Config overrides of the sizes of a ``lerobot_mate.benchmark`` profile ("paper": none, ATM's defaults),
    the trajectory model's under ``track_transformer``, e.g. ``{"image_size": 64, "track_transformer": {...}}``."""
    from lerobot_mate.benchmark import PROFILES

    overrides: dict = {}
    for flag in (*PROFILES[name].track_flags, *PROFILES[name].policy_flags):
        key, value = flag.removeprefix("--policy.").split("=", 1)
        *parents, leaf = key.split(".")
        target = overrides
        for parent in parents:
            target = target.setdefault(parent, {})
        target[leaf] = json.loads(value)
    return overrides


def percentiles(values_ms: np.ndarray) -> dict[str, float]:
    return {f"p{q}": round(float(np.percentile(values_ms, q)), 2) for q in (50, 90, 99)}


def machine() -> dict:
    """What a timing depends on: threads, CPU count and the load it ran under."""
    return {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
