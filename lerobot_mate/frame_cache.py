"""Decoded video files held in memory, so that training reads frames instead of decoding them per sample.

LeRobot 0.4.4 decodes the frames of every sample when it is drawn (``LeRobotDataset._query_videos`` calls
``video_utils.decode_video_frames`` per sample and camera): a seek and the frames from the key frame before
(for a 64 px camera and a 2-step window on 2 cores, 0.4 ms a call with torchcodec, 1.3 ms with PyAV; more
at higher resolution). Small datasets fit in memory once decoded, so a video file's frames are decoded on
their first use (with torchcodec in blocks of ``BLOCK_FRAMES``, so that a dataset loading some of a file's
episodes, or a DataLoader worker living one epoch, decodes only what it reads; with PyAV the whole file) and
the frames of later queries are picked from memory by the same rules as LeRobot's backends (see
``frames_at``): the same timestamps give the same tensors.

The cache lives in each process (DataLoader workers fill their own; frames cached before a fork are
shared copy-on-write) and is bounded by ``LEROBOT_MATE_FRAME_CACHE_MB`` per process (default
``DEFAULT_FRAME_CACHE_MB``; ``0`` turns it off). A file whose decoded frames do not fit in what is left
is decoded per sample by LeRobot, as without the cache. Entries are keyed by the video file's resolved
path and the backend, and dropped when the file's size or modification time changes.
"""

import logging
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path

import av
import torch
from lerobot.datasets.video_utils import FrameTimestampError

from lerobot_mate.env_sizes import megabytes_from_env

FRAME_CACHE_ENV = "LEROBOT_MATE_FRAME_CACHE_MB"
# MetaWorld's 10-demo suite (5 tasks x 10 demos x <= 150 steps x 2 cameras) decodes to 0.18 GB at 64 px and
# 0.74 GB at 128 px; LeRobot's default of 4 DataLoader workers holds 4 copies.
DEFAULT_FRAME_CACHE_MB = 1024
CACHED_BACKENDS = ("torchcodec", "pyav")
# LeRobot's workers are forked anew every epoch (not persistent): a 10-demo subset of a 400-demo table-tennis file
# took 5.5 s to decode whole at each epoch's first sample, for 39 batches.
BLOCK_FRAMES = 256


def frame_cache_limit_bytes() -> int:
    """The size limit of this process's frame cache, from ``LEROBOT_MATE_FRAME_CACHE_MB`` (read at each use)."""
    expected = "the frame cache's size limit in MB per process, a number >= 0 (0 turns the cache off)"
    return int(megabytes_from_env(FRAME_CACHE_ENV, DEFAULT_FRAME_CACHE_MB, expected) * 2**20)


@dataclass(frozen=True)
class DecodedVideo:
    """Every frame of one video file, as one backend decodes it."""

    frames: torch.Tensor  # (N, 3, H, W) uint8, presentation order
    pts_s: torch.Tensor  # (N,) float64, presentation time of each frame in seconds
    average_fps: float  # the stream header's, which torchcodec's frame indices are computed with
    file_stat: tuple[int, int]  # (size, mtime_ns) of the file when it was decoded

    @property
    def num_frames(self) -> int:
        return len(self.pts_s)

    @property
    def nbytes(self) -> int:
        return self.frames.numel()

    def decode(self, indices: torch.Tensor, room: int) -> bool:
        return True  # decoded whole already

    def pts_of(self, indices: torch.Tensor) -> torch.Tensor:
        return self.pts_s[indices]

    def frames_of(self, indices: torch.Tensor) -> torch.Tensor:
        return self.frames[indices]


