"""ODrive CANSimple (firmware 0.6): `codec` (frames ↔ typed messages, both directions) and
`driver` (`ODriveCanDriver`, a `MotorDriver` over any python-can bus). Import the driver from
its module; this package import stays free of python-can."""
