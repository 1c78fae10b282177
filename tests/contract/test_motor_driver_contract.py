"""One contract for every `MotorDriver`, run over every rig (see rigs.py).

What the runtime relies on, checked against each simulator's ground truth: commanded speeds are
reached, encoders integrate, `stop()` works in every state, the drive's own watchdog / serial
timeout stops the wheels when commands cease (the host killed with SIGKILL included), faults
surface as the right exception, `close()` is idempotent and leaving the context manager stops.
"""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from rigs import WATCHDOG_S, ODriveSlcanRig, ODriveVirtualRig, ProcessRig, Rig, RoboClawRig, SimRig

from firmware_interface.types import DriverError, DriverFault, DriverTimeout, MotorDriver

RIGS = [
    pytest.param(SimRig, id="sim"),
    pytest.param(ODriveVirtualRig, id="odrive-virtual"),
    pytest.param(ODriveSlcanRig, id="odrive-slcan-pty", marks=pytest.mark.hil),
    pytest.param(RoboClawRig, id="roboclaw-pty", marks=pytest.mark.hil),
]
# Fault times count from the firmware's power-on; a firmware process on two shared cores can take
# over a second to get ready, so faults come late enough to start after enable().
FAULT_AT_S = 2.5
PROCESS_RIGS = [p for p in RIGS if p.id in ("odrive-slcan-pty", "roboclaw-pty")]
WIRE_RIGS = [p for p in RIGS if p.id != "sim"]


@pytest.fixture(params=RIGS)
def rig(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Rig]:
    cls = request.param
    r: Rig = cls(tmp_path) if issubclass(cls, ProcessRig) else cls()
    yield r
    r.close()


def make_rig(cls: type[Rig], tmp_path: Path) -> Rig:
    return cls(tmp_path) if issubclass(cls, ProcessRig) else cls()  # type: ignore[call-arg]


def stream(rig: Rig, driver: MotorDriver, left: float, right: float, seconds: float,
           period: float = 0.02) -> None:
    for _ in range(round(seconds / period)):
        driver.command_wheel_speeds(left, right)
        rig.sleep(period)


def drive_until_error(rig: Rig, driver: MotorDriver, seconds: float, period: float = 0.02) -> None:
    """Command and read as a control loop does, for up to `seconds`; whatever it raises escapes."""
    for _ in range(round(seconds / period)):
        driver.command_wheel_speeds(1.0, 1.0)
        driver.read_wheel_states()
        rig.sleep(period)


def wheel_speeds(rig: Rig) -> list[float]:
    speeds: list[float] = rig.truth()["wheel_speeds_rad_s"]
    return speeds


def test_commanded_speeds_are_reached(rig: Rig) -> None:
    rig.start()
    with rig.driver() as driver:
        driver.enable()
        stream(rig, driver, 4.0, -2.0, 1.0)
        states = driver.read_wheel_states()
        truth = wheel_speeds(rig)
    assert states.ok
    assert states.velocities_rad_s == pytest.approx((4.0, -2.0), abs=0.1)
    assert truth == pytest.approx([4.0, -2.0], abs=0.1)


def test_encoders_integrate(rig: Rig) -> None:
    rig.start()
    with rig.driver() as driver:
        driver.enable()
        stream(rig, driver, 3.0, -3.0, 0.6)  # reach the speed first
        first = driver.read_wheel_states()
        stream(rig, driver, 3.0, -3.0, 1.0)
        second = driver.read_wheel_states()
    dt = second.stamp_s - first.stamp_s
    assert dt > 0.8
    moved = [b - a for a, b in zip(first.positions_rad, second.positions_rad, strict=True)]
    # 15 %: a firmware process starved of CPU for ~0.1 s (2 shared cores) delivers stale samples
    assert moved == pytest.approx([3.0 * dt, -3.0 * dt], rel=0.15, abs=0.05)


def test_stop_works_in_every_state(rig: Rig) -> None:
    rig.start()
    driver = rig.driver()
    driver.stop()  # unopened
    driver.open()
    driver.stop()  # opened, not enabled
    driver.enable()
    stream(rig, driver, 5.0, 5.0, 0.5)
    assert min(wheel_speeds(rig)) > 3.0
    driver.stop()  # enabled and moving
    rig.sleep(0.4)
    assert wheel_speeds(rig) == pytest.approx([0.0, 0.0], abs=0.05)
    rig.sleep(WATCHDOG_S + 0.3)  # faulted, for drives that trip on silence
    driver.stop()
    driver.close()
    driver.stop()  # closed
    driver.close()  # idempotent
    with pytest.raises(DriverError):
        driver.read_wheel_states()


