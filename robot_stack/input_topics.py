"""Topics the runtime subscribes to (documented in docs/runtime.md), on the telemetry session.

- `robot/<id>/obstacles`: moving obstacles from an outside tracker, JSON
  `{"cells": [[x, y], ...]}` (grid cells, y from the bottom). The latest message wins; cells
  outside the map are ignored. Used when `[mission] obstacle_source = "topic"`.
- `robot/<id>/estop`: any message stops the robot (the payload, if text, is the reason).

Callbacks run on zenoh's threads: they only store a value or set the loop's stop request, so
they never block the control loop.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from typing import Any

from robot_stack.errors import UserInputError
from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.telemetry.keys import topic_key
from robot_stack.telemetry.sink import TelemetrySink

log = logging.getLogger(__name__)

OBSTACLES_TOPIC = "obstacles"
ESTOP_TOPIC = "estop"


def _session(sink: TelemetrySink, what: str) -> Any:
    session = getattr(sink, "session", None)
    if session is None:
        raise UserInputError(f"{what} needs telemetry enabled (a zenoh session to subscribe on)")
    return session


def parse_obstacles(payload: bytes, grid: GridMap) -> tuple[Cell, ...]:
    """Cells from an obstacles message; raises ValueError if it is not `{"cells": [[x, y], ...]}`."""
    data = json.loads(payload)
    cells = data.get("cells") if isinstance(data, dict) else None
    if not isinstance(cells, list):
        raise ValueError("obstacles message must be an object with a 'cells' list")
    out = []
    for c in cells:
        if not (isinstance(c, list) and len(c) == 2 and all(isinstance(v, int) for v in c)):
            raise ValueError(f"obstacle cell {c!r} is not [x, y] integers")
        if grid.in_bounds((c[0], c[1])):
            out.append((c[0], c[1]))
    return tuple(out)


class TopicObstacles:
    """An `ObstacleFeed` from `robot/<id>/obstacles`. Bad messages are logged and ignored."""

    def __init__(self, sink: TelemetrySink, robot_id: str, grid: GridMap) -> None:
        self._grid = grid
        self._cells: tuple[Cell, ...] = ()
        self._lock = threading.Lock()
        self.received = 0
        self.rejected = 0
        session = _session(sink, "[mission] obstacle_source = \"topic\"")
        self._sub = session.declare_subscriber(topic_key(robot_id, OBSTACLES_TOPIC), self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        try:
            cells = parse_obstacles(sample.payload.to_bytes(), self._grid)
        except (ValueError, UnicodeDecodeError) as exc:
            self.rejected += 1
            log.warning("ignoring obstacles message: %s", exc)
            return
        with self._lock:
            self._cells = cells
            self.received += 1

    def cells(self) -> tuple[Cell, ...]:
        with self._lock:
            return self._cells

    def step(self, robot_cell: Cell) -> None:
        return None


def subscribe_estop(sink: TelemetrySink, robot_id: str, stop: Callable[[str], None]) -> Any | None:
    """Subscribe `robot/<id>/estop` if the sink has a zenoh session; returns the subscriber
    (undeclared with the session) or None without one."""
    session = getattr(sink, "session", None)
    if session is None:
        return None

    def on_sample(sample: Any) -> None:
        try:
            reason = sample.payload.to_bytes().decode("utf-8", "replace")[:200]
        except Exception:  # the stop must happen whatever the payload
            reason = ""
        stop(reason or "e-stop message")

    return session.declare_subscriber(topic_key(robot_id, ESTOP_TOPIC), on_sample)
