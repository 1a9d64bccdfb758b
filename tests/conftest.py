"""Shared fixtures: tiny configurations that render in a second or two."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from stepedge.config import Config, load_config

#: A grid of 2 x 1 x 2 x 2 = 8 records with few samples: fast, for plumbing tests only.
TINY: dict[str, Any] = {
    "samples": None,
    "calibration_sheet": None,
    "grid": {"mu_per_mm": [2.0, 8.0], "alpha": [0.5, 0.95], "g": [0.4], "t_mm": [0.5, 1.0]},
    "render": {"spp": 32, "spp_per_pass": 16, "max_depth": 64, "shard_size": 3, "seed": 7},
    "setup": {"record": {"pixels": 20}, "reflector": {"albedo_source": "config"}},
}


def tiny_data(**render: Any) -> dict[str, Any]:
    data = copy.deepcopy(TINY)
    data["render"].update(render)
    return data


@pytest.fixture
def tiny_config() -> Config:
    return load_config(tiny_data())
