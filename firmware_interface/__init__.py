"""The `MotorDriver` seam and its real implementations (ODrive CANSimple over python-can,
RoboClaw packet serial over pyserial). Never imports robot_stack.

Lazy name → class table for the composition root (STYLE.md #2): `DRIVERS`.
"""

from firmware_interface.types import (
    DriverError,
    DriverFault,
    DriverTimeout,
    MotorDriver,
    ProtocolError,
    WheelStates,
)

# driver name (as in a deployment config) -> "module:Class". Imported only when chosen.
DRIVERS: dict[str, str] = {
    "odrive-can": "firmware_interface.odrive.driver:ODriveCanDriver",
    "roboclaw-serial": "firmware_interface.roboclaw.driver:RoboClawDriver",
    "sim": "sim_bridge.sim_driver:SimMotorDriver",
}

__all__ = ["DRIVERS", "DriverError", "DriverFault", "DriverTimeout", "MotorDriver",
           "ProtocolError", "WheelStates"]
