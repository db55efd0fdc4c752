"""Point-track labels for trajectory pre-training (stage 1), from any LeRobotDataset's videos.

``annotate_dataset`` writes a copy of a dataset with ``observation.tracks.<camera>`` (T, P, 2) and
``observation.track_vis.<camera>`` (T, P) per frame; ``draw_tracks`` renders tracks over frames.
"""

from lerobot_mate.tracks.annotate import (
    annotate_dataset,
    decode_episode,
    load_episode_tracks,
    track_vis_key,
    tracks_key,
    video_cameras,
)
from lerobot_mate.tracks.config import TrackLabelConfig
from lerobot_mate.tracks.draw import draw_tracks, save_animation
from lerobot_mate.tracks.lk import LKConfig, LKTracker

__all__ = [
    "LKConfig",
    "LKTracker",
    "TrackLabelConfig",
    "annotate_dataset",
    "decode_episode",
    "draw_tracks",
    "load_episode_tracks",
    "save_animation",
    "track_vis_key",
    "tracks_key",
    "video_cameras",
]
