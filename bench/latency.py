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

from lerobot_mate.feature_keys import camera_name
from lerobot_mate.moe import MoEConfig
from lerobot_mate.policies.mate.configuration_mate import MATEConfig
from lerobot_mate.policies.mate.modeling_mate import MATEPolicy
from lerobot_mate.policies.mate.processor_mate import make_mate_pre_post_processors
from lerobot_mate.policies.mate_track.configuration_mate_track import TrackTransformerConfig
from lerobot_mate.presets import preset_moe

TASK = "return the ball to the opponent's half"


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
    config = MATEConfig(
        device="cpu", input_features=inputs, output_features=outputs, track_transformer=track, **overrides
    )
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
            self.policy.track_model.predict_grid = self.track_watch.wrap(self.policy.track_model.predict_grid)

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


def profile_overrides(size: str) -> dict:
    """Config overrides of a benchmark size: "cpu" is the ``bench.grid`` ``cpu_paired`` profile's, "paper" none
    (ATM's defaults); the trajectory model's under ``track_transformer``, e.g.
    ``{"image_size": 64, "track_transformer": {...}}``."""
    from bench.grid import PROFILES

    profile = PROFILES["cpu_paired" if size == "cpu" else size]
    overrides: dict = {}
    for flag in (*profile.track_flags, *profile.policy_flags):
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


# ----- training throughput ---------------------------------------------------------------------------
TRAIN_CAMERAS = ("corner", "gripper")  # MetaWorld's shape: two cameras, 4-D state and action
TRAIN_IMAGE_SIZE = {"cpu": 64, "paper": 128}


def bench_dataset(root: Path, size: str, num_episodes: int = 4, episode_length: int = 50) -> Path:
    """A synthetic two-camera dataset with tracks at the profile's image size, made once under ``root``."""
    from bench.synthetic import make_synthetic_track_dataset

    path = Path(root) / f"synthetic_{size}"
    if not (path / "meta" / "info.json").is_file():
        make_synthetic_track_dataset(
            path, num_episodes=num_episodes, episode_length=episode_length, image_size=TRAIN_IMAGE_SIZE[size],
            cameras=TRAIN_CAMERAS, state_dim=4, pool_size=48,
        )  # fmt: skip
    return path


def train_policy_config(
    policy_type: str, size: str, preset: str, track_model_path: Path | None = None, changes: dict | None = None
):
    """The ``mate_track`` or ``mate`` config of one benchmark variant; ``preset`` is the trajectory
    model's FFN (for ``mate``, the frozen model at ``track_model_path`` has it); ``changes`` are config fields
    set on top of the size's (an arm, e.g. ``{"action_decoder": "queries"}``; ``mate_track``'s transformer fields as
    ``track_transformer.<field>``, as on lerobot-train's command line)."""
    from lerobot_mate.policies.mate_track.configuration_mate_track import MATETrackConfig

    overrides = profile_overrides(size)
    track = overrides.pop("track_transformer", {})
    changes = dict(changes or {})
    nested = {key: changes.pop(key) for key in list(changes) if key.startswith("track_transformer.")}
    if policy_type == "mate_track":
        track.update({key.removeprefix("track_transformer."): value for key, value in nested.items()})
        return MATETrackConfig(device="cpu", track_transformer=TrackTransformerConfig(moe=preset_moe(preset), **track),
                               **changes)  # fmt: skip
    if nested:
        raise ValueError(f"{sorted(nested)}: the mate policy's trajectory model is the frozen checkpoint; "
                         "track_transformer fields are mate_track's")
    return MATEConfig(device="cpu", track_model_path=str(track_model_path), **{**overrides, **changes})


def save_track_checkpoint(directory: Path, size: str, preset: str, dataset_root: Path) -> Path:
    """A randomly initialised stage-1 checkpoint for the dataset at ``dataset_root`` (made once)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy

    if not (directory / "model.safetensors").is_file():
        meta = LeRobotDatasetMetadata("local/bench", root=dataset_root)
        make_policy(train_policy_config("mate_track", size, preset), ds_meta=meta).save_pretrained(directory)
    return directory


def measure_training(
    config, dataset_root: Path, batch_size: int, steps: int, warmup: int, num_workers: int = 0, video_backend=None
) -> dict:
    """Samples/s of training steps made the way ``lerobot-train`` makes them (``make_dataset``, its DataLoader,
    the policy's pre-processor, forward + backward + clip + AdamW step), with the time spent waiting for the
    loader, in the pre-processor and in compute kept apart, and the trajectory model's share of compute
    (``mate``: the frames the training-time track cache has not seen yet), and the minor page faults of compute
    (memory the allocator mapped anew, which the kernel zeroes). Peak memory is the process's."""
    import resource

    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.factory import make_dataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    dataset_cfg = DatasetConfig(repo_id="local/bench", root=str(dataset_root))
    if video_backend:
        dataset_cfg.video_backend = video_backend
    dataset = make_dataset(TrainPipelineConfig(dataset=dataset_cfg, policy=config))
    policy = make_policy(config, ds_meta=dataset.meta).train()
    preprocessor, _ = make_pre_post_processors(config, dataset_stats=dataset.meta.stats)
    optimizer = config.get_optimizer_preset().build(policy.get_optim_params())
    loader = torch.utils.data.DataLoader(
        dataset, num_workers=num_workers, batch_size=batch_size, shuffle=True, drop_last=False,
        prefetch_factor=2 if num_workers > 0 else None,
    )  # fmt: skip
    track_watch = Stopwatch()
    if getattr(policy, "track_model", None) is not None:
        policy.track_model.predict_grid = track_watch.wrap(policy.track_model.predict_grid)
    rss_before_mb = _rss_mb()

    times: dict[str, list[float]] = {k: [] for k in ("loader", "preprocessor", "compute", "compute_cpu", "track_model")}
    page_faults: list[int] = []
    batches = iter(())
    for step in range(warmup + steps):
        start = time.perf_counter()
        try:
            batch = next(batches)
        except StopIteration:
            batches = iter(loader)
            batch = next(batches)
        loaded = time.perf_counter()
        batch = preprocessor(batch)
        track_watch.seconds = 0.0
        computing, cpu_start = time.perf_counter(), time.process_time()
        faults_start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), config.optimizer_grad_clip_norm)
        optimizer.step()
        optimizer.zero_grad()
        end, cpu_end = time.perf_counter(), time.process_time()
        if step >= warmup:
            page_faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults_start)
            for key, seconds in (("loader", loaded - start), ("preprocessor", computing - loaded),
                                 ("compute", end - computing), ("compute_cpu", cpu_end - cpu_start),
                                 ("track_model", track_watch.seconds)):
                times[key].append(seconds)  # fmt: skip
    median = {f"{k}_s": round(float(np.median(v)), 4) for k, v in times.items()}
    return {
        "batch_size": batch_size,
        **throughput(batch_size, median),
        **median,
        "compute_page_faults": int(np.median(page_faults)),
        "steps": steps,
        "warmup": warmup,
        "num_workers": num_workers,
        "video_backend": dataset.video_backend,
        "rss_before_training_mb": round(rss_before_mb),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
    }


def throughput(batch_size: int, seconds: dict[str, float]) -> dict[str, float]:
    """Frames/s of whole steps (loader + pre-processor + compute) and of compute alone."""
    step = seconds["loader_s"] + seconds["preprocessor_s"] + seconds["compute_s"]
    return {
        "samples_per_s": round(batch_size / step, 2),
        "compute_samples_per_s": round(batch_size / seconds["compute_s"], 2),
    }


def _rss_mb() -> float:
    """Resident memory of this process now (Linux)."""
    return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
