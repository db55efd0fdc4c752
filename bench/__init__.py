"""Benchmark tooling beside the installed plugin (not installed with it): the few-demo grid, its report and
statistics, latency/throughput harnesses, synthetic fixtures and simulator calibrations.

The grid drives LeRobot's CLIs offline and renders MuJoCo off-screen; both defaults are set here, before any
of its modules imports LeRobot or MuJoCo.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
