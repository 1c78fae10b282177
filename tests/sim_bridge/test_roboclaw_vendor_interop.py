"""The vendor's own Python library (`basicmicro`) against our simulated RoboClaw over a real pty."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from typing import Any

import pytest

from firmware_interface.roboclaw import DEFAULT_TRANSMISSIONS
from sim_bridge.process import SimFirmware, SimFirmwareConfig

basicmicro = pytest.importorskip("basicmicro")
A = 0x80


@pytest.fixture
def sim() -> Iterator[SimFirmware]:
    with SimFirmware(SimFirmwareConfig(protocol="roboclaw-serial", link="pty")) as firmware:
        yield firmware


@pytest.fixture
def vendor(sim: SimFirmware) -> Iterator[Any]:
    logging.getLogger("basicmicro").setLevel(logging.ERROR)
    controller = basicmicro.Basicmicro(sim.url, 115200, timeout=0.05, retries=3)
    assert controller.Open()
    try:
        yield controller
    finally:
        controller.close()


def test_vendor_reads_version_battery_and_status(vendor: Any) -> None:
    ok, version = vendor.ReadVersion(A)
    assert ok
    assert version.startswith("USB Roboclaw")
    assert vendor.ReadMainBatteryVoltage(A) == (True, 240)  # 24.0 V in 0.1 V units
    assert vendor.ReadError(A) == (True, 0)


def test_vendor_reads_back_the_encoder_counts_it_set(vendor: Any) -> None:
    assert vendor.SetEncM1(A, 123456)
    assert vendor.SetEncM2(A, 4000)
    assert vendor.GetEncoders(A) == (True, 123456, 4000)
    ok, count, _status = vendor.ReadEncM1(A)
    assert (ok, count) == (True, 123456)
    assert vendor.ResetEncoders(A)
    assert vendor.GetEncoders(A) == (True, 0, 0)


def test_vendor_speeds_reach_what_it_set_and_encoders_integrate(vendor: Any, sim: SimFirmware) -> None:
    m1 = 30_000  # counts/s on M1; M2 backwards (mirrored, so the robot drives straight)
    assert vendor.SetTimeout(A, 1.0)
    assert vendor.GetTimeout(A) == (True, 1.0)
    assert vendor.SpeedAccelM1M2(A, 300_000, m1, -m1)
    time.sleep(0.6)
    ok, s1, s2 = vendor.GetSpeeds(A)
    assert ok
    assert s1 == pytest.approx(m1, abs=50)
    # the vendor reads the 32-bit word unsigned: a negative speed comes back as its two's complement
    assert s2 - 2**32 == pytest.approx(-m1, abs=50)
    ok, e1, e2 = vendor.GetEncoders(A)
    assert ok
    assert e1 > 10_000
    assert e2 - 2**32 < -10_000
    # the counts are the plant's wheel angles through the transmission
    left_rad = sim.plant.wheel_positions_rad()[0]
    assert DEFAULT_TRANSMISSIONS[0].wheel_rad_to_counts(left_rad) == pytest.approx(e1, rel=0.05)
    assert sim.plant.pose[0] > 0.05
    ok, _speed, direction = vendor.ReadSpeedM2(A)
    assert (ok, direction) == (True, 1)
    assert vendor.SpeedM1M2(A, 0, 0)
