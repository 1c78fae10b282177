"""Clocks: the fake one jumps to deadlines; the real one sleeps to absolute deadlines."""

from __future__ import annotations

import time

import pytest

from robot_stack.clock import Clock, FakeClock, MonotonicClock


def test_fake_clock_jumps_to_deadlines_and_never_goes_back() -> None:
    c = FakeClock(10.0)
    c.sleep_until(12.5)
    assert c.now() == 12.5
    c.sleep_until(11.0)  # past deadline: no change
    assert c.now() == 12.5
    c.advance(0.25)
    assert c.now() == 12.75
    with pytest.raises(ValueError):
        c.advance(-1.0)
    assert isinstance(c, Clock)


def test_monotonic_clock_sleeps_to_an_absolute_deadline() -> None:
    c = MonotonicClock()
    assert isinstance(c, Clock)
    t0 = c.now()
    deadlines = [t0 + 0.01 * k for k in range(1, 11)]
    late = []
    for d in deadlines:
        c.sleep_until(d)
        late.append(c.now() - d)
    assert min(late) >= 0.0          # never wakes early
    assert c.now() - t0 < 0.5        # absolute deadlines: lateness does not accumulate
    start = time.monotonic()
    c.sleep_until(start - 1.0)       # a past deadline returns at once
    assert time.monotonic() - start < 0.01
