"""Decoded video files held in memory, so that training reads frames instead of decoding them per sample.

LeRobot 0.4.4 decodes the frames of every sample when it is drawn (``LeRobotDataset._query_videos`` calls
``video_utils.decode_video_frames`` per sample and camera): a seek and the frames from the key frame before
(for a 64 px camera and a 2-step window on 2 cores, 0.4 ms a call with torchcodec, 1.3 ms with PyAV; more
at higher resolution). Small datasets fit in memory once decoded, so a video file is decoded whole on its
first use and the frames of later queries are picked from memory by the same rules as LeRobot's backends
(see ``frames_at``): the same timestamps give the same tensors.

The cache lives in each process (DataLoader workers fill their own; frames cached before a fork are
shared copy-on-write) and is bounded by ``LEROBOT_MATE_FRAME_CACHE_MB`` per process (default
``DEFAULT_FRAME_CACHE_MB``; ``0`` turns it off). A file whose decoded frames do not fit in what is left
is decoded per sample by LeRobot, as without the cache. Entries are keyed by the video file's resolved
path and the backend, and dropped when the file's size or modification time changes.
"""

import functools
import logging
import os
import threading
from dataclasses import dataclass
from pathlib import Path

import av
import torch
from lerobot.datasets.video_utils import FrameTimestampError

FRAME_CACHE_ENV = "LEROBOT_MATE_FRAME_CACHE_MB"
# MetaWorld's 10-demo suite (5 tasks x 10 demos x <= 150 steps x 2 cameras) decodes to 0.18 GB at 64 px and
# 0.74 GB at 128 px; LeRobot's default of 4 DataLoader workers holds 4 copies.
DEFAULT_FRAME_CACHE_MB = 1024
CACHED_BACKENDS = ("torchcodec", "pyav")


@functools.cache
def _parse_limit_mb(value: str) -> float:
    try:
        limit_mb = float(value)
    except ValueError:
        limit_mb = -1.0
    if not limit_mb >= 0:  # also rejects nan
        raise ValueError(
            f"{FRAME_CACHE_ENV}={value!r}: expected the frame cache's size limit in MB per process, a number >= 0 "
            "(0 turns the cache off)."
        )
    return limit_mb


def frame_cache_limit_bytes() -> int:
    """The size limit of this process's frame cache, from ``LEROBOT_MATE_FRAME_CACHE_MB`` (read at each use)."""
    return int(_parse_limit_mb(os.environ.get(FRAME_CACHE_ENV, str(DEFAULT_FRAME_CACHE_MB))) * 2**20)


@dataclass(frozen=True)
class DecodedVideo:
    """Every frame of one video file, as one backend decodes it."""

    frames: torch.Tensor  # (N, 3, H, W) uint8, presentation order
    pts_s: torch.Tensor  # (N,) float64, presentation time of each frame in seconds
    average_fps: float  # the stream header's, which torchcodec's frame indices are computed with
    file_stat: tuple[int, int]  # (size, mtime_ns) of the file when it was decoded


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


def _decode_torchcodec(path: str, file_stat: tuple[int, int]) -> DecodedVideo:
    from torchcodec.decoders import VideoDecoder

    # The seek mode LeRobot's decoder cache uses: frame i is the one it returns for index i.
    decoder = VideoDecoder(path, seek_mode="approximate")
    batch = decoder.get_frames_in_range(0, len(decoder))
    return DecodedVideo(batch.data, batch.pts_seconds.to(torch.float64), decoder.metadata.average_fps, file_stat)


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


_DECODERS = {"torchcodec": _decode_torchcodec, "pyav": _decode_pyav}


def frames_at(
    video: DecodedVideo, timestamps: list[float], tolerance_s: float, backend: str, video_path
) -> torch.Tensor | None:
    """The frames LeRobot's ``backend`` returns for ``timestamps`` (float32 (T, 3, H, W) in [0, 1]), picked
    from ``video``; None where that backend would not reach a frame (LeRobot's decoder then says why).

    torchcodec: LeRobot decodes frame ``round(ts * average_fps)`` of each timestamp and takes, per timestamp,
    the nearest of those. pyav: it decodes from the key frame before the first timestamp to the first frame
    at or after the last and takes the nearest; no frame outside that span is nearer, so the nearest of the
    whole file is the same. Distances are float32 as in LeRobot, so the tolerance check decides alike.
    """
    candidates = torch.arange(len(video.pts_s))
    if backend == "torchcodec":
        candidates = torch.tensor([round(ts * video.average_fps) for ts in timestamps])
        if candidates.min() < 0 or candidates.max() >= len(video.pts_s):
            return None
    query_ts = torch.tensor(timestamps)
    loaded_ts = video.pts_s[candidates].to(torch.float32)
    distance, nearest = (query_ts[:, None] - loaded_ts[None, :]).abs().min(1)
    within_tolerance = distance < tolerance_s
    if not within_tolerance.all():
        raise FrameTimestampError(
            f"One or several query timestamps unexpectedly violate the tolerance "
            f"({distance[~within_tolerance]} > {tolerance_s=}): the closest frame of the video is too far away in "
            f"time, which means the data is out of sync.\nqueried timestamps: {query_ts}\n"
            f"closest frame timestamps: {loaded_ts[nearest]}\nvideo: {video_path}\nbackend: {backend}"
        )
    return video.frames[candidates[nearest]].to(torch.float32) / 255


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
        return None if video is None else frames_at(video, timestamps, tolerance_s, backend, video_path)

    def video(self, video_path, backend: str) -> DecodedVideo | None:
        """The decoded file, decoding it now if it fits; None where it is not cached."""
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
            if isinstance(entry, DecodedVideo) and entry.file_stat == file_stat:
                return entry
            if entry == file_stat:  # this version of the file did not fit or did not decode
                return None
            if isinstance(entry, DecodedVideo):  # the file changed since it was decoded
                self.nbytes -= entry.frames.numel()
            self._videos[key] = file_stat
            video = self._decode_if_it_fits(path, backend, file_stat, limit - self.nbytes)
            if video is not None:
                self._videos[key] = video
                self.nbytes += video.frames.numel()
            return video

    def _decode_if_it_fits(self, path: str, backend: str, file_stat: tuple[int, int], room: int) -> DecodedVideo | None:
        try:
            estimate = _estimated_nbytes(path)
            if estimate is None or estimate > room:
                logging.info(
                    "Frame cache: %s (%s MB decoded) does not fit in the %.0f MB left of %s; decoding it per sample.",
                    path, "unknown" if estimate is None else f"{estimate / 2**20:.0f}", room / 2**20, FRAME_CACHE_ENV,
                )  # fmt: skip
                return None
            video = _DECODERS[backend](path, file_stat)
        except Exception as error:  # noqa: BLE001  (LeRobot's own decoder then raises what is wrong with the file)
            logging.warning(
                "Frame cache: cannot decode %s whole with %s (%s); decoding it per sample.", path, backend, error
            )
            return None
        if video.frames.numel() > room:  # the header undercounted the frames
            return None
        return video


FRAME_CACHE = FrameCache()
