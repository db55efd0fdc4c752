"""Names of the features the two stages read and write, in one place.

- ``observation.images.<camera>`` (LeRobot's cameras; the single-camera ``observation.image`` too);
- ``observation.tracks.<camera>`` (T, P, 2) and ``observation.track_vis.<camera>`` (T, P): the point-track
  labels that ``scripts/annotate_tracks.py`` adds for stage 1;
- ``observation.language.embedding``: the frozen text encoder's embedding of the task string, added by
  both stages' pre-processors.
"""

from lerobot.utils.constants import OBS_IMAGE, OBS_IMAGES, OBS_LANGUAGE

OBS_TRACKS = "observation.tracks"
OBS_TRACK_VIS = "observation.track_vis"
OBS_LANGUAGE_EMBEDDING = OBS_LANGUAGE + ".embedding"


def camera_name(image_key: str) -> str:
    """Name of a camera in its track features: ``observation.images.<camera>`` -> ``<camera>``, and
    LeRobot's single-camera ``observation.image`` -> ``img``.

    "image" is spelled "img" because LeRobot's stats code takes every feature whose key contains
    "image" for a picture and rejects the track stats (e.g. LIBERO's camera ``image2`` -> ``img2``).
    """
    suffix = "image" if image_key == OBS_IMAGE else image_key.removeprefix(OBS_IMAGES + ".")
    return suffix.replace("image", "img")


def image_key(camera: str) -> str:
    """Feature key of a camera; "image" is LeRobot's single-camera key ``observation.image``."""
    return OBS_IMAGE if camera == "image" else f"{OBS_IMAGES}.{camera}"


def tracks_key(camera: str) -> str:
    """Track-label key of a camera given by its track name (``camera_name``)."""
    return f"{OBS_TRACKS}.{camera}"


def track_vis_key(camera: str) -> str:
    """Visibility-label key of a camera given by its track name (``camera_name``)."""
    return f"{OBS_TRACK_VIS}.{camera}"


def track_feature_keys(image_key: str) -> tuple[str, str]:
    """(tracks key, visibility key) of the camera ``image_key``."""
    return tracks_key(camera_name(image_key)), track_vis_key(camera_name(image_key))
