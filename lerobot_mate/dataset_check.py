"""Check a local LeRobotDataset file by file, so a missing or damaged file is named before any work starts.

LeRobot's own loader reports a missing video or parquet file as "Cached dataset doesn't contain all requested
episodes" and then tries the Hugging Face hub; a truncated video fails deep inside the decoder. This check
reads the LeRobot v3.0 layout (``lerobot/datasets/utils.py`` of lerobot 0.4.4: ``INFO_PATH``,
``DEFAULT_TASKS_PATH``, ``EPISODES_DIR``, ``info["data_path"]``, ``info["video_path"]``) and raises
``FileNotFoundError`` for a missing file or :class:`DatasetError` for a corrupt or inconsistent one, naming the
file and what to do. Our scripts run it first; ``python scripts/check_dataset.py ROOT`` runs it alone.
"""

from __future__ import annotations

import contextlib
import json
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import av
import pyarrow.parquet as pq

INFO_PATH = "meta/info.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
SUPPORTED_VERSION = "v3.0"
RECREATE = "re-create or re-download the dataset (or restore the file from a copy)"


class DatasetError(ValueError):
    """A dataset file exists but cannot be read or disagrees with the episode index."""

    def __init__(self, path: Path, problem: str, fix: str = RECREATE):
        super().__init__(f"{path}: {problem}; {fix}.")
        self.path = path


@dataclass(frozen=True)
class DatasetSummary:
    """What a passing check saw."""

    root: Path
    episodes: int
    frames: int
    fps: float
    video_keys: tuple[str, ...]

    def __str__(self) -> str:
        videos = ", ".join(self.video_keys) or "no videos"
        return f"{self.root}: OK, {self.episodes} episodes, {self.frames} frames at {self.fps:g} fps ({videos})"


