"""Training telemetry of the MATE policies: loss terms and expert balance, to the console and a JSONL file.

LeRobot forwards a policy's ``forward`` info dict to Weights & Biases only, so offline runs would lose
the route/processed load scores. The policies hand every training info dict to a ``TelemetryLog``,
which logs a line every ``every`` calls and, when given a path, appends it as JSON (one object per
line, with the call count as ``step``) for ``scripts/plot_routing.py``.
"""

import json
import logging
import os
from pathlib import Path


def is_main_process() -> bool:
    """Under multi-process training every rank runs the policy; one of them writes the log."""
    return int(os.environ.get("RANK", "0")) == 0


class TelemetryLog:
    def __init__(self, name: str, path: str | None, every: int):
        self.name = name
        self.path = Path(path) if path else None
        self.every = every
        self.calls = 0
        self.enabled = every > 0 and is_main_process()

    def record(self, info: dict[str, float]) -> None:
        self.calls += 1
        if not self.enabled or self.calls % self.every:
            return
        logging.info("%s step %d: %s", self.name, self.calls, " ".join(f"{k}={v:.4g}" for k, v in info.items()))
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a") as file:
                file.write(json.dumps({"step": self.calls, **info}) + "\n")
