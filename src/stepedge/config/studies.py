"""Settings of the studies: the setup-sensitivity study (config ``robustness``) and the planning of
samples (config ``planning``)."""

from __future__ import annotations

import copy
import dataclasses
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from stepedge.config.bands import DEFAULT_BANDS
from stepedge.config.errors import ConfigError
from stepedge.config.grid import RenderSettings, geometric_space, logit_space
from stepedge.config.schema import Section, build_record, check_increasing, validated_section

__all__ = [
    "RobustnessTarget",
    "ROBUSTNESS_LAYOUTS",
    "RobustnessSettings",
    "robustness_settings",
    "ExpectedRange",
    "PlanningRegion",
    "PlanningNoise",
    "PlanningSettings",
    "planning_settings",
]


@dataclass(frozen=True, kw_only=True)
class RobustnessTarget:
    mode: str
    distance: float
    noise_sigma: float


#: The robustness study's two layouts (``robustness.size``); explicit keys of the section override them.
#: demo: 4 t x 5 mu x 5 alpha = 100 base records (~1.5k profiles), about 1-2 minutes on 2 cores.
#: paper: 4 t x 25 mu x 20 alpha = 2000 base records, 30k profiles in all, like the paper's study.
ROBUSTNESS_LAYOUTS: Mapping[str, Mapping[str, Any]] = types.MappingProxyType(
    {
        "demo": {"mu": (1.0, 30.0, 5), "alpha": (0.5, 0.999, 5), "paths_per_set": 131072, "passes": 4},
        "paper": {"mu": (1.0, 30.0, 25), "alpha": (0.5, 0.9995, 20), "paths_per_set": 262144, "passes": 16},
    }
)


@dataclass(frozen=True, kw_only=True)
class RobustnessSettings:
    """The setup-sensitivity study (config section ``robustness``, Sect. 6.1, Fig. 11), with the
    layout's values in place of the section's nulls and ``render.seed`` as the default seed."""

    SECTION: ClassVar[str] = "robustness"
    size: str
    g: float
    t_mm: tuple[float, ...]
    mu_per_mm: tuple[float, ...]
    alpha: tuple[float, ...]
    paths_per_set: int
    passes: int
    seed: int
    perturbed: tuple[str, ...]
    deltas: Mapping[str, float]
    reflector_roughness_base: float | None
    #: "measured": the row's base albedo is solved again at every roughness; "base": held fixed
    reflector_roughness_holds: str
    noise_correction: bool
    target: RobustnessTarget

    @classmethod
    def from_section(cls, section: Mapping[str, Any] | None = None, *, render_seed: int = 1) -> RobustnessSettings:
        """The study's settings from a (partial) section; ``render_seed`` stands in for ``render.seed``."""
        return robustness_settings(validated_section(cls.SECTION, section), render_seed)

    @property
    def n_records(self) -> int:
        """Base records of the study (every one has up to 14 differential profiles)."""
        return len(self.t_mm) * len(self.mu_per_mm) * len(self.alpha)

    def fast_settings(self, render: RenderSettings) -> RenderSettings:
        return dataclasses.replace(render, integrator="fast", paths_per_set=self.paths_per_set, passes=self.passes)

    def thickness_label(self, t_mm: float) -> str:
        """The label of a thickness in file names and wildcards (``f"{t:g}"``)."""
        return f"{t_mm:g}"

    def thickness_of(self, label: str) -> float:
        """The configured thickness whose label is ``label`` (the rule's wildcard)."""
        for t in self.t_mm:
            if self.thickness_label(t) == str(label):
                return t
        raise ConfigError(f"robustness.t_mm: thickness {label!r} is not one of {list(self.t_mm)}")


@dataclass(frozen=True, kw_only=True)
class ExpectedRange:
    """One expected region of a channel's parameters (an item of ``planning.ranges``): ``mu_per_mm`` and
    ``alpha`` as (lo, hi); ``name`` labels it in the plan (the channel when None)."""

    channel: str
    name: str | None
    mu_per_mm: tuple[float, float]
    alpha: tuple[float, float]

    @property
    def label(self) -> str:
        return self.name if self.name else self.channel


