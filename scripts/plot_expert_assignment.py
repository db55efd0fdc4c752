"""Which experts each modality's sub-tokens go to, per MoE layer, for a trained trajectory model.

    python scripts/plot_expert_assignment.py outputs/track/checkpoints/last/pretrained_model \
        --dataset.root data/suite_videos --out benchmarks/expert_assignment.png

Rows: track-query, image and language sub-tokens; columns: experts; one panel per MoE layer. A row that
concentrates on a few experts means those experts specialise in that modality. It also prints, per layer and
modality, how much of the routing the token's slot fixes across the frames (1.0: the slot alone predicts the expert) beside
the modality's largest expert share, which is what a position that says nothing gives; and, since a fixed
camera shows much the same at most patches, the image tokens' agreement split by how much each patch changed.
"""

import argparse
import sys
from pathlib import Path

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

import lerobot_mate  # noqa: F401
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
from bench.routing_analysis import (  # noqa: E402
    MODALITIES,
    PATCH_CHANGE_EDGES,
    dataset_inputs,
    expert_share_by_modality,
    image_agreement_by_patch_change,
    plot_expert_share,
    routing_position_agreement,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path, help="a mate_track pretrained_model directory")
    parser.add_argument("--dataset.root", dest="root", type=Path, required=True)
    parser.add_argument("--dataset.repo_id", dest="repo_id", default="local/dataset")
    parser.add_argument("--frames", type=int, default=32)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/expert_assignment.png"))
    parser.add_argument("--untrained_seed", type=int, default=None,
                        help="analyse the checkpoint's config with fresh weights from this seed (the untrained reference)")
    args = parser.parse_args()
    policy = MATETrackPolicy.from_pretrained(args.checkpoint)
    if args.untrained_seed is not None:
        torch.manual_seed(args.untrained_seed)
        policy = MATETrackPolicy(policy.config)
    dataset = LeRobotDataset(args.repo_id, root=args.root)
    inputs = dataset_inputs(policy, dataset, args.frames)
    shares = expert_share_by_modality(policy, *inputs)
    agreement = routing_position_agreement(policy, *inputs)
    print("| MoE layer | " + " | ".join(f"{m}: position agreement (largest share)" for m in MODALITIES) + " |")
    print("|---" * (1 + len(MODALITIES)) + "|")
    for layer, (row, share) in enumerate(zip(agreement, shares, strict=True)):
        print(f"| {layer} | " + " | ".join(f"{a:.2f} ({s.max():.2f})" for a, s in zip(row, share, strict=True)) + " |")
    by_change, counts = image_agreement_by_patch_change(policy, *inputs)
    bounds = [0.0, *PATCH_CHANGE_EDGES, 1.0]
    print("\n| MoE layer | " + " | ".join(f"image, patch change {lo:g}-{hi:g} ({n} patches)"
                                       for lo, hi, n in zip(bounds, bounds[1:], counts, strict=False)) + " |")
    print("|---" * (1 + len(counts)) + "|")
    for layer, row in enumerate(by_change):
        print(f"| {layer} | " + " | ".join(f"{a:.2f}" for a in row) + " |")
    print(plot_expert_share(shares, args.out))


if __name__ == "__main__":
    main()
