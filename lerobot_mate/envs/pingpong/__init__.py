"""Table tennis with a Unitree Z1 on a 2-axis gantry: the env, its LeRobot config and its scripted expert.

Importing this package registers the gym id ``lerobot_mate/PingPong-v0`` and the LeRobot env type
``pingpong`` (from :mod:`.config`, which needs no simulator); ``PingPongEnv`` loads MuJoCo on first use.
"""

from lerobot_mate.envs.pingpong.config import GYM_ID, PingPongEnvConfig, register_pingpong_env

register_pingpong_env()

__all__ = ["GYM_ID", "PingPongEnv", "PingPongEnvConfig"]


def __getattr__(name: str):
    if name == "PingPongEnv":
        from lerobot_mate.envs.pingpong.pingpong import PingPongEnv

        return PingPongEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
