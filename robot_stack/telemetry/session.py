"""Open a zenoh session and make sure it really connected, or say in one line why not.

zenoh fails quietly in two ways that matter across machines: a *peer* whose connect endpoint
refuses it (bad certificate, wrong password) opens anyway and retries in the background, and a
*client* that is refused raises the same generic "Unable to connect" as one with nothing to
connect to. `open_session` tells these apart, so that the runtime, the monitor, `command` and
`router` exit 2 for a configuration the user must fix and 1 for a peer that is not (yet) there:

- nothing accepts a TCP connection at any connect endpoint: `Unreachable` (exit 1);
- something accepts TCP there but the zenoh handshake fails: the far end refused our TLS or
  credentials, or speaks TLS where we speak plain TCP (or the reverse): `UserInputError`
  naming the endpoint and, with a security file, that file (exit 2);
- a peer session with connect endpoints that has not joined a router or peer within
  `timeout_s`: diagnosed the same way.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from robot_stack.errors import Unreachable, UserInputError

if TYPE_CHECKING:
    import zenoh

PROBE_TIMEOUT_S = 1.0


class SessionOpenError(UserInputError):
    """zenoh could not open a session that connects nowhere (a listen port in use, a bad TLS
    file); `reason` is zenoh's own, without its source location."""

    def __init__(self, what: str, reason: str) -> None:
        super().__init__(f"{what}: cannot open a zenoh session: {reason}")
        self.reason = reason


def open_session(config: zenoh.Config, *, connect: Sequence[str] = (), what: str = "telemetry",
                 timeout_s: float = 3.0, security: Path | None = None) -> zenoh.Session:
    """`zenoh.open(config)`, then (with connect endpoints) wait up to `timeout_s` until the
    session has a router or peer. Raises `Unreachable` or `UserInputError` (module docstring);
    zenoh errors without connect endpoints (a listen port in use) are `SessionOpenError`."""
    import zenoh

    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        if not connect:
            raise SessionOpenError(what, _reason(exc)) from None
        raise diagnose(connect, what, security) from None
    if connect:
        deadline = time.monotonic() + timeout_s
        while not _joined(session):
            if time.monotonic() >= deadline:
                session.close()  # type: ignore[no-untyped-call]
                raise diagnose(connect, what, security)
            time.sleep(0.02)
    return session


def _joined(session: zenoh.Session) -> bool:
    info = session.info
    return bool(list(info.routers_zid()) or list(info.peers_zid()))


def _reason(exc: Exception) -> str:
    return str(exc).split(" at ")[0].strip()  # zenoh appends its Rust source location


def diagnose(connect: Sequence[str], what: str, security: Path | None) -> Exception:
    """The error for a session that could not join any of `connect` (see the module docstring)."""
    answering = [e for e in connect if _tcp_answers(e)]
    listed = ", ".join(connect)
    if not answering:
        return Unreachable(f"{what}: nothing answers at {listed} (is the router or robot running, and "
                           "is the address right?)")
    endpoint = answering[0]
    if security is None:
        hint = ("it may need TLS and credentials: pass the security file of your identity "
                "(robot-stack keys init; docs/remote.md)")
    else:
        hint = (f"check {security}: a wrong user or password, a certificate not signed by the far end's "
                "CA, an expired certificate, or a host name not in its certificate")
    return UserInputError(f"{what}: {endpoint} answered but refused the session; {hint}")


def _tcp_answers(endpoint: str) -> bool:
    """Whether a TCP connection to the endpoint's host:port succeeds (tcp/ and tls/ only)."""
    proto, _, address = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        return False
    address = address.split("?")[0].split("#")[0]
    from robot_stack.telemetry.zenoh_config import bare_host

    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((bare_host(host), int(port)), timeout=PROBE_TIMEOUT_S):
            return True
    except (OSError, ValueError):
        return False
