"""MATE for LeRobot: mixture-of-experts trajectory model (stage 1) and track-guided policy (stage 2).

Importing this package registers everything LeRobot's CLIs look up by name: the ``mate_track`` and
``mate`` policy configs and their processor steps, the project's env configs and gym ids, and the
Z1 robot config. LeRobot imports it through the ``lerobot_policy_mate`` discovery shim, for every CLI
call once the plugin is installed, so registration imports no simulator, MetaWorld, OpenCV or robot
SDK: those load when an env or robot is made. On glibc it also raises the allocator's mmap and trim thresholds
(``host_memory``): CPU training then reuses its freed activations instead of faulting them in at every step.
"""

from lerobot_mate import video_decoding  # noqa: F401, I001  (first: patches LeRobot's video decoding before any use)
from lerobot_mate import dataset_reads  # noqa: F401  (LeRobotDataset's window reads: one per sample)
from lerobot_mate.policies.mate_track.configuration_mate_track import MATETrackConfig  # noqa: F401
from lerobot_mate.policies.mate_track.processor_mate_track import make_mate_track_pre_post_processors  # noqa: F401
from lerobot_mate.policies.mate.configuration_mate import MATEConfig  # noqa: F401
from lerobot_mate.policies.mate.processor_mate import make_mate_pre_post_processors  # noqa: F401
from lerobot_mate import envs  # noqa: F401  (mwsuite and pingpong EnvConfigs and their gym ids)
from lerobot_mate import robots  # noqa: F401  (z1_gantry RobotConfig)
from lerobot_mate.host_memory import keep_freed_blocks

keep_freed_blocks()
