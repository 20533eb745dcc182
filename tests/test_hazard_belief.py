"""`diagnostics/hazard_belief.py`'s readings at a spot: the strongest object centre near it, whatever its size; the recalled heat
near it."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import torch

from reasonnet_agent import get_config

SCRIPT = Path(__file__).resolve().parents[1] / "diagnostics" / "hazard_belief.py"


def load_script():
    spec = importlib.util.spec_from_file_location("hazard_belief", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def add_object(bev: torch.Tensor, cfg, cell_x: float, cell_y: float, heat: float, length: float, width: float,
               dy: float = 0.0) -> None:
    """One object centre in the cell of the ego-frame point (cell_x, cell_y) of an (8, H, W) BEV map, `dy` metres
    left of that cell's centre."""
    row, col = int((cell_x + cfg.bev_back) // cfg.bev_resolution), int((cell_y + cfg.bev_w * cfg.bev_resolution / 2) // cfg.bev_resolution)
    bev[0, row, col], bev[2, row, col], bev[3, row, col], bev[4, row, col], bev[6, row, col] = heat, dy, length, width, 1.0


def test_the_strongest_object_centre_near_the_spot_counts_whatever_its_size():
    belief, cfg = load_script(), get_config("cpu")
    bev = torch.zeros(8, cfg.bev_h, cfg.bev_w)
    assert belief.spot_heat(bev, np.array([20.3, -5.2]), cfg, 1.5) == 0.0
    add_object(bev, cfg, 20.0, -5.0, 0.4, 0.6, 0.5)  # a pedestrian
    add_object(bev, cfg, 20.0, -3.0, 0.7, 4.5, 1.8, dy=-1.5)  # drawn as a car, 1.2 m away (two cells over)
    add_object(bev, cfg, 26.0, -5.0, 0.9, 5.2, 2.0)  # a van 6 m away
    assert belief.spot_heat(bev, np.array([20.3, -5.2]), cfg, 1.5) == np.float32(0.7)
    assert belief.spot_heat(bev, np.array([20.3, -5.2]), cfg, 0.8) == np.float32(0.4)
    assert belief.spot_heat(bev, np.array([14.0, -5.2]), cfg, 1.5) == 0.0


def test_the_recalled_heat_near_a_spot_is_its_hottest_pixel_within_the_radius_and_none_outside_the_grid():
    belief, cfg = load_script(), get_config("cpu")
    recalled = torch.zeros(1, 1, cfg.bev_h, cfg.bev_w)
    row, col = belief.spot_cell(np.array([20.3, -5.2]), cfg)
    recalled[0, 0, row + 1, col] = 0.3  # a metre ahead of the spot
    recalled[0, 0, row + 4, col] = 0.9  # four metres ahead
    assert belief.recalled_near(recalled, np.array([20.3, -5.2]), cfg, 1.5) == np.float32(0.3)
    assert belief.recalled_near(recalled, np.array([20.3, -5.2]), cfg, 4.0) == np.float32(0.9)
    assert belief.recalled_near(recalled, np.array([14.0, -5.2]), cfg, 1.5) == 0.0
    assert belief.recalled_near(recalled, np.array([40.0, -5.2]), cfg, 1.5) is None
    assert belief.recalled_near(None, np.array([20.3, -5.2]), cfg, 1.5) is None
