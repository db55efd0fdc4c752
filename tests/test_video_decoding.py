"""Video decoding falls back to PyAV when torchcodec is installed but cannot load FFmpeg."""

import sys

import torch
from lerobot.datasets import video_utils
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate import video_decoding


def test_default_backend_decodes_with_pyav_when_torchcodec_cannot_load(tmp_path, monkeypatch):
    make_synthetic_track_dataset(tmp_path / "d", num_episodes=1, episode_length=6, image_size=32, pool_size=40)
    reference = LeRobotDataset("local/synthetic_tracks", root=tmp_path / "d", video_backend="pyav")[3]

    # What a machine without FFmpeg's shared libraries looks like: torchcodec's decoders do not import.
    monkeypatch.setitem(sys.modules, "torchcodec.decoders", None)
    monkeypatch.setattr(video_utils, "_default_decoder_cache", video_utils.VideoDecoderCache())
    video_decoding.torchcodec_loads.cache_clear()
    try:
        dataset = LeRobotDataset("local/synthetic_tracks", root=tmp_path / "d")  # LeRobot's default backend
        assert dataset.video_backend == "torchcodec" and not video_decoding.torchcodec_loads()
        torch.testing.assert_close(dataset[3]["observation.images.front"], reference["observation.images.front"])
    finally:
        video_decoding.torchcodec_loads.cache_clear()
