"""The one place a `zenoh.Config` is built in this project.

Every session robot-stack opens (the runtime's telemetry, `robot-stack monitor`, the demo, the
tests) comes from `make_zenoh_config`, which always:
- disables multicast and gossip scouting, so a session only talks to the endpoints it is given
  and never discovers (or is discovered by) anything else on the network;
- sets `listen/endpoints` and `connect/endpoints` explicitly (zenoh's default listens on every
  interface, `tcp/[::]:7447` for a router);
- accepts only loopback endpoints (`tcp/127.0.0.1:PORT`, `tcp/[::1]:PORT`) unless the caller
  passes `allow_non_loopback=True`. A real robot that streams to a workstation needs its LAN
  address here; that is a deliberate, visible choice in its config, and such a link should also
  get zenoh's TLS and user/password authentication (docs/telemetry.md, "Another machine");
- turns shared-memory transport off: telemetry payloads are a few hundred bytes (zenoh only uses
  shared memory above 3 KiB), and leaving it on makes every process map /dev/shm segments.

Keys checked against eclipse-zenoh 1.10.2 by reading them back with `Config.get_json`.
"""

from __future__ import annotations

import ipaddress
import json
from collections.abc import Sequence
from typing import TYPE_CHECKING

from robot_stack.errors import UserInputError

if TYPE_CHECKING:
    import zenoh

    from robot_stack.telemetry.identity import Identity

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
MODES = ("peer", "client", "router")
# tls and quic carry the same host:port form; udp has no reliability, so telemetry does not use it.
PROTOCOLS = ("tcp", "tls", "quic")


class TelemetryConfigError(UserInputError):
    """A zenoh mode or endpoint is invalid or not allowed; the message names it."""


def make_zenoh_config(
    mode: str,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    *,
    allow_non_loopback: bool = False,
    source: str = "telemetry",
    identity: Identity | None = None,
    opt_out: str = "",
) -> zenoh.Config:
    """A zenoh config with scouting off and exactly the given endpoints.

    mode: "peer", "client" or "router". listen/connect: endpoints `PROTO/HOST:PORT` (a listen
    port may be 0 for an ephemeral one). source: prefix for error messages, e.g. the config
    file and field ("deploy/config/sim.toml: telemetry.listen").
    Raises `TelemetryConfigError` for an unknown mode, a malformed endpoint, or a non-loopback
    host when `allow_non_loopback` is False. Does not open anything.
    identity: credentials (`identity.load_identity`): mutual TLS with the identity's certificate
    and key, trusting only its CA, and user/password authentication (a router checks others
    against its dictionary file, and enforces the access control generated from its `[access]`
    roles: `telemetry.access`). Every endpoint must then be `tls/`: credentials are never sent
    over plain TCP, and non-loopback endpoints are allowed.
    opt_out: how the caller's user allows plain TCP to another machine (`insecure_lan = true`,
    `--allow-non-loopback`), named in the refusal.
    """
    import zenoh

    if mode not in MODES:
        raise TelemetryConfigError(f"{source}: mode {mode!r} is not one of {', '.join(MODES)}")
    if mode == "client" and not connect:
        raise TelemetryConfigError(f"{source}: a client needs at least one connect endpoint")
    # TLS with mutual certificates and a password is what makes another machine acceptable
    open_to_lan = allow_non_loopback or identity is not None
    for endpoint in listen:
        check_endpoint(endpoint, allow_non_loopback=open_to_lan, listen=True, source=source, opt_out=opt_out)
    for endpoint in connect:
        check_endpoint(endpoint, allow_non_loopback=open_to_lan, listen=False, source=source, opt_out=opt_out)
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("transport/shared_memory/enabled", "false")
    if identity is not None:
        plain = [e for e in (*listen, *connect) if not e.startswith("tls/")]
        if plain:
            raise TelemetryConfigError(f"{source}: {plain[0]}: with a security file every endpoint must be "
                                       f"tls/HOST:PORT (credentials never go over plain TCP)")
        _insert_identity(config, identity)
    return config


def _insert_identity(config: zenoh.Config, identity: Identity) -> None:
    tls = {"root_ca_certificate": identity.root_ca,
           "listen_certificate": identity.certificate, "listen_private_key": identity.private_key,
           "connect_certificate": identity.certificate, "connect_private_key": identity.private_key}
    for key, path in tls.items():
        config.insert_json5(f"transport/link/tls/{key}", json.dumps(str(path)))
    config.insert_json5("transport/link/tls/enable_mtls", "true")
    config.insert_json5("transport/auth/usrpwd/user", json.dumps(identity.user))
    config.insert_json5("transport/auth/usrpwd/password", json.dumps(identity.password))
    if identity.dictionary_file is not None:
        dictionary = json.dumps(str(identity.dictionary_file))
        config.insert_json5("transport/auth/usrpwd/dictionary_file", dictionary)
    if identity.access is not None:
        from robot_stack.telemetry.access import acl_config

        config.insert_json5("access_control", json.dumps(acl_config(identity.access)))


def bare_host(host: str) -> str:
    """`host` without the brackets of an IPv6 literal (`[::1]` → `::1`)."""
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def is_loopback_host(host: str) -> bool:
    """Whether `host` (bracketed IPv6 allowed) is a literal loopback address. A host name is
    not: it could resolve anywhere."""
    try:
        return ipaddress.ip_address(bare_host(host)).is_loopback
    except ValueError:
        return False


def check_endpoint(
    endpoint: str, *, allow_non_loopback: bool, listen: bool, source: str = "telemetry", opt_out: str = ""
) -> None:
    """Validate one `PROTO/HOST:PORT` endpoint; raises `TelemetryConfigError` naming it (and
    `opt_out`, the caller's way to allow plain TCP to another machine, if it has one)."""
    what = f"{source}: {'listen' if listen else 'connect'} endpoint {endpoint!r}"
    proto, sep, address = endpoint.partition("/")
    if not sep or proto not in PROTOCOLS:
        raise TelemetryConfigError(f"{what}: expected {'|'.join(PROTOCOLS)}/HOST:PORT")
    if any(c in address for c in "?#"):
        # zenoh endpoint metadata (`#iface=eth0`, `?prio=...`) can rebind a link; keep it explicit.
        if not allow_non_loopback:
            raise TelemetryConfigError(f"{what}: endpoint options need allow_non_loopback")
        address = address.split("?")[0].split("#")[0]
    host, sep, port_text = address.rpartition(":")
    if not sep or not host:
        raise TelemetryConfigError(f"{what}: expected HOST:PORT after {proto}/")
    try:
        port = int(port_text)
    except ValueError:
        raise TelemetryConfigError(f"{what}: port {port_text!r} is not a number") from None
    if not (0 if listen else 1) <= port <= 65535:
        raise TelemetryConfigError(f"{what}: port {port} is out of range")
    if allow_non_loopback:
        return
    if not is_loopback_host(host):
        alternative = f", or {opt_out} on a network you trust" if opt_out else ""
        raise TelemetryConfigError(
            f"{what}: {host} is not a loopback address: another machine needs TLS and authentication "
            f"(a security file: docs/remote.md){alternative}"
        )
