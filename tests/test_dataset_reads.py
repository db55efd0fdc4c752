"""Window reads of one row read per sample give the items LeRobot's per-key reads give."""

import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate import dataset_reads
from lerobot_mate.feature_keys import image_key, track_feature_keys

TRACKS_KEY, VIS_KEY = track_feature_keys(image_key("front"))


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset_reads") / "d"
    make_synthetic_track_dataset(root, num_episodes=3, episode_length=6, image_size=32, pool_size=4, horizon=2)
    return root


def items(root, episodes) -> list[dict]:
    # Windows that run past both ends of episodes (clamped, padded), of different lengths per key.
    window = {
        "observation.state": [-0.2, -0.1, 0.0],
        "action": [0.0, 0.1, 0.2, 0.3],
        TRACKS_KEY: [-0.1, 0.0],
        VIS_KEY: [0.0],
    }
    dataset = LeRobotDataset("local/synthetic_tracks", root=root, episodes=episodes, delta_timestamps=window)
    return [dataset[i] for i in range(len(dataset))]


@pytest.mark.parametrize("episodes", [None, [0, 2]], ids=["all episodes", "some episodes"])
def test_items_equal_lerobot_per_key_reads(root, episodes, monkeypatch):
    with monkeypatch.context() as patch:
        patch.setattr(LeRobotDataset, "_query_hf_dataset", dataset_reads._lerobot_query_hf_dataset)
        reference = items(root, episodes)

    got = items(root, episodes)
    assert len(got) == len(reference) == (18 if episodes is None else 12)
    for item, expected in zip(got, reference, strict=True):
        assert item.keys() == expected.keys()
        for key, value in expected.items():
            if isinstance(value, torch.Tensor):
                assert item[key].dtype == value.dtype and torch.equal(item[key], value), key
            else:
                assert item[key] == value, key
    assert got[0]["observation.state_is_pad"].tolist() == [True, True, False]
