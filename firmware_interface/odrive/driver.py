"""`MotorDriver` for two ODrive axes (firmware 0.6, CANSimple) over any python-can bus.

One node per wheel: node_ids[0] drives the left wheel, node_ids[1] the right one. The right
motor is usually mounted mirrored, hence the default right transmission sign of -1.

I/O only; bytes ↔ values live in `codec.py`, units in `Transmission`. Feedback is cyclic
(heartbeat every 100 ms, encoder estimates every 10 ms by default on the drive): a python-can
`Notifier` thread caches the newest of each per node, so `read_wheel_states()` never blocks.

Safety: the drive's own watchdog (`axis.config.enable_watchdog`, `watchdog_timeout`; set on the
drive with odrivetool, CANSimple 0.6 has no message for it) is armed when the axis enters
closed loop and is fed by the streamed Set_Input_Vel. If this process dies the drive disarms
within `watchdog_timeout_s` and latches WATCHDOG_TIMER_EXPIRED until the next `enable()`.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Sequence
from types import TracebackType
from typing import Any, Self

import can

from firmware_interface.can_bus import CanBusConfig, open_bus
from firmware_interface.odrive import codec
from firmware_interface.odrive.codec import AxisState, Cmd, ControlMode, InputMode, ProcedureResult
from firmware_interface.odrive.feedback import NodeFeedback, describe_heartbeat, heartbeat_fault_names
from firmware_interface.transmission import Transmission
from firmware_interface.types import DriverError, DriverFault, DriverTimeout, ProtocolError, WheelStates


def _slcan_port(bus: can.BusABC) -> Any:
    """The pyserial port of a python-can slcan bus (standard frames are written on it
    directly, see `_send_all`), or None for any other bus."""
    from can.interfaces.slcan import slcanBus

    return getattr(bus, "serialPortOrig", None) if isinstance(bus, slcanBus) else None


class _Listener(can.Listener):
    """Runs on the Notifier thread: decode and cache, nothing else."""

    def __init__(self, driver: ODriveCanDriver) -> None:
        self._driver = driver

    def on_message_received(self, msg: can.Message) -> None:
        self._driver._on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        if isinstance(exc, can.CanError | OSError):
            self._driver._on_link_error(exc)
            # The Notifier retries recv() when the error is handled; pace it on a dead link.
            time.sleep(0.05)
        # Anything else is one garbled line from a serial adapter (python-can's slcan parser
        # raises ValueError/IndexError on it): the next frame is fine, keep listening.


class ODriveCanDriver:
    """Two ODrive axes in velocity control, streamed over CAN.

    bus_config: how to open the bus (any python-can interface, explicit arguments).
    node_ids: (left, right) CANSimple node ids.
    transmissions: (left, right) wheel ↔ motor transmissions; the mirrored motor has sign -1.
    watchdog_timeout_s: the drive's watchdog timeout as configured on the drive (odrivetool:
        `axis.config.watchdog_timeout`); CANSimple 0.6 has no message to set it, so this records
        the deployment's expectation: commands must be streamed faster than this or the drive
        disarms with WATCHDOG_TIMER_EXPIRED (then `read_wheel_states` raises DriverFault).
    heartbeat_timeout_s: heartbeats older than this → DriverTimeout (3 missed at 100 ms).
    feedback_timeout_s: encoder estimates older than this → DriverTimeout.
    vel_limit_rev_s, current_limit_a: sent with Set_Limits on enable (motor side).
    startup_timeout_s: how long open() waits for heartbeats and enable() for closed loop.
    send_timeout_s: how long one frame may wait for the adapter. Not much shorter: pyserial
        (slcan) raises a write timeout after a successful write if this process was descheduled
        for longer than this, which would turn CPU starvation into a link error.
    clock: monotonic seconds for feedback stamps and staleness (the runtime's clock); blocking
        waits (open, enable, read_bus_voltage) always use real monotonic time.
    """

    def __init__(
        self,
        bus_config: CanBusConfig,
        node_ids: tuple[int, int] = (0, 1),
        transmissions: tuple[Transmission, Transmission] = (Transmission(), Transmission(sign=-1)),
        watchdog_timeout_s: float = 0.5,
        heartbeat_timeout_s: float = 0.35,
        feedback_timeout_s: float = 0.1,
        vel_limit_rev_s: float = 20.0,
        current_limit_a: float = 10.0,
        startup_timeout_s: float = 1.0,
        send_timeout_s: float = 0.25,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if len(set(node_ids)) != 2:
            raise ValueError(f"need two distinct node ids, got {node_ids}")
        for n in node_ids:
            codec.arbitration_id(n, 0)  # validates the range
        for name, v in (("watchdog_timeout_s", watchdog_timeout_s),
                        ("heartbeat_timeout_s", heartbeat_timeout_s),
                        ("feedback_timeout_s", feedback_timeout_s), ("vel_limit_rev_s", vel_limit_rev_s),
                        ("current_limit_a", current_limit_a), ("startup_timeout_s", startup_timeout_s)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        self.bus_config = bus_config
        self.node_ids = node_ids
        self.transmissions = transmissions
        self.watchdog_timeout_s = watchdog_timeout_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.feedback_timeout_s = feedback_timeout_s
        self.vel_limit_rev_s = vel_limit_rev_s
        self.current_limit_a = current_limit_a
        self.startup_timeout_s = startup_timeout_s
        self.send_timeout_s = send_timeout_s
        self._clock = clock
        self._lock = threading.Lock()
        # stop() may come from another thread (a signal handler, a supervisor); serial adapters
        # must not interleave two frames' bytes.
        self._send_lock = threading.Lock()
        self._feedback = {n: NodeFeedback() for n in node_ids}
        self._pos_offset_rev: dict[int, float] = {}
        self._bus: can.BusABC | None = None
        self._slcan_port: Any = None  # the serial port under python-can's slcan bus, if that is the bus
        self._notifier: can.Notifier | None = None
        self._link_error: Exception | None = None
        self._enabled = False
        self._closed = False

    # --- lifecycle -------------------------------------------------------------------------------

    def open(self) -> None:
        """Open the bus, flush stale frames, and wait for a heartbeat and an encoder estimate
        from both nodes. Blocks up to `startup_timeout_s`. Raises DriverTimeout if a node is
        silent, DriverError if the bus cannot be opened or the driver was closed."""
        if self._closed:
            raise DriverError("driver is closed; make a new one")
        if self._bus is not None:
            return
        filters = [{"can_id": n << 5, "can_mask": 0x7E0, "extended": False} for n in self.node_ids]
        config = self.bus_config
        if config.can_filters is None:
            config = CanBusConfig(config.interface, config.channel, config.bitrate, config.tty_baudrate,
                                  tuple(filters), config.options)
        bus = open_bus(config)
        try:
            # Flush RX: frames queued before we opened describe a past we did not command.
            for _ in range(10_000):
                try:
                    if bus.recv(timeout=0) is None:
                        break
                except (ValueError, IndexError):
                    continue  # a garbled partial line left on a serial adapter's port
            self._notifier = can.Notifier(bus, [_Listener(self)], timeout=0.02)
        except Exception:
            bus.shutdown()
            raise
        self._bus = bus
        self._slcan_port = _slcan_port(bus)
        try:
            for n in self.node_ids:  # ask now rather than wait up to one heartbeat period
                self._send(codec.encode_request(n, Cmd.HEARTBEAT))
                self._send(codec.encode_request(n, Cmd.GET_ENCODER_ESTIMATES))
            self._wait(lambda fb: fb.heartbeat is not None and fb.encoder is not None,
                       "a heartbeat and an encoder estimate")
        except DriverError:
            self.close()
            raise
        with self._lock:
            for n in self.node_ids:
                enc = self._feedback[n].encoder
                assert enc is not None
                self._pos_offset_rev[n] = enc.pos_rev

    def enable(self) -> None:
        """Vendor start-up: Clear_Errors → Set_Limits → Set_Controller_Mode(VELOCITY, VEL_RAMP) →
        Set_Input_Vel(0) → Set_Axis_State(CLOSED_LOOP) → wait for a heartbeat in closed loop.
        Blocks up to `startup_timeout_s`. Raises DriverFault if an axis refuses (error bits or
        procedure result), DriverTimeout if it does not confirm."""
        self._require_open()
        for n in self.node_ids:
            self._send(codec.encode(n, codec.ClearErrors(0)))
            self._send(codec.encode(n, codec.SetLimits(self.vel_limit_rev_s, self.current_limit_a)))
            self._send(codec.encode(n, codec.SetControllerMode(ControlMode.VELOCITY_CONTROL,
                                                                InputMode.VEL_RAMP)))
            self._send(codec.encode(n, codec.SetInputVel(0.0, 0.0)))
        with self._lock:
            seen = {n: self._feedback[n].heartbeats_seen for n in self.node_ids}
        for n in self.node_ids:
            self._send(codec.encode(n, codec.SetAxisState(AxisState.CLOSED_LOOP_CONTROL)))
            # Ask for a heartbeat now rather than wait up to one cyclic period.
            self._send(codec.encode_request(n, Cmd.HEARTBEAT))

        def confirmed(fb: NodeFeedback, n: int) -> bool:
            hb = fb.heartbeat
            if hb is None or fb.heartbeats_seen <= seen[n]:
                return False
            if hb.axis_state == AxisState.CLOSED_LOOP_CONTROL and hb.axis_error == 0:
                return True
            # The first heartbeat after the request may predate it; two refusals are a refusal.
            busy = hb.procedure_result == ProcedureResult.BUSY
            if fb.heartbeats_seen >= seen[n] + 2 and not busy:
                raise DriverFault(f"ODrive node {n} refused closed loop: {describe_heartbeat(hb)}",
                                  heartbeat_fault_names(hb))
            return False

        try:
            self._wait_node(confirmed, "closed-loop control")
        except DriverError:
            for n in self.node_ids:  # never leave one axis armed when the other refused
                self._send_quietly(codec.encode(n, codec.SetAxisState(AxisState.IDLE)))
            raise
        self._enabled = True
        for n in self.node_ids:  # feed the freshly armed watchdog
            self._send(codec.encode(n, codec.SetInputVel(0.0, 0.0)))

    def command_wheel_speeds(self, left_rad_s: float, right_rad_s: float) -> None:
        """Stream wheel speeds (rad/s): one Set_Input_Vel frame per axis (rev/s through the
        transmissions; the drive ramps at its vel_ramp_rate). Non-blocking up to the send
        timeout. Raises ValueError on non-finite input, DriverError if not enabled or the
        link fails."""
        if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
            raise ValueError(f"wheel speeds must be finite, got ({left_rad_s}, {right_rad_s})")
        if not self._enabled:
            raise DriverError("command_wheel_speeds before enable()")
        self._send_all([codec.encode(n, codec.SetInputVel(tx.wheel_rad_to_motor_rev(w), 0.0))
                        for n, tx, w in zip(self.node_ids, self.transmissions, (left_rad_s, right_rad_s),
                                            strict=True)])

    def read_wheel_states(self) -> WheelStates:
        """Newest cached feedback in wheel space; never blocks. Raises DriverTimeout when a
        node's heartbeat or encoder estimates are stale, DriverFault when a node reports error
        bits or (while enabled) left closed loop, DriverError if the link failed."""
        self._require_open()
        now = self._clock()
        with self._lock:
            link_error = self._link_error
            snapshot = {n: (fb.heartbeat, fb.heartbeat_stamp, fb.encoder, fb.encoder_stamp)
                        for n, fb in self._feedback.items()}
            offsets = dict(self._pos_offset_rev)
        if link_error is not None:
            raise DriverError(f"CAN link failed: {link_error}")
        positions, velocities, stamps = [], [], []
        for n, tx in zip(self.node_ids, self.transmissions, strict=True):
            hb, hb_stamp, enc, enc_stamp = snapshot[n]
            if hb is None or now - hb_stamp > self.heartbeat_timeout_s:
                raise DriverTimeout(f"ODrive node {n}: no heartbeat for {now - hb_stamp:.3f} s "
                                    f"(limit {self.heartbeat_timeout_s} s)")
            if hb.axis_error:
                raise DriverFault(f"ODrive node {n}: {describe_heartbeat(hb)}", heartbeat_fault_names(hb))
            if self._enabled and hb.axis_state != AxisState.CLOSED_LOOP_CONTROL:
                raise DriverFault(f"ODrive node {n} left closed loop: {describe_heartbeat(hb)}",
                                  ("DISARMED",))
            if enc is None or now - enc_stamp > self.feedback_timeout_s:
                raise DriverTimeout(f"ODrive node {n}: no encoder estimate for {now - enc_stamp:.3f} s "
                                    f"(limit {self.feedback_timeout_s} s)")
            # pos_estimate counts from the drive's power-on: a drive that rebooted since open()
            # restarts it at 0 (and comes back IDLE, which raised DriverFault above while enabled).
            positions.append(tx.motor_rev_to_wheel_rad(enc.pos_rev - offsets[n]))
            velocities.append(tx.motor_rev_to_wheel_rad(enc.vel_rev_s))
            stamps.append(enc_stamp)
        return WheelStates((positions[0], positions[1]), (velocities[0], velocities[1]), max(stamps))

    def read_bus_voltage(self, timeout_s: float = 0.1) -> float:
        """Request Get_Bus_Voltage_Current from the left node and return the bus voltage (V).
        Blocks up to `timeout_s`. Raises DriverTimeout without an answer."""
        self._require_open()
        n = self.node_ids[0]
        with self._lock:
            self._feedback[n].bus = None
        self._send(codec.encode_request(n, Cmd.GET_BUS_VOLTAGE_CURRENT))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                reply = self._feedback[n].bus
            if reply is not None:
                return reply.voltage_v
            time.sleep(0.002)
        raise DriverTimeout(f"ODrive node {n}: no Get_Bus_Voltage_Current reply in {timeout_s} s")

    def estop(self) -> None:
        """Send Estop to both axes: they disarm and latch ESTOP_REQUESTED. Never raises."""
        self._enabled = False
        for n in self.node_ids:
            self._send_quietly(codec.encode(n, codec.Estop()))

    def stop(self) -> None:
        """Command zero speed on both axes (they ramp down). Safe in any state; never raises."""
        for n in self.node_ids:
            self._send_quietly(codec.encode(n, codec.SetInputVel(0.0, 0.0)))

    def disable(self) -> None:
        """Stop, then Set_Axis_State(IDLE) on both axes. Raises DriverError if the link fails."""
        self.stop()
        self._enabled = False
        if self._bus is None:
            return
        for n in self.node_ids:
            self._send(codec.encode(n, codec.SetAxisState(AxisState.IDLE)))

    def close(self) -> None:
        """Stop, put the axes in IDLE (best effort), stop the Notifier and shut the bus down.
        Idempotent; never raises."""
        if self._bus is not None:
            self.stop()
            for n in self.node_ids:
                self._send_quietly(codec.encode(n, codec.SetAxisState(AxisState.IDLE)))
        self._enabled = False
        self._closed = True
        notifier, self._notifier = self._notifier, None
        bus, self._bus = self._bus, None
        self._slcan_port = None
        if notifier is not None:
            notifier.stop(timeout=1.0)
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # close must not raise; the bus is gone either way
                # python-can 4.6's slcan shutdown writes "C" before closing its port, so on a
                # vanished adapter it raises and leaks the port's fd: close the port ourselves.
                port = getattr(bus, "serialPortOrig", None)
                if port is not None:
                    with contextlib.suppress(Exception):
                        port.close()

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # --- internals -------------------------------------------------------------------------------

    def _on_frame(self, msg: can.Message) -> None:
        stamp = self._clock()
        if msg.is_extended_id or msg.is_error_frame:
            return
        node_id, cmd_id = msg.arbitration_id >> 5, msg.arbitration_id & codec.CMD_MASK
        fb = self._feedback.get(node_id)
        if fb is None or msg.is_remote_frame:
            return
        try:
            decoded = codec.decode_payload(cmd_id, bytes(msg.data))
        except ProtocolError:
            return  # another node's or a garbled frame: not ours to act on
        with self._lock:
            match decoded:
                case codec.Heartbeat():
                    fb.heartbeat, fb.heartbeat_stamp = decoded, stamp
                    fb.heartbeats_seen += 1
                case codec.EncoderEstimates():
                    fb.encoder, fb.encoder_stamp = decoded, stamp
                case codec.GetError():
                    fb.error = decoded
                case codec.BusVoltageCurrent():
                    fb.bus = decoded
                case _:
                    pass  # our own commands echoed by a bus with receive_own_messages

    def _on_link_error(self, exc: Exception) -> None:
        with self._lock:
            self._link_error = exc

    def _require_open(self) -> None:
        if self._bus is None:
            raise DriverError("driver is closed" if self._closed else "driver is not open; call open()")

    def _send(self, frame: codec.Frame) -> None:
        bus = self._bus
        if bus is None:
            raise DriverError("driver is not open")
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False,
                          is_remote_frame=frame.is_remote,
                          dlc=frame.dlc if frame.dlc is not None else len(frame.data), check=True)
        try:
            with self._send_lock:
                bus.send(msg, timeout=self.send_timeout_s)
        except (can.CanError, OSError, ValueError) as exc:
            raise DriverError(f"CAN send failed: {exc}") from exc

    def _send_all(self, frames: Sequence[codec.Frame]) -> None:
        # python-can's slcan send() drains the tty after every frame (tcdrain: it returns once
        # the adapter has read the bytes; on a pty, a round trip to the adapter's process, with
        # no timeout). The streamed commands need no such wait: like a SocketCAN send, they are
        # handed to the kernel in one write (bounded by the write timeout, so an adapter that
        # stops reading fails the send once the tty buffer is full) and reach the adapter as the
        # same Lawicel bytes in the same order. Other buses, and remote frames: one send() each.
        port = self._slcan_port
        if port is None or any(f.is_remote or f.dlc not in (None, len(f.data)) for f in frames):
            for frame in frames:
                self._send(frame)
            return
        lines = b"".join(b"t%03X%d%s\r" % (f.arbitration_id, len(f.data), f.data.hex().upper().encode())
                         for f in frames)
        try:
            with self._send_lock:
                if port.write_timeout != self.send_timeout_s:
                    port.write_timeout = self.send_timeout_s
                port.write(lines)
        except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
            raise DriverError(f"CAN send failed: {exc}") from exc

    def _send_quietly(self, frame: codec.Frame) -> None:
        with contextlib.suppress(Exception):  # stop paths must never raise
            self._send(frame)

    def _wait(self, ready: Callable[[NodeFeedback], bool], what: str) -> None:
        self._wait_node(lambda fb, n: ready(fb), what)

    def _wait_node(self, ready: Callable[[NodeFeedback, int], bool], what: str) -> None:
        # Blocking waits are real time even under an injected clock: the drive answers in it.
        deadline = time.monotonic() + self.startup_timeout_s
        pending: Sequence[int] = self.node_ids
        while True:
            with self._lock:
                link_error = self._link_error
                pending = [n for n in pending if not ready(self._feedback[n], n)]
            if not pending:
                return
            if link_error is not None:
                raise DriverError(f"CAN link failed: {link_error}")
            if time.monotonic() > deadline:
                raise DriverTimeout(f"ODrive node(s) {list(pending)} gave no {what} within "
                                    f"{self.startup_timeout_s} s")
            time.sleep(0.002)
