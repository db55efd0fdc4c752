"""Facts about a ``lerobot-train`` output folder that LeRobot itself does not report.

``lerobot-train --resume=true`` on a run whose last checkpoint already reached ``--steps`` trains nothing,
saves nothing and exits 0 (its loop is ``for _ in range(step, cfg.steps)``, lerobot 0.4.4
``scripts/lerobot_train.py``). We cannot change lerobot-train, so our tools that resume (the benchmark
grid) ask :func:`finished_run_message` first and say so instead.
"""

from __future__ import annotations

import json
from pathlib import Path

from lerobot.utils.constants import CHECKPOINTS_DIR, LAST_CHECKPOINT_LINK, TRAINING_STATE_DIR, TRAINING_STEP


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
