"""Publish a lerobot-train checkpoint into a self-contained, hub-style local directory.

    python scripts/push_to_dir.py outputs/run/checkpoints/last/pretrained_model models/mate_reach \
        --eval-info outputs/eval/eval_info.json

The directory loads with ``--policy.path=DEST`` or ``MATEPolicy.from_pretrained(DEST)`` and can be
uploaded as is (``huggingface-cli upload user/name DEST``) where a network is available. The checkpoint
(weights, policy, processors) and --eval-info are validated before anything is written, and DEST appears
only once complete.
"""

import argparse

from lerobot_mate.dataset_check import exit_on_bad_input
from lerobot_mate.publish import InvalidCheckpointError, publish_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", help="a pretrained_model directory written by lerobot-train")
    parser.add_argument("destination", help="new (or empty) directory to publish into")
    parser.add_argument("--eval-info", default=None, help="eval_info.json from lerobot-eval, for the model card")
    args = parser.parse_args()
    with exit_on_bad_input(InvalidCheckpointError, ValueError):  # ValueError: an unreadable --eval-info
        print(publish_checkpoint(args.source, args.destination, args.eval_info))


if __name__ == "__main__":
    main()
