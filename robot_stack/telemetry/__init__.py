"""Telemetry: typed records, the `TelemetrySink` seam, zenoh transport, monitor and replay.

The loop builds records (`records.py`) and hands them to a sink; `ZenohSink` publishes them on
`robot/<id>/<topic>` as JSON (docs/telemetry.md). Importing this package does not import zenoh.
"""

from robot_stack.telemetry.keys import check_robot_id, split_key, subscription_key, topic_key
from robot_stack.telemetry.records import (
    EVENT_KINDS,
    RECORD_TYPES,
    SCHEMA_VERSION,
    ActionRecord,
    CmdRecord,
    DriverRecord,
    EventRecord,
    GroundTruthRecord,
    LoopRecord,
    MissionRecord,
    ObjectivesRecord,
    PoseRecord,
    Record,
    TelemetryDecodeError,
    WheelsRecord,
    decode_payload,
)
from robot_stack.telemetry.sink import MemorySink, NullSink, SinkStats, TelemetrySink

__all__ = [
    "EVENT_KINDS",
    "RECORD_TYPES",
    "SCHEMA_VERSION",
    "ActionRecord",
    "CmdRecord",
    "DriverRecord",
    "EventRecord",
    "GroundTruthRecord",
    "LoopRecord",
    "MemorySink",
    "MissionRecord",
    "NullSink",
    "ObjectivesRecord",
    "PoseRecord",
    "Record",
    "SinkStats",
    "TelemetryDecodeError",
    "TelemetrySink",
    "WheelsRecord",
    "check_robot_id",
    "decode_payload",
    "split_key",
    "subscription_key",
    "topic_key",
]
