"""The two views of the world an agent can be handed: `PrivilegedView` (ground truth) and `PerceptionView`.

The env computes one `PrivilegedView` per step and puts it in `info["privileged"]`; labels, the dataset
collector, the occlusion analysis and the privileged expert read it. A non-privileged agent never sees it:
`dos_envs.agent.agent_info` hands such an agent the `PerceptionView` derived from it, which holds

- the actors the ego's sensors see now (the `visible` flags of the same ray caster that renders the cameras
  and the LiDAR), with the ground-truth `parked` and `hazard` flags cleared: nothing a sensor cannot show;
- the light state of the next stop line only while that stop line's traffic light is visible;
- the ego and navigation measurements: speed, route, progress, command, target point, the distances to the
  junction and the next stop line, whether that stop line has a stop sign, and the route's free-flow speed.

Map knowledge: the route, its stop lines and junction, the stop sign's presence at a stop line and the
route's speed (`free_speed`) are navigation data a real car has from its map, whatever its sensors see, so
the perception view keeps them. A light's *state* changes and can only be seen, so it is gated by visibility.

Both views are frozen dataclasses with the same field names for what they share, so a planner written
against those attributes (the expert's `RuleAgent.plan`) runs on either. `view["scene"]` (mapping-style
access) still works, for scripts written when `info["privileged"]` was a dict.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from dos_envs.simulation.scene import LightState, Scene, fields_equal

if TYPE_CHECKING:  # Path imports highway-env; the views only pass it through
    from dos_envs.simulation.path import Path


class _View:
    """Mapping-style read access, `view["scene"]` = `view.scene` (an unknown name raises KeyError), and
    value equality (Gymnasium's env checker compares infos step by step)."""

    __eq__ = fields_equal

    def __getitem__(self, key: str) -> Any:
        try:
            return getattr(self, key)
        except AttributeError:
            raise KeyError(key) from None


@dataclass(frozen=True, eq=False, kw_only=True)
class _Measurements(_View):
    """The ego and navigation measurements both views share (world frame, metres, seconds)."""

    ego_speed: float  # [m/s]
    route: Path  # the planned route (navigation)
    route_s: float  # the ego's progress along `route` [m]
    target_point: np.ndarray  # (2,) the route point `target_lookahead` ahead, ego frame (x forward, y left)
    command: int  # index into dos_envs.contract.COMMANDS
    junction_distance: float  # along the route to the junction's start [m], inf on a plain street
    stop_line_distance: float  # from the ego's front to the next stop line not yet crossed [m], inf if none
    stop_sign: bool  # that stop line is a stop sign's and lies within 30 m (map knowledge)
    free_speed: float  # the route's free-flow speed [m/s] (map knowledge)


@dataclass(frozen=True, eq=False, kw_only=True)
class PrivilegedView(_Measurements):
    """Ground truth for privileged agents and labels: every actor, hidden ones included, with the scenario's
    `parked` and `hazard` flags, and the true state of the next stop line's light.

    `visible` (per actor of `scene`, True when some enabled sensor's ray hits it) costs a full ray cast when
    the env renders no sensor, so it is computed on first access from `visibility`."""

    scene: Scene  # every actor, hidden ones included
    light_state: int  # LightState of the next stop line's light within 60 m, else NONE
    light_id: int | None  # the actor id of that light (None: no light governs the next stop line)
    visibility: Callable[[], np.ndarray] = field(repr=False, compare=False)  # computes `visible` (a ray cast)

    @cached_property
    def visible(self) -> np.ndarray:
        """(N,) bool over `scene.actors`: seen by the ego's sensors at this step."""
        return np.asarray(self.visibility(), dtype=bool).reshape(len(self.scene.actors))

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (a vector env's worker sends its info to the learner) with `visible` computed: the ray
        caster behind `visibility` stays in the worker."""
        state = dict(self.__dict__)
        state["visible"] = self.visible
        state["visibility"] = _Known(state["visible"])
        return state


@dataclass(frozen=True)
class _Known:
    """A `visibility` that was already computed."""

    flags: np.ndarray

    def __call__(self) -> np.ndarray:
        return self.flags


@dataclass(frozen=True, eq=False, kw_only=True)
class PerceptionView(_Measurements):
    """What a non-privileged agent may know (see the module docstring): `scene.actors` are the actors seen
    now, with `parked` and `hazard` all False; `light_state` is NONE unless the next stop line's light is
    among them."""

    scene: Scene  # the actors seen now
    light_state: int  # LightState, or NONE while the light is hidden

    @classmethod
    def of(cls, truth: PrivilegedView) -> PerceptionView:
        """The perception view of `truth`: its visible actors, flags cleared, light gated by visibility."""
        visible = truth.visible
        seen = truth.scene.actors.subset(visible)
        seen.parked = np.zeros_like(seen.parked)
        seen.hazard = np.zeros_like(seen.hazard)
        light_seen = truth.light_id is not None and bool(np.isin(truth.light_id, seen.id))
        shared = {f.name: getattr(truth, f.name) for f in dataclasses.fields(_Measurements)}
        return cls(**shared, scene=dataclasses.replace(truth.scene, actors=seen),
                   light_state=truth.light_state if light_seen else int(LightState.NONE))
