"""Semantic colours of the camera renders and LiDAR reflectivities: the one place that defines them.

Colours follow the spirit of the CARLA/Cityscapes palette, adjusted so that every class the agent must tell
apart (moving vs parked cars, light states vs pedestrians) has a distinct hue.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from dos_envs.simulation.scene import Actors, ActorKind, Ground, LightState


class Look(IntEnum):
    """What a rendered actor pixel shows (actor kind refined by parked flag and lamp part)."""

    CAR = 0
    TRUCK = 1
    PEDESTRIAN = 2
    POLE = 3  # traffic-light pole below the lamp box
    STOP_SIGN_POLE = 4
    STOP_SIGN = 5  # the sign plate on top of its pole
    PARKED_CAR = 6
    LAMP_OFF = 7  # lamp box of a light whose state is NONE
    LAMP_RED = 8
    LAMP_YELLOW = 9
    LAMP_GREEN = 10


ACTOR_COLOURS = np.array(
    [
        (40, 70, 230),  # car
        (0, 160, 160),  # truck
        (220, 20, 60),  # pedestrian
        (153, 153, 153),  # traffic-light pole
        (153, 153, 153),  # stop-sign pole
        (255, 130, 0),  # stop-sign plate
        (150, 110, 210),  # parked car
        (70, 70, 70),  # lamp off
        (255, 0, 0),  # lamp red
        (255, 220, 0),  # lamp yellow
        (0, 230, 0),  # lamp green
    ],
    dtype=np.uint8,
)
EMISSIVE = np.zeros(len(Look), dtype=bool)  # lamps glow: drawn in their exact state colour at any distance
EMISSIVE[[Look.LAMP_RED, Look.LAMP_YELLOW, Look.LAMP_GREEN]] = True

GROUND_COLOURS = np.zeros((len(Ground), 3), dtype=np.uint8)
GROUND_COLOURS[Ground.OFFROAD] = (110, 140, 90)
GROUND_COLOURS[Ground.ROAD] = (128, 64, 128)
GROUND_COLOURS[Ground.LANE_MARK] = (157, 234, 50)
GROUND_COLOURS[Ground.SIDEWALK] = (244, 35, 232)
GROUND_COLOURS[Ground.STOP_LINE] = (255, 255, 255)
GROUND_COLOURS[Ground.CROSSWALK] = (200, 200, 200)
GROUND_COLOURS[Ground.PARKING] = (90, 90, 120)

SKY_COLOUR = np.array((70, 130, 180), dtype=np.uint8)
HAZE_COLOUR = np.array((150, 160, 170), dtype=np.uint8)  # ground beyond the camera's range

LAMP_BOX_HEIGHT = 1.0  # metres at the top of a traffic-light box drawn as its lamp
SIGN_PLATE_HEIGHT = 0.75  # metres at the top of a stop-sign box drawn as its plate

# LiDAR reflectivity in [0, 1] (returned as intensity): paint and metal return more than asphalt.
ACTOR_REFLECTIVITY = np.array([0.6, 0.5, 0.3, 0.7, 0.7, 0.9, 0.6, 0.7, 0.7, 0.7, 0.7], dtype=np.float32)
GROUND_REFLECTIVITY = np.zeros(len(Ground), dtype=np.float32)
GROUND_REFLECTIVITY[[Ground.OFFROAD, Ground.ROAD, Ground.LANE_MARK, Ground.SIDEWALK]] = (0.1, 0.15, 0.8, 0.3)
GROUND_REFLECTIVITY[[Ground.STOP_LINE, Ground.CROSSWALK, Ground.PARKING]] = (0.85, 0.8, 0.15)

_BODY_LOOK = np.array([Look.CAR, Look.TRUCK, Look.PEDESTRIAN, Look.POLE, Look.STOP_SIGN_POLE], dtype=np.int64)
_LAMP_LOOK = np.array([Look.LAMP_OFF, Look.LAMP_RED, Look.LAMP_YELLOW, Look.LAMP_GREEN], dtype=np.int64)


@dataclass
class ActorLooks:
    """Per box: its body look, the look of its top part (lamp, sign plate) and the height where that starts."""

    body: np.ndarray  # (M,) int64, Look
    top: np.ndarray  # (M,) int64, Look
    top_from: np.ndarray  # (M,) float64, metres above ground (inf: no top part)

    def at(self, box: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Look of surface points on boxes `box` at heights `z`."""
        return np.where(z >= self.top_from[box], self.top[box], self.body[box])


def actor_looks(actors: Actors, index: np.ndarray) -> ActorLooks:
    """The looks of actors[index]."""
    kind = actors.kind[index].astype(np.int64)
    body = _BODY_LOOK[kind]
    body = np.where(actors.parked[index] & (kind == ActorKind.CAR), Look.PARKED_CAR, body)
    height = actors.height[index]
    top = body.copy()
    top_from = np.full(index.shape, np.inf)
    is_light = kind == ActorKind.TRAFFIC_LIGHT
    state = np.clip(actors.light_state[index].astype(np.int64), LightState.NONE, LightState.GREEN)
    top[is_light] = _LAMP_LOOK[state[is_light]]
    top_from[is_light] = height[is_light] - LAMP_BOX_HEIGHT
    is_sign = kind == ActorKind.STOP_SIGN
    top[is_sign] = Look.STOP_SIGN
    top_from[is_sign] = height[is_sign] - SIGN_PLATE_HEIGHT
    return ActorLooks(body, top, top_from)


def shaded_table(colours: np.ndarray, levels: int, darkest: float) -> np.ndarray:
    """(classes, levels, 3) uint8: each colour at brightness from 1 (level 0) down to `darkest`."""
    scale = np.linspace(1.0, darkest, levels)[None, :, None]
    return np.clip(colours[:, None, :].astype(np.float64) * scale + 0.5, 0, 255).astype(np.uint8)
