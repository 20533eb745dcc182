"""Sensor-suite configuration: defaults (the paper's rig), merging of user overrides and validation.

A config is a dict with one sub-dict per sensor. Users override only what they need, e.g.
`{"front": {"width": 112, "height": 112}, "lidar": {"enabled": False}}`. Every unknown key or out-of-range
value raises `ValueError` naming the dotted key and its valid range, at construction time (one schema,
`SENSOR_SCHEMA`, built from the fields of `dos_envs.plumbing.schema`).
"""
from __future__ import annotations

from typing import Any

from dos_envs.contract import CAMERA_NAMES, LIDAR_NAME
from dos_envs.plumbing.schema import Flag, Integer, Number, Section, Vector
SENSOR_NAMES: tuple[str, ...] = (*CAMERA_NAMES, LIDAR_NAME)

_ROOF_FRONT = (1.3, 0.0, 1.6)  # camera mount relative to the ego centre (x forward, y left, z up from ground)
_ROOF_REAR = (-1.3, 0.0, 1.6)

_MAX_PIXELS = 4096
_COORD = Number(0.0, -10.0, 10.0)  # mount x (forward) and y (left) [m]
_HEIGHT = Number(1.0, 0.0, 10.0, open_low=True)  # mount z [m], above the ground


def _mount(default: tuple[float, float, float]) -> Vector:
    return Vector(default, (("x", _COORD), ("y", _COORD), ("z", _HEIGHT)))


def _camera(width: int, height: int, fov: float, yaw: float, mount: tuple[float, float, float]) -> Section:
    return Section({
        "enabled": Flag(True),
        "width": Integer(width, 1, _MAX_PIXELS),
        "height": Integer(height, 1, _MAX_PIXELS),
        "fov": Number(fov, 0.0, 180.0, open_low=True, open_high=True),
        "yaw": Number(yaw, -360.0, 360.0),
        "mount": _mount(mount),
        "range": Number(100.0, 0.0, 1000.0, open_low=True),
    })


SENSOR_SCHEMA = Section({
    # fov: horizontal field of view in degrees; yaw: degrees counter-clockwise from the ego's heading;
    # range: metres beyond which actors are not drawn and the ground fades into haze.
    "front": _camera(224, 224, 100.0, 0.0, _ROOF_FRONT),
    "left": _camera(128, 128, 100.0, 60.0, _ROOF_FRONT),
    "right": _camera(128, 128, 100.0, -60.0, _ROOF_FRONT),
    "rear": _camera(128, 128, 100.0, 180.0, _ROOF_REAR),
    "focus": _camera(128, 128, 30.0, 0.0, _ROOF_FRONT),
    "lidar": Section({
        "enabled": Flag(True),
        "channels": Integer(32, 1, 256),
        "elevation_min": Number(-30.0, -90.0, 90.0, open_low=True, open_high=True),  # degrees, lowest beam
        "elevation_max": Number(10.0, -90.0, 90.0, open_low=True, open_high=True),  # degrees, highest beam
        "range": Number(50.0, 0.0, 1000.0, open_low=True),  # metres, 3D distance from the mount
        "points": Integer(16384, 1, 1 << 22),  # fixed size P of the (P, 4) point array
        "azimuth_steps": Integer(720, 1, 1 << 16),  # beams per revolution and channel (0.5 deg)
        "mount": _mount((0.0, 0.0, 2.5)),
    }),
})
DEFAULT_SENSOR_CONFIG: dict[str, dict[str, Any]] = SENSOR_SCHEMA.defaults()


def resolve_config(overrides: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Defaults deep-merged with `overrides`, validated; raises ValueError on unknown keys or bad values."""
    config = SENSOR_SCHEMA.resolve(overrides, "sensor config")
    lidar = config[LIDAR_NAME]  # the highest beam must not lie below the lowest
    Number(0.0, lidar["elevation_min"], 90.0, open_high=True).check("sensor config", "lidar.elevation_max",
                                                                     lidar["elevation_max"])
    return config
