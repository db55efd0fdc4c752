"""Table tennis with a Unitree Z1 on a 2-axis gantry: the env, its LeRobot config and its scripted expert.

Importing this package registers the gym id ``lerobot_mate/PingPong-v0`` and the LeRobot env type
``pingpong``.
"""

from lerobot_mate.envs.pingpong.pingpong import GYM_ID, PingPongEnv, PingPongEnvConfig, register_pingpong_env

register_pingpong_env()

__all__ = ["GYM_ID", "PingPongEnv", "PingPongEnvConfig"]
