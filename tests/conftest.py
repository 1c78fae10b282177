"""Shared test fixtures. Every test fails if it leaks child processes, threads or file
descriptors (ptys, sockets, buses): hardware-facing code must clean up after itself."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

# No per-example deadline: the suite runs on loaded 2-core CI machines and timing is never what a
# property test asserts (performance is measured by bench/ scripts).
settings.register_profile("robot-stack", deadline=None, print_blob=True)
settings.load_profile("robot-stack")


def _children() -> set[int]:
    pids: set[int] = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        try:
            text = (task / "children").read_text()
        except OSError:
            continue
        pids.update(int(p) for p in text.split())
    # zombies already reaped are gone; a zombie still listed counts as a leak only if alive
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


def _fds() -> set[int]:
    return {int(n) for n in os.listdir("/proc/self/fd")}


def _threads() -> set[int]:
    # Threads that libraries start once per process (zenoh's runtime, onnxruntime pools, the
    # hypothesis/pytest-timeout helpers) are not leaks; only Python threads we started are.
    return {t.ident or 0 for t in threading.enumerate() if not t.daemon or t.name.startswith("rs-")}


@pytest.fixture(autouse=True)
def no_leaks(request: pytest.FixtureRequest) -> Iterator[None]:
    if request.node.get_closest_marker("allow_leaks"):
        yield
        return
    children, threads = _children(), _threads()
    fds = _fds()
    yield
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        leaked_children = _children() - children
        leaked_threads = _threads() - threads
        leaked_fds = _fds() - fds
        if not (leaked_children or leaked_threads or leaked_fds):
            return
        time.sleep(0.05)
    problems = []
    if leaked_children:
        problems.append(f"child processes {sorted(leaked_children)}")
    if leaked_threads:
        names = [t.name for t in threading.enumerate() if (t.ident or 0) in leaked_threads]
        problems.append(f"threads {names}")
    if leaked_fds:
        targets = []
        for fd in sorted(leaked_fds):
            try:
                targets.append(f"{fd}->{os.readlink(f'/proc/self/fd/{fd}')}")
            except OSError:
                continue
        if targets:
            problems.append(f"file descriptors {targets}")
    if problems:
        pytest.fail("test leaked " + "; ".join(problems))
