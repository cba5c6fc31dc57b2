"""Sensors: the gimbaled 3D LiDAR of each vehicle (Section IV-E)."""

from nsb_transport.sensors.lidar import Lidar, LidarKernelParams, LidarParams, LidarScan

__all__ = ["Lidar", "LidarKernelParams", "LidarParams", "LidarScan"]
