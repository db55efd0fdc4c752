"""The interface a real 2-axis gantry must offer to the ``z1_gantry`` robot's ``sdk`` backend.

The gantry is not a Unitree product, so its driver is the integrator's: subclass :class:`GantryDriver`
and name the class in ``Z1GantryConfig.gantry_driver``.
"""

import abc
import importlib

import numpy as np


class GantryDriver(abc.ABC):
    """Position-controlled 2-axis gantry. Positions are ``(gantry_x, gantry_y)`` in metres in the robot's
    frame (see ``lerobot_mate/sim/assets/z1_gantry.xml``)."""

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the connection and enable the axes."""

    @abc.abstractmethod
    def read_positions(self) -> np.ndarray:
        """Measured ``(gantry_x, gantry_y)`` (m)."""

    @abc.abstractmethod
    def command_positions(self, positions: np.ndarray, velocities: np.ndarray) -> None:
        """Send set-points (m) and their velocities (m/s, for feed-forward), at the arm's command rate."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Stop the axes and close the connection."""


def load_gantry_driver(dotted: str | None, kwargs: dict) -> GantryDriver:
    """Instantiate ``"package.module:ClassName"`` with ``kwargs``; ValueError naming the field if unusable."""
    if not dotted or ":" not in dotted:
        raise ValueError(
            "gantry_driver must name a GantryDriver subclass as 'package.module:ClassName' for the sdk "
            "backend, "
            f"got {dotted!r}"
        )
    module_name, class_name = dotted.split(":", 1)
    driver_class = getattr(importlib.import_module(module_name), class_name)
    if not (isinstance(driver_class, type) and issubclass(driver_class, GantryDriver)):
        raise ValueError(f"gantry_driver {dotted!r} is not a subclass of {GantryDriver.__qualname__}")
    return driver_class(**kwargs)
