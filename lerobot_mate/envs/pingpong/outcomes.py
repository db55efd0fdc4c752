"""How a serve ended: returned, or why not (the miss classes of the table-tennis task).

:class:`ServeJudge` follows the ball's contacts that the scene reports (paddle, table, net, floor, with
where they started) through one serve, decides when the episode is over, and classifies it:

| Outcome      | Definition                                                                                     |
|--------------|------------------------------------------------------------------------------------------------|
| `returned`   | the paddle touched the ball, and the return's first table contact is on the opponent's half    |
|              | (x > 0): the env's success                                                                     |
| `no_contact` | the paddle never touched the ball (it reached the floor, bounced twice on the robot's half, or |
|              | the time ran out)                                                                              |
| `net`        | paddle contact, but the return did not get across: its first table contact is on the robot's   |
|              | half (a ball the net stops drops there), or it came down without a table contact within the   |
|              | table's width and short of the opponent's end line (e.g. behind the robot)                     |
| `long`       | paddle contact, no table contact, and the ball came down beyond the opponent's end line        |
|              | (x > half length)                                                                              |
| `wide`       | paddle contact, no table contact, and the ball came down beside the table (abs(y) > half width)|
|              | with x up to the opponent's end line                                                           |

"Came down" is the first floor contact after the hit; if the episode ends before one (time limit or a
physics blow-up), the ball's position at the end is used instead.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from lerobot_mate.sim.scene import BallEvent, TableGeometry

OUTCOMES = ("returned", "no_contact", "net", "long", "wide")
MISSES = OUTCOMES[1:]


def landing_class(position: np.ndarray, table: TableGeometry) -> str:
    """Miss class of a return that came down at ``position`` without a table contact."""
    x, y = float(position[0]), float(position[1])
    if x > table.half_length:
        return "long"
    if abs(y) > table.half_width:
        return "wide"
    return "net"


class ServeJudge:
    """Referee of one serve: feed it each step's :class:`BallEvent`\\ s in order with :meth:`update`.

    Attributes:
        paddle_hit: the paddle has touched the ball.
        own_half_bounces: table contacts on the robot's half before the hit.
        landing_position: (x, y) of the return's first table contact, once there is one.
        done: the serve is decided (the episode terminates).
        outcome: one of :data:`OUTCOMES`; final once ``done``, else the class the serve would get if it
            ended now (see :meth:`outcome_at_end`).
    """

    def __init__(self, table: TableGeometry):
        self.table = table
        self.paddle_hit = False
        self.own_half_bounces = 0
        self.landing_position: np.ndarray | None = None
        self.done = False
        self.outcome = "no_contact"

    def update(self, events: Iterable[BallEvent]) -> None:
        """Account for new contacts; the first decisive one settles the serve and later ones are ignored."""
        for event in events:
            if self.done:
                return
            if event.surface == "paddle":
                self.paddle_hit = True
            elif event.surface == "floor":
                self._decide(landing_class(event.position, self.table) if self.paddle_hit else "no_contact")
            elif event.surface == "table":
                on_opponent_half = event.position[0] > 0
                if self.paddle_hit:
                    self.landing_position = np.asarray(event.position[:2], dtype=np.float64).copy()
                    self._decide("returned" if on_opponent_half else "net")
                elif not on_opponent_half:
                    self.own_half_bounces += 1
                    if self.own_half_bounces >= 2:
                        self._decide("no_contact")

    def _decide(self, outcome: str) -> None:
        self.outcome, self.done = outcome, True

    def outcome_at_end(self, ball_position: np.ndarray) -> str:
        """The outcome if the episode ends now with the ball at ``ball_position`` (time limit, blow-up)."""
        if self.done or not self.paddle_hit:
            return self.outcome
        return landing_class(ball_position, self.table)

    @property
    def success(self) -> bool:
        return self.done and self.outcome == "returned"
