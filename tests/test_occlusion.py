"""Occlusion really happens: each hazard is hidden from every sensor for >= 1 s of the 3 s before it enters
the ego's path; #1/#3 hazards were seen earlier (intermittent), #2/#4 hazards never (constant).
A sample of cases here; `benchmarks/occlusion_report.py` reports all 100."""
from __future__ import annotations

import gymnasium as gym
import pytest

import dos_envs
from dos_envs.analysis.occlusion import measure
from experts.baselines import VisibleRulesAgent

INTERMITTENT = {"parked_cars", "left_turn"}
SAMPLE_CASES = (2, 11)


@pytest.mark.parametrize("scenario", dos_envs.SCENARIOS)
@pytest.mark.parametrize("case", SAMPLE_CASES)
def test_hazard_is_hidden_before_it_enters_the_path(scenario, case):
    agent = VisibleRulesAgent()
    env = gym.make(dos_envs.SCENARIOS[scenario][0], config=agent.env_config)
    record = measure(env, agent, case=case)
    assert record.enter_time is not None, "the hazard never entered the ego's path"
    assert record.hidden_in_window >= 1.0, f"hidden only {record.hidden_in_window:.1f} s of the 3 s window"
    assert record.seen_before_window == (scenario in INTERMITTENT)
