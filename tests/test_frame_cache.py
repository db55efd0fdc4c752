"""The frame cache gives exactly the frames LeRobot's own decoders give, within its size limit, per process."""

import shutil

import pytest
import torch
from lerobot.datasets import video_utils
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate.feature_keys import image_key
from lerobot_mate import frame_cache
from lerobot_mate.frame_cache import FRAME_CACHE, FRAME_CACHE_ENV
from lerobot_mate.video_decoding import torchcodec_loads

CAMERAS = ("front", "wrist")
BACKENDS = ["pyav", pytest.param("torchcodec", marks=pytest.mark.skipif(not torchcodec_loads(), reason="no FFmpeg"))]
REPO_ID = "local/synthetic_tracks"
FILE_NBYTES = 3 * 8 * 3 * 32 * 32  # episodes x frames x RGB x 32 x 32: all episodes of a camera share one mp4


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    """Two datasets whose videos have the same relative paths and different frames."""
    base = tmp_path_factory.mktemp("frame_cache")
    for name, seed in (("a", 0), ("b", 1)):
        make_synthetic_track_dataset(
            base / name, num_episodes=3, episode_length=8, image_size=32, cameras=CAMERAS, pool_size=4, horizon=2,
            seed=seed,
        )  # fmt: skip
    return base / "a", base / "b"


@pytest.fixture(autouse=True)
def empty_cache(monkeypatch):
    monkeypatch.delenv(FRAME_CACHE_ENV, raising=False)
    FRAME_CACHE.clear()
    yield
    FRAME_CACHE.clear()


def open_dataset(root, backend, episodes=None) -> LeRobotDataset:
    # A 3-step history: the first frames of each episode clamp to its start, in files holding 3 episodes.
    window = {image_key(cam): [-0.2, -0.1, 0.0] for cam in CAMERAS}
    return LeRobotDataset(REPO_ID, root=root, video_backend=backend, delta_timestamps=window, episodes=episodes)


def all_frames(dataset) -> list[torch.Tensor]:
    return [dataset[i][image_key(cam)] for i in range(len(dataset)) for cam in CAMERAS]


def lerobot_frames(root, backend, monkeypatch) -> list[torch.Tensor]:
    """What LeRobot's own decoders give, the cache turned off."""
    with monkeypatch.context() as patch:
        patch.setenv(FRAME_CACHE_ENV, "0")
        return all_frames(open_dataset(root, backend))


def assert_same(frames, reference):
    assert len(frames) == len(reference)
    for got, expected in zip(frames, reference, strict=True):
        assert got.dtype == expected.dtype == torch.float32
        assert torch.equal(got, expected)


@pytest.mark.parametrize("backend", BACKENDS)
def test_dataset_items_equal_lerobot_decoding(roots, backend, monkeypatch):
    reference = lerobot_frames(roots[0], backend, monkeypatch)
    assert FRAME_CACHE.nbytes == 0

    assert_same(all_frames(open_dataset(roots[0], backend)), reference)
    assert FRAME_CACHE.nbytes == len(CAMERAS) * FILE_NBYTES  # each camera's file decoded whole, once


@pytest.mark.parametrize("backend", BACKENDS)
def test_timestamps_off_the_frame_grid_equal_lerobot_decoding(roots, backend, monkeypatch):
    path = roots[0] / open_dataset(roots[0], backend).meta.get_video_file_path(0, image_key("front"))
    # Within the tolerance of a frame, early and late; several frames per call, out of order.
    timestamps = [[0.0, 0.1], [2.3 - 4e-5, 0.7 + 4e-5, 1.5], [1.2 + 9e-5]]
    with monkeypatch.context() as patch:
        patch.setenv(FRAME_CACHE_ENV, "0")
        reference = [video_utils.decode_video_frames(path, ts, 1e-4, backend) for ts in timestamps]
    assert_same([video_utils.decode_video_frames(path, ts, 1e-4, backend) for ts in timestamps], reference)
    assert FRAME_CACHE.nbytes == FILE_NBYTES


@pytest.mark.parametrize("backend", BACKENDS)
def test_timestamp_between_frames_raises_lerobot_error_naming_the_video(roots, backend):
    path = roots[0] / open_dataset(roots[0], backend).meta.get_video_file_path(0, image_key("front"))
    with pytest.raises(video_utils.FrameTimestampError, match=str(path.name)):
        video_utils.decode_video_frames(path, [0.3, 0.45], 1e-4, backend)
    assert FRAME_CACHE.nbytes == FILE_NBYTES  # answered from memory, not by LeRobot's decoder


