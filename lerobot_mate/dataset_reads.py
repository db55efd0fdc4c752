"""LeRobot's sample reads, patched at import: a dataset's rows are read from memory, not from Arrow per sample.

LeRobot 0.4.4's ``LeRobotDataset.__getitem__`` reads Arrow rows six times per sample: the sample's own row,
its window rows once per windowed key (``hf_dataset[key][indices]``, which with LeRobot's formatting
transform reads and converts every column of those rows), the video window's rows again for their
timestamps, and the episode's metadata row three times. On a small dataset that costs more CPU than the
training step itself (table tennis: ~5 ms a sample, 0.3 s a batch of 64 against a 0.3 s step).

Here each dataset keeps its numeric columns as tensors (``RowStore``, built once per process and per loaded
``hf_dataset``, ~30 MB for 56k rows of table-tennis state and actions) and the loaded episodes' bounds and video
files, and ``__getitem__`` indexes them, with LeRobot's clamping, padding, timestamps, video decoding, image
transforms and task strings unchanged: the same items, tensor for tensor (tested against LeRobot's own). A
dataset whose rows hold images or other non-numeric values, or whose columns would take more than
``ROW_STORE_MAX_BYTES``, or any dataset where torchcodec cannot load, is read by LeRobot's ``__getitem__``, with its window reads done once for all keys.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import lerobot_dataset
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.utils import load_episodes

from lerobot_mate.video_decoding import torchcodec_loads

ROW_STORE_MAX_BYTES = 2**30

_lerobot_query_hf_dataset = LeRobotDataset._query_hf_dataset
_lerobot_getitem = LeRobotDataset.__getitem__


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


@dataclass
class RowStore:
    """A loaded dataset's rows as tensors (in ``hf_dataset`` order) and, per loaded episode, what a sample reads
    of its metadata."""

    columns: dict[str, torch.Tensor]
    to_relative: dict[int, int] | None  # absolute -> row, where only some episodes are loaded
    bounds: dict[int, tuple[int, int]]  # episode -> (dataset_from_index, dataset_to_index)
    videos: dict[tuple[int, str], tuple[Path, float]]  # (episode, video key) -> (file, from_timestamp)
    tasks: list[str]  # by task_index

    def rows(self, absolute: list[int]) -> torch.Tensor:
        to_relative = self.to_relative
        return torch.tensor(absolute if to_relative is None else [to_relative[index] for index in absolute])


def _as_torch(values: np.ndarray) -> torch.Tensor:
    """What LeRobot's ``hf_transform_to_torch`` makes of each value (``torch.tensor`` of the Python value):
    floats in the default dtype, integers as int64, booleans as bool."""
    if values.dtype == np.bool_:
        return torch.from_numpy(values)
    if np.issubdtype(values.dtype, np.integer):
        return torch.from_numpy(values.astype(np.int64, copy=False))
    return torch.from_numpy(values).to(torch.get_default_dtype())


def build_row_store(dataset: LeRobotDataset) -> RowStore | None:
    """The dataset's ``RowStore``, or None where LeRobot's reads must serve it (see the module docstring)."""
    hf_dataset = dataset.hf_dataset
    if any(feature["dtype"] == "image" for feature in dataset.meta.features.values()):
        return None
    if not torchcodec_loads():  # datasets' numpy formatter imports torchcodec's decoders, which then raise
        return None
    if hf_dataset.data.nbytes > ROW_STORE_MAX_BYTES:
        return None
    columns = {}
    for name, values in hf_dataset.with_format("numpy")[:].items():
        if not isinstance(values, np.ndarray) or not (np.issubdtype(values.dtype, np.number) or values.dtype == np.bool_):
            return None  # strings, ragged lists, ...
        columns[name] = _as_torch(values)
    episode_indices = sorted(set(columns["episode_index"].tolist()))
    # None while a dataset is being recorded; read from disk then, as LeRobot's get_video_file_path does
    episodes = dataset.meta.episodes if dataset.meta.episodes is not None else load_episodes(dataset.root)
    bounds, videos = {}, {}
    for episode in episode_indices:
        row = episodes[episode]
        bounds[episode] = (int(row["dataset_from_index"]), int(row["dataset_to_index"]))
        for key in dataset.meta.video_keys:
            file = dataset.meta.video_path.format(video_key=key, chunk_index=row[f"videos/{key}/chunk_index"],
                                                  file_index=row[f"videos/{key}/file_index"])  # fmt: skip
            videos[(episode, key)] = (dataset.root / file, float(row[f"videos/{key}/from_timestamp"]))
    return RowStore(columns, dataset._absolute_to_relative_idx, bounds, videos, list(dataset.meta.tasks.index))


def _row_store(dataset: LeRobotDataset) -> RowStore | None:
    """The dataset's store, rebuilt if its ``hf_dataset`` has been replaced since (LeRobot loads it anew)."""
    source = (id(dataset.hf_dataset), len(dataset.hf_dataset))
    cached = getattr(dataset, "_mate_row_store", None)
    if cached is None or cached[0] != source:
        cached = dataset._mate_row_store = (source, build_row_store(dataset))
    return cached[1]


def getitem(self: LeRobotDataset, idx) -> dict:
    """``LeRobotDataset.__getitem__`` with its rows read from the dataset's ``RowStore``."""
    self._ensure_hf_dataset_loaded()
    store = _row_store(self)
    if store is None:
        return _lerobot_getitem(self, idx)
    item = {key: column[idx] for key, column in store.columns.items()}
    ep_idx, abs_idx = item["episode_index"].item(), item["index"].item()
    query_indices = None
    if self.delta_indices is not None:
        start, end = store.bounds[ep_idx]
        query_indices = {key: [max(start, min(end - 1, abs_idx + delta)) for delta in deltas]
                         for key, deltas in self.delta_indices.items()}  # fmt: skip
        item |= {f"{key}_is_pad": torch.BoolTensor([(abs_idx + delta < start) | (abs_idx + delta >= end) for delta in deltas])
                 for key, deltas in self.delta_indices.items()}  # fmt: skip
        for key, indices in query_indices.items():
            if key not in self.meta.video_keys:
                item[key] = store.columns[key][store.rows(indices)]

    if self.meta.video_keys:
        frames = {}
        for key in self.meta.video_keys:
            if query_indices is not None and key in query_indices:
                timestamps = store.columns["timestamp"][store.rows(query_indices[key])].tolist()
            else:
                timestamps = [item["timestamp"].item()]
            path, from_timestamp = store.videos[(ep_idx, key)]
            shifted = [from_timestamp + timestamp for timestamp in timestamps]
            # looked up in LeRobot's module at each call, so the frame cache's patch of it applies
            decoded = lerobot_dataset.decode_video_frames(path, shifted, self.tolerance_s, self.video_backend)
            frames[key] = decoded.squeeze(0)
        item = {**frames, **item}

    if self.image_transforms is not None:
        for cam in self.meta.camera_keys:
            item[cam] = self.image_transforms(item[cam])
    item["task"] = store.tasks[item["task_index"].item()]
    if "subtask_index" in self.features and self.meta.subtasks is not None:
        item["subtask"] = self.meta.subtasks.iloc[item["subtask_index"].item()].name
    return item


LeRobotDataset._query_hf_dataset = query_hf_dataset
LeRobotDataset.__getitem__ = getitem
