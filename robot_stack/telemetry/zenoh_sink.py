"""`ZenohSink`: the runtime's telemetry over zenoh, decoupled from the loop by a bounded queue.

The loop thread only appends to a `DropOldestQueue` (a lock held for an O(1) deque operation).
A publisher thread, `rs-telemetry`, drains the queue, encodes each record to JSON and puts it on
a publisher declared once per key `robot/<id>/<topic>` with congestion control DROP, so zenoh
itself never blocks either. If the thread falls behind (a stalled link, a burst), the queue
evicts its oldest records and counts them in `stats.dropped`.

Latched topics (by default `mission`) are re-put every `latch_period_s`, so a monitor that
connects after the robot armed still learns the map and the plan.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from robot_stack.errors import UserInputError
from robot_stack.telemetry.keys import check_robot_id, topic_key
from robot_stack.telemetry.records import RECORD_TYPES, MissionRecord, Record
from robot_stack.telemetry.sink import DropOldestQueue, SinkStats
from robot_stack.telemetry.zenoh_config import DEFAULT_ENDPOINT, make_zenoh_config

if TYPE_CHECKING:
    import zenoh

    from robot_stack.telemetry.identity import Identity

log = logging.getLogger(__name__)

THREAD_NAME = "rs-telemetry"
BATCH = 24  # records encoded and sent between two GIL yields
YIELD_S = 0.0002


class TelemetryOpenError(UserInputError):
    """The zenoh session could not be opened (port in use, nothing to connect to)."""


class ZenohSink:
    """Publishes records on `robot/<robot_id>/<topic>` through its own zenoh session.

    Opening (in the constructor) blocks for a few milliseconds (with connect endpoints, until the
    session joined a router or peer, at most `connect_timeout_s`) and raises `TelemetryOpenError`
    (port already in use), `TelemetryConfigError` (bad mode/endpoint; non-loopback without
    `allow_non_loopback` or an identity), another `UserInputError` (the far end refused the
    identity's TLS or credentials) or `Unreachable` (nothing answers at `connect`); see
    `telemetry.session`. identity: mutual TLS + user/password (`identity.load_identity`). After
    that, `publish` never blocks and never raises; `close` joins the thread within
    `close_timeout_s` and closes the session.

    queue_size: records buffered between the loop and the thread (drop-oldest beyond it);
    at 100 Hz with ~8 topics per tick, 1024 is about 1.3 s of telemetry.
    """

    def __init__(
        self,
        robot_id: str,
        *,
        mode: str = "peer",
        listen: Sequence[str] = (DEFAULT_ENDPOINT,),
        connect: Sequence[str] = (),
        allow_non_loopback: bool = False,
        identity: Identity | None = None,
        source: str = "telemetry",
        connect_timeout_s: float = 3.0,
        queue_size: int = 1024,
        latched_topics: Sequence[str] = (MissionRecord.TOPIC,),
        latch_period_s: float = 1.0,
        close_timeout_s: float = 2.0,
    ) -> None:
        from robot_stack.telemetry.session import SessionOpenError, open_session

        self.robot_id = check_robot_id(robot_id)
        config = make_zenoh_config(mode, listen, connect, allow_non_loopback=allow_non_loopback,
                                   identity=identity, source=source, opt_out="insecure_lan = true")
        self._queue = DropOldestQueue(queue_size)  # validates before anything is opened
        try:
            self._session: zenoh.Session = open_session(
                config, connect=connect, what=source, timeout_s=connect_timeout_s,
                security=identity.source if identity is not None else None)
        except SessionOpenError as exc:
            where = ", ".join(f"listen {e}" for e in listen)
            raise TelemetryOpenError(
                f"{source}: cannot open a zenoh {mode} session ({where}): {exc.reason} "
                "(is another robot-stack run/demo using that port?)"
            ) from None
        self._latched_topics = frozenset(latched_topics)
        self._latched: dict[str, Record] = {}
        self._latch_period_s = latch_period_s
        self._close_timeout_s = close_timeout_s
        self._publishers: dict[str, zenoh.Publisher] = {}
        try:
            for topic in RECORD_TYPES:
                self._publishers[topic] = self._declare(topic)
        except BaseException:
            self._session.close()  # type: ignore[no-untyped-call]
            raise
        self._published = 0
        self._errors = 0
        self._dropped_after_close = 0
        self._closing = False
        self._closed = False
        # Daemon so that a zenoh call stuck forever can never keep a stopping robot process
        # alive; close() still joins it, and the name lets the test leak check see it.
        self._thread = threading.Thread(target=self._run, name=THREAD_NAME, daemon=True)
        self._thread.start()

    @property
    def session(self) -> zenoh.Session:
        """The underlying session, to declare other entities (e.g. an input subscriber) on it."""
        return self._session

    def publish(self, topic: str, record: Record) -> None:
        """Queue the record; O(1), never blocks, never raises (see the class docstring)."""
        if self._closing:
            self._dropped_after_close += 1
            return
        self._queue.put(topic, record)

    @property
    def stats(self) -> SinkStats:
        return SinkStats(
            published=self._published,
            dropped=self._queue.dropped + self._dropped_after_close,
            errors=self._errors,
        )

    def close(self) -> None:
        """Send what is queued (within `close_timeout_s`), stop the thread, close the session."""
        if self._closed:
            return
        self._closed = True
        self._closing = True
        self._queue.wake()
        self._thread.join(self._close_timeout_s)
        if self._thread.is_alive():
            log.warning("telemetry thread did not stop within %.1f s; closing the session anyway",
                        self._close_timeout_s)
        for publisher in self._publishers.values():
            try:
                publisher.undeclare()  # type: ignore[no-untyped-call]
            except Exception:  # already gone with a broken session; closing must still finish
                log.debug("undeclare failed", exc_info=True)
        self._publishers.clear()
        self._session.close()  # type: ignore[no-untyped-call]

    def __enter__(self) -> ZenohSink:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # ---- the publisher thread --------------------------------------------------------------

    def _declare(self, topic: str) -> zenoh.Publisher:
        import zenoh

        return self._session.declare_publisher(
            topic_key(self.robot_id, topic),
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.DROP,
        )

    def _run(self) -> None:
        next_latch = time.monotonic() + self._latch_period_s
        while True:
            self._queue.wait(self._latch_period_s)
            stopping = self._closing
            for i, (topic, record) in enumerate(self._queue.take_all(), start=1):
                self._send(topic, record)
                if topic in self._latched_topics:
                    self._latched[topic] = record
                if i % BATCH == 0 and not stopping:
                    # Encoding holds the GIL. Working through a backlog, step aside between
                    # batches so the control loop never waits for the GIL longer than one
                    # batch takes (~0.3 ms), instead of up to the 5 ms switch interval.
                    time.sleep(YIELD_S)
            now = time.monotonic()
            if now >= next_latch:
                next_latch = now + self._latch_period_s
                for topic, record in self._latched.items():
                    self._send(topic, record)
            if stopping:
                return

    def _send(self, topic: str, record: Record) -> None:
        try:
            publisher = self._publishers.get(topic)
            if publisher is None:
                publisher = self._publishers[topic] = self._declare(topic)
            publisher.put(record.to_json())
        except Exception:
            # Bad record or broken session: count it and keep serving the other topics.
            self._errors += 1
            if self._errors == 1:
                log.warning("telemetry: could not send on %r", topic, exc_info=True)
            return
        self._published += 1
