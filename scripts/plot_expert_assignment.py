"""Which experts each modality's sub-tokens go to, per MoE layer, for a trained trajectory model.

    python scripts/plot_expert_assignment.py outputs/track/checkpoints/last/pretrained_model \
        --dataset.root data/suite_videos --out benchmarks/expert_assignment.png

Rows: track-query, image and language sub-tokens; columns: experts; one panel per MoE layer. A row that
concentrates on a few experts means those experts specialise in that modality.
"""

import argparse
import sys
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset

import lerobot_mate  # noqa: F401
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
from bench.routing_analysis import dataset_inputs, expert_share_by_modality, plot_expert_share  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path, help="a mate_track pretrained_model directory")
    parser.add_argument("--dataset.root", dest="root", type=Path, required=True)
    parser.add_argument("--dataset.repo_id", dest="repo_id", default="local/dataset")
    parser.add_argument("--frames", type=int, default=32)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/expert_assignment.png"))
    args = parser.parse_args()
    policy = MATETrackPolicy.from_pretrained(args.checkpoint)
    dataset = LeRobotDataset(args.repo_id, root=args.root)
    shares = expert_share_by_modality(policy, *dataset_inputs(policy, dataset, args.frames))
    print(plot_expert_share(shares, args.out))


if __name__ == "__main__":
    main()
