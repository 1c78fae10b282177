"""robot-stack: a learned grid-navigation policy on a differential-drive robot.

Importing this package is cheap and never imports torch: the robot path needs only numpy,
python-can, pyserial, onnxruntime, zenoh and filterpy, each imported by the module that uses it.
"""

__version__ = "0.1.0"
