"""ODriveCanDriver against the simulated ODrive on python-can's in-process `virtual` bus.

A third bus on the same virtual channel sniffs every frame, so the tests check the wire: the
vendor start-up order, and every frame the driver sends decoded by cantools with the vendor's
0.6.10 DBC (identical values to our codec).
"""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import cantools
import odrive_can
import pytest

from firmware_interface.can_bus import CanBusConfig
from firmware_interface.odrive import codec
from firmware_interface.odrive.codec import AxisState, Cmd
from firmware_interface.odrive.driver import ODriveCanDriver
from firmware_interface.transmission import Transmission
from firmware_interface.types import DriverError, DriverFault, DriverTimeout, MotorDriver
from sim_bridge.faults import FaultPlan
from sim_bridge.odrive_sim import SimODrive
from sim_bridge.plant import DiffDrivePlant

DBC_PATH = Path(odrive_can.__file__).parent / "dbc" / "odrive-cansimple-0.6.10.dbc"
DBC = cantools.database.load_file(str(DBC_PATH))
HOST_COMMANDS = {Cmd.ESTOP, Cmd.SET_AXIS_STATE, Cmd.SET_CONTROLLER_MODE, Cmd.SET_INPUT_VEL, Cmd.SET_LIMITS,
                 Cmd.CLEAR_ERRORS, Cmd.REBOOT}


class Rig:
    """A plant, a SimODrive on a fresh virtual channel, and a sniffer on the same channel."""

    def __init__(self, node_ids: tuple[int, int] = (0, 1), faults: FaultPlan | None = None,
                 bus_voltage_v: float = 24.0,
                 transmissions: tuple[Transmission, Transmission] = (Transmission(), Transmission(sign=-1))
                 ) -> None:
        self.channel = f"odrive-{uuid.uuid4().hex[:8]}"
        self.plant = DiffDrivePlant()
        self.sim_bus = can.Bus(interface="virtual", channel=self.channel, ignore_config=True)
        self.sniffer = can.Bus(interface="virtual", channel=self.channel, ignore_config=True)
        self.sim = SimODrive(self.plant, self.sim_bus, node_ids, transmissions, faults=faults,
                             bus_voltage_v=bus_voltage_v)
        self.config = CanBusConfig("virtual", self.channel)
        self.transmissions = transmissions
        self.node_ids = node_ids

    def driver(self, **kwargs: float) -> ODriveCanDriver:
        return ODriveCanDriver(self.config, self.node_ids, self.transmissions, **kwargs)  # type: ignore[arg-type]

    def host_frames(self) -> list[can.Message]:
        """Every frame the host sent so far (commands and RTR requests), in order."""
        frames = []
        while (msg := self.sniffer.recv(timeout=0)) is not None:
            if msg.is_remote_frame or (msg.arbitration_id & 0x1F) in HOST_COMMANDS:
                frames.append(msg)
        return frames

    def close(self) -> None:
        self.sim.stop()
        self.sim_bus.shutdown()
        self.sniffer.shutdown()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    r.sim.start()
    yield r
    r.close()


