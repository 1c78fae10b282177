"""The runtime's exception hierarchy.

`UserInputError` is what bad input raises anywhere (a malformed map or config file, an
impossible start/goal, an unknown preset): the CLI prints its message as one line on stderr
and exits 2, with no traceback. The message names the file or field and the problem.
"""

from __future__ import annotations


class RobotStackError(Exception):
    """Base class of every error raised by robot_stack."""


class UserInputError(RobotStackError, ValueError):
    """Bad input from the user: the message is printed as-is and the CLI exits 2."""


class Unreachable(RobotStackError):
    """Nothing answers at an address we must connect to (a router not started yet, a cable out):
    a runtime failure, not bad input. The CLI prints the message as one line and exits 1, so a
    service manager retries."""


def missing_extra(exc: ModuleNotFoundError, what: str, package: str,
                  extra: str = "monitor") -> UserInputError:
    """The one-line error for `what` ("export-ros2 needs", "monitor: --foxglove ... need") when
    an optional package of `extra` is not installed: names the missing top-level package (or
    `package` when the error does not say) and the install."""
    package = (exc.name or package).split(".")[0]
    return UserInputError(f"{what} the {package!r} package (pip install 'robot-stack[{extra}]')")
