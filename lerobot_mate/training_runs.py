"""Facts about a ``lerobot-train`` output folder that LeRobot itself does not report.

``lerobot-train --resume=true`` on a run whose last checkpoint already reached ``--steps`` trains nothing,
saves nothing and exits 0 (its loop is ``for _ in range(step, cfg.steps)``, lerobot 0.4.4
``scripts/lerobot_train.py``). We cannot change lerobot-train, so our tools that resume (the benchmark
grid) check :func:`last_checkpoint_step` first, and both policies call :func:`warn_if_resuming_a_finished_run`
when LeRobot builds them from a checkpoint, so a plain ``lerobot-train --resume=true`` says so in its log.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from lerobot.configs import parser
from lerobot.configs.train import TRAIN_CONFIG_NAME
from lerobot.utils.constants import (
    CHECKPOINTS_DIR,
    LAST_CHECKPOINT_LINK,
    PRETRAINED_MODEL_DIR,
    TRAINING_STATE_DIR,
    TRAINING_STEP,
)


def last_checkpoint_step(output_dir: str | Path) -> int | None:
    """The optimizer step of the run's ``checkpoints/last``, or None when it has no readable checkpoint."""
    path = Path(output_dir) / CHECKPOINTS_DIR / LAST_CHECKPOINT_LINK / TRAINING_STATE_DIR / TRAINING_STEP
    try:
        return int(json.loads(path.read_text())["step"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def finished_run_message(output_dir: str | Path, steps: int) -> str | None:
    """What to tell a user who resumes the run in ``output_dir`` to ``steps``; None when resuming trains."""
    step = last_checkpoint_step(output_dir)
    if step is None or step < steps:
        return None
    return (
        f"{output_dir} already finished: its last checkpoint is at step {step} and --steps={steps}, so "
        f"`lerobot-train --resume=true` would train nothing. Pass --steps larger than {step} to train on."
    )


def warn_if_resuming_a_finished_run(pretrained_path: str | Path | None) -> str | None:
    """In a ``lerobot-train --resume=true`` process that resumes ``<run>/checkpoints/last/pretrained_model``,
    log (and return) :func:`finished_run_message` when that run already reached ``--steps``.

    ``--resume`` and ``--steps`` are read from the command line as LeRobot's own config code reads
    ``--policy.path`` (``lerobot.configs.parser``); without ``--steps`` the run's ``train_config.json`` holds
    them. Anywhere else (evaluation, fine-tuning, Python) this does nothing.
    """
    checkpoint = Path(pretrained_path) if pretrained_path is not None else None
    if parser.parse_arg("resume") not in ("true", "True", "1") or checkpoint is None:
        return None
    if checkpoint.name != PRETRAINED_MODEL_DIR or checkpoint.parent.parent.name != CHECKPOINTS_DIR:
        return None
    steps = parser.parse_arg("steps")
    if steps is None:
        try:
            steps = json.loads((checkpoint / TRAIN_CONFIG_NAME).read_text())["steps"]
        except (OSError, ValueError, KeyError):
            return None
    message = finished_run_message(checkpoint.parents[2], int(steps))
    if message:
        logging.warning(message)
    return message
