"""What the ODrive driver knows about each node: the newest cyclic messages with their receive
stamps, and how a heartbeat reads as fault names and as a sentence for an error message."""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_interface.odrive import codec
from firmware_interface.odrive.codec import AxisState, ProcedureResult


@dataclass
class NodeFeedback:
    """Newest cyclic messages from one node and their monotonic receive stamps."""

    heartbeat: codec.Heartbeat | None = None
    heartbeat_stamp: float = -math.inf
    heartbeats_seen: int = 0
    encoder: codec.EncoderEstimates | None = None
    encoder_stamp: float = -math.inf
    error: codec.GetError | None = None
    bus: codec.BusVoltageCurrent | None = None


def heartbeat_fault_names(hb: codec.Heartbeat) -> tuple[str, ...]:
    """The error-bit names, or the procedure result's name when no bit is set."""
    names = codec.decode_axis_error(hb.axis_error)
    if names:
        return names
    try:
        return (ProcedureResult(hb.procedure_result).name,)
    except ValueError:
        return (f"PROCEDURE_RESULT_{hb.procedure_result}",)


def describe_heartbeat(hb: codec.Heartbeat) -> str:
    """"state IDLE, WATCHDOG_TIMER_EXPIRED, procedure result 3": for error messages."""
    try:
        state = AxisState(hb.axis_state).name
    except ValueError:
        state = str(hb.axis_state)
    errors = "|".join(codec.decode_axis_error(hb.axis_error)) or "no error bits"
    return f"state {state}, {errors}, procedure result {hb.procedure_result}"
