"""Config schemas: every key of a config declared once, with its default, its type and its range.

The env config (`DOSEnv`) and the sensor config (`dos_envs.sensors.config`) are both `Section`s of these
fields. `Section.resolve(overrides)` deep-merges user overrides into the defaults and checks every key, so
a bad value fails when the env is made, not steps later inside the simulation, with a `ValueError` naming
the dotted key, the value and what is allowed, e.g.

    config 'max_acceleration' must be a number in (0, 50], got nan

Why strict: a value that merely converts is a silent wrong result. `bool("false")` is True, a NaN limit
compares False with everything (a NaN timeout never fires), a float frequency breaks the integer step
ratio, a negative time limit ends every episode at its first step. So numbers must be real, finite numbers
in range (integers where a count is meant; numpy scalars are accepted and stored as Python numbers, so
configs stay JSON-serialisable), booleans must be real booleans, and a section must be a dict.
Relations between keys (e.g. simulation_frequency a multiple of policy_frequency) are checked by the owner
of the section after `resolve`.
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        return False


def _fail(where: str, key: str, expected: str, value: Any) -> None:
    raise ValueError(f"{where} '{key}' must be {expected}, got {value!r}")


@dataclass(frozen=True)
class Number:
    """A finite real number in [low, high] (or open at either end); `integer` for counts and sizes."""

    default: float
    low: float = -math.inf
    high: float = math.inf
    open_low: bool = False
    open_high: bool = False
    integer: bool = False

    def describe(self) -> str:
        if self.integer:
            return f"an integer in [{self.low}, {self.high}]"
        return "a number in " + ("(" if self.open_low else "[") + f"{self.low}, {self.high}" + (
            ")" if self.open_high else "]")

    def check(self, where: str, key: str, value: Any) -> float | int:
        kind = numbers.Integral if self.integer else numbers.Real
        ok = isinstance(value, kind) and not isinstance(value, bool) and _finite(value)
        if ok:
            ok = (value > self.low if self.open_low else value >= self.low) and (
                value < self.high if self.open_high else value <= self.high)
        if not ok:
            _fail(where, key, self.describe(), value)
        return int(value) if self.integer else float(value)


def Integer(default: int, low: int, high: int) -> Number:  # noqa: N802 (reads as a type in the schemas)
    return Number(default, low, high, integer=True)


def Positive(default: float, high: float = math.inf) -> Number:  # noqa: N802
    """A number > 0 (a rate, a duration, a distance that must not end an episode at once)."""
    return Number(default, 0.0, high, open_low=True)


@dataclass(frozen=True)
class Flag:
    """A real boolean (`True`/`False`, or a numpy bool); strings such as "false" are refused."""

    default: bool

    def check(self, where: str, key: str, value: Any) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            _fail(where, key, "true or false (a boolean)", value)
        return bool(value)


@dataclass(frozen=True)
class Choice:
    """One of a fixed set of names (an observation or reward `type`)."""

    default: str
    options: tuple[str, ...]

    def check(self, where: str, key: str, value: Any) -> str:
        if not isinstance(value, str) or value not in self.options:
            _fail(where, key, "one of " + ", ".join(repr(o) for o in self.options), value)
        return value


@dataclass(frozen=True)
class Vector:
    """A fixed-length sequence of numbers, one `Number` per component (stored as a tuple)."""

    default: tuple[float, ...]
    components: tuple[tuple[str, Number], ...]

    def check(self, where: str, key: str, value: Any) -> tuple[float, ...]:
        names = ", ".join(name for name, _ in self.components)
        if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__") or len(value) != len(
                self.components):
            _fail(where, key, f"{len(self.components)} numbers ({names})", value)
        return tuple(spec.check(where, f"{key}.{name}", v) for (name, spec), v in zip(self.components, value))


@dataclass(frozen=True)
class Section:
    """A dict of named fields (which may be sections themselves)."""

    fields: Mapping[str, Any]

    def defaults(self) -> dict[str, Any]:
        return {k: _default(spec) for k, spec in self.fields.items()}

    def resolve(self, overrides: Any, where: str = "config", key: str = "") -> dict[str, Any]:
        """The defaults deep-merged with `overrides` (None: no overrides), every key checked."""
        if overrides is None:
            overrides = {}
        if not isinstance(overrides, Mapping):
            if key:
                _fail(where, key, "a dict of options", overrides)
            raise ValueError(f"{where} must be a dict, got {overrides!r}")
        for name in overrides:
            if name not in self.fields:
                dotted = f"{key}.{name}" if key else name
                raise ValueError(f"unknown {where} key {dotted!r}; valid keys: {', '.join(self.fields)}")
        out = {}
        for name, spec in self.fields.items():
            dotted = f"{key}.{name}" if key else name
            if isinstance(spec, Section):
                out[name] = spec.resolve(overrides.get(name), where, dotted)
            else:
                out[name] = spec.check(where, dotted, overrides.get(name, spec.default))
        return out


def _default(spec: Any) -> Any:
    return spec.defaults() if isinstance(spec, Section) else spec.default