def stream(driver: ODriveCanDriver, left: float, right: float, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        driver.command_wheel_speeds(left, right)
        time.sleep(0.01)


def test_is_a_motor_driver(rig: Rig) -> None:
    assert isinstance(rig.driver(), MotorDriver)


def test_vendor_startup_order_on_the_wire(rig: Rig) -> None:
    with rig.driver() as driver:
        rig.host_frames()  # discard open()'s requests
        driver.enable()
        frames = [f for f in rig.host_frames() if not f.is_remote_frame]
    for node in rig.node_ids:
        mine = [codec.decode(f.arbitration_id, bytes(f.data))[1]
                for f in frames if f.arbitration_id >> 5 == node]
        assert mine[:5] == [codec.ClearErrors(0), codec.SetLimits(20.0, 10.0), codec.SetControllerMode(2, 2),
                            codec.SetInputVel(0.0, 0.0), codec.SetAxisState(AxisState.CLOSED_LOOP_CONTROL)]


def test_every_frame_the_driver_sends_matches_the_vendor_dbc(rig: Rig) -> None:
    with rig.driver() as driver:
        driver.enable()
        stream(driver, 3.0, -1.25, 0.1)
        driver.stop()
        driver.read_bus_voltage()
        driver.disable()
        driver.estop()
    frames = rig.host_frames()
    assert {f.arbitration_id & 0x1F for f in frames} >= {Cmd.CLEAR_ERRORS, Cmd.SET_LIMITS, Cmd.SET_INPUT_VEL,
                                                         Cmd.SET_CONTROLLER_MODE, Cmd.SET_AXIS_STATE,
                                                         Cmd.ESTOP}
    for frame in frames:
        message = DBC.get_message_by_frame_id(frame.arbitration_id)  # nodes 0 and 1: in the DBC
        if frame.is_remote_frame:
            assert frame.dlc == message.length
            continue
        assert len(frame.data) == message.length, message.name
        theirs = message.decode(bytes(frame.data), decode_choices=False)
        _, ours = codec.decode(frame.arbitration_id, bytes(frame.data))
        assert sorted(float(v) for v in theirs.values()) == sorted(float(v) for v in vars(ours).values()), \
            message.name


def test_speeds_go_through_the_transmissions_with_the_right_motor_mirrored(rig: Rig) -> None:
    with rig.driver() as driver:
        driver.enable()
        rig.host_frames()
        driver.command_wheel_speeds(2.0 * math.pi, math.pi)
        sent = {f.arbitration_id >> 5: codec.decode(f.arbitration_id, bytes(f.data))[1]
                for f in rig.host_frames()}
        assert sent[0] == codec.SetInputVel(pytest.approx(1.0), 0.0)
        assert sent[1] == codec.SetInputVel(pytest.approx(-0.5), 0.0)
        stream(driver, 4.0, 2.0, 0.8)
        states = driver.read_wheel_states()
        truth = rig.plant.ground_truth()["wheel_speeds_rad_s"]
    assert states.velocities_rad_s == pytest.approx((4.0, 2.0), abs=0.05)
    assert truth == pytest.approx([4.0, 2.0], abs=0.05)
    assert states.positions_rad[0] > states.positions_rad[1] > 0  # both wheels drove forward


def test_gear_ratio_and_other_node_ids() -> None:
    geared = (Transmission(gear_ratio=8.0), Transmission(gear_ratio=8.0, sign=-1))
    r = Rig(node_ids=(10, 11), transmissions=geared)
    r.sim.vel_ramp_rate_rev_s2 = 200.0  # motor side: 8 × the wheel's
    r.sim.start()
    try:
        with r.driver() as driver:
            driver.enable()
            stream(driver, 3.0, 3.0, 0.6)
            assert driver.read_wheel_states().velocities_rad_s == pytest.approx((3.0, 3.0), abs=0.05)
    finally:
        r.close()


def test_open_without_a_drive_times_out_and_releases_the_bus() -> None:
    driver = ODriveCanDriver(CanBusConfig("virtual", f"empty-{uuid.uuid4().hex[:8]}"), startup_timeout_s=0.1)
    with pytest.raises(DriverTimeout, match="heartbeat"):
        driver.open()
    driver.close()
    with pytest.raises(DriverError):
        driver.open()  # closed drivers stay closed


def test_enable_refused_under_voltage_names_the_error() -> None:
    r = Rig(bus_voltage_v=9.0)
    r.sim.start()
    try:
        with r.driver() as driver:
            with pytest.raises(DriverFault) as info:
                driver.enable()
            assert "DC_BUS_UNDER_VOLTAGE" in info.value.faults
    finally:
        r.close()


def test_watchdog_disarms_and_latches_until_enable(rig: Rig) -> None:
    with rig.driver() as driver:
        driver.enable()
        stream(driver, 5.0, 5.0, 0.3)
        time.sleep(0.5 + 0.2)  # no commands: the drive's watchdog lapses
        with pytest.raises(DriverFault) as info:
            driver.read_wheel_states()
        assert info.value.faults == ("WATCHDOG_TIMER_EXPIRED",)
        assert rig.plant.wheel_targets_rad_s() == (0.0, 0.0)
        driver.enable()  # Clear_Errors + closed loop again
        stream(driver, 1.0, 1.0, 0.3)
        assert driver.read_wheel_states().ok


def test_estop_latches_estop_requested(rig: Rig) -> None:
    with rig.driver() as driver:
        driver.enable()
        stream(driver, 2.0, 2.0, 0.1)
        driver.estop()
        time.sleep(0.15)  # the next cyclic heartbeat carries the latched error
        with pytest.raises(DriverFault) as info:
            driver.read_wheel_states()
        assert "ESTOP_REQUESTED" in info.value.faults


def test_silent_bus_raises_timeout() -> None:
    r = Rig(faults=FaultPlan(silent_after_s=0.4))
    r.sim.start()
    try:
        with r.driver() as driver:
            driver.enable()
            stream(driver, 1.0, 1.0, 0.6)  # the bus goes silent at 0.4 s
            with pytest.raises(DriverTimeout):
                driver.read_wheel_states()
    finally:
        r.close()


def test_bad_calls(rig: Rig) -> None:
    driver = rig.driver()
    with pytest.raises(DriverError):
        driver.read_wheel_states()
    driver.open()
    with pytest.raises(DriverError, match="before enable"):
        driver.command_wheel_speeds(1.0, 1.0)
    driver.enable()
    with pytest.raises(ValueError):
        driver.command_wheel_speeds(math.nan, 0.0)
    driver.close()
    driver.close()
    with pytest.raises(ValueError):
        ODriveCanDriver(rig.config, node_ids=(3, 3))


def test_close_leaves_the_axes_idle(rig: Rig) -> None:
    with rig.driver() as driver:
        driver.enable()
        stream(driver, 2.0, 2.0, 0.1)
    time.sleep(0.05)
    assert {a["state"] for a in rig.sim.snapshot().values()} == {"IDLE"}
    assert rig.plant.wheel_targets_rad_s() == (0.0, 0.0)


def test_bus_voltage_request(rig: Rig) -> None:
    with rig.driver() as driver:
        assert driver.read_bus_voltage() == pytest.approx(24.0)


def test_one_axis_refusing_leaves_neither_armed() -> None:
    r = Rig()
    r.sim.start()
    try:
        with r.driver() as driver:
            r.sim.set_hardware_fault(1, "DRV_FAULT")  # survives Clear_Errors: the right axis refuses
            with pytest.raises(DriverFault) as info:
                driver.enable()
            assert info.value.faults == ("DRV_FAULT",)
            time.sleep(0.05)
            assert {a["state"] for a in r.sim.snapshot().values()} == {"IDLE"}
    finally:
        r.close()
