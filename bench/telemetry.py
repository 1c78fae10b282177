"""Telemetry cost on the control loop and delivery over zenoh (printed, not asserted).

    .venv/bin/python bench/telemetry.py            # 20,000 calls per case
    .venv/bin/python bench/telemetry.py --quick    # 2,000 calls per case (a smoke run)
    .venv/bin/python bench/telemetry.py --json     # one JSON object on stdout

What the loop pays per `publish()` call (µs, p50/p99 of single calls timed with perf_counter_ns):
- `ZenohSink` with its thread keeping up and a subscriber attached (the normal case);
- `ZenohSink` with its thread stalled and the queue full (drop-oldest path: what the loop pays
  when the network is stuck);
- peers side by side: `queue.Queue.put_nowait` (the stdlib bounded queue, drop-newest on Full),
  and a zenoh `Publisher.put` of the JSON done inline in the loop (what a sink without a thread
  would cost, encoding included), and `MemorySink`.
Per tick: building and publishing the eight records a 100 Hz loop sends each tick.
Delivery: end-to-end latency publisher → subscriber through loopback TCP (same process, both
sessions real), and the rate the thread sustains flat out.
Loop wake lateness at 100 Hz (ms after each absolute deadline) with no sink thread, with the
sink at 8 records per tick, and with a 1,000-record burst every second: the publisher thread
encodes JSON holding the GIL, so a backlog can delay the loop's wake-up by up to the
interpreter's switch interval (5 ms by default). Run it on a quiet machine: other load on the
cores shows up in every row alike.
"""

from __future__ import annotations

import argparse
import json
import queue
import socket
import statistics
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import zenoh

from robot_stack.telemetry.records import (
    ActionRecord,
    CmdRecord,
    DriverRecord,
    LoopRecord,
    ObjectivesRecord,
    PoseRecord,
    Record,
    WheelsRecord,
)
from robot_stack.telemetry.sink import MemorySink
from robot_stack.telemetry.zenoh_config import make_zenoh_config
from robot_stack.telemetry.zenoh_sink import ZenohSink


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def pose(t: float) -> PoseRecord:
    return PoseRecord(t_s=t, x_m=1.0, y_m=2.0, yaw_rad=0.5, covariance=[1e-3, 0, 0, 0, 1e-3, 0, 0, 0, 1e-2],
                      cell=[4, 8])


def tick_records(t: float, tick: int) -> list[tuple[str, Record]]:
    return [
        ("pose", pose(t)),
        ("wheels", WheelsRecord(t_s=t, positions_rad=[1.0, 1.1], velocities_rad_s=[4.0, 4.1], stamp_s=t,
                                faults=[])),
        ("cmd", CmdRecord(t_s=t, left_rad_s=4.0, right_rad_s=4.1, requested_left_rad_s=4.0,
                          requested_right_rad_s=4.1, limited=False)),
        ("loop", LoopRecord(t_s=t, tick=tick, period_s=0.01, compute_s=3e-4, overruns=0, deadline_misses=0,
                            jitter_s=1e-4, telemetry_dropped=0)),
        ("action", ActionRecord(t_s=t, index=1, name="forward", q_values=[0.1, 0.9, 0.3])),
        ("driver", DriverRecord(t_s=t, state="enabled", faults=[])),
        ("objectives", ObjectivesRecord(t_s=t, distance_m=1.0, energy=2.0, time_s=3.0)),
        ("pose", pose(t)),  # stands in for ground_truth in sim runs: same size
    ]


def time_calls(call: Callable[[int], None], n: int) -> list[float]:
    """Microseconds of each of n calls."""
    out = []
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        call(i)
        out.append((clock() - t0) / 1000.0)
    return out


def stats(samples: list[float]) -> dict[str, float]:
    ordered = sorted(samples)
    return {"p50_us": statistics.median(ordered), "p99_us": ordered[int(0.99 * (len(ordered) - 1))]}


