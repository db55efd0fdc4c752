"""Check a local LeRobotDataset before training on it, labelling it or sharing it.

    python scripts/check_dataset.py data/suite_videos
    python scripts/check_dataset.py data/suite_videos --decode   # also decode every frame (slow)

Reads meta/info.json, meta/tasks.parquet, the episode index, every data parquet and every video (header
and frame count against the episode index) and names the first missing or damaged file with what to do.
Exits 0 and prints a one-line summary when the dataset is whole; see ``lerobot_mate.dataset_check``.
"""

import argparse

from lerobot_mate.dataset_check import check_dataset, exit_on_bad_input


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", help="the dataset's folder (what --dataset.root points at)")
    parser.add_argument("--decode", action="store_true", help="decode every video frame, not only count them")
    args = parser.parse_args()
    with exit_on_bad_input():
        print(check_dataset(args.root, decode=args.decode))


if __name__ == "__main__":
    main()
