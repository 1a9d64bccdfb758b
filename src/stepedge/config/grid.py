"""The dictionary's grid and its rendering (config sections ``grid``, ``render``, ``export``), and the
spacings the studies lay their axes out with."""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from stepedge.config.errors import ConfigError
from stepedge.config.schema import Section

__all__ = ["Grid", "RenderSettings", "ExportSettings", "logit_space", "geometric_space", "sheet_thicknesses_mm"]


@dataclass(frozen=True, kw_only=True)
class Grid(Section):
    """The dictionary's sampling of the volume parameter space (paper Sect. 5.3), axes in the store's
    order (t, g, mu, alpha). ``t_mm`` is the sample sheet's thicknesses when the config gives none, and
    empty when there is no sheet either (:func:`stepedge.config.loading.load_config`)."""

    SECTION: ClassVar[str] = "grid"
    t_mm: tuple[float, ...]
    g: tuple[float, ...]
    mu_per_mm: tuple[float, ...]
    alpha: tuple[float, ...]

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return (len(self.t_mm), len(self.g), len(self.mu_per_mm), len(self.alpha))

    @property
    def size(self) -> int:
        return math.prod(self.shape)


def sheet_thicknesses_mm(samples: str | Path) -> tuple[float, ...]:
    """The distinct thicknesses of a sample sheet's ``thickness_mm`` column, ascending: the dictionary's
    ``grid.t_mm`` when the config gives none, so that every sample is rendered at its measured thickness.

    Only the column is read here; a value that is no positive number is skipped and reported with the
    rest of the sheet's problems when the sheet is loaded (:func:`stepedge.formats.sheets.load_sample_sheet`).

    Raises
    ------
    ConfigError
        A sheet without a ``thickness_mm`` column or without a positive thickness.
    """
    path = Path(samples)
    with path.open(newline="", encoding="utf-8-sig") as fh:
        rows = [r for r in csv.reader(fh, delimiter="\t") if r and not r[0].lstrip().startswith("#")]
    header = [h.strip() for h in rows[0]] if rows else []
    if "thickness_mm" not in header:
        raise ConfigError(
            f"grid.t_mm: not given, and the sample sheet {path} has no thickness_mm column to take the "
            "thicknesses from (a tab-separated header: material, thickness_mm, capture, path)"
        )
    col = header.index("thickness_mm")
    found = set()
    for r in rows[1:]:
        try:
            t = float(r[col])
        except (IndexError, ValueError):
            continue
        if math.isfinite(t) and t > 0:
            found.add(t)
    if not found:
        raise ConfigError(f"grid.t_mm: not given, and the sample sheet {path} holds no positive thickness_mm")
    return tuple(sorted(found))


#: render keys that only one of the integrators reads
_VOLPATH_ONLY = ("spp", "spp_per_pass")
_FAST_ONLY = ("paths_per_set", "passes", "rr_depth")


@dataclass(frozen=True, kw_only=True)
class RenderSettings(Section):
    SECTION: ClassVar[str] = "render"
    variant: str
    integrator: str
    spp: int
    spp_per_pass: int
    max_depth: int
    seed: int
    shard_size: int
    threads: int
    paths_per_set: int
    passes: int
    rr_depth: int

    def determining(self) -> dict[str, Any]:
        """The settings that determine a record's bytes (not shard_size, not threads, not the other
        integrator's keys)."""
        d = dataclasses.asdict(self)
        d.pop("shard_size")
        d.pop("threads")
        for key in _FAST_ONLY if self.integrator == "volpath" else _VOLPATH_ONLY:
            d.pop(key)
        return d


@dataclass(frozen=True, kw_only=True)
class ExportSettings(Section):
    SECTION: ClassVar[str] = "export"
    scene_unit_mm: float


def logit_space(lo: float, hi: float, n: int) -> tuple[float, ...]:
    """``n`` albedos from ``lo`` to ``hi`` evenly spaced in logit(alpha) (dense towards alpha = 1),
    rounded to 6 significant digits."""
    if n == 1:
        return (float(lo),)
    z = np.linspace(math.log(lo / (1 - lo)), math.log(hi / (1 - hi)), n)
    return tuple(float(f"{v:.6g}") for v in 1.0 / (1.0 + np.exp(-z)))


def geometric_space(lo: float, hi: float, n: int) -> tuple[float, ...]:
    """``n`` values from ``lo`` to ``hi`` evenly spaced in log, rounded to 5 significant digits."""
    if n == 1:
        return (float(lo),)
    return tuple(float(f"{v:.5g}") for v in np.geomspace(lo, hi, n))
