"""Point-track labels for trajectory pre-training (stage 1), from any LeRobotDataset's videos.

``annotate_dataset`` writes a copy of a dataset with ``observation.tracks.<camera>`` (T, P, 2) and
``observation.track_vis.<camera>`` (T, P) per frame; ``draw_tracks`` renders tracks over frames.

The names below load their module on first use: the policy imports ``lerobot_mate.tracks.queries``
without pulling in the labelling code (datasets, OpenCV).
"""

import importlib

_EXPORTS = {
    "LKConfig": "lk",
    "LKTracker": "lk",
    "TrackLabelConfig": "config",
    "annotate_dataset": "annotate",
    "decode_episode": "annotate",
    "load_episode_tracks": "annotate",
    "video_cameras": "annotate",
    "draw_tracks": "draw",
    "save_animation": "draw",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