class Counter:
    def __init__(self) -> None:
        self.n = 0
        self.latencies_us: list[float] = []
        self.lock = threading.Lock()

    def on_sample(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        t_s = json.loads(sample.payload.to_bytes())["t_s"]
        with self.lock:
            self.n += 1
            if t_s > 0:
                self.latencies_us.append((now - t_s) * 1e6)


_gate_entered = threading.Event()
_gate_release = threading.Event()


@dataclass(frozen=True, slots=True)
class GateRecord(Record):
    """Blocks the publisher thread in encoding, to measure publish() against a stalled thread."""

    TOPIC: ClassVar[str] = "gate"

    def to_json(self) -> str:
        _gate_entered.set()
        _gate_release.wait(30.0)
        return Record.to_json(self)


def bench(n: int) -> dict[str, Any]:
    results: dict[str, Any] = {"calls_per_case": n}
    endpoint = free_endpoint()
    sink = ZenohSink("bench", listen=[endpoint], queue_size=1024)
    sub_session = zenoh.open(make_zenoh_config("client", connect=[endpoint]))
    counter = Counter()
    subscriber = sub_session.declare_subscriber("robot/bench/**", counter.on_sample)
    try:
        time.sleep(0.5)  # let the subscription reach the publisher before measuring delivery
        record = pose(0.0)
        # 1. normal case, paced like a loop (bursts of 8, then let the thread drain)
        samples: list[float] = []
        for _ in range(n // 8):
            samples += time_calls(lambda _i: sink.publish("pose", record), 8)
            time.sleep(0.0002)
        results["zenoh_sink_publish"] = stats(samples)
        # 2. per tick: build 8 records + publish them (what the loop really pays)
        tick_samples = []
        for tick in range(n // 8):
            t0 = time.perf_counter_ns()
            for topic, rec in tick_records(time.monotonic(), tick):
                sink.publish(topic, rec)
            tick_samples.append((time.perf_counter_ns() - t0) / 1000.0)
            time.sleep(0.0005)
        results["tick_build_and_publish_8_records"] = stats(tick_samples)
        time.sleep(0.3)
        with counter.lock:
            latencies = list(counter.latencies_us)
            counter.latencies_us.clear()
        results["delivery_latency"] = stats(latencies) if latencies else None
        results["delivered_vs_published"] = [counter.n, sink.stats.published]
        # 3. stalled thread, full queue: drop-oldest path
        _gate_entered.clear()
        _gate_release.clear()
        sink.publish("gate", GateRecord(t_s=-1.0))
        _gate_entered.wait(5.0)
        for _ in range(1100):
            sink.publish("pose", record)
        dropped_before = sink.stats.dropped
        results["zenoh_sink_publish_stalled_full_queue"] = stats(
            time_calls(lambda _i: sink.publish("pose", record), n))
        results["stalled_drops_counted"] = sink.stats.dropped - dropped_before
        _gate_release.set()
        # 4. throughput: flat out for 1 s, how many reach the subscriber
        time.sleep(0.3)
        with counter.lock:
            counter.n = 0
        published_before = sink.stats.published
        t_end = time.monotonic() + 1.0
        sent = 0
        while time.monotonic() < t_end:
            sink.publish("pose", record)
            sent += 1
            if sent % 256 == 0:
                time.sleep(0.0001)
        time.sleep(0.5)
        results["flat_out_1s"] = {"offered": sent, "sent_by_thread": sink.stats.published - published_before,
                                  "received": counter.n}
        # peers
        bounded: queue.Queue[tuple[str, Record]] = queue.Queue(maxsize=1024)

        def stdlib_put(_i: int) -> None:
            try:
                bounded.put_nowait(("pose", record))
            except queue.Full:
                bounded.get_nowait()
                bounded.put_nowait(("pose", record))

        results["peer_queue_Queue_put_nowait"] = stats(time_calls(stdlib_put, n))
        inline = sink.session.declare_publisher("robot/bench/inline",
                                                congestion_control=zenoh.CongestionControl.DROP)
        results["peer_inline_zenoh_put_with_json"] = stats(
            time_calls(lambda _i: inline.put(record.to_json()), n))
        inline.undeclare()
        memory = MemorySink(maxlen=1024)
        results["memory_sink_publish"] = stats(time_calls(lambda _i: memory.publish("pose", record), n))
    finally:
        _gate_release.set()
        subscriber.undeclare()
        sub_session.close()
        sink.close()
    return results


def loop_lateness(sink: Any, burst_every: int, burst: int, ticks: int) -> dict[str, float]:
    """Wake lateness (ms) of a 100 Hz absolute-deadline loop that publishes 8 records a tick."""
    record = pose(0.0)
    late: list[float] = []
    period = 0.01
    deadline = time.monotonic() + period
    for tick in range(ticks):
        while (left := deadline - time.monotonic()) > 0:
            time.sleep(left)
        late.append((time.monotonic() - deadline) * 1e3)
        for _ in range(burst if burst_every and tick % burst_every == 0 else 8):
            sink.publish("pose", record)
        deadline += period
    late.sort()
    p99 = late[int(0.99 * (len(late) - 1))]
    return {"p50_ms": statistics.median(late), "p99_ms": p99, "max_ms": late[-1]}


def bench_lateness(ticks: int) -> dict[str, Any]:
    from robot_stack.telemetry.sink import NullSink

    out: dict[str, Any] = {"switch_interval_s": sys.getswitchinterval()}
    out["no_sink_thread"] = loop_lateness(NullSink(), 0, 8, ticks)
    for name, every, burst in (("zenoh_sink_8_per_tick", 0, 8), ("zenoh_sink_1000_burst_per_s", 100, 1000)):
        sink = ZenohSink("bench", listen=[free_endpoint()], queue_size=4096)
        try:
            out[name] = loop_lateness(sink, every, burst, ticks)
        finally:
            sink.close()
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results = bench(2_000 if args.quick else 20_000)
    results["loop_wake_lateness"] = bench_lateness(100 if args.quick else 500)
    if args.json:
        print(json.dumps(results))
        return 0
    print(f"telemetry publish cost ({results['calls_per_case']} calls per case; µs)")
    rows = [
        ("ZenohSink.publish, thread keeping up", "zenoh_sink_publish"),
        ("ZenohSink.publish, thread stalled, queue full", "zenoh_sink_publish_stalled_full_queue"),
        ("peer: queue.Queue.put_nowait (drop on Full)", "peer_queue_Queue_put_nowait"),
        ("peer: inline zenoh put + JSON encode", "peer_inline_zenoh_put_with_json"),
        ("MemorySink.publish", "memory_sink_publish"),
        ("per tick: build + publish 8 records", "tick_build_and_publish_8_records"),
        ("delivery latency publish → subscriber", "delivery_latency"),
    ]
    base = results["zenoh_sink_publish"]["p50_us"]
    for label, key in rows:
        row = results[key]
        if row is None:
            print(f"  {label:48s} (nothing received)")
            continue
        ratio = f"  ×{row['p50_us'] / base:.1f} vs ZenohSink" if key.startswith("peer") else ""
        print(f"  {label:48s} p50 {row['p50_us']:8.2f}  p99 {row['p99_us']:8.2f}{ratio}")
    print(f"  drops counted while stalled: {results['stalled_drops_counted']} of {results['calls_per_case']}")
    flat = results["flat_out_1s"]
    print(f"  flat out for 1 s: offered {flat['offered']}, sent by thread {flat['sent_by_thread']}, "
          f"received {flat['received']}")
    delivered, published = results["delivered_vs_published"]
    print(f"  paced phase: delivered {delivered} of {published} published")
    lateness = results["loop_wake_lateness"]
    print(f"100 Hz loop wake lateness (ms; switch interval {lateness['switch_interval_s'] * 1e3:.1f} ms)")
    for name in ("no_sink_thread", "zenoh_sink_8_per_tick", "zenoh_sink_1000_burst_per_s"):
        row = lateness[name]
        print(f"  {name:48s} p50 {row['p50_ms']:8.3f}  p99 {row['p99_ms']:8.3f}  max {row['max_ms']:7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