TORCHCODEC = BACKENDS[1]


@pytest.mark.parametrize("backend", [TORCHCODEC])
def test_torchcodec_decodes_only_the_blocks_a_subset_of_episodes_reads(roots, backend, monkeypatch):
    """Episode 1 of 3 (file frames 8-15) in blocks of 5 frames: blocks 1-3 (frames 5-19) are decoded, the same
    frames as LeRobot's; with room for less than those blocks, LeRobot decodes every sample."""
    monkeypatch.setattr(frame_cache, "BLOCK_FRAMES", 5)
    with monkeypatch.context() as patch:
        patch.setenv(FRAME_CACHE_ENV, "0")
        reference = all_frames(open_dataset(roots[0], backend, episodes=[1]))
    assert FRAME_CACHE.nbytes == 0
    frame_nbytes = 3 * 32 * 32
    assert_same(all_frames(open_dataset(roots[0], backend, episodes=[1])), reference)
    assert FRAME_CACHE.nbytes == len(CAMERAS) * 15 * frame_nbytes < len(CAMERAS) * FILE_NBYTES

    FRAME_CACHE.clear()
    monkeypatch.setenv(FRAME_CACHE_ENV, str(4 * frame_nbytes / 2**20))  # less than one block
    assert_same(all_frames(open_dataset(roots[0], backend, episodes=[1])), reference)
    assert FRAME_CACHE.nbytes == 0


def test_files_over_the_size_limit_are_decoded_by_lerobot(roots, monkeypatch):
    reference = lerobot_frames(roots[0], "pyav", monkeypatch)
    monkeypatch.setenv(FRAME_CACHE_ENV, str(1.5 * FILE_NBYTES / 2**20))  # room for one camera's file only

    assert_same(all_frames(open_dataset(roots[0], "pyav")), reference)
    assert FRAME_CACHE.nbytes == FILE_NBYTES


def test_two_datasets_in_one_process_keep_their_own_frames(roots, monkeypatch):
    references = [lerobot_frames(root, "pyav", monkeypatch) for root in roots]
    assert not torch.equal(references[0][-1], references[1][-1])

    datasets = [open_dataset(root, "pyav") for root in roots]
    for dataset, reference in zip(datasets, references, strict=True):
        assert_same(all_frames(dataset), reference)
    assert FRAME_CACHE.nbytes == 2 * len(CAMERAS) * FILE_NBYTES


def test_rewritten_video_file_is_decoded_again(roots, tmp_path, monkeypatch):
    root = tmp_path / "a"
    shutil.copytree(roots[0], root)
    all_frames(open_dataset(root, "pyav"))
    for cam in CAMERAS:  # the file changes under the running process, e.g. re-recorded
        relative = open_dataset(root, "pyav").meta.get_video_file_path(0, image_key(cam))
        shutil.copyfile(roots[1] / relative, root / relative)

    assert_same(all_frames(open_dataset(root, "pyav")), lerobot_frames(roots[1], "pyav", monkeypatch))
    assert FRAME_CACHE.nbytes == len(CAMERAS) * FILE_NBYTES  # the old frames were dropped


def test_dataloader_workers_fill_their_own_caches(roots, monkeypatch):
    def batches(num_workers):
        loader = torch.utils.data.DataLoader(open_dataset(roots[0], "pyav"), batch_size=5, num_workers=num_workers)
        return [batch[image_key(cam)] for batch in loader for cam in CAMERAS]

    with monkeypatch.context() as patch:
        patch.setenv(FRAME_CACHE_ENV, "0")
        reference = batches(num_workers=0)
    assert_same(batches(num_workers=2), reference)
    assert FRAME_CACHE.nbytes == 0  # the workers decoded, into their own memory


@pytest.mark.parametrize("value", ["1GB", "inf"])
def test_bad_size_limit_names_the_variable(roots, monkeypatch, value):
    monkeypatch.setenv(FRAME_CACHE_ENV, value)
    with pytest.raises(ValueError, match=f"{FRAME_CACHE_ENV}='{value}'"):
        open_dataset(roots[0], "pyav")[0]
