"""Robots of the project as LeRobot ``RobotConfig`` / ``Robot`` pairs.

Importing this package registers the ``z1_gantry`` robot type (LeRobot finds the :class:`Z1Gantry` class
next to its config, in :mod:`lerobot_mate.robots.z1_gantry`). The robot's kinematics and limits live in
:mod:`lerobot_mate.sim.z1_gantry_model`, read from ``lerobot_mate/sim/assets/z1_gantry.xml``.
"""

from lerobot_mate.robots.config_z1_gantry import Z1GantryConfig

__all__ = ["Z1GantryConfig"]
