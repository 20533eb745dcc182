"""`diagnostics/hazard_belief.py`'s reading of the BEV map at a hazard: only an object of the hazard's size counts."""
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


def bev_with_object(cfg, x: float, y: float, heat: float, length: float, width: float) -> torch.Tensor:
    """An (8, H, W) BEV map with one object centre at the ego-frame cell of (x, y)."""
    bev = torch.zeros(8, cfg.bev_h, cfg.bev_w)
    row, col = int((x + cfg.bev_back) // cfg.bev_resolution), int((y + cfg.bev_w * cfg.bev_resolution / 2) // cfg.bev_resolution)
    bev[0, row, col], bev[3, row, col], bev[4, row, col], bev[6, row, col] = heat, length, width, 1.0
    return bev


def test_the_heat_of_an_object_of_the_hazards_size_near_it_counts_and_a_van_beside_it_does_not():
    belief, cfg = load_script(), get_config("cpu")
    pedestrian = np.array([0.5, 0.5])
    ped = bev_with_object(cfg, 20.0, -5.0, 0.7, 0.6, 0.5)
    assert belief.hazard_heat(ped, np.array([20.3, -5.2]), pedestrian, cfg, 2.0) == np.float32(0.7)
    assert belief.hazard_heat(ped, np.array([25.0, -5.2]), pedestrian, cfg, 2.0) == 0.0  # too far from it
    van = bev_with_object(cfg, 20.0, -4.0, 0.9, 5.2, 2.0)
    assert belief.hazard_heat(van, np.array([20.3, -5.2]), pedestrian, cfg, 2.0) == 0.0