def test_drive_watchdog_stops_the_wheels_when_commands_cease(rig: Rig) -> None:
    rig.start()
    with rig.driver() as driver:
        driver.enable()
        stream(rig, driver, 5.0, 5.0, 0.6)
        assert min(wheel_speeds(rig)) > 4.0
        rig.sleep(WATCHDOG_S + 0.5)  # nobody calls stop(): only the drive can stop the wheels
        truth = rig.truth()
    assert truth["wheel_targets_rad_s"] == [0.0, 0.0]
    assert truth["wheel_speeds_rad_s"] == pytest.approx([0.0, 0.0], abs=0.05)


@pytest.mark.parametrize("rig_cls", PROCESS_RIGS)
def test_drive_stops_the_wheels_when_the_host_is_killed(rig_cls: type[ProcessRig], tmp_path: Path) -> None:
    rig = rig_cls(tmp_path)
    rig.start()
    host = subprocess.Popen(rig.host_command(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert host.stdout is not None
        line = host.stdout.readline()
        assert line.strip() == "streaming", host.stderr.read() if host.stderr else ""
        rig.sleep(0.8)
        assert min(wheel_speeds(rig)) > 4.0
        host.send_signal(signal.SIGKILL)
        host.wait(timeout=5.0)
        rig.sleep(WATCHDOG_S + 0.5)
        truth = rig.truth()
        assert truth["wheel_targets_rad_s"] == [0.0, 0.0]
        assert truth["wheel_speeds_rad_s"] == pytest.approx([0.0, 0.0], abs=0.05)
        # and a new host can take over the same link afterwards
        with rig.driver() as driver:
            driver.enable()
            stream(rig, driver, 2.0, 2.0, 0.6)
            assert wheel_speeds(rig) == pytest.approx([2.0, 2.0], abs=0.1)
    finally:
        if host.poll() is None:
            host.kill()
            host.wait(timeout=5.0)
        for pipe in (host.stdout, host.stderr):
            if pipe is not None:
                pipe.close()
        rig.close()


def test_under_voltage_surfaces_as_driver_fault(rig: Rig) -> None:
    rig.start(faults=f"undervoltage_at_s={FAULT_AT_S}")
    with rig.driver() as driver:
        driver.enable()
        with pytest.raises(DriverFault) as info:
            drive_until_error(rig, driver, FAULT_AT_S + 3.0)
        assert rig.undervoltage_fault in info.value.faults
        driver.stop()
        rig.sleep(0.4)
        assert rig.truth()["wheel_targets_rad_s"] == [0.0, 0.0]


@pytest.mark.parametrize("rig_cls", WIRE_RIGS)
def test_silent_link_surfaces_as_driver_timeout(rig_cls: type[Rig], tmp_path: Path) -> None:
    rig = make_rig(rig_cls, tmp_path)
    rig.start(faults=f"silent_after_s={FAULT_AT_S}")
    try:
        with rig.driver() as driver:
            driver.enable()
            with pytest.raises(DriverTimeout):
                drive_until_error(rig, driver, FAULT_AT_S + 3.0)
            rig.sleep(WATCHDOG_S + 0.5)
            assert rig.truth()["wheel_speeds_rad_s"] == pytest.approx([0.0, 0.0], abs=0.05)
    finally:
        rig.close()


def test_context_manager_stops_and_close_is_idempotent(rig: Rig) -> None:
    rig.start()
    driver = rig.driver()
    with driver:
        driver.enable()
        stream(rig, driver, 3.0, 3.0, 0.4)
    rig.sleep(0.05)
    assert rig.truth()["wheel_targets_rad_s"] == [0.0, 0.0]
    driver.close()
    driver.close()
    with pytest.raises(DriverError):
        driver.command_wheel_speeds(1.0, 1.0)
    with pytest.raises(ValueError):
        rig.driver().command_wheel_speeds(float("nan"), 0.0)
