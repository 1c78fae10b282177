"""The `TelemetrySink` seam and the sinks that need no network.

The control loop calls `publish(topic, record)` once per topic per tick. A sink must never make
the loop wait: `publish` costs a bounded few microseconds whatever happens downstream (a stalled
network, a slow subscriber), and when its buffer is full it drops the OLDEST record and counts
the drop. Old telemetry is worth less than new telemetry, and a monitor would rather see the
latest pose than a backlog.

- `NullSink`: discards everything (telemetry disabled), still counts.
- `MemorySink`: keeps every record in order, for tests and the in-process demo summary.
- `DropOldestQueue`: the bounded, lock-protected queue that `ZenohSink` puts between the loop and
  its publisher thread.
`ZenohSink` (in `zenoh_sink.py`) is the networked one.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from robot_stack.telemetry.records import Record


@dataclass(frozen=True, slots=True)
class SinkStats:
    """Counters since the sink was created.

    published: records handed on (to zenoh, or kept/discarded by the local sinks);
    dropped: records evicted unsent because the queue was full (drop-oldest) or the sink closed;
    errors: records that could not be encoded or sent (the sink keeps going).
    """

    published: int = 0
    dropped: int = 0
    errors: int = 0


@runtime_checkable
class TelemetrySink(Protocol):
    """Where the runtime publishes telemetry. Implementations need no inheritance."""

    def publish(self, topic: str, record: Record) -> None:
        """Queue `record` for `robot/<id>/<topic>`. Never blocks and never raises for a full
        buffer or a network problem (those are counted in `stats`); a publish after `close()`
        is counted as dropped."""
        ...

    def close(self) -> None:
        """Flush what can be flushed quickly, release the session and threads. Idempotent;
        blocks for at most the sink's documented close timeout."""
        ...

    @property
    def stats(self) -> SinkStats:
        """A snapshot of the counters (cheap, thread-safe)."""
        ...


class NullSink:
    """Telemetry switched off: every record is accepted and discarded."""

    def __init__(self) -> None:
        self._published = 0
        self._closed = False

    def publish(self, topic: str, record: Record) -> None:
        self._published += 1

    def close(self) -> None:
        self._closed = True

    @property
    def stats(self) -> SinkStats:
        return SinkStats(published=self._published)


class MemorySink:
    """Keeps `(topic, record)` pairs in publish order (all of them, or the newest `maxlen`).

    Thread-safe; `publish` is a lock-protected append. Used by tests and by the demo to compute
    its summary from exactly what the loop published.
    """

    def __init__(self, maxlen: int | None = None) -> None:
        self._lock = threading.Lock()
        self._items: deque[tuple[str, Record]] = deque(maxlen=maxlen)
        self._published = 0
        self._dropped = 0
        self._closed = False

    def publish(self, topic: str, record: Record) -> None:
        with self._lock:
            if self._closed:
                self._dropped += 1
                return
            if self._items.maxlen is not None and len(self._items) == self._items.maxlen:
                self._dropped += 1
            self._items.append((topic, record))
            self._published += 1

    def close(self) -> None:
        with self._lock:
            self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def stats(self) -> SinkStats:
        with self._lock:
            return SinkStats(published=self._published, dropped=self._dropped)

    def items(self) -> list[tuple[str, Record]]:
        """Every kept `(topic, record)` pair, oldest first."""
        with self._lock:
            return list(self._items)

    def records(self, topic: str) -> list[Record]:
        """The kept records published on `topic`, oldest first."""
        with self._lock:
            return [r for t, r in self._items if t == topic]

    def last(self, topic: str) -> Record | None:
        """The newest record on `topic`, or None."""
        with self._lock:
            for t, r in reversed(self._items):
                if t == topic:
                    return r
        return None


class DropOldestQueue:
    """Bounded FIFO of `(topic, record)` between one producer that must not wait and a consumer.

    `put` never blocks on the consumer: the lock is held only for an O(1) deque operation (the
    consumer swaps the whole buffer out in O(1) too), and a full queue evicts its oldest item.
    `wait` lets the consumer sleep until something arrives.
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"queue capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self._lock = threading.Lock()
        self._items: deque[tuple[str, Record]] = deque(maxlen=capacity)
        self._ready = threading.Event()
        self.dropped = 0

    def put(self, topic: str, record: Record) -> None:
        with self._lock:
            if len(self._items) == self.capacity:
                self.dropped += 1  # deque(maxlen) evicts the oldest on append
            self._items.append((topic, record))
        self._ready.set()

    def take_all(self) -> deque[tuple[str, Record]]:
        """Remove and return everything queued, oldest first (an O(1) swap)."""
        with self._lock:
            items, self._items = self._items, deque(maxlen=self.capacity)
            self._ready.clear()
        return items

    def wait(self, timeout_s: float) -> bool:
        """Block the consumer up to `timeout_s` for an item; True if one may be there."""
        return self._ready.wait(timeout_s)

    def wake(self) -> None:
        """Wake a waiting consumer (used on close)."""
        self._ready.set()

    def __len__(self) -> int:
        return len(self._items)
