"""Building python-can buses from explicit configuration."""

from __future__ import annotations

import time
import uuid

import can
import pytest

from firmware_interface.can_bus import CanBusConfig, open_bus
from firmware_interface.types import DriverError
from sim_bridge.slcan_adapter import SlcanAdapter


def test_virtual_bus_with_filters() -> None:
    channel = f"cfg-{uuid.uuid4().hex[:8]}"
    filters = ({"can_id": 1 << 5, "can_mask": 0x7E0, "extended": False},)
    bus = open_bus(CanBusConfig("virtual", channel, can_filters=filters))
    peer = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    try:
        peer.send(can.Message(arbitration_id=0x009, data=b"", is_extended_id=False))  # node 0: filtered
        peer.send(can.Message(arbitration_id=0x029, data=b"", is_extended_id=False))  # node 1
        got = bus.recv(timeout=0.5)
        assert got is not None
        assert got.arbitration_id == 0x029
        assert bus.recv(timeout=0.05) is None
    finally:
        bus.shutdown()
        peer.shutdown()


def test_slcan_opens_without_the_two_second_sleep_and_sets_the_bitrate() -> None:
    adapter_bus = can.Bus(interface="virtual", channel=f"cfg-{uuid.uuid4().hex[:8]}", ignore_config=True)
    with SlcanAdapter(adapter_bus, "pty") as adapter:
        start = time.monotonic()
        bus = open_bus(CanBusConfig("slcan", adapter.url, bitrate=250_000))
        elapsed = time.monotonic() - start
        time.sleep(0.05)
        bus.shutdown()
        assert elapsed < 0.5  # python-can's default sleep_after_open is 2 s
        assert adapter.bitrate == 250_000
    adapter_bus.shutdown()


def test_unopenable_buses_raise_driver_error() -> None:
    with pytest.raises(DriverError, match="no-such-interface"):
        open_bus(CanBusConfig("no-such-interface", "x"))
    with pytest.raises(DriverError, match="slcan:/nonexistent/tty"):
        open_bus(CanBusConfig("slcan", "/nonexistent/tty"))
