"""The real-time physics thread: steps a plant against the monotonic clock and ticks firmware.

Each period it integrates the plant up to now (the plant substeps at ≤ 1 ms itself, so a late
wake-up costs accuracy of nothing but timing) and calls every `on_tick(now)` (the simulated
firmware's ramps, timeouts and timed faults). Deadlines are absolute; after a stall it resumes
from now rather than running a burst of catch-up ticks.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence

from sim_bridge.plant import DiffDrivePlant


class PhysicsThread:
    """Steps `plant` at `rate_hz` on a thread named "rs-physics". start()/stop() are idempotent."""

    def __init__(self, plant: DiffDrivePlant, rate_hz: float = 1000.0,
                 on_tick: Sequence[Callable[[float], None]] = (),
                 now: Callable[[], float] = time.monotonic) -> None:
        if not rate_hz > 0:
            raise ValueError(f"physics rate must be positive, got {rate_hz}")
        self.plant = plant
        self.period_s = 1.0 / rate_hz
        self._on_tick = list(on_tick)
        self._now = now
        self._t0 = now() - plant.t_s  # plant time = now() − t0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.ticks = 0
        self.late_ticks = 0

    def plant_time(self, now: float) -> float:
        """Plant time (s) that corresponds to monotonic time `now`."""
        return now - self._t0

    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="rs-physics", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            thread.join(timeout=2.0)

    def step_once(self, now: float | None = None) -> None:
        """Advance the plant and tick the firmware to `now` (default: the clock)."""
        now = self._now() if now is None else now
        self.plant.advance_to(now - self._t0)
        for tick in self._on_tick:
            tick(now)
        self.ticks += 1

    def _run(self) -> None:
        deadline = self._now()
        while not self._stop.is_set():
            self.step_once()
            deadline += self.period_s
            wait = deadline - self._now()
            if wait < 0:
                self.late_ticks += 1
                deadline = self._now()
            elif self._stop.wait(wait):
                break
