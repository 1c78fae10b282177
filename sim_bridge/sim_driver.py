"""`SimMotorDriver`: the `MotorDriver` seam implemented straight on a `DiffDrivePlant`.

No wire protocol: for fast loop tests with a fake clock. Every call first advances the plant to
`now()`, so whoever owns the clock drives the physics (a 60 s mission runs in milliseconds).

It behaves like a drive with a watchdog: when the newest command is older than `cmd_timeout_s`
the drive disarms, the wheels coast to a stop on their lag, and "WATCHDOG_TIMER_EXPIRED" stays
latched until `enable()`. A jammed wheel (commanded but not turning for `stall_time_s`) trips
"CURRENT_LIMIT_VIOLATION", a bus below `undervoltage_trip_v` trips "DC_BUS_UNDER_VOLTAGE" (the
ODrive names). A tripped drive stops both wheels and raises `DriverFault` from
`command_wheel_speeds` and `read_wheel_states`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from types import TracebackType
from typing import Self

from firmware_interface.types import DriverError, DriverFault, WheelStates
from sim_bridge.faults import FaultInjector, FaultPlan, apply_to_plant
from sim_bridge.plant import DiffDrivePlant, PlantParams

WATCHDOG_TIMER_EXPIRED = "WATCHDOG_TIMER_EXPIRED"
CURRENT_LIMIT_VIOLATION = "CURRENT_LIMIT_VIOLATION"
DC_BUS_UNDER_VOLTAGE = "DC_BUS_UNDER_VOLTAGE"
SUPERVISION_PERIOD_S = 0.01  # how often the simulated drive checks its watchdog and stall detector


class SimMotorDriver:
    """A `MotorDriver` on an in-process plant (see the module docstring).

    plant: the robot (a default `DiffDrivePlant` if None); `self.plant` gives ground truth.
    now: monotonic clock (s); plant time follows it from the first call on.
    cmd_timeout_s: drive-side watchdog; 0 disables it.
    faults: a FaultPlan / FaultInjector timed on `now` (stuck wheel, under-voltage, glitch,
        reset), applied within one supervision period (10 ms) of their time however seldom the
        driver is called; frame-level faults (drop, corrupt, silence) have no meaning without a
        wire and are ignored.
    """

    def __init__(self, plant: DiffDrivePlant | None = None, now: Callable[[], float] = time.monotonic,
                 cmd_timeout_s: float = 0.5, faults: FaultPlan | FaultInjector | None = None,
                 undervoltage_trip_v: float = 10.5, stall_time_s: float = 0.3) -> None:
        if not (math.isfinite(cmd_timeout_s) and cmd_timeout_s >= 0):
            raise ValueError(f"cmd_timeout_s must be >= 0, got {cmd_timeout_s}")
        self.plant = plant if plant is not None else DiffDrivePlant(PlantParams())
        self._now = now
        self.cmd_timeout_s = cmd_timeout_s
        self.undervoltage_trip_v = undervoltage_trip_v
        self.stall_time_s = stall_time_s
        self._faults = FaultInjector(faults, now) if isinstance(faults, FaultPlan) else faults
        self._t0 = now() - self.plant.t_s  # plant time = now() - _t0
        self._opened = False
        self._closed = False
        self._enabled = False
        self._latched: list[str] = []
        self._last_cmd_s = -math.inf
        self._stalled_since: list[float | None] = [None, None]
        self._position_offset = (0.0, 0.0)

    # --- time and drive-side supervision ---
    def _sync(self) -> float:
        """Advance the plant to now() under the drive's supervision; returns now().

        The gap since the last call is walked in supervision periods and split at the watchdog
        deadline, so a long silence stops the wheels when the watchdog lapses, not at the next call.
        """
        now = self._now()
        target = now - self._t0
        while (t := self.plant.t_s) < target:
            self._apply_faults(t + self._t0)
            step_to = min(target, t + SUPERVISION_PERIOD_S)
            if self._enabled and self.cmd_timeout_s > 0:
                step_to = min(step_to, self._last_cmd_s - self._t0 + self.cmd_timeout_s)
            if step_to > t:
                self.plant.advance_to(step_to)
            self._supervise(step_to + self._t0)
        self._apply_faults(now)
        self._supervise(now)
        return now

    def _apply_faults(self, now: float) -> None:
        if self._faults is None:
            return
        for event in self._faults.due_events(now):
            # a reset is a reboot: outputs off, back to unarmed, encoders count from zero
            if not apply_to_plant(event, self.plant) and event.kind == "reset":
                self._disarm()
                self._position_offset = self.plant.wheel_positions_rad()

    def _supervise(self, now: float) -> None:
        if not self._enabled:
            return
        if self.cmd_timeout_s > 0 and now - self._last_cmd_s >= self.cmd_timeout_s:
            self._trip(WATCHDOG_TIMER_EXPIRED)
        elif self.plant.bus_voltage_v < self.undervoltage_trip_v:
            self._trip(DC_BUS_UNDER_VOLTAGE)
        else:
            self._check_stall(now)

    def _check_stall(self, now: float) -> None:
        targets = self.plant.wheel_targets_rad_s()
        speeds = self.plant.wheel_velocities_rad_s()
        for i in (0, 1):
            if abs(targets[i]) > 1.0 and abs(speeds[i]) < 0.1 * abs(targets[i]):
                since = self._stalled_since[i]
                if since is None:
                    self._stalled_since[i] = now
                elif now - since >= self.stall_time_s:
                    self._trip(CURRENT_LIMIT_VIOLATION)
                    return
            else:
                self._stalled_since[i] = None

    def _trip(self, fault: str) -> None:
        if fault not in self._latched:
            self._latched.append(fault)
        self._disarm()

    def _disarm(self) -> None:
        self._enabled = False
        self._stalled_since = [None, None]
        self.plant.set_wheel_speed_targets(0.0, 0.0)

    def _check_open(self) -> None:
        if self._closed:
            raise DriverError("SimMotorDriver is closed")
        if not self._opened:
            raise DriverError("SimMotorDriver is not open: call open() first")

    def _raise_if_faulted(self) -> None:
        if self._latched:
            raise DriverFault(f"drive faulted: {', '.join(self._latched)}", tuple(self._latched))

    # --- MotorDriver ---
    def open(self) -> None:
        """Attach to the plant (never blocks). Raises DriverError after close()."""
        if self._closed:
            raise DriverError("SimMotorDriver is closed")
        self._opened = True
        self._sync()
        self._position_offset = self.plant.wheel_positions_rad()  # positions count from open()

    def enable(self) -> None:
        """Clear latched faults and arm the drive (and its watchdog). Raises DriverFault if a
        fault condition persists (bus under-voltage)."""
        self._check_open()
        now = self._sync()
        self._latched.clear()
        if self.plant.bus_voltage_v < self.undervoltage_trip_v:
            self._trip(DC_BUS_UNDER_VOLTAGE)
            self._raise_if_faulted()
        self._enabled = True
        self._last_cmd_s = now  # arming counts as a command, like the ODrive's watchdog feed

    def command_wheel_speeds(self, left_rad_s: float, right_rad_s: float) -> None:
        """Set wheel speed targets (rad/s) and feed the watchdog. Raises ValueError on non-finite
        input, DriverFault when the drive is tripped, DriverError when not enabled."""
        if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
            raise ValueError(f"wheel speeds must be finite, got {left_rad_s}, {right_rad_s}")
        self._check_open()
        now = self._sync()
        self._raise_if_faulted()
        if not self._enabled:
            raise DriverError("SimMotorDriver is not enabled: call enable() first")
        self._last_cmd_s = now
        self.plant.set_wheel_speed_targets(left_rad_s, right_rad_s)

    def read_wheel_states(self) -> WheelStates:
        """Encoder positions (rad, since open or the last reset) and speeds (rad/s) at now().
        Raises DriverFault while a fault is latched."""
        self._check_open()
        now = self._sync()
        self._raise_if_faulted()
        left, right = self.plant.wheel_positions_rad()
        speeds = self.plant.wheel_velocities_rad_s()
        return WheelStates(positions_rad=(left - self._position_offset[0], right - self._position_offset[1]),
                           velocities_rad_s=speeds, stamp_s=now, faults=tuple(self._latched))

    @property
    def faults(self) -> tuple[str, ...]:
        """Latched fault names (empty when healthy)."""
        return tuple(self._latched)

    def stop(self) -> None:
        """Zero speed targets; safe in any state, never raises."""
        try:
            if self._opened and not self._closed:
                self._sync()
                self.plant.set_wheel_speed_targets(0.0, 0.0)
        except Exception:  # stop() must never raise: it runs on every error path
            self.plant.set_wheel_speed_targets(0.0, 0.0)

    def disable(self) -> None:
        """Stop and disarm (the ODrive IDLE equivalent)."""
        self.stop()
        self._enabled = False

    def close(self) -> None:
        """Stop and detach. Idempotent."""
        if self._closed:
            return
        self.disable()
        self._closed = True

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
