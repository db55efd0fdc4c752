"""Does a trained ``mate`` policy read the tracks its trajectory model gives it? Its action loss on a dataset with
the predicted tracks, and with them replaced.

    python scripts/probe_track_reliance.py --policy.path=<run>/checkpoints/last/pretrained_model \
        --dataset.root=<demos> --output=probe.json

Every batch of the dataset (one fixed shuffle, the policy in eval mode: no dropout, no augmentation) is scored
three times, the trajectory model queried once: with its tracks (``predicted``), with every point left at its query
for the whole horizon (``zero motion``: tracks that say nothing) and with another sample's tracks (``other sample``:
the batch rolled by one; shuffled, that is another episode's frame, mostly another task's). A policy that reads its
tracks scores worse without them; one whose loss does not move acts on the images, the state and the task alone.
Prints the table (how far each condition moves the tracks, mean pixels per point and step at the policy's image size;
action MSE in the policy's normalised units; the change against ``predicted`` with a 95% bootstrap interval over the
batches) and writes it as JSON.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from lerobot.configs.default import DatasetConfig
from lerobot.configs.train import TrainPipelineConfig
from lerobot.datasets.factory import make_dataset
from lerobot.policies.factory import make_pre_post_processors

import lerobot_mate  # noqa: F401  (registers the policy types)
from lerobot_mate.policies.mate.modeling_mate import MATEPolicy

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the benchmark tooling (bench/) sits beside the package
from bench.stats import mean_difference  # noqa: E402
from bench.track_reliance import CONDITIONS, probe  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy.path", dest="policy_path", type=Path, required=True)
    parser.add_argument("--dataset.root", dest="root", type=Path, required=True)
    parser.add_argument("--batch_size", type=int, default=32)
    parser.add_argument("--max_batches", type=int, default=None, help="score only the first batches")
    parser.add_argument("--output", type=Path, required=True)
    args = parser.parse_args()

    policy = MATEPolicy.from_pretrained(args.policy_path).eval()
    dataset = make_dataset(TrainPipelineConfig(dataset=DatasetConfig(repo_id=f"local/{args.root.name}",
                                                                      root=str(args.root)), policy=policy.config))  # fmt: skip
    preprocessor, _ = make_pre_post_processors(policy.config, pretrained_path=str(args.policy_path))
    loader = torch.utils.data.DataLoader(dataset, batch_size=args.batch_size, shuffle=True,
                                         generator=torch.Generator().manual_seed(0))
    batches = (preprocessor(batch) for i, batch in enumerate(loader) if args.max_batches is None or i < args.max_batches)
    with torch.no_grad():
        losses, distances = probe(policy, batches)

    rows = []
    for name in CONDITIONS:
        change = mean_difference(losses[name], losses["predicted"])
        moved_px = float(np.mean(distances[name])) * policy.config.image_size
        rows.append({"condition": name, "action_mse": float(np.mean(losses[name])), "change": change,
                     "tracks_moved_px": moved_px})  # fmt: skip
    print("| tracks | moved from predicted (px) | action MSE | change against predicted [95% interval over batches] |\n"
          "|---|---|---|---|")
    for row in rows:
        mean, low, high = row["change"]
        print(f"| {row['condition']} | {row['tracks_moved_px']:.2f} | {row['action_mse']:.4f} | {mean:+.4f} "
              f"[{low:+.4f}, {high:+.4f}] ({100 * mean / rows[0]['action_mse']:+.0f}%) |")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps({
        "policy": str(args.policy_path), "dataset": str(args.root), "batch_size": args.batch_size,
        "command": " ".join(["scripts/probe_track_reliance.py", *sys.argv[1:]]),
        "batches": len(losses["predicted"]), "samples": min(len(dataset), len(losses["predicted"]) * args.batch_size),
        "rows": rows, "per_batch": losses,
    }, indent=2) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
