"""Importing the plugin makes glibc reuse freed large blocks (no page faults at each use), unless the user says no."""

import os
import platform
import subprocess
import sys

import pytest

from lerobot_mate.host_memory import MALLOC_THRESHOLD_ENV, keep_freed_blocks, malloc_threshold_bytes

glibc_only = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")

# A 40 MiB activation (over glibc's largest dynamic mmap threshold, 32 MiB) allocated, written and freed ten times
# after importing the plugin; prints each cycle's minor page faults.
FAULTS_PER_CYCLE = """
import resource, torch, lerobot_mate
def cycle():
    start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = torch.ones(10 * 2**20)
    del block
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start
print(*[cycle() for _ in range(10)])
"""
PAGES = 40 * 2**20 // 4096


def faults_per_cycle(**env: str) -> list[int]:
    clean = {k: v for k, v in os.environ.items()
             if k not in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES", MALLOC_THRESHOLD_ENV)}
    done = subprocess.run([sys.executable, "-c", FAULTS_PER_CYCLE], env={**clean, **env}, capture_output=True,
                          text=True, check=True)  # fmt: skip
    return [int(n) for n in done.stdout.split()]


@glibc_only
def test_import_makes_freed_blocks_reused():
    tuned = faults_per_cycle()
    untouched = faults_per_cycle(**{MALLOC_THRESHOLD_ENV: "0"})
    assert all(n > PAGES // 2 for n in untouched), untouched  # glibc's default maps and zeroes the block each time
    # The first cycles grow the heap (an aligned block may not fit the freed one yet); then it is reused in place.
    assert all(n < PAGES // 100 for n in tuned[5:]), tuned


@glibc_only
def test_users_own_glibc_settings_win(monkeypatch):
    monkeypatch.delenv(MALLOC_THRESHOLD_ENV, raising=False)
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.mmap_threshold=131072")
    assert keep_freed_blocks() is None
    assert all(n > PAGES // 2 for n in faults_per_cycle(MALLOC_MMAP_THRESHOLD_="131072"))


@pytest.mark.parametrize("value", ["lots", "-1", "nan", "4096"])
def test_bad_threshold_names_the_variable(monkeypatch, value):
    monkeypatch.setenv(MALLOC_THRESHOLD_ENV, value)
    with pytest.raises(ValueError, match=MALLOC_THRESHOLD_ENV):
        malloc_threshold_bytes()