@dataclass
class BlockDecodedVideo:
    """One video file's frames as torchcodec returns them, ``BLOCK_FRAMES`` consecutive frames decoded at a time."""

    path: str
    num_frames: int
    average_fps: float  # the stream header's, which torchcodec's frame indices are computed with
    frame_nbytes: int  # 3 x height x width
    file_stat: tuple[int, int]
    blocks: dict[int, tuple[torch.Tensor, torch.Tensor]] = field(default_factory=dict)  # b -> (frames, pts_s)
    nbytes: int = 0

    @classmethod
    def open(cls, path: str, file_stat: tuple[int, int]) -> "BlockDecodedVideo":
        from torchcodec.decoders import VideoDecoder

        # The seek mode LeRobot's decoder cache uses: frame i is the one it returns for index i.
        decoder = VideoDecoder(path, seek_mode="approximate")
        metadata = decoder.metadata
        return cls(path, len(decoder), metadata.average_fps, 3 * metadata.height * metadata.width, file_stat)

    def _block_range(self, block: int) -> tuple[int, int]:
        return block * BLOCK_FRAMES, min((block + 1) * BLOCK_FRAMES, self.num_frames)

    def decode(self, indices: torch.Tensor, room: int) -> bool:
        """Decodes the blocks of frame ``indices`` not decoded yet; False, decoding nothing, where they would
        take more than ``room`` bytes."""
        missing = sorted(set((indices // BLOCK_FRAMES).tolist()) - self.blocks.keys())
        if not missing:
            return True
        if sum(stop - start for start, stop in map(self._block_range, missing)) * self.frame_nbytes > room:
            return False
        from torchcodec.decoders import VideoDecoder

        decoder = VideoDecoder(self.path, seek_mode="approximate")
        for block in missing:
            batch = decoder.get_frames_in_range(*self._block_range(block))
            self.blocks[block] = (batch.data, batch.pts_seconds.to(torch.float64))
            self.nbytes += batch.data.numel()
        return True

    def _pick(self, indices: torch.Tensor, part: int) -> torch.Tensor:
        return torch.stack([self.blocks[i // BLOCK_FRAMES][part][i % BLOCK_FRAMES] for i in indices.tolist()])

    def pts_of(self, indices: torch.Tensor) -> torch.Tensor:
        return self._pick(indices, 1)

    def frames_of(self, indices: torch.Tensor) -> torch.Tensor:
        return self._pick(indices, 0)


def _file_stat(path: str) -> tuple[int, int]:
    stat = os.stat(path)
    return stat.st_size, stat.st_mtime_ns


def _estimated_nbytes(path: str) -> int | None:
    """Size of the file's decoded RGB frames from its container header, None where the header does not say."""
    with av.open(path) as container:
        if not container.streams.video:
            return None
        stream = container.streams.video[0]
        num_frames = stream.frames
        if not num_frames and stream.duration and stream.average_rate:
            num_frames = round(float(stream.duration * stream.time_base * stream.average_rate))
        return num_frames * 3 * stream.height * stream.width if num_frames else None


def _decode_pyav(path: str, file_stat: tuple[int, int]) -> DecodedVideo:
    import torchvision

    # The reader LeRobot's "pyav" backend uses, read from the first frame to the last.
    torchvision.set_video_backend("pyav")
    reader = torchvision.io.VideoReader(path, "video")
    average_fps = reader.get_metadata()["video"]["fps"][0]
    frames, pts_s = [], []
    for frame in reader:
        frames.append(frame["data"])
        pts_s.append(frame["pts"])
    reader.container.close()
    return DecodedVideo(torch.stack(frames), torch.tensor(pts_s, dtype=torch.float64), average_fps, file_stat)


def candidate_frames(video: "DecodedVideo | BlockDecodedVideo", timestamps: list[float], backend: str) -> torch.Tensor | None:
    """The frame indices among which LeRobot's ``backend`` picks the frames of ``timestamps`` (see
    ``frames_at``); None where torchcodec would not reach a frame."""
    if backend != "torchcodec":
        return torch.arange(video.num_frames)
    candidates = torch.tensor([round(ts * video.average_fps) for ts in timestamps])
    return None if candidates.min() < 0 or candidates.max() >= video.num_frames else candidates


def frames_at(
    video: "DecodedVideo | BlockDecodedVideo", timestamps: list[float], candidates: torch.Tensor, tolerance_s: float,
    backend: str, video_path,
) -> torch.Tensor:
    """The frames LeRobot's ``backend`` returns for ``timestamps`` (float32 (T, 3, H, W) in [0, 1]), picked
    from ``video`` among ``candidates`` (``candidate_frames``, decoded).

    torchcodec: LeRobot decodes frame ``round(ts * average_fps)`` of each timestamp and takes, per timestamp,
    the nearest of those. pyav: it decodes from the key frame before the first timestamp to the first frame
    at or after the last and takes the nearest; no frame outside that span is nearer, so the nearest of the
    whole file is the same. Distances are float32 as in LeRobot, so the tolerance check decides alike.
    """
    query_ts = torch.tensor(timestamps)
    loaded_ts = video.pts_of(candidates).to(torch.float32)
    distance, nearest = (query_ts[:, None] - loaded_ts[None, :]).abs().min(1)
    within_tolerance = distance < tolerance_s
    if not within_tolerance.all():
        raise FrameTimestampError(
            f"One or several query timestamps unexpectedly violate the tolerance "
            f"({distance[~within_tolerance]} > {tolerance_s=}): the closest frame of the video is too far away in "
            f"time, which means the data is out of sync.\nqueried timestamps: {query_ts}\n"
            f"closest frame timestamps: {loaded_ts[nearest]}\nvideo: {video_path}\nbackend: {backend}"
        )
    return video.frames_of(candidates[nearest]).to(torch.float32) / 255


class FrameCache:
    """This process's decoded video files, up to ``frame_cache_limit_bytes()`` of frames in all."""

    def __init__(self):
        self._videos: dict[tuple[str, str], DecodedVideo | tuple[int, int]] = {}  # a stat: does not fit / failed
        self.nbytes = 0
        self._lock = threading.Lock()
        # A fork while another thread holds the lock would leave the child's copy locked for good.
        os.register_at_fork(after_in_child=self._renew_lock)

    def _renew_lock(self) -> None:
        self._lock = threading.Lock()

    def clear(self) -> None:
        with self._lock:
            self._videos.clear()
            self.nbytes = 0

    def frames(self, video_path, timestamps: list[float], tolerance_s: float, backend: str) -> torch.Tensor | None:
        """LeRobot's ``backend`` frames at ``timestamps`` from memory; None where the caller should decode
        them itself: the cache is off or full, the file is not local, or the backend would not reach them."""
        video = self.video(video_path, backend) if len(timestamps) else None
        candidates = None if video is None else candidate_frames(video, timestamps, backend)
        if candidates is None:
            return None
        with self._lock:
            before = video.nbytes
            try:
                decoded = video.decode(candidates, frame_cache_limit_bytes() - self.nbytes)
            except Exception as error:  # noqa: BLE001  (LeRobot's own decoder then raises what is wrong)
                logging.warning("Frame cache: cannot decode frames of %s (%s); decoding it per sample.", video_path, error)
                self._videos[(video.path, backend)] = video.file_stat  # not tried again for this version of the file
                self.nbytes -= before
                return None
            self.nbytes += video.nbytes - before
        return frames_at(video, timestamps, candidates, tolerance_s, backend, video_path) if decoded else None

    def video(self, video_path, backend: str) -> DecodedVideo | BlockDecodedVideo | None:
        """The file's entry (PyAV: decoded whole now if it fits); None where it is not cached."""
        limit = frame_cache_limit_bytes()
        if limit == 0 or backend not in CACHED_BACKENDS:
            return None
        path = str(Path(video_path).resolve())
        try:
            file_stat = _file_stat(path)
        except OSError:  # remote (hf://) or missing: LeRobot's decoder handles it or says what is wrong
            return None
        key = (path, backend)
        with self._lock:
            entry = self._videos.get(key)
            if isinstance(entry, (DecodedVideo, BlockDecodedVideo)) and entry.file_stat == file_stat:
                return entry
            if entry == file_stat:  # this version of the file did not fit or did not decode
                return None
            if isinstance(entry, (DecodedVideo, BlockDecodedVideo)):  # the file changed since it was decoded
                self.nbytes -= entry.nbytes
            self._videos[key] = file_stat
            video = self._open(path, backend, file_stat, limit - self.nbytes)
            if video is not None:
                self._videos[key] = video
                self.nbytes += video.nbytes
            return video

    def _open(self, path: str, backend: str, file_stat: tuple[int, int], room: int) -> DecodedVideo | BlockDecodedVideo | None:
        try:
            if backend == "torchcodec":
                return BlockDecodedVideo.open(path, file_stat)
            estimate = _estimated_nbytes(path)
            if estimate is None or estimate > room:
                logging.info(
                    "Frame cache: %s (%s MB decoded) does not fit in the %.0f MB left of %s; decoding it per sample.",
                    path, "unknown" if estimate is None else f"{estimate / 2**20:.0f}", room / 2**20, FRAME_CACHE_ENV,
                )  # fmt: skip
                return None
            video = _decode_pyav(path, file_stat)
        except Exception as error:  # noqa: BLE001  (LeRobot's own decoder then raises what is wrong with the file)
            logging.warning(
                "Frame cache: cannot decode %s whole with %s (%s); decoding it per sample.", path, backend, error
            )
            return None
        if video.frames.numel() > room:  # the header undercounted the frames
            return None
        return video


FRAME_CACHE = FrameCache()
