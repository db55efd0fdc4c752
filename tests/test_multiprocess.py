"""Two-process data-parallel training (gloo) through ``accelerate launch ... lerobot-train``, MoE on.

``accelerate launch --cpu`` starts more than one process only through MPI (``--mpirun_hostfile``); the
torchrun launcher behind ``--multi_gpu`` starts them on any machine, and LeRobot's ``Accelerator(cpu=True)``
(from ``--policy.device=cpu``) then joins them over gloo. With 64 (stage 1) and 128 (stage 2) experts,
top-1 routing and one sample per process, most experts receive no token in every step.
"""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
from test_mate_policy import POLICY, TRACK

import lerobot_mate  # noqa: F401
from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate.feature_keys import OBS_LANGUAGE_EMBEDDING
from lerobot_mate.policies.mate.modeling_mate import MATEPolicy
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy

BIN = Path(sys.executable).parent
# 8 query points (POLICY's query grid: 2 * 2^2): 32 track + 16 image + 1 text tokens per sample, fewer than
# the 64 experts.
TRACK_MOE = {"router": "cosine", "num_experts": 64, "top_k": 1, "sub_tokens": 1}
POLICY_MOE = {"router": "cosine", "num_experts": 128, "top_k": 1, "sub_tokens": 1}

pytestmark = pytest.mark.skipif(
    not (dist.is_available() and dist.is_gloo_available() and (BIN / "accelerate").exists()),
    reason="needs torch.distributed with gloo and accelerate",
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(policy_type: str, dataset: Path, output_dir: Path, *flags: str) -> subprocess.CompletedProcess:
    cmd = [
        str(BIN / "accelerate"), "launch", "--multi_gpu", "--num_processes=2", f"--main_process_port={free_port()}",
        str(BIN / "lerobot-train"), f"--policy.type={policy_type}", "--policy.device=cpu", "--policy.push_to_hub=false",
        "--dataset.repo_id=local/synthetic_tracks", f"--dataset.root={dataset}", f"--output_dir={output_dir}",
        "--batch_size=1", "--num_workers=0", "--steps=2", "--save_freq=2", "--log_freq=1", "--wandb.enable=false",
        "--policy.telemetry_every=1", f"--policy.telemetry_path={output_dir.parent / (policy_type + '.jsonl')}", *flags,
    ]  # fmt: skip
    # One thread per process: two processes already fill the cores.
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})


def flags(prefix: str, values: dict) -> list[str]:
    return [f"--policy.{prefix}{k}={v}" for k, v in values.items()]


def test_two_process_training_with_empty_experts_gives_loadable_checkpoints(tmp_path):
    dataset = tmp_path / "data"
    make_synthetic_track_dataset(dataset, num_episodes=2, episode_length=8, image_size=32, pool_size=40)

    stage1 = launch("mate_track", dataset, tmp_path / "track", f"--policy.num_track_points={2 * POLICY['query_grid'] ** 2}",
                    *flags("track_transformer.", TRACK), *flags("track_transformer.moe.", TRACK_MOE))  # fmt: skip
    assert stage1.returncode == 0, stage1.stderr[-3000:]
    assert "Effective batch size: 1 x 2 = 2" in stage1.stdout + stage1.stderr, "did not train on two processes"
    track_dir = tmp_path / "track" / "checkpoints" / "last" / "pretrained_model"

    stage2 = launch("mate", dataset, tmp_path / "policy", f"--policy.track_model_path={track_dir}",
                    *flags("", POLICY), *flags("moe.", POLICY_MOE))  # fmt: skip
    assert stage2.returncode == 0, stage2.stderr[-3000:]
    assert "Effective batch size: 1 x 2 = 2" in stage2.stdout + stage2.stderr

    # Only rank 0 writes telemetry: one line per step, not one per process.
    for name in ("mate_track", "mate"):
        lines = (tmp_path / f"{name}.jsonl").read_text().splitlines()
        assert [json.loads(line)["step"] for line in lines] == [1, 2]

    track_policy = MATETrackPolicy.from_pretrained(track_dir).train()
    image = torch.rand(1, 3, 32, 32)
    routed = track_policy.model(image, torch.rand(1, 4, 2), torch.randn(1, 384))
    counts = track_policy.model.transformer.blocks[0].ffn.last_routing.route_counts
    assert torch.isfinite(routed[0]).all() and counts.count(0) >= 64 - 33, "the run must leave experts empty"

    policy = MATEPolicy.from_pretrained(tmp_path / "policy" / "checkpoints" / "last" / "pretrained_model")
    assert bool(policy.track_model_loaded)
    torch.testing.assert_close(policy.track_model.state_dict(), track_policy.model.state_dict())
    obs = {"observation.images.front": image, "observation.state": torch.randn(1, 2),
           OBS_LANGUAGE_EMBEDDING: torch.randn(1, 384)}  # fmt: skip
    assert torch.isfinite(policy.select_action(obs)).all()
