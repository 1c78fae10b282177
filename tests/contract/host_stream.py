"""A host that opens a driver on a sim-firmware link, enables it and streams wheel speeds until it
is killed. The contract suite kills it with SIGKILL: only the drive's own watchdog (ODrive) or
serial timeout (RoboClaw) can then stop the wheels.

Usage: python host_stream.py odrive-can|roboclaw-serial LINK
"""

from __future__ import annotations

import sys
import time

from firmware_interface.types import MotorDriver

SPEED_RAD_S = 5.0
WATCHDOG_S = 0.5


def make_driver(protocol: str, link: str) -> MotorDriver:
    if protocol == "odrive-can":
        from firmware_interface.can_bus import CanBusConfig
        from firmware_interface.odrive.driver import ODriveCanDriver

        return ODriveCanDriver(CanBusConfig("slcan", link), watchdog_timeout_s=WATCHDOG_S)
    from firmware_interface.roboclaw.driver import RoboClawDriver

    return RoboClawDriver(link, serial_timeout_s=WATCHDOG_S)


def main() -> None:
    driver = make_driver(sys.argv[1], sys.argv[2])
    driver.open()
    driver.enable()
    print("streaming", flush=True)
    deadline = time.monotonic()
    while True:
        driver.command_wheel_speeds(SPEED_RAD_S, SPEED_RAD_S)
        deadline += 0.02
        time.sleep(max(0.0, deadline - time.monotonic()))


if __name__ == "__main__":
    main()
