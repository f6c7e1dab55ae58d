"""Anytime estimators: OpenCV visual odometry and kiss-icp LiDAR odometry (see base.py)."""

from onboard.estimation.base import AnytimeEstimator, Camera, PoseEstimate, SensorFrame, SettingError
from onboard.estimation.lidar import LidarOdometry
from onboard.estimation.vo import VisualOdometry

__all__ = ["AnytimeEstimator", "Camera", "LidarOdometry", "PoseEstimate", "SensorFrame", "SettingError",
           "VisualOdometry"]
