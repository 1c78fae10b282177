"""Telemetry recordings: JSON lines written by `robot-stack monitor --record`, read by replay.

Line 1 is a header `{"format": "robot-stack-telemetry", "version": 1, "started_unix_s": ...,
"source": ..., "key": ...}`; every other line is one received message:
`{"key": "robot/r1/pose", "rx_s": <receive time, Unix seconds>, "payload": {...}}` (or
`"payload_text"` for a payload that was not JSON). The writer flushes a few times a second, so
a Ctrl-C or a crash loses at most the last fraction of a second; a reader skips a truncated
last line (with a warning) instead of rejecting the whole file.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from robot_stack.errors import UserInputError

FORMAT = "robot-stack-telemetry"
FORMAT_VERSION = 1


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One recorded message: `payload` is the decoded JSON, or None when only `text` was kept;
    `line` is its 1-based line number in the file (for error messages)."""

    key: str
    rx_s: float
    payload: Any
    text: str | None = None
    line: int = 0


class RecordingWriter:
    """Appends messages to a JSON-lines file; `flush_period_s` bounds what a crash can lose.

    Opening raises `UserInputError` when the file cannot be created, or already exists and
    `overwrite` is False (an earlier recording is never clobbered by accident); a failed write
    (disk full) raises `UserInputError` too. Not thread-safe: the monitor writes from its main
    thread only.
    """

    def __init__(
        self, path: Path, *, source: str, key: str, flush_period_s: float = 0.25, overwrite: bool = False
    ) -> None:
        self.path = path
        try:
            self._file: TextIO = path.open("w" if overwrite else "x", encoding="utf-8")
        except FileExistsError:
            raise UserInputError(
                f"{path}: already exists; record to a new file (or pass --overwrite)"
            ) from None
        except OSError as exc:
            raise UserInputError(f"{path}: cannot write the recording ({exc.strerror})") from None
        self._flush_period_s = flush_period_s
        self._last_flush = time.monotonic()
        self.lines = 0
        header = {"format": FORMAT, "version": FORMAT_VERSION, "started_unix_s": time.time(),
                  "source": source, "key": key}
        try:
            self._file.write(json.dumps(header) + "\n")
            self._file.flush()
        except OSError as exc:
            _close_quietly(self._file)
            raise UserInputError(f"{path}: writing the recording failed ({exc.strerror})") from None

    def write(self, key: str, rx_s: float, payload: bytes) -> None:
        """Record one message as received (kept verbatim when it is one-line JSON)."""
        text = payload.decode("utf-8", errors="replace")
        try:
            parsed = json.loads(text)
        except ValueError:
            line = json.dumps({"key": key, "rx_s": rx_s, "payload_text": text})
        else:
            if "\n" in text or "\r" in text:
                text = json.dumps(parsed)
            line = f'{{"key":{json.dumps(key)},"rx_s":{rx_s!r},"payload":{text}}}'
        try:
            self._file.write(line + "\n")
        except OSError as exc:
            raise UserInputError(f"{self.path}: writing the recording failed ({exc.strerror})") from None
        self.lines += 1
        self.maybe_flush()

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self._flush_period_s:
            try:
                self._file.flush()
            except OSError as exc:
                raise UserInputError(f"{self.path}: writing the recording failed ({exc.strerror})") from None
            self._last_flush = now

    def close(self) -> None:
        """Flush and close; idempotent; a failing flush (disk full) still closes the file."""
        if not self._file.closed:
            _close_quietly(self._file)


def _close_quietly(file: TextIO) -> None:
    # close() flushes first; a failed flush (disk full) was already reported by write(), and
    # the descriptor is closed even when that flush raises. What reached the disk stays readable.
    with contextlib.suppress(OSError):
        file.close()


def read_recording(path: Path, warn: Callable[[str], None] | None = None) -> list[RecordedMessage]:
    """Every message of a recording, in file order.

    Raises `UserInputError("<path>: line N: ...")` for a missing file, a file that is not a
    recording, or a malformed line; a truncated LAST line is skipped and reported to `warn`.
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise UserInputError(f"{path}: cannot read the recording ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserInputError(
            f"{path}: not a telemetry recording (not UTF-8 text at byte {exc.start})"
        ) from None
    lines = text.split("\n")
    truncated_tail = not text.endswith("\n")
    messages: list[RecordedMessage] = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            if truncated_tail and number == len(lines):
                if warn is not None:
                    warn(f"{path}: line {number}: truncated last line skipped")
                break
            raise UserInputError(f"{path}: line {number}: not JSON ({exc.msg})") from None
        if number == 1 and isinstance(obj, dict) and "format" in obj:
            _check_header(path, obj)
            continue
        messages.append(_message(path, number, obj))
    if not messages and not lines[0].strip():
        raise UserInputError(f"{path}: empty file, not a telemetry recording")
    return messages


def _check_header(path: Path, header: dict[str, Any]) -> None:
    if header.get("format") != FORMAT:
        raise UserInputError(f"{path}: line 1: format {header.get('format')!r} is not {FORMAT!r}")
    if header.get("version") != FORMAT_VERSION:
        raise UserInputError(
            f"{path}: line 1: recording version {header.get('version')!r} is not supported "
            f"(this reader: {FORMAT_VERSION})"
        )


def _message(path: Path, number: int, obj: Any) -> RecordedMessage:
    where = f"{path}: line {number}"
    if not isinstance(obj, dict):
        raise UserInputError(f"{where}: expected a JSON object, got {type(obj).__name__}")
    key = obj.get("key")
    if not isinstance(key, str):
        raise UserInputError(f"{where}: not a telemetry recording line (no string 'key')")
    rx_s = obj.get("rx_s")
    if isinstance(rx_s, bool) or not isinstance(rx_s, int | float) or not math.isfinite(rx_s):
        raise UserInputError(f"{where}: 'rx_s' must be a finite number")
    if "payload" in obj:
        return RecordedMessage(key, float(rx_s), obj["payload"], line=number)
    payload_text = obj.get("payload_text")
    if not isinstance(payload_text, str):
        raise UserInputError(f"{where}: needs 'payload' or 'payload_text'")
    return RecordedMessage(key, float(rx_s), None, payload_text, line=number)
