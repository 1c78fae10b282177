"""Byte links for simulated serial devices: a pty or a loopback TCP port, and the pump between a
link and a byte-in/bytes-out device (the simulated RoboClaw).

The host opens `url` with pyserial: the pty slave path, or `socket://127.0.0.1:PORT`.

Wire timing: a pty or socket moves bytes at once, so `SerialLinkServer` holds each reply back by
the time the request and the reply would take on a UART at `baudrate` (10 bits a byte, 8N1),
plus any injected delay. Round trips measured through it are those of the real link.

If the host stops reading (it died), replies are dropped once the pty buffer is full, as bytes
from a UART with nobody listening are; the pty slave stays open here, so a new host can open the
same path later. TCP serves one client at a time; a new connection replaces the old one.
"""

from __future__ import annotations

import contextlib
import heapq
import os
import select
import socket
import threading
import time
import tty
from collections.abc import Callable
from typing import Protocol


class ByteDevice(Protocol):
    def receive(self, data: bytes, t: float | None = None) -> list[bytes]:
        """Bytes that arrived at monotonic time t; returns the replies to send."""


class ByteLink(Protocol):
    url: str

    def wait_fds(self) -> list[int]: ...
    def on_readable(self, fd: int) -> bytes | None: ...
    def send(self, data: bytes) -> None: ...
    def close(self) -> None: ...


class PtyLink:
    """A pseudo-terminal: the device holds the master, the host opens `url` (the slave path)."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo or line editing before the host configures the port
        os.set_blocking(self._master, False)
        self.url = os.ttyname(self._slave)

    def wait_fds(self) -> list[int]:
        return [self._master]

    def on_readable(self, fd: int) -> bytes | None:
        try:
            return os.read(self._master, 4096)
        except BlockingIOError:
            return None
        except OSError:  # EIO: no slave open (cannot happen while we hold it, kept for safety)
            return None

    def send(self, data: bytes) -> None:
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self._master, data)

    def close(self) -> None:
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._master = self._slave = -1


class TcpLink:
    """A listening socket on 127.0.0.1:port (0 picks a free port); one client at a time."""

    def __init__(self, port: int = 0) -> None:
        self._listener = socket.create_server(("127.0.0.1", port))
        self._client: socket.socket | None = None
        self.port = int(self._listener.getsockname()[1])
        self.url = f"socket://127.0.0.1:{self.port}"

    def wait_fds(self) -> list[int]:
        fds = [self._listener.fileno()]
        if self._client is not None:
            fds.append(self._client.fileno())
        return fds

    def on_readable(self, fd: int) -> bytes | None:
        if fd == self._listener.fileno():
            client, _ = self._listener.accept()
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self._client is not None:
                self._client.close()
            self._client = client
            return None
        if self._client is None:
            return None
        try:
            data = self._client.recv(4096)
        except OSError:
            data = b""
        if not data:  # the host hung up
            self._client.close()
            self._client = None
            return None
        return data

    def send(self, data: bytes) -> None:
        if self._client is not None:
            try:
                self._client.sendall(data)
            except OSError:
                self._client.close()
                self._client = None

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        self._listener.close()


def open_link(spec: str) -> PtyLink | TcpLink:
    """"pty" or "tcp:PORT" → a link. Raises ValueError on anything else."""
    if spec == "pty":
        return PtyLink()
    if spec.startswith("tcp:"):
        try:
            port = int(spec[4:])
        except ValueError:
            raise ValueError(f"link must be pty or tcp:PORT, got {spec!r}") from None
        if not 0 <= port <= 65535:
            raise ValueError(f"TCP port must be 0..65535, got {port}")
        return TcpLink(port)
    raise ValueError(f"link must be pty or tcp:PORT, got {spec!r}")


class SerialLinkServer:
    """Pumps bytes between `link` and `device` on one thread ("rs-serial-link").

    delay: extra latency (s) per reply, called per reply (the fault injector's `delay_s`).
    silent: when true, nothing is sent (a dead link).
    """

    def __init__(self, device: ByteDevice, link: ByteLink, baudrate: int = 115200,
                 delay: Callable[[], float] = lambda: 0.0, now: Callable[[], float] = time.monotonic) -> None:
        if baudrate <= 0:
            raise ValueError(f"baudrate must be positive, got {baudrate}")
        self.device = device
        self.link = link
        self.byte_time_s = 10.0 / baudrate
        self._delay = delay
        self._now = now
        self._queue: list[tuple[float, int, bytes]] = []
        self._seq = 0
        self._line_free_at = 0.0
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._thread: threading.Thread | None = None
        self.bytes_in = 0
        self.bytes_out = 0

    @property
    def url(self) -> str:
        return self.link.url

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="rs-serial-link", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Join the thread, close the link. Idempotent."""
        self._stop.set()
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.link.close()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._wake_r = self._wake_w = -1

    def _run(self) -> None:
        while not self._stop.is_set():
            now = self._now()
            timeout = max(0.0, self._queue[0][0] - now) if self._queue else 0.1
            fds = [*self.link.wait_fds(), self._wake_r]
            readable, _, _ = select.select(fds, [], [], timeout)
            for fd in readable:
                if fd == self._wake_r:
                    continue
                data = self.link.on_readable(fd)
                if data:
                    self._handle(data, self._now())
            now = self._now()
            while self._queue and self._queue[0][0] <= now:
                reply = heapq.heappop(self._queue)[2]
                self.link.send(reply)
                self.bytes_out += len(reply)

    def _handle(self, data: bytes, t: float) -> None:
        self.bytes_in += len(data)
        # the request's last byte reaches the device len·byte_time after the host wrote it
        arrived = t + len(data) * self.byte_time_s
        for reply in self.device.receive(data, t):
            start = max(arrived + self._delay(), self._line_free_at)
            self._line_free_at = start + len(reply) * self.byte_time_s
            heapq.heappush(self._queue, (self._line_free_at, self._seq, reply))
            self._seq += 1
