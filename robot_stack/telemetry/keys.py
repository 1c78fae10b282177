"""The telemetry key space: `robot/<robot_id>/<topic>` (topic = a record's `TOPIC`)."""

from __future__ import annotations

import re

from robot_stack.errors import UserInputError

KEY_ROOT = "robot"
# One zenoh key segment, without the characters zenoh reserves (`* $ ? # /`).
_ROBOT_ID = re.compile(r"[A-Za-z0-9_.-]+")


def check_robot_id(robot_id: str, source: str = "telemetry") -> str:
    """Return `robot_id` if it is one plain key segment; raises `UserInputError` naming it."""
    if not _ROBOT_ID.fullmatch(robot_id):
        raise UserInputError(
            f"{source}: robot id {robot_id!r} must be letters, digits, '_', '-' or '.' (one key segment)"
        )
    return robot_id


def topic_key(robot_id: str, topic: str) -> str:
    """`robot/<robot_id>/<topic>`."""
    return f"{KEY_ROOT}/{robot_id}/{topic}"


def subscription_key(robot_id: str | None) -> str:
    """What a monitor subscribes to: one robot's topics, or every robot's (`robot/*/**`)."""
    return f"{KEY_ROOT}/{robot_id or '*'}/**"


def split_key(key: str) -> tuple[str, str] | None:
    """`robot/<id>/<topic>` → (id, topic); None for any other key."""
    parts = key.split("/")
    if len(parts) != 3 or parts[0] != KEY_ROOT:
        return None
    return parts[1], parts[2]
