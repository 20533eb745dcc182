"""Sensor-suite configuration: defaults (the paper's rig), merging of user overrides and validation.

A config is a dict with one sub-dict per sensor. Users override only what they need, e.g.
`{"front": {"width": 112, "height": 112}, "lidar": {"enabled": False}}`. Every unknown key or out-of-range
value raises `ValueError` naming the dotted key and its valid range, at construction time.
"""
from __future__ import annotations

import copy
import math
from typing import Any

from dos_envs.contract import CAMERA_NAMES, LIDAR_NAME
SENSOR_NAMES: tuple[str, ...] = (*CAMERA_NAMES, LIDAR_NAME)

_ROOF_FRONT = (1.3, 0.0, 1.6)  # camera mount relative to the ego centre (x forward, y left, z up from ground)
_ROOF_REAR = (-1.3, 0.0, 1.6)


def _camera(width: int, height: int, fov: float, yaw: float, mount: tuple[float, float, float]) -> dict[str, Any]:
    return {"enabled": True, "width": width, "height": height, "fov": fov, "yaw": yaw, "mount": mount, "range": 100.0}


DEFAULT_SENSOR_CONFIG: dict[str, dict[str, Any]] = {
    # fov: horizontal field of view in degrees; yaw: degrees counter-clockwise from the ego's heading;
    # range: metres beyond which actors are not drawn and the ground fades into haze.
    "front": _camera(224, 224, 100.0, 0.0, _ROOF_FRONT),
    "left": _camera(128, 128, 100.0, 60.0, _ROOF_FRONT),
    "right": _camera(128, 128, 100.0, -60.0, _ROOF_FRONT),
    "rear": _camera(128, 128, 100.0, 180.0, _ROOF_REAR),
    "focus": _camera(128, 128, 30.0, 0.0, _ROOF_FRONT),
    "lidar": {
        "enabled": True,
        "channels": 32,
        "elevation_min": -30.0,  # degrees, lowest beam
        "elevation_max": 10.0,  # degrees, highest beam
        "range": 50.0,  # metres, 3D distance from the mount
        "points": 16384,  # fixed size P of the (P, 4) point array
        "azimuth_steps": 720,  # beams per revolution and channel (0.5 deg)
        "mount": (0.0, 0.0, 2.5),
    },
}

_MAX_PIXELS = 4096


def _fail(key: str, expected: str, value: Any) -> None:
    raise ValueError(f"sensor config '{key}' must be {expected}, got {value!r}")


def _check_int(key: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        _fail(key, f"an integer in [{low}, {high}]", value)
    return int(value)


def _check_float(key: str, value: Any, low: float, high: float, open_low: bool = False, open_high: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > low if open_low else value >= low) and (value < high if open_high else value <= high)
    if not ok:
        brackets = ("(" if open_low else "[") + f"{low}, {high}" + (")" if open_high else "]")
        _fail(key, f"a number in {brackets}", value)
    return float(value)


def _check_mount(key: str, value: Any) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in value)
    except (TypeError, ValueError):
        _fail(key, "three numbers (x, y, z) in metres", value)
    for name, v in (("x", x), ("y", y)):
        _check_float(f"{key}.{name}", v, -10.0, 10.0)
    _check_float(f"{key}.z", z, 0.0, 10.0, open_low=True)
    return (x, y, z)


def _check_camera(name: str, cfg: dict[str, Any]) -> None:
    cfg["enabled"] = bool(cfg["enabled"])
    cfg["width"] = _check_int(f"{name}.width", cfg["width"], 1, _MAX_PIXELS)
    cfg["height"] = _check_int(f"{name}.height", cfg["height"], 1, _MAX_PIXELS)
    cfg["fov"] = _check_float(f"{name}.fov", cfg["fov"], 0.0, 180.0, open_low=True, open_high=True)
    cfg["yaw"] = _check_float(f"{name}.yaw", cfg["yaw"], -360.0, 360.0)
    cfg["range"] = _check_float(f"{name}.range", cfg["range"], 0.0, 1000.0, open_low=True)
    cfg["mount"] = _check_mount(f"{name}.mount", cfg["mount"])


def _check_lidar(cfg: dict[str, Any]) -> None:
    cfg["enabled"] = bool(cfg["enabled"])
    cfg["channels"] = _check_int("lidar.channels", cfg["channels"], 1, 256)
    low = _check_float("lidar.elevation_min", cfg["elevation_min"], -90.0, 90.0, open_low=True, open_high=True)
    cfg["elevation_min"] = low
    cfg["elevation_max"] = _check_float("lidar.elevation_max", cfg["elevation_max"], low, 90.0, open_high=True)
    cfg["range"] = _check_float("lidar.range", cfg["range"], 0.0, 1000.0, open_low=True)
    cfg["points"] = _check_int("lidar.points", cfg["points"], 1, 1 << 22)
    cfg["azimuth_steps"] = _check_int("lidar.azimuth_steps", cfg["azimuth_steps"], 1, 1 << 16)
    cfg["mount"] = _check_mount("lidar.mount", cfg["mount"])


def resolve_config(overrides: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Defaults deep-merged with `overrides`, validated; raises ValueError on unknown keys or bad values."""
    config = copy.deepcopy(DEFAULT_SENSOR_CONFIG)
    for name, sub in (overrides or {}).items():
        if name not in config:
            raise ValueError(f"unknown sensor config key '{name}'; valid keys: {', '.join(SENSOR_NAMES)}")
        if not isinstance(sub, dict):
            raise ValueError(f"sensor config '{name}' must be a dict of options, got {sub!r}")
        for key, value in sub.items():
            if key not in config[name]:
                raise ValueError(
                    f"unknown sensor config key '{name}.{key}'; valid keys: {', '.join(config[name])}"
                )
            config[name][key] = value
    for name in CAMERA_NAMES:
        _check_camera(name, config[name])
    _check_lidar(config[LIDAR_NAME])
    return config
