"""The main job on the embedded default: a tiny generated dataset through both MATE stages.

    python scripts/demo.py [--out outputs/demo] [--steps-track 300] [--steps-policy 300]

1. writes a small LeRobotDataset of sliding squares with exact point tracks (``lerobot_mate.synthetic``);
2. trains the trajectory model with ``lerobot-train --policy.type=mate_track`` (MATE preset);
3. trains the track-guided policy with ``lerobot-train --policy.type=mate`` on top of it;
4. prints the trajectory model's track error against the exact labels (and a no-motion guess).

Everything runs offline through LeRobot's own CLIs; a stage whose output exists is reused, so an
interrupted demo continues where it stopped.
"""

import argparse
import os
import subprocess
import sys
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
# Small enough for a few minutes on 2 CPU cores; the benchmark scripts hold the full sizes.
TRACK_SIZE = ["--policy.track_transformer.dim=128", "--policy.track_transformer.depth=4",
              "--policy.track_transformer.heads=4", "--policy.track_transformer.dim_head=32",
              "--policy.track_transformer.ffn_hidden_dim=512", "--policy.track_transformer.image_size=64"]  # fmt: skip
POLICY_SIZE = ["--policy.image_size=64", "--policy.n_obs_steps=4", "--policy.spatial_depth=2",
               "--policy.temporal_depth=2", "--policy.head_hidden_dim=256"]  # fmt: skip


def lerobot_train(policy_type: str, dataset: Path, output_dir: Path, steps: int, *flags: str) -> Path:
    checkpoint = output_dir / "checkpoints" / "last" / "pretrained_model"
    if checkpoint.is_dir():
        print(f"[demo] reusing {checkpoint}")
        return checkpoint
    cmd = [
        str(BIN / "lerobot-train"), f"--policy.type={policy_type}", "--policy.device=cpu",
        "--policy.push_to_hub=false", "--dataset.repo_id=local/demo_squares", f"--dataset.root={dataset}",
        f"--output_dir={output_dir}", f"--steps={steps}", "--batch_size=16", "--num_workers=2",
        f"--log_freq={max(1, steps // 10)}", f"--save_freq={steps}", "--wandb.enable=false", *flags,
    ]  # fmt: skip
    print("[demo] $", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    return checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=REPO / "outputs" / "demo")
    parser.add_argument("--steps-track", type=int, default=300)
    parser.add_argument("--steps-policy", type=int, default=300)
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")

    import lerobot_mate  # noqa: F401
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_mate.policies.mate.modeling_mate import MATEPolicy
    from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy
    from lerobot_mate.synthetic import make_synthetic_track_dataset

    dataset_root = args.out / "data" / "squares"
    if not dataset_root.exists():
        print(f"[demo] writing the dataset to {dataset_root}")
        make_synthetic_track_dataset(dataset_root, repo_id="local/demo_squares", num_episodes=16, image_size=64)
    track = lerobot_train(
        "mate_track", dataset_root, args.out / "track", args.steps_track,
        f"--config_path={REPO / 'configs/policy/mate.json'}", *TRACK_SIZE,
    )  # fmt: skip
    policy_dir = lerobot_train(
        "mate", dataset_root, args.out / "policy", args.steps_policy, f"--policy.track_model_path={track}", *POLICY_SIZE
    )

    dataset = LeRobotDataset("local/demo_squares", root=dataset_root)
    track_model = MATETrackPolicy.from_pretrained(track)
    errors, still = [], []
    for index in range(0, len(dataset), 7):
        frame = dataset[index]
        truth = frame["observation.tracks.front"][: track_model.config.track_transformer.num_track_ts]
        predicted = track_model.predict_tracks(frame["observation.images.front"][None], frame["task"], truth[0])
        errors.append((predicted[0, 0] - truth).norm(dim=-1).mean() * 64)  # pixels at 64 px
        still.append((truth[:1] - truth).norm(dim=-1).mean() * 64)  # error of predicting no motion
    print("\n| model | metric | value |\n|---|---|---|")
    print(f"| mate_track | mean track error (px @ 64 px) | {torch.stack(errors).mean():.2f} |")
    print(f"| (no-motion guess) | mean track error (px @ 64 px) | {torch.stack(still).mean():.2f} |")
    MATEPolicy.from_pretrained(policy_dir)  # the stage-2 checkpoint loads on its own
    print(f"| mate | checkpoint | {policy_dir} |")


if __name__ == "__main__":
    main()
