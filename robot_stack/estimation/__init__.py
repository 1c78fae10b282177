"""Pose estimation: an EKF fusing wheel odometry and an optional gyro (`ekf.py`)."""

from robot_stack.estimation.ekf import EkfNoise, PoseEstimate, PoseEstimator, WheelOdometryEkf

__all__ = ["EkfNoise", "PoseEstimate", "PoseEstimator", "WheelOdometryEkf"]
