"""The MoE-family presets of the trajectory model, as LeRobot ``--config_path`` files shipped with the package.

Each ``<name>.json`` sets ``policy.type=mate_track`` and its ``track_transformer.moe`` (``baseline`` is the
dense FFN; ``mate`` the full method). From a source checkout they are also ``configs/policy/<name>.json``;
from any install, ask the package for the path::

    lerobot-train --config_path=$(python -m lerobot_mate.presets mate) --dataset.repo_id=... ...
    python -m lerobot_mate.presets          # lists the presets
"""

import json
import warnings
from importlib.resources import files
from pathlib import Path

# Old preset names, still resolved: "switch_moe" was a top-2 linear router, not Switch's gate.
DEPRECATED_PRESETS = {"switch_moe": "linear_moe"}


def preset_names() -> list[str]:
    """Names of the shipped presets, sorted."""
    return sorted(entry.name.removesuffix(".json") for entry in files(__name__).iterdir() if entry.name.endswith(".json"))


def preset_path(name: str) -> Path:
    """Path of the preset ``name`` (e.g. "mate"), for ``--config_path``."""
    if name in DEPRECATED_PRESETS:
        warnings.warn(f"Preset {name!r} is deprecated; use {DEPRECATED_PRESETS[name]!r}", FutureWarning, stacklevel=2)
        name = DEPRECATED_PRESETS[name]
    if name not in preset_names():
        raise ValueError(f"No preset {name!r}; the presets are {preset_names()}.")
    return Path(str(files(__name__).joinpath(f"{name}.json")))


def preset_policy_fields(name: str) -> dict:
    """The ``policy`` section of the preset ``name``, as a dict of config fields."""
    return json.loads(preset_path(name).read_text())["policy"]


def preset_moe(name: str):
    """The trajectory model's FFN config (``policy.track_transformer.moe``) of the preset ``name``, as a ``MoEConfig``."""
    from lerobot_mate.moe import MoEConfig

    return MoEConfig(**preset_policy_fields(name)["track_transformer"]["moe"])
