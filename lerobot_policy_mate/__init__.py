"""Discovery shim: LeRobot imports every installed ``lerobot_policy_*`` distribution by its name.

Importing this module imports :mod:`lerobot_mate`, which registers the ``mate_track`` and ``mate``
policies, the project's env configs, gym ids and robot configs.
"""

import lerobot_mate  # noqa: F401
