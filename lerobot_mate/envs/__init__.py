"""Simulated environments of the project, registered with gymnasium and LeRobot on import.

Only the configs and gym ids are registered here; MetaWorld and MuJoCo load when an env is made.
"""

from lerobot_mate.envs import pingpong  # noqa: F401  (pingpong EnvConfig and lerobot_mate/PingPong-v0)
from lerobot_mate.envs.mw_suite import MWSuiteEnv, MWSuiteEnvConfig, register_mw_suite_envs

register_mw_suite_envs()

__all__ = ["MWSuiteEnv", "MWSuiteEnvConfig"]
