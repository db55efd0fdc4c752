"""Keep LeRobot's video decoding working where torchcodec is installed but cannot load.

LeRobot 0.4.4 picks ``torchcodec`` as the default video backend whenever the module is importable
(``get_safe_default_codec`` only checks ``find_spec``), but torchcodec 0.10 needs FFmpeg 4-8 shared
libraries on the system. Without them every decode fails, so users would have to pass
``--dataset.video_backend=pyav`` by hand. We route torchcodec decodes to LeRobot's own PyAV path when
torchcodec cannot load, and leave everything untouched when it can.
"""

import functools
import logging

from lerobot.datasets import video_utils

_decode_with_torchcodec = video_utils.decode_video_frames_torchcodec


@functools.cache
def torchcodec_loads() -> bool:
    """Whether torchcodec's native library (and so system FFmpeg) loads on this machine."""
    try:
        from torchcodec.decoders import VideoDecoder  # noqa: F401
    except Exception as error:  # torchcodec raises RuntimeError/OSError subclasses depending on the platform
        logging.warning("torchcodec cannot load (%s); decoding videos with PyAV instead.", error)
        return False
    return True


def _decode_video_frames_torchcodec_or_pyav(video_path, timestamps, tolerance_s, *args, **kwargs):
    if torchcodec_loads():
        return _decode_with_torchcodec(video_path, timestamps, tolerance_s, *args, **kwargs)
    return video_utils.decode_video_frames_torchvision(video_path, timestamps, tolerance_s, backend="pyav")


# decode_video_frames looks this name up in the module's globals at call time, so the patch also
# reaches DataLoader workers forked after import.
video_utils.decode_video_frames_torchcodec = _decode_video_frames_torchcodec_or_pyav
