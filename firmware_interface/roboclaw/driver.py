"""`RoboClawDriver`: a `MotorDriver` for a RoboClaw in packet-serial mode, over pyserial.

Only I/O lives here; bytes are built and parsed by `codec`, counts ↔ radians by the transmissions.
M1 is the left wheel, M2 the right (defaults in `firmware_interface.roboclaw`).

Link discipline:
- one request at a time, each answered within `timeout_s` (a write by exactly 0xFF, a read by its
  data and CRC); anything else is retried up to `retries` more times;
- before a retry the driver waits out the controller's 10 ms inter-byte packet timeout (so it drops
  any half-received packet of ours) and flushes its own input (so a late or garbled reply cannot be
  mistaken for the next one): that resynchronises after garbage or a short read;
- when every attempt fails: `DriverTimeout` if the last attempt got no (or a short) reply,
  `ProtocolError` if it got bytes that do not decode; OS-level link failures are `DriverError`.

Safety: `enable()` arms the controller's serial timeout (command 14), so the motors stop by
themselves if this process dies or the link goes quiet for `serial_timeout_s`.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Self, TypeVar

import serial

from firmware_interface.roboclaw import DEFAULT_ADDRESS, DEFAULT_BAUDRATE, DEFAULT_TRANSMISSIONS, codec
from firmware_interface.roboclaw.codec import Cmd
from firmware_interface.transmission import Transmission
from firmware_interface.types import DriverError, DriverFault, DriverTimeout, ProtocolError, WheelStates

T = TypeVar("T")
PACKET_TIMEOUT_S = 0.010  # the controller discards a packet after a 10 ms gap between bytes
STOP_LOCK_TIMEOUT_S = 0.5


class RoboClawDriver:
    """Two wheels on one RoboClaw (see the module docstring).

    port: a device path ("/dev/ttyACM0", a pty) or a pyserial URL ("socket://127.0.0.1:PORT").
    timeout_s: how long one reply may take (s). retries: extra attempts per request.
    serial_timeout_s: the controller's own stop-on-silence timeout armed by enable() (0 = off).
    accel_rad_s2: wheel acceleration for speed commands (command 40); None uses command 37 and the
        controller's default acceleration.
    min_battery_v: below this main battery voltage (V) enable() refuses and read_wheel_states()
        raises (DriverFault "MAIN_BATTERY_LOW"; checked with command 24 at most once per
        `battery_check_period_s`); None leaves it to the controller's own status bits.
    """

    def __init__(self, port: str, baudrate: int = DEFAULT_BAUDRATE, address: int = DEFAULT_ADDRESS,
                 transmissions: tuple[Transmission, Transmission] = DEFAULT_TRANSMISSIONS,
                 timeout_s: float = 0.05, retries: int = 2, serial_timeout_s: float = 0.5,
                 accel_rad_s2: float | None = 40.0, min_battery_v: float | None = None,
                 battery_check_period_s: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        if not codec.MIN_ADDRESS <= address <= codec.MAX_ADDRESS:
            raise ValueError(f"address must be 0x80..0x87, got {address:#x}")
        if not (timeout_s > 0 and math.isfinite(timeout_s)):
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        if not 0 <= serial_timeout_s <= 25.5:
            raise ValueError(f"serial_timeout_s must be 0..25.5 s, got {serial_timeout_s}")
        if accel_rad_s2 is not None and not (accel_rad_s2 > 0 and math.isfinite(accel_rad_s2)):
            raise ValueError(f"accel_rad_s2 must be positive, got {accel_rad_s2}")
        self.port = port
        self.baudrate = baudrate
        self.address = address
        self.transmissions = transmissions
        self.timeout_s = timeout_s
        self.retries = retries
        self.serial_timeout_s = serial_timeout_s
        self.accel_rad_s2 = accel_rad_s2
        self.min_battery_v = min_battery_v
        self.battery_check_period_s = battery_check_period_s
        self._battery_checked_s = -math.inf
        self._clock = clock
        self._serial: serial.SerialBase | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._enabled = False
        self._last_counts = (0, 0)
        self._counts = [0, 0]  # unwrapped counts since open
        self.firmware_version = ""
        self.last_status = 0

    # --- transactions ---
    def _port(self) -> serial.SerialBase:
        if self._serial is None:
            raise DriverError("RoboClawDriver is closed" if self._closed else "RoboClawDriver is not open")
        return self._serial

    def _transact(self, request: bytes, read_reply: Callable[[serial.SerialBase], bytes],
                  decode: Callable[[bytes], T]) -> T:
        port = self._port()
        error: DriverError = DriverTimeout("no reply")
        for attempt in range(1 + self.retries):
            try:
                if attempt:
                    time.sleep(PACKET_TIMEOUT_S * 1.5)
                port.reset_input_buffer()
                port.write(request)
                reply = read_reply(port)
            except (serial.SerialException, OSError) as exc:
                raise DriverError(f"serial link {self.port}: {exc}") from exc
            try:
                return decode(reply)
            except DriverTimeout as exc:
                error = exc
            except ProtocolError as exc:
                error = exc
        command = request[1]
        raise type(error)(f"RoboClaw {self.address:#x} command {command} failed after "
                          f"{1 + self.retries} attempts: {error}")

    def _expect(self, length: int, decode: Callable[[bytes], T]) -> Callable[[bytes], T]:
        def check(reply: bytes) -> T:
            if len(reply) < length:
                raise DriverTimeout(f"short reply: {len(reply)} of {length} bytes" if reply else "no reply")
            return decode(reply)
        return check

    def _write(self, request: bytes) -> None:
        with self._lock:
            self._transact(request, lambda port: port.read(1), self._expect(1, codec.decode_ack))

    def _read(self, command: int, decode: Callable[[bytes], T]) -> T:
        length = codec.READ_REPLY_LENGTHS[command]
        assert length is not None
        with self._lock:
            return self._transact(codec.encode_read_request(self.address, command),
                                  lambda port: port.read(length + 2), self._expect(length + 2, decode))

    def read_version(self) -> str:
        """Command 21: the firmware version text. Raises DriverTimeout / ProtocolError."""
        def read_reply(port: serial.SerialBase) -> bytes:
            text = port.read_until(b"\x00", codec.MAX_VERSION_LENGTH)
            return bytes(text + port.read(2)) if text.endswith(b"\x00") else bytes(text)

        def decode(reply: bytes) -> str:
            if not reply:
                raise DriverTimeout("no reply")
            if len(reply) < 3 or b"\x00" not in reply:
                raise DriverTimeout(f"short version reply of {len(reply)} bytes")
            return codec.decode_version(self.address, reply)

        with self._lock:
            request = codec.encode_read_request(self.address, Cmd.READ_VERSION)
            return self._transact(request, read_reply, decode)

    def read_battery_voltage(self) -> float:
        """Command 24: main battery voltage (V)."""
        return self._read(Cmd.READ_MAIN_BATTERY, lambda r: codec.decode_main_battery(self.address, r))

    def read_status(self) -> int:
        """Command 90: the status word (see codec.STATUS_BITS); also kept in `last_status`."""
        self.last_status = self._read(Cmd.READ_STATUS, lambda r: codec.decode_status(self.address, r))
        return self.last_status

    def read_currents_a(self) -> tuple[float, float]:
        """Command 49: motor currents (left, right) in A, as the controller reports them."""
        return self._read(Cmd.READ_CURRENTS, lambda r: codec.decode_currents(self.address, r))

    def _read_encoders(self) -> tuple[int, int]:
        return self._read(Cmd.READ_ENCODERS, lambda r: codec.decode_encoders(self.address, r))

    def _check_battery(self, force: bool = False) -> None:
        if self.min_battery_v is None:
            return
        now = self._clock()
        if not force and now - self._battery_checked_s < self.battery_check_period_s:
            return
        volts = self.read_battery_voltage()
        self._battery_checked_s = now
        if volts < self.min_battery_v:
            raise DriverFault(f"main battery {volts:.1f} V is below {self.min_battery_v:.1f} V",
                              ("MAIN_BATTERY_LOW",))

    def _raise_on_errors(self, status: int) -> None:
        errors = codec.status_names(status & codec.STATUS_ERROR_MASK)
        if errors:
            raise DriverFault(f"RoboClaw {self.address:#x} reports {', '.join(errors)}", errors)

    # --- MotorDriver ---
    def open(self) -> None:
        """Open the port, check the controller answers (version) and zero the wheel positions.
        Raises DriverTimeout if it does not answer, DriverError if the port cannot be opened."""
        if self._closed:
            raise DriverError("RoboClawDriver is closed")
        if self._serial is not None:
            return
        try:
            self._serial = serial.serial_for_url(self.port, baudrate=self.baudrate, timeout=self.timeout_s,
                                                 write_timeout=max(self.timeout_s, 0.1))
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DriverError(f"cannot open {self.port}: {exc}") from exc
        try:
            self.firmware_version = self.read_version()
            self._last_counts = self._read_encoders()
            self._counts = [0, 0]
        except DriverError:
            self._release()
            raise

    def enable(self) -> None:
        """Check status and battery, arm the serial timeout (command 14), command zero speed.
        Raises DriverFault on controller errors or a low battery, DriverTimeout if it is silent."""
        self._raise_on_errors(self.read_status())
        self._check_battery(force=True)
        self._write(codec.encode_set_serial_timeout_request(self.address, self.serial_timeout_s))
        self._write(codec.encode_mixed_speed_request(self.address, 0, 0))
        self._enabled = True

    def command_wheel_speeds(self, left_rad_s: float, right_rad_s: float) -> None:
        """Send both wheel speeds (rad/s) as one packet (command 40, or 37 without accel_rad_s2).
        Raises ValueError on non-finite input, DriverError when not enabled or the link fails."""
        if not (math.isfinite(left_rad_s) and math.isfinite(right_rad_s)):
            raise ValueError(f"wheel speeds must be finite, got {left_rad_s}, {right_rad_s}")
        if not self._enabled:
            raise DriverError("RoboClawDriver is not enabled: call enable() first")
        m1 = round(self.transmissions[0].wheel_rad_to_counts(left_rad_s))
        m2 = round(self.transmissions[1].wheel_rad_to_counts(right_rad_s))
        if self.accel_rad_s2 is None:
            self._write(codec.encode_mixed_speed_request(self.address, m1, m2))
        else:
            accel = max(abs(t.wheel_rad_to_counts(self.accel_rad_s2)) for t in self.transmissions)
            self._write(codec.encode_mixed_speed_accel_request(self.address, round(accel), m1, m2))

    def read_wheel_states(self) -> WheelStates:
        """Read status (90), encoders (78) and speeds (108): three short transactions.
        Raises DriverFault on controller errors, DriverTimeout / ProtocolError on link trouble."""
        self._raise_on_errors(self.read_status())
        self._check_battery()
        counts = self._read_encoders()
        speeds = self._read(Cmd.READ_SPEEDS, lambda r: codec.decode_speeds(self.address, r))
        stamp = self._clock()
        for i in (0, 1):
            # the register is 32-bit: take the short way round so a wrap is not a 4-billion-count jump
            self._counts[i] += codec.wrap_i32(counts[i] - self._last_counts[i])
        self._last_counts = counts
        left, right = self.transmissions
        return WheelStates(
            positions_rad=(left.counts_to_wheel_rad(self._counts[0]),
                           right.counts_to_wheel_rad(self._counts[1])),
            velocities_rad_s=(left.counts_to_wheel_rad(speeds[0]), right.counts_to_wheel_rad(speeds[1])),
            stamp_s=stamp,
        )

    def stop(self) -> None:
        """Command zero speed (command 37), best effort; safe in any state, never raises."""
        if self._serial is None or not self._lock.acquire(timeout=STOP_LOCK_TIMEOUT_S):
            return
        try:
            self._transact(codec.encode_mixed_speed_request(self.address, 0, 0), lambda port: port.read(1),
                           self._expect(1, codec.decode_ack))
        except Exception:  # stop() runs on every error path; the serial timeout is the backstop
            pass
        finally:
            self._lock.release()

    def disable(self) -> None:
        """Stop, then zero duty (command 34) so the motors coast."""
        self.stop()
        self._enabled = False
        if self._serial is not None:
            self._write(codec.encode_mixed_duty_request(self.address, 0, 0))

    def close(self) -> None:
        """Stop and close the port. Idempotent."""
        if self._closed:
            return
        self.stop()
        self._enabled = False
        self._release()
        self._closed = True

    def _release(self) -> None:
        port, self._serial = self._serial, None
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
