"""SimMotorDriver on a fake clock: the drive's watchdog, faults, lifecycle."""

from __future__ import annotations

import pytest

from firmware_interface.types import DriverError, DriverFault, MotorDriver
from sim_bridge.faults import FaultPlan
from sim_bridge.sim_driver import SimMotorDriver


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def drive(driver: SimMotorDriver, clock: FakeClock, left: float, right: float, seconds: float,
          period: float = 0.02) -> None:
    for _ in range(round(seconds / period)):
        driver.command_wheel_speeds(left, right)
        clock.t += period


def test_is_a_motor_driver_and_reaches_speed() -> None:
    clock = FakeClock()
    with SimMotorDriver(now=clock) as driver:
        assert isinstance(driver, MotorDriver)
        driver.enable()
        drive(driver, clock, 10.0, 10.0, 60.0)  # a 60 s mission on the fake clock
        states = driver.read_wheel_states()
        assert states.velocities_rad_s == pytest.approx((10.0, 10.0), abs=1e-6)
        assert states.positions_rad[0] == pytest.approx(600.0, rel=0.01)
        assert states.stamp_s == clock.t
        assert driver.plant.pose[0] == pytest.approx(30.0, rel=0.01)


def test_watchdog_stops_the_wheels_and_latches() -> None:
    clock = FakeClock()
    with SimMotorDriver(now=clock, cmd_timeout_s=0.5) as driver:
        driver.enable()
        drive(driver, clock, 10.0, 10.0, 1.0)
        clock.t += 2.0  # commands cease
        with pytest.raises(DriverFault) as info:
            driver.read_wheel_states()
        assert info.value.faults == ("WATCHDOG_TIMER_EXPIRED",)
        assert driver.plant.wheel_velocities_rad_s() == pytest.approx((0.0, 0.0), abs=1e-3)
        with pytest.raises(DriverFault):
            driver.command_wheel_speeds(1.0, 1.0)
        driver.enable()  # re-enabling clears it
        assert driver.read_wheel_states().ok


def test_stuck_wheel_and_undervoltage_surface_as_faults() -> None:
    clock = FakeClock()
    with SimMotorDriver(now=clock, faults=FaultPlan.parse("stuck=left@1")) as driver:
        driver.enable()
        with pytest.raises(DriverFault) as info:
            drive(driver, clock, 10.0, 10.0, 3.0)
        assert info.value.faults == ("CURRENT_LIMIT_VIOLATION",)
    clock = FakeClock()
    with SimMotorDriver(now=clock, faults=FaultPlan.parse("undervoltage_at_s=1")) as driver:
        driver.enable()
        with pytest.raises(DriverFault) as info:
            drive(driver, clock, 5.0, 5.0, 3.0)
        assert info.value.faults == ("DC_BUS_UNDER_VOLTAGE",)
        with pytest.raises(DriverFault):
            driver.enable()  # the bus is still low


def test_lifecycle() -> None:
    clock = FakeClock()
    driver = SimMotorDriver(now=clock)
    driver.stop()  # before open: fine
    with pytest.raises(DriverError):
        driver.command_wheel_speeds(1.0, 1.0)
    driver.open()
    with pytest.raises(DriverError):
        driver.command_wheel_speeds(1.0, 1.0)  # not enabled
    driver.enable()
    with pytest.raises(ValueError):
        driver.command_wheel_speeds(float("inf"), 0.0)
    drive(driver, clock, 5.0, -5.0, 1.0)
    driver.stop()
    clock.t += 0.4
    assert driver.read_wheel_states().velocities_rad_s == pytest.approx((0.0, 0.0), abs=1e-2)
    driver.close()
    driver.close()
    driver.stop()
    with pytest.raises(DriverError):
        driver.read_wheel_states()


def test_timed_faults_land_at_their_time_between_calls() -> None:
    def positions(spec: str) -> list[float]:
        clock = FakeClock()
        with SimMotorDriver(now=clock, cmd_timeout_s=0.0, faults=FaultPlan.parse(spec)) as d:
            d.enable()
            d.command_wheel_speeds(10.0, 10.0)
            clock.t += 1.5  # one call covers the glitch time
            seen = [d.read_wheel_states().positions_rad[0]]
            clock.t += 1.0  # the reset at 2 s disarms the drive: the wheels spin down from then on
            seen.append(d.read_wheel_states().positions_rad[0])
            seen.append(d.plant.wheel_velocities_rad_s()[0])
            return seen

    clean, faulty = positions("none"), positions("glitch_at_s=1,reset_at_s=2")
    assert faulty[0] - clean[0] == pytest.approx(1.0)  # the encoder jumped by glitch_rad
    assert clean[2] == pytest.approx(10.0)
    assert faulty[2] < 0.5  # stopped since the reset at 2 s, not since this call at 2.5 s
    assert faulty[1] < 2.0  # counts restart at the reboot