def check_dataset(root: str | Path, decode: bool = False) -> DatasetSummary:
    """Check the dataset at ``root``: meta files, every data parquet and every video against the episode index.

    Args:
        root: the dataset's folder (``--dataset.root``); only read.
        decode: also decode every video frame (slow); by default a video's header is parsed and its
            packets are counted, which finds missing, truncated and foreign files.

    Returns:
        A summary of the dataset.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(
            f"No dataset folder at {root.absolute()} (so no {INFO_PATH} either): check the path given as the "
            "dataset root (a local folder; nothing is downloaded from the hub)."
        )
    info = _read_info(root)
    _read_parquet(root / TASKS_PATH, "the task strings")
    episodes = _read_episodes(root, info)
    _check_data_files(root, info, episodes)
    video_keys = tuple(key for key, feature in info["features"].items() if feature.get("dtype") == "video")
    for key in video_keys:
        _check_videos(root, info, episodes, key, decode)
    return DatasetSummary(
        root=root,
        episodes=len(episodes),
        frames=sum(row["length"] for row in episodes),
        fps=float(info["fps"]),
        video_keys=video_keys,
    )


@contextlib.contextmanager
def exit_on_bad_input(*also: type[Exception]) -> Iterator[None]:
    """For our command lines: a missing, damaged or occupied file (or an error of a type in ``also``) ends the
    program with its message, which names the file and the fix, instead of a traceback."""
    try:
        yield
    except (FileNotFoundError, FileExistsError, DatasetError, *also) as error:
        raise SystemExit(f"error: {error}") from None


def _read_info(root: Path) -> dict:
    path = root / INFO_PATH
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} is missing, so {root} is not a LeRobotDataset; pass the folder that holds meta/, data/ "
            f"and videos/, or {RECREATE}."
        )
    try:
        info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DatasetError(path, f"not valid JSON ({error})") from error
    if not isinstance(info, dict):
        raise DatasetError(path, f"holds a {type(info).__name__}, not LeRobot's metadata object")
    missing = [key for key in ("codebase_version", "fps", "features", "total_episodes", "data_path") if key not in info]
    if missing:
        raise DatasetError(path, f"lacks the fields {missing}")
    if info["codebase_version"] != SUPPORTED_VERSION:
        raise DatasetError(
            path,
            f"is a LeRobot {info['codebase_version']} dataset, this project reads {SUPPORTED_VERSION}",
            "convert it with LeRobot's dataset conversion script for v3.0",
        )
    return info


def _read_parquet(path: Path, holds: str, columns: list[str] | None = None):
    if not path.is_file():
        raise FileNotFoundError(f"{path} ({holds}) is missing; {RECREATE}.")
    try:
        return pq.read_table(path, columns=columns)
    except Exception as error:  # pyarrow raises several types for a damaged file
        raise DatasetError(path, f"not a readable parquet file ({error})") from error


def _read_episodes(root: Path, info: dict) -> list[dict]:
    """The episode index (without its per-episode stats), checked against ``info.json``."""
    paths = sorted((root / EPISODES_DIR).glob("*/*.parquet"))
    if not paths:
        raise FileNotFoundError(f"{root / EPISODES_DIR} holds no episode index (chunk-*/file-*.parquet); {RECREATE}.")
    episodes = []
    for path in paths:
        try:
            names = pq.read_schema(path).names
        except Exception as error:
            raise DatasetError(path, f"not a readable parquet file ({error})") from error
        table = _read_parquet(path, "the episode index", [name for name in names if not name.startswith("stats/")])
        episodes += table.to_pylist()
    episodes.sort(key=lambda row: row["episode_index"])
    if [row["episode_index"] for row in episodes] != list(range(info["total_episodes"])):
        raise DatasetError(
            root / EPISODES_DIR,
            f"indexes episodes {_span([row['episode_index'] for row in episodes])}, but {INFO_PATH} says "
            f"total_episodes={info['total_episodes']}",
        )
    return episodes


def _check_data_files(root: Path, info: dict, episodes: list[dict]) -> None:
    """Every data parquet exists, parses and holds the rows its episodes claim."""
    rows_per_file = defaultdict(int)
    for row in episodes:
        rows_per_file[row["data/chunk_index"], row["data/file_index"]] += row["length"]
    for (chunk, file), expected in sorted(rows_per_file.items()):
        path = root / info["data_path"].format(chunk_index=chunk, file_index=file)
        if not path.is_file():
            raise FileNotFoundError(f"{path} (frames of {expected} rows) is missing; {RECREATE}.")
        try:
            rows = pq.ParquetFile(path).metadata.num_rows
        except Exception as error:
            raise DatasetError(path, f"not a readable parquet file ({error})") from error
        if rows != expected:
            raise DatasetError(path, f"holds {rows} frames but the episode index expects {expected}")


def _check_videos(root: Path, info: dict, episodes: list[dict], key: str, decode: bool) -> None:
    """Every video file of ``key`` opens and holds the frames its episodes index."""
    fps = float(info["fps"])
    last_frame = defaultdict(int)  # (chunk, file) -> frames the episode index needs from that file
    episodes_in = defaultdict(list)
    for row in episodes:
        location = row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"]
        last_frame[location] = max(last_frame[location], round(row[f"videos/{key}/to_timestamp"] * fps))
        episodes_in[location].append(row["episode_index"])
    for location, expected in sorted(last_frame.items()):
        chunk, file = location
        path = root / info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file)
        span = _span(episodes_in[location])
        if not path.is_file():
            raise FileNotFoundError(f"{path} ({key}, episodes {span}) is missing; {RECREATE}.")
        frames = _count_frames(path, decode)
        if frames < expected:
            raise DatasetError(
                path,
                f"holds {frames} frames but the episode index needs {expected} ({key}, episodes {span}); the "
                "file is truncated",
            )


def _count_frames(path: Path, decode: bool) -> int:
    # Capture keeps FFmpeg's complaints ("moov atom not found", "partial file") out of the console.
    try:
        with av.logging.Capture(), av.open(str(path)) as container:
            if not container.streams.video:
                raise DatasetError(path, "holds no video stream (damaged, or not a video)")
            stream = container.streams.video[0]
            if decode:
                return sum(1 for _ in container.decode(stream))
            # Packets, not the header's frame count: LeRobot writes the index first (faststart), so a file
            # cut short keeps a header that promises every frame.
            return sum(1 for packet in container.demux(stream) if packet.size)
    except av.error.FFmpegError as error:
        raise DatasetError(path, f"not a readable video ({error})") from error


def _span(indices: list[int]) -> str:
    if not indices:
        return "none"
    return str(indices[0]) if len(indices) == 1 else f"{min(indices)}-{max(indices)}"
