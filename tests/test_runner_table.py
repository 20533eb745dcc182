"""The table math of `dos-bench` on hand-made episode records."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import pytest

from dos_envs.benchmark.summary import Summary, per_km, table_row


def _record(repeat: int, case: int, *, ds: float, rc: float, is_: float, km: float, success: bool = False,
            ped: int = 0, veh: int = 0, layout: int = 0, red: int = 0, blocked: bool = False, twin: bool = False,
            scenario: str = "parked_cars") -> dict[str, Any]:
    metrics = {
        "driving_score": ds, "route_completion": rc, "infraction_score": is_, "success": success,
        "driving_score_lb1": ds, "success_lb1": success,
        "distance_m": 1000.0 * km, "collisions_pedestrian": ped, "collisions_vehicle": veh,
        "collisions_layout": layout, "red_light": red, "blocked": blocked, "twin": twin,
    }
    return {"repeat": repeat, "scenario": scenario, "case": case, "seed": repeat, "twin": twin, "metrics": metrics,
            "error": None}


PARKED = [
    _record(0, 5, ds=100, rc=100, is_=1.0, km=0.5, success=True),
    _record(0, 6, ds=30, rc=50, is_=0.6, km=0.25, veh=1, red=1, blocked=True),
    _record(1, 5, ds=100, rc=100, is_=1.0, km=0.5, success=True),
    _record(1, 6, ds=50, rc=100, is_=0.5, km=0.5, ped=1, layout=1),
    {"repeat": 1, "metrics": None, "error": "Traceback ...\nRuntimeError: boom"},  # not counted
]
TURN = [_record(0, 5, ds=0, rc=10, is_=1.0, km=0.25, blocked=True, scenario="left_turn")]


def test_scenario_row_is_mean_and_std_over_repeats() -> None:
    row = table_row("#1 ParkedCars", "parked_cars", PARKED)
    assert row.episodes == 4
    # repeat 0: DS (100+30)/2 = 65, 1 collision / 0.75 km; repeat 1: DS 75, 2 collisions / 1 km
    expected = {
        "DS": (70.0, 5.0), "RC": (87.5, 12.5), "IS": (0.775, 0.025), "CR": ((4 / 3 + 2) / 2, (2 - 4 / 3) / 2),
        "Red": (2 / 3, 2 / 3), "Blocked": (2 / 3, 2 / 3), "SR": (50.0, 0.0),
    }
    for name, (mean, std) in expected.items():
        assert (row.stats[name].mean, row.stats[name].std) == (pytest.approx(mean), pytest.approx(std)), name
    assert row.stats["CR"].per_repeat == [pytest.approx(4 / 3), pytest.approx(2.0)]


def test_all_row_pools_scenarios_per_repeat() -> None:
    row = table_row("all", "all", PARKED + TURN)
    # repeat 0 pools 3 routes over 1 km: DS 130/3, CR 1/km, Blocked 2/km, SR 1/3; repeat 1 is parked only.
    assert row.stats["DS"].per_repeat == [pytest.approx(130 / 3), pytest.approx(75.0)]
    assert (row.stats["CR"].mean, row.stats["CR"].std) == (pytest.approx(1.5), pytest.approx(0.5))
    assert (row.stats["Blocked"].mean, row.stats["Blocked"].std) == (pytest.approx(1.0), pytest.approx(1.0))
    assert row.stats["SR"].per_repeat == [pytest.approx(100 / 3), pytest.approx(50.0)]


def test_pair_scoring_counts_a_case_only_when_it_and_its_twin_succeed() -> None:
    """Case 5 passes both members, case 6 only its hazard member (blanket caution failed its twin), case 7 only
    its twin (the hazard hit it): the pair SR is 1 of 3; each member's SR and the LB1.0 columns (hazard members
    only) are shown beside it; DS averages both members."""
    records = [
        _record(0, 5, ds=100, rc=100, is_=1.0, km=0.2, success=True),
        _record(0, 5, ds=100, rc=100, is_=1.0, km=0.2, success=True, twin=True),
        _record(0, 6, ds=100, rc=100, is_=1.0, km=0.2, success=True),
        _record(0, 6, ds=70, rc=100, is_=0.7, km=0.2, twin=True),
        _record(0, 7, ds=50, rc=100, is_=0.5, km=0.2, ped=1),
        _record(0, 7, ds=100, rc=100, is_=1.0, km=0.2, success=True, twin=True),
    ]
    row = table_row("#1 ParkedCars", "parked_cars", records)
    assert row.episodes == 6
    assert row.stats["SR"].mean == pytest.approx(100 / 3)
    assert row.stats["SR_hazard"].mean == pytest.approx(200 / 3)
    assert row.stats["SR_twin"].mean == pytest.approx(200 / 3)
    assert row.stats["SR_LB1"].mean == pytest.approx(200 / 3)
    assert row.stats["DS_LB1"].mean == pytest.approx(250 / 3)  # the hazard members alone
    assert row.stats["DS"].mean == pytest.approx(520 / 6)


def test_pairs_of_procedural_variants_are_told_apart_by_their_seed() -> None:
    records = [_record(0, None, ds=100, rc=100, is_=1.0, km=0.2, success=seed == 1, twin=twin)
               for seed in (1, 2) for twin in (False, True)]
    for record, seed in zip(records, (1, 1, 2, 2)):
        record["seed"] = seed
    assert table_row("x", "x", records).stats["SR"].mean == pytest.approx(50.0)


def test_rates_without_distance() -> None:
    assert per_km(3, 500.0) == pytest.approx(6.0)
    assert math.isnan(per_km(0, 0.0))
    assert per_km(1, 0.0) == math.inf


def test_table_and_files(tmp_path: Path) -> None:
    rows = [table_row("#1 ParkedCars", "parked_cars", PARKED), table_row("all", "all", PARKED)]
    rows.append(table_row("#2 X", "x", []))
    summary = Summary(agent="expert", privileged=True, rows=rows, errors=[], out_dir=tmp_path)
    lines = summary.table().splitlines()
    assert lines[0].split() == ["Scenario", "DS", "RC", "IS", "CR", "Red", "Blocked", "SR", "SR_hazard", "SR_twin",
                                "DS_LB1", "SR_LB1", "Privileged"]
    # the records' LB1.0 scores equal their DOS ones here: the LB1.0 columns repeat DS and SR; no twins ran
    assert lines[2].startswith("#1 ParkedCars  70.0 ± 5.0  87.5 ± 12.5")
    assert lines[2].split()[-14:] == ["50.0", "±", "0.0", "50.0", "±", "0.0", "-", "70.0", "±", "5.0", "50.0", "±",
                                      "0.0", "yes"]
    assert "1.67 ± 0.33" in lines[2]
    assert lines[4].split()[2:] == ["-"] * 11 + ["yes"]  # a scenario with no finished episode

    summary.write()
    with open(tmp_path / "summary.csv") as file:
        csv_rows = list(csv.DictReader(file))
    assert [r["scenario"] for r in csv_rows] == ["parked_cars", "all", "x"]
    assert float(csv_rows[0]["DS_mean"]) == pytest.approx(70.0) and float(csv_rows[0]["DS_std"]) == pytest.approx(5.0)
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["rows"][2]["stats"]["DS"]["mean"] is None  # NaN is written as null
