"""Samples read from the in-memory row store are the items LeRobot's own reads give."""

import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate import dataset_reads
from lerobot_mate.feature_keys import image_key, track_feature_keys

TRACKS_KEY, VIS_KEY = track_feature_keys(image_key("front"))
# Windows that run past both ends of episodes (clamped, padded), of different lengths per key, video included.
WINDOW = {
    "observation.state": [-0.2, -0.1, 0.0],
    "action": [0.0, 0.1, 0.2, 0.3],
    TRACKS_KEY: [-0.1, 0.0],
    VIS_KEY: [0.0],
    image_key("front"): [-0.1, 0.0],
}


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset_reads") / "d"
    make_synthetic_track_dataset(root, num_episodes=3, episode_length=6, image_size=32, pool_size=4, horizon=2)
    return root


def items(dataset: LeRobotDataset) -> list[dict]:
    return [dataset[i] for i in range(len(dataset))]


def assert_same_items(got: list[dict], expected: list[dict]) -> None:
    assert len(got) == len(expected)
    for item, reference in zip(got, expected, strict=True):
        assert item.keys() == reference.keys()
        for key, value in reference.items():
            if isinstance(value, torch.Tensor):
                assert item[key].dtype == value.dtype and torch.equal(item[key], value), key
            else:
                assert item[key] == value, key


def lerobot_items(dataset: LeRobotDataset, monkeypatch) -> list[dict]:
    """The items of LeRobot 0.4.4's own ``__getitem__`` and per-key window reads."""
    with monkeypatch.context() as patch:
        patch.setattr(LeRobotDataset, "__getitem__", dataset_reads._lerobot_getitem)
        patch.setattr(LeRobotDataset, "_query_hf_dataset", dataset_reads._lerobot_query_hf_dataset)
        return items(dataset)


@pytest.mark.parametrize("window", [WINDOW, None], ids=["windows", "no windows"])
@pytest.mark.parametrize("episodes", [None, [0, 2]], ids=["all episodes", "some episodes"])
def test_items_equal_lerobot_reads(root, episodes, window, monkeypatch):
    dataset = LeRobotDataset("local/synthetic_tracks", root=root, episodes=episodes, delta_timestamps=window)
    got = items(dataset)
    assert dataset._mate_row_store[1] is not None, "a small numeric dataset is read from memory"
    assert_same_items(got, lerobot_items(dataset, monkeypatch))
    assert len(got) == (18 if episodes is None else 12)
    if window is not None:
        assert got[0]["observation.state_is_pad"].tolist() == [True, True, False]
        assert got[-1]["action_is_pad"].tolist() == [False, True, True, True]


def test_window_reads_of_lerobots_getitem_equal_its_per_key_reads(root, monkeypatch):
    """Where the store does not serve a dataset, LeRobot's ``__getitem__`` reads each sample's rows once."""
    monkeypatch.setattr(dataset_reads, "ROW_STORE_MAX_BYTES", 0)
    dataset = LeRobotDataset("local/synthetic_tracks", root=root, delta_timestamps=WINDOW)
    got = items(dataset)
    assert dataset._mate_row_store[1] is None
    assert_same_items(got, lerobot_items(dataset, monkeypatch))
