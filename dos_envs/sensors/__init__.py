"""Agent sensors with real occlusion: 2.5D ray-cast cameras, a spinning LiDAR and ego-visibility flags.

    from dos_envs.sensors import SensorSuite
    suite = SensorSuite({"lidar": {"points": 8192}})
    obs, visible = suite.observe_with_visibility(scene, roadmap)
"""
from dos_envs.sensors.config import CAMERA_NAMES, DEFAULT_SENSOR_CONFIG, SENSOR_NAMES, resolve_config
from dos_envs.sensors.suite import SensorSuite

__all__ = ["SensorSuite", "DEFAULT_SENSOR_CONFIG", "CAMERA_NAMES", "SENSOR_NAMES", "resolve_config"]