@dataclass(frozen=True, kw_only=True)
class PlanningRegion(Section):
    """The expected region of every band when ``planning.ranges`` is empty (``planning.region``)."""

    SECTION: ClassVar[str] = "planning.region"
    mu_per_mm: tuple[float, float]
    alpha: tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class PlanningNoise(Section):
    """The camera's noise on a measured profile (``planning.noise``)."""

    SECTION: ClassVar[str] = "planning.noise"
    sd_reflectance: float
    sd_relative: float


@dataclass(frozen=True, kw_only=True)
class PlanningSettings(Section):
    """Planning the samples before printing them (config section ``planning``, :mod:`stepedge.studies.planning`)."""

    SECTION: ClassVar[str] = "planning"
    source: str
    ranges: tuple[ExpectedRange, ...]
    region: PlanningRegion
    table1: str
    records: str
    thicknesses_mm: tuple[float, ...]
    max_thicknesses: int
    g: float
    noise: PlanningNoise
    paths_per_set: int
    passes: int
    robustness: bool

    @classmethod
    def from_section(cls, section: Mapping[str, Any] | None = None) -> PlanningSettings:
        return planning_settings(validated_section(cls.SECTION, section), DEFAULT_BANDS)


def robustness_settings(section: Mapping[str, Any], render_seed: int) -> RobustnessSettings:
    s = dict(section)
    layout = ROBUSTNESS_LAYOUTS[s["size"]]
    if s["mu_per_mm"] is None:
        s["mu_per_mm"] = geometric_space(*layout["mu"])
    if s["alpha"] is None:
        s["alpha"] = logit_space(*layout["alpha"])
    for key in ("paths_per_set", "passes"):
        if s[key] is None:
            s[key] = layout[key]
    if s["seed"] is None:
        s["seed"] = render_seed
    for name in ("mu_per_mm", "alpha", "t_mm"):
        check_increasing(f"robustness.{name}", list(s[name]))
    if s["paths_per_set"] % s["passes"]:
        raise ConfigError(
            f"robustness.paths_per_set ({s['paths_per_set']}) must be a multiple of robustness.passes ({s['passes']})"
        )
    return build_record(RobustnessSettings, s, "robustness")


def planning_settings(section: Mapping[str, Any], bands: Sequence[str]) -> PlanningSettings:
    """The planning section as a record, with the checks its schema cannot express (each naming its key);
    no ``ranges``: one for every band of ``bands`` over ``region``."""
    s = copy.deepcopy(dict(section))
    check_increasing("planning.thicknesses_mm", list(s["thicknesses_mm"]))
    if s["max_thicknesses"] > len(s["thicknesses_mm"]):
        s["max_thicknesses"] = len(s["thicknesses_mm"])
    for key in ("mu_per_mm", "alpha"):
        lo, hi = s["region"][key]
        if not lo <= hi:
            raise ConfigError(f"planning.region.{key}: [lo, hi] needs lo <= hi, got [{lo}, {hi}]")
    if not s["ranges"]:
        s["ranges"] = [{"channel": b, "name": None, **copy.deepcopy(s["region"])} for b in bands]
    for i, r in enumerate(s["ranges"]):
        r.setdefault("name", None)
        if r["channel"] not in bands:
            raise ConfigError(f"planning.ranges.{i}.channel: {r['channel']!r} is not one of the bands {list(bands)}")
        for key in ("mu_per_mm", "alpha"):
            lo, hi = r[key]
            if not lo <= hi:
                raise ConfigError(f"planning.ranges.{i}.{key}: [lo, hi] needs lo <= hi, got [{lo}, {hi}]")
    labels = [r["name"] or r["channel"] for r in s["ranges"]]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ConfigError(f"planning.ranges: two ranges are labelled {dup[0]!r}; give each its own name")
    if s["noise"]["sd_reflectance"] <= 0 and s["noise"]["sd_relative"] <= 0:
        raise ConfigError(
            "planning.noise: sd_reflectance and sd_relative are both 0; a noise-free camera discriminates everything"
        )
    if s["paths_per_set"] % s["passes"]:
        raise ConfigError(
            f"planning.paths_per_set ({s['paths_per_set']}) must be a multiple of planning.passes ({s['passes']})"
        )
    return build_record(PlanningSettings, s, "planning")
