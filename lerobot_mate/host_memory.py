"""glibc's allocator told to keep freed blocks for reuse, so CPU training stops faulting its activations in anew.

glibc serves an allocation above its mmap threshold (128 KiB, raised on the fly to at most 32 MiB) with a fresh
mapping and returns it to the system on free. A stage-2 step at 128 px allocates 34 MB activations per camera
(32 frames x 64 channels x 64 x 64 floats): each step maps them again and the kernel zeroes every page, about
200 000 page faults a step; the policy's compute then takes 1.5x as long on one thread as with the blocks reused
(``scripts/bench_train.py --malloc plugin glibc``).
Raising the mmap and trim thresholds (``mallopt(3)``) keeps such blocks in the heap; values are unchanged.

The plugin does it on import, so for every LeRobot CLI call and every policy, unless the user has set glibc's own
``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_`` / ``GLIBC_TUNABLES`` malloc settings (theirs win) or
``LEROBOT_MATE_MALLOC_THRESHOLD_MB=0``. The cost: up to the threshold of freed memory may stay with each process
(each DataLoader worker too) instead of going back to the system.
"""

import ctypes
import logging
import os
import platform

from lerobot_mate.env_sizes import megabytes_from_env

MALLOC_THRESHOLD_ENV = "LEROBOT_MATE_MALLOC_THRESHOLD_MB"
# A 128-px stage-2 step (batch 16, one thread) still faulted in 8 200 pages per step at 256 MiB (the heap's freed
# top outgrows the trim threshold and is returned), 18 at 1024 MiB.
DEFAULT_MALLOC_THRESHOLD_MB = 1024
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # mallopt's parameter numbers (glibc's malloc.h)
MAX_MALLOC_THRESHOLD_MB = (2**31 - 1) // 2**20  # mallopt takes a C int


def user_malloc_settings() -> list[str]:
    """The user's own glibc malloc settings in the environment, which this module leaves alone."""
    names = [name for name in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_") if name in os.environ]
    return names + (["GLIBC_TUNABLES"] if "glibc.malloc." in os.environ.get("GLIBC_TUNABLES", "") else [])


def malloc_threshold_bytes() -> int:
    """The threshold from ``LEROBOT_MATE_MALLOC_THRESHOLD_MB`` (default 1024; 0 leaves glibc's allocator as it is)."""
    expected = (f"the size in MB up to which glibc keeps freed blocks for reuse, a number from 0 to "
                f"{MAX_MALLOC_THRESHOLD_MB} (0 leaves it as it is)")  # fmt: skip
    threshold_mb = megabytes_from_env(MALLOC_THRESHOLD_ENV, DEFAULT_MALLOC_THRESHOLD_MB, expected)
    if threshold_mb > MAX_MALLOC_THRESHOLD_MB:
        raise ValueError(f"{MALLOC_THRESHOLD_ENV}={os.environ[MALLOC_THRESHOLD_ENV]!r}: expected {expected}.")
    return int(threshold_mb * 2**20)


def keep_freed_blocks() -> int | None:
    """Raise glibc's mmap and trim thresholds to :func:`malloc_threshold_bytes`; returns the bytes set, or None
    where nothing changed (not glibc, turned off, the user's own settings, or glibc refused the value)."""
    threshold = malloc_threshold_bytes()
    if threshold == 0 or platform.libc_ver()[0] != "glibc" or user_malloc_settings():
        return None
    mallopt = ctypes.CDLL(None).mallopt
    if not (mallopt(M_MMAP_THRESHOLD, threshold) and mallopt(M_TRIM_THRESHOLD, threshold)):
        logging.getLogger(__name__).warning("glibc refused %s=%s: its allocator is left as it is.",
                                            MALLOC_THRESHOLD_ENV, os.environ.get(MALLOC_THRESHOLD_ENV))  # fmt: skip
        return None
    return threshold
