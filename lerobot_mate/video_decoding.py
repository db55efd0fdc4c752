"""LeRobot's video decoding, patched at import: it works where torchcodec cannot load, and reads decoded
frames from memory (``lerobot_mate.frame_cache``) instead of decoding them per sample.

LeRobot 0.4.4 picks ``torchcodec`` as the default video backend whenever the module is importable
(``get_safe_default_codec`` only checks ``find_spec``), but torchcodec 0.10 needs FFmpeg 4-8 shared
libraries on the system. Without them every decode fails, so users would have to pass
``--dataset.video_backend=pyav`` by hand. We route torchcodec decodes to LeRobot's own PyAV path when
torchcodec cannot load, and leave the backend choice untouched when it can.

Both backends go through the frame cache first; it gives the tensors LeRobot's decoders give, so it
changes nothing but speed and memory, and it is on by default. ``LEROBOT_MATE_FRAME_CACHE_MB=0`` turns it
off. Every LeRobotDataset read in a process that imported the plugin uses it, LeRobot's own policies'
training (ACT, Diffusion) included.
"""

import functools
import logging

from lerobot.datasets import video_utils

from lerobot_mate.frame_cache import FRAME_CACHE

_lerobot_decode_torchcodec = video_utils.decode_video_frames_torchcodec
_lerobot_decode_torchvision = video_utils.decode_video_frames_torchvision


@functools.cache
def torchcodec_loads() -> bool:
    """Whether torchcodec's native library (and so system FFmpeg) loads on this machine."""
    try:
        from torchcodec.decoders import VideoDecoder  # noqa: F401
    except Exception as error:  # torchcodec raises RuntimeError/OSError subclasses depending on the platform
        logging.warning("torchcodec cannot load (%s); decoding videos with PyAV instead.", error)
        return False
    return True


def decode_video_frames_torchcodec(
    video_path, timestamps, tolerance_s, log_loaded_timestamps=False, decoder_cache=None
):
    """``video_utils.decode_video_frames_torchcodec``, from the frame cache where it can, with PyAV where
    torchcodec cannot load."""
    if not torchcodec_loads():
        return decode_video_frames_torchvision(video_path, timestamps, tolerance_s, backend="pyav")
    # A caller logging timestamps or passing its own decoders wants LeRobot's decoder itself.
    if not log_loaded_timestamps and decoder_cache is None:
        frames = FRAME_CACHE.frames(video_path, timestamps, tolerance_s, "torchcodec")
        if frames is not None:
            return frames
    return _lerobot_decode_torchcodec(video_path, timestamps, tolerance_s, log_loaded_timestamps, decoder_cache)


def decode_video_frames_torchvision(video_path, timestamps, tolerance_s, backend="pyav", log_loaded_timestamps=False):
    """``video_utils.decode_video_frames_torchvision``, from the frame cache where it can."""
    if not log_loaded_timestamps:
        frames = FRAME_CACHE.frames(video_path, timestamps, tolerance_s, backend)
        if frames is not None:
            return frames
    return _lerobot_decode_torchvision(video_path, timestamps, tolerance_s, backend, log_loaded_timestamps)


# decode_video_frames looks these names up in the module's globals at call time, so the patch reaches
# every caller (LeRobotDataset, our track labelling) and DataLoader workers forked after import.
video_utils.decode_video_frames_torchcodec = decode_video_frames_torchcodec
video_utils.decode_video_frames_torchvision = decode_video_frames_torchvision
