"""Occlusion really happens: each hazard is hidden from every sensor for >= 1 s of the 3 s before it enters
the ego's path; #1/#3 hazards were seen earlier (intermittent), #2/#4 hazards never (constant).
A sample of cases here; `diagnostics/occlusion_report.py` reports all 100."""
from __future__ import annotations

import gymnasium as gym
import pytest

import dos_envs
from dos_envs.analysis.occlusion import measure
from experts.baselines import VisibleRulesAgent

INTERMITTENT = {"parked_cars", "left_turn"}
SAMPLE_CASES = (2, 13)  # 13: a stop-sign case of #3


def _assert_hidden_before_entry(scenario: str, case: int) -> None:
    agent = VisibleRulesAgent()
    env = gym.make(dos_envs.SCENARIOS[scenario][0], config=agent.env_config)
    record = measure(env, agent, case=case)
    assert record.enter_time is not None, "the hazard never entered the ego's path"
    assert record.hidden_in_window >= 1.0, f"hidden only {record.hidden_in_window:.1f} s of the 3 s window"
    assert record.seen_before_window == (scenario in INTERMITTENT)
    if scenario == "parked_cars":  # seen where a BEV-grid memory can hold it (the scene's design, envs/parked_cars.py)
        assert record.seen_in_grid > 0


@pytest.mark.parametrize("scenario", dos_envs.SCENARIOS)
@pytest.mark.parametrize("case", SAMPLE_CASES)
def test_hazard_is_hidden_before_it_enters_the_path(scenario, case):
    _assert_hidden_before_entry(scenario, case)


@pytest.mark.parametrize("case", (8, 19))
def test_the_left_turn_car_meets_an_ego_that_eases_off_in_its_turn_and_speeds_up_again(case):
    """In these #3 cases `visible` eases off early in its turn, then speeds up: the car, adapting for as long
    as it is hidden, still meets it (a car that committed once the ego seemed to keep its pace fell behind).
    Case 23 was a third: since the car is placed for a harder launch (design §2), it comes into view in the
    box while `visible` stands at its stop sign, which then waits for it (the one #3 case of 25 whose car
    never enters `visible`'s path, `diagnostics/occlusion_report.py`)."""
    _assert_hidden_before_entry("left_turn", case)


def test_dashboard_auto_step_is_the_last_hidden_frame_before_entry():
    from types import SimpleNamespace

    import numpy as np

    from dos_envs.tools.dashboard import occlusion_step

    hazard = np.array([False, True])
    scenes = [SimpleNamespace(actors=SimpleNamespace(hazard=hazard))] * 30
    seen = [np.array([True, v]) for v in [True] * 5 + [False] * 10 + [True] * 15]  # hidden at steps 5-14
    assert occlusion_step(scenes, seen, entered=20) == 14
    assert occlusion_step(scenes, seen, entered=4) == 0  # never hidden before entry: 1 s earlier, clipped
    assert occlusion_step(scenes, seen, entered=None) == 15  # never entered: mid-episode


def test_dashboard_pair_gif_shows_case_and_twin_side_by_side(tmp_path, capsys):
    from PIL import Image

    from dos_envs.tools.dashboard import main

    out = tmp_path / "pair.gif"
    main(["--scenario", "parked_cars", "--case", "5", "--video", "--pair", "--steps", "0:6", "--out", str(out)])
    gif = Image.open(out)
    assert gif.n_frames == 2  # steps 0 and 3
    single = tmp_path / "case.png"
    main(["--scenario", "parked_cars", "--case", "5", "--step", "0", "--out", str(single)])
    assert gif.width == 2 * (Image.open(single).width // 2)
    with pytest.raises(SystemExit):
        main(["--scenario", "parked_cars", "--pair"])
    assert "--pair makes a GIF: add --video" in capsys.readouterr().err
