"""The traffic signals of a world: fixed-time plans for its lights (`TrafficSignal`) and `Signals`, what a
world's traffic control is (its plan, its stop-sign approaches) and the state of each light now."""
from __future__ import annotations

from dataclasses import dataclass, field

from dos_envs.simulation.scene import LightState


@dataclass
class TrafficSignal:
    """Fixed-time plan shared by one signal group: list of (state, duration) for each approach, cyclic."""

    plans: dict[str, list[tuple[LightState, float]]]
    offset: float = 0.0
    offsets: dict[str, float] = field(default_factory=dict)  # per approach, where it differs from `offset`
    _cycles: dict[str, float] = field(default_factory=dict, repr=False, compare=False)  # plan lengths, as asked

    @classmethod
    def north_south_first(cls, green: float = 60.0, yellow: float = 3.0, all_red: float = 1.0,
                          cross_green: float = 29.0, green_at: float = 0.0) -> "TrafficSignal":
        """Two phases, each ending in yellow and an all-red: north/south approaches green, then east/west.
        The north/south green starts at episode time `green_at` (before that, the east/west phase ends)."""
        ns_red = all_red + cross_green + yellow + all_red
        ns = [(LightState.GREEN, green), (LightState.YELLOW, yellow), (LightState.RED, ns_red)]
        ew = [(LightState.RED, green + yellow + all_red), (LightState.GREEN, cross_green),
              (LightState.YELLOW, yellow), (LightState.RED, all_red)]
        cycle = green + yellow + ns_red
        if not 0.0 <= green_at <= ns_red:
            raise ValueError(f"green_at must be in [0, {ns_red}] s, got {green_at}")
        return cls({"s": ns, "n": ns, "e": ew, "w": ew}, offset=(cycle - green_at) % cycle)

    @classmethod
    def combine(cls, signals: dict[str, "TrafficSignal"]) -> "TrafficSignal":
        """One signal for many junctions, each with its own plan: approach `a` of `signals[name]` becomes
        approach `{name}{a}` (the approach names of a `Junction` called `name`)."""
        plans, offsets = {}, {}
        for name, signal in signals.items():
            for approach, plan in signal.plans.items():
                plans[name + approach] = plan
                offsets[name + approach] = signal.offsets.get(approach, signal.offset)
        return cls(plans, offsets=offsets)

    def state(self, approach: str, t: float) -> LightState:
        plan = self.plans.get(approach)
        if not plan:
            return LightState.NONE
        cycle = self._cycles.get(approach)
        if cycle is None:  # every driver asks each step: the plan's length once
            cycle = self._cycles[approach] = sum(d for _, d in plan)
        tau = (t + self.offsets.get(approach, self.offset)) % cycle
        for state, d in plan:
            if tau < d:
                return state
            tau -= d
        return plan[-1][0]


class Signals:
    """A world's traffic control: the fixed-time plan of its lights (`plan`), the approaches that have a stop
    sign instead (`stop_sign_approaches`), and each light's state at a time, kept for the latest time asked
    since every driver asks for every stop line ahead of it at each step."""

    def __init__(self, plan: TrafficSignal, stop_sign_approaches: set[str]):
        self.plan = plan
        self.stop_sign_approaches = stop_sign_approaches
        self._states_at: tuple[float | None, dict] = (None, {})  # (time, approach -> light state then)

    def light_state(self, approach: str, now: float) -> LightState:
        """The state of `approach`'s light at time `now` (NONE where the plan has no light for it)."""
        if self._states_at[0] != now:
            self._states_at = (now, {})
        states = self._states_at[1]
        if approach not in states:
            states[approach] = self.plan.state(approach, now)
        return states[approach]
