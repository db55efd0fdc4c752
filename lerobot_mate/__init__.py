"""MATE for LeRobot: mixture-of-experts trajectory model (stage 1) and track-guided policy (stage 2).

Importing this package registers everything LeRobot's CLIs look up by name: the ``mate_track`` and
``mate`` policy configs and their processor steps, the project's env configs and gym ids, and the
Z1 robot config. LeRobot imports it through the ``lerobot_policy_mate`` discovery shim.
"""

from lerobot_mate import compat  # noqa: F401  (must run before LeRobot reads its video backend default)
from lerobot_mate.policies.mate_track.configuration_mate_track import MATETrackConfig  # noqa: F401
from lerobot_mate.policies.mate_track.processor_mate_track import make_mate_track_pre_post_processors  # noqa: F401
from lerobot_mate.policies.mate.configuration_mate import MATEConfig  # noqa: F401
from lerobot_mate.policies.mate.processor_mate import make_mate_pre_post_processors  # noqa: F401
# registrations: envs and robots
from lerobot_mate import envs  # noqa: F401  (mwsuite EnvConfig and gym_mwsuite/<task> ids)
from lerobot_mate.envs import pingpong  # noqa: F401  (pingpong EnvConfig and lerobot_mate/PingPong-v0)
from lerobot_mate import robots  # noqa: F401  (z1_gantry RobotConfig)
