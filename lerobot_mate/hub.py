"""Deprecated alias of :mod:`lerobot_mate.publish` (it writes a local folder; "hub" misled). Import from
``lerobot_mate.publish`` instead; this module will be removed in a later release."""

import warnings

from lerobot_mate.publish import CHECKPOINT_FILES, PROCESSOR_PATTERNS, model_card, publish_checkpoint

warnings.warn(
    "lerobot_mate.hub is deprecated; import from lerobot_mate.publish instead.", DeprecationWarning, stacklevel=2
)

__all__ = ["CHECKPOINT_FILES", "PROCESSOR_PATTERNS", "model_card", "publish_checkpoint"]
