"""LeRobot's window reads, patched at import: each sample reads its rows once, for all keys together.

For every key of ``delta_timestamps`` that is not a video, LeRobot 0.4.4's ``LeRobotDataset._query_hf_dataset``
calls ``hf_dataset[key][indices]``. On a dataset with LeRobot's formatting transform (``set_transform``),
``datasets`` answers that by reading and converting every column of those rows (the transform may need
them all), so a sample reads its rows once per windowed key: with ``n_obs_steps`` > 1 every ``observation.*``
key is windowed, stage 1's track labels included. Reading the rows once gives the same tensors (LeRobot's
own fallback, ``hf_dataset[indices][key]``, reads them this way) for a fraction of the time.
"""

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

_lerobot_query_hf_dataset = LeRobotDataset._query_hf_dataset


def query_hf_dataset(self: LeRobotDataset, query_indices: dict[str, list[int]]) -> dict[str, torch.Tensor]:
    """``LeRobotDataset._query_hf_dataset``: ``{key: stacked rows}`` of the non-video keys, one read for all."""
    keys = [key for key in query_indices if key not in self.meta.video_keys]
    if not keys:
        return {}
    rows = sorted({index for key in keys for index in query_indices[key]})  # absolute indices, each once
    position = {index: i for i, index in enumerate(rows)}
    to_relative = self._absolute_to_relative_idx  # set where only some episodes were loaded
    table = self.hf_dataset[rows if to_relative is None else [to_relative[index] for index in rows]]
    return {key: torch.stack([table[key][position[index]] for index in query_indices[key]]) for key in keys}


LeRobotDataset._query_hf_dataset = query_hf_dataset
