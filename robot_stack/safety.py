"""Why the control loop stopped the wheels, and the checks that decide it (pure functions).

Every way out of the loop is a `StopCause`; the loop always sends a stop to the drive before it
returns, whatever the cause. The drive's own watchdog (ODrive) or serial timeout (RoboClaw) is
armed as well, so a runtime that dies without running its `finally` still stops the robot.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from enum import StrEnum

from firmware_interface.types import WheelStates


class StopCause(StrEnum):
    GOAL_REACHED = "goal_reached"
    ESTOP = "estop"                    # request_stop(), an e-stop message
    SIGNAL = "signal"                  # SIGINT / SIGTERM
    STALE_FEEDBACK = "stale_feedback"  # wheel feedback older than feedback_timeout_s
    DRIVER_FAULT = "driver_fault"      # the drive reports a fault, or the link failed
    DRIVER_TIMEOUT = "driver_timeout"  # the drive stopped answering
    NON_FINITE = "non_finite"          # NaN/inf in feedback, estimate or command
    EXCEPTION = "exception"            # any other error inside a tick
    BLOCKED_ACTION = "blocked_action"  # the policy chose to drive into an obstacle
    TIME_LIMIT = "time_limit"          # the mission's max_duration_s ran out
    DECISION_TIMEOUT = "decision_timeout"  # one action took longer than max_decision_s


class NonFiniteError(ValueError):
    """A NaN or infinity where a number was needed (a policy's output, an estimate, a command)."""


def all_finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def check_feedback(states: WheelStates, now_s: float,
                   feedback_timeout_s: float) -> tuple[StopCause, str] | None:
    """Why this feedback must stop the robot, or None if it is usable."""
    if states.faults:
        return StopCause.DRIVER_FAULT, "drive reports " + ", ".join(states.faults)
    if not all_finite((*states.positions_rad, *states.velocities_rad_s, states.stamp_s)):
        return StopCause.NON_FINITE, f"non-finite wheel feedback {states}"
    age = now_s - states.stamp_s
    if age > feedback_timeout_s:
        return StopCause.STALE_FEEDBACK, f"wheel feedback is {age:.3f} s old (limit {feedback_timeout_s} s)"
    return None
