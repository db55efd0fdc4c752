"""Simulated environments of the project, registered with gymnasium and LeRobot on import."""

from lerobot_mate.envs.mw_suite import MWSuiteEnv, MWSuiteEnvConfig, register_mw_suite_envs

register_mw_suite_envs()

__all__ = ["MWSuiteEnv", "MWSuiteEnvConfig"]
