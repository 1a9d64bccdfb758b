"""Configuration: schema validation, defaults and typed, frozen records of setup, grid and rendering.

The schema (``config.schema.yaml``, also reachable as ``workflow/schemas/config.schema.yaml``) is the
single definition of every key, its default and its description. :func:`load_config` validates a
mapping against it, fills the defaults, adds the checks a schema cannot express (strictly increasing
grids, a ring whose polar angles are ordered, files that exist) and returns a :class:`Config`.
Every problem is reported with the dotted key that holds it.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import jsonschema
import yaml

__all__ = [
    "ConfigError",
    "GlassSlip",
    "Gel",
    "SampleSurface",
    "Reflector",
    "Illumination",
    "RecordGeometry",
    "Setup",
    "Grid",
    "RenderSettings",
    "Config",
    "load_schema",
    "load_config",
    "read_config_file",
    "RING_RESOLUTION_DEG",
]

#: Angular resolution (degrees) of the ring emitter's polar-angle table; ring limits must be multiples.
RING_RESOLUTION_DEG = 0.1


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of range; the message names the key."""


@dataclass(frozen=True)
class GlassSlip:
    thickness_mm: float
    ior: float


@dataclass(frozen=True)
class Gel:
    thickness_mm: float
    ior: float


@dataclass(frozen=True)
class SampleSurface:
    ior: float
    roughness: float


@dataclass(frozen=True)
class Reflector:
    white_rgb: tuple[float, float, float]
    black_rgb: tuple[float, float, float]
    roughness: float
    coating_ior: float


@dataclass(frozen=True)
class Illumination:
    kind: str
    theta_min_deg: float
    theta_max_deg: float


@dataclass(frozen=True)
class RecordGeometry:
    pixels: int
    width_mm: float
    height_mm: float

    @property
    def pixel_mm(self) -> float:
        return self.width_mm / self.pixels

    def x_mm(self) -> "list[float]":
        """Pixel centres across the edge (edge at 0, black reflector at x < 0)."""
        w = self.pixel_mm
        return [-0.5 * self.width_mm + (i + 0.5) * w for i in range(self.pixels)]


@dataclass(frozen=True)
class Setup:
    """The virtual measurement stack (paper Sect. 4.1 and 5.1), lengths in mm."""

    glass_slip: GlassSlip
    gel: Gel
    sample: SampleSurface
    reflector: Reflector
    illumination: Illumination
    record: RecordGeometry
    lateral_extent_mm: float

    def replace_reflector(self, white_rgb: tuple[float, float, float],
                          black_rgb: tuple[float, float, float]) -> "Setup":
        return dataclasses.replace(
            self, reflector=dataclasses.replace(self.reflector, white_rgb=white_rgb, black_rgb=black_rgb))


@dataclass(frozen=True)
class Grid:
    """The dictionary's sampling of the volume parameter space (paper Sect. 5.3)."""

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


@dataclass(frozen=True)
class RenderSettings:
    variant: str
    integrator: str
    spp: int
    spp_per_pass: int
    max_depth: int
    seed: int
    shard_size: int
    threads: int
    paths_per_set: int = 262_144
    passes: int = 16
    rr_depth: int = 1_000_000

    #: keys that only one of the integrators reads
    _VOLPATH_ONLY = ("spp", "spp_per_pass")
    _FAST_ONLY = ("paths_per_set", "passes", "rr_depth")

    def determining(self) -> dict[str, Any]:
        """The settings that determine a record's bytes (not shard_size, not threads, not the other
        integrator's keys)."""
        d = dataclasses.asdict(self)
        d.pop("shard_size")
        d.pop("threads")
        for key in (self._FAST_ONLY if self.integrator == "volpath" else self._VOLPATH_ONLY):
            d.pop(key)
        return d


@dataclass(frozen=True)
class Config:
    setup: Setup
    grid: Grid
    render: RenderSettings
    materials: tuple[str, ...]
    samples_path: str | None
    sample_input: str
    calibration_sheet_path: str | None
    albedo_source: str
    raw: Mapping[str, Any]


def load_schema() -> dict[str, Any]:
    text = resources.files("stepedge").joinpath("config.schema.yaml").read_text()
    return yaml.safe_load(text)


def _fill_defaults(instance: dict[str, Any], schema: Mapping[str, Any]) -> None:
    for key, sub in schema.get("properties", {}).items():
        if key not in instance and "default" in sub:
            instance[key] = copy.deepcopy(sub["default"])
        if isinstance(instance.get(key), dict) and sub.get("type") == "object":
            _fill_defaults(instance[key], sub)


def _key_of(error: jsonschema.ValidationError) -> str:
    path = ".".join(str(p) for p in error.absolute_path)
    if error.validator == "additionalProperties":
        extra = sorted(set(error.instance) - set(error.schema.get("properties", {})))
        unknown = ", ".join(f"{path + '.' if path else ''}{k}" for k in extra)
        return f"unknown key {unknown}"
    return f"{path or '<top level>'}: {error.message}"


def _check_increasing(name: str, values: list[float]) -> None:
    for i in range(1, len(values)):
        if not values[i] > values[i - 1]:
            raise ConfigError(f"grid.{name}: values must be strictly increasing, "
                              f"got {values[i - 1]!r} then {values[i]!r} at positions {i - 1} and {i}")


def load_config(data: Mapping[str, Any] | None, base_dir: str | Path = ".") -> Config:
    """Validate a configuration mapping and return it as typed records.

    Parameters
    ----------
    data : mapping
        The configuration as read from YAML (may be partial; defaults fill the rest).
    base_dir : path
        Directory against which relative paths in the configuration are resolved.

    Raises
    ------
    ConfigError
        Naming the key and the problem: an unknown key, a value of the wrong type or out of range,
        an empty or non-increasing grid, a ring with theta_min >= theta_max, or a missing sample
        or calibration sheet.
    """
    raw: dict[str, Any] = copy.deepcopy(dict(data or {}))
    schema = load_schema()
    _fill_defaults(raw, schema)
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(raw), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        raise ConfigError("invalid configuration:\n  " + "\n  ".join(_key_of(e) for e in errors))

    s, gr, r = raw["setup"], raw["grid"], raw["render"]
    for name in ("mu_per_mm", "alpha", "g", "t_mm"):
        _check_increasing(name, gr[name])
    ill = s["illumination"]
    if ill["kind"] == "ring":
        if not ill["theta_min_deg"] < ill["theta_max_deg"]:
            raise ConfigError("setup.illumination: theta_min_deg must be smaller than theta_max_deg, got "
                              f"{ill['theta_min_deg']} and {ill['theta_max_deg']}")
        for key in ("theta_min_deg", "theta_max_deg"):
            steps = ill[key] / RING_RESOLUTION_DEG
            if abs(steps - round(steps)) > 1e-6:
                raise ConfigError(f"setup.illumination.{key}: must be a multiple of {RING_RESOLUTION_DEG} deg, "
                                  f"got {ill[key]}")
    if r["integrator"] == "fast" and r["paths_per_set"] % r["passes"]:
        raise ConfigError(f"render.paths_per_set ({r['paths_per_set']}) must be a multiple of render.passes "
                          f"({r['passes']})")
    if r["integrator"] == "fast" and s["reflector"]["roughness"] > 0:
        raise ConfigError(f"setup.reflector.roughness ({s['reflector']['roughness']}) must be 0 with "
                          "render.integrator: fast (a glossy reflector's BSDF depends on its albedo, which the "
                          "fast renderer factors out of the paths); use render.integrator: volpath")
    if r["spp"] % r["spp_per_pass"]:
        raise ConfigError(f"render.spp ({r['spp']}) must be a multiple of render.spp_per_pass "
                          f"({r['spp_per_pass']})")
    paths: dict[str, str | None] = {}
    for key in ("samples", "calibration_sheet"):
        value = raw[key]
        if value is not None:
            p = Path(value)
            if not p.is_absolute():
                p = Path(base_dir) / p
            if not p.is_file():
                raise ConfigError(f"{key}: file {p} does not exist")
            value = str(p)
        paths[key] = value
    if s["reflector"]["albedo_source"] == "calibration" and paths["calibration_sheet"] is None:
        raise ConfigError("setup.reflector.albedo_source: 'calibration' needs a calibration_sheet")

    setup = Setup(
        glass_slip=GlassSlip(**s["glass_slip"]),
        gel=Gel(**s["gel"]),
        sample=SampleSurface(**s["sample"]),
        reflector=Reflector(
            white_rgb=tuple(float(v) for v in s["reflector"]["white_rgb"]),  # type: ignore[arg-type]
            black_rgb=tuple(float(v) for v in s["reflector"]["black_rgb"]),  # type: ignore[arg-type]
            roughness=float(s["reflector"]["roughness"]),
            coating_ior=float(s["reflector"]["coating_ior"]),
        ),
        illumination=Illumination(ill["kind"], float(ill["theta_min_deg"]), float(ill["theta_max_deg"])),
        record=RecordGeometry(**s["record"]),
        lateral_extent_mm=float(s["lateral_extent_mm"]),
    )
    grid = Grid(*(tuple(float(v) for v in gr[k]) for k in ("t_mm", "g", "mu_per_mm", "alpha")))
    render = RenderSettings(**r)
    return Config(setup=setup, grid=grid, render=render, materials=tuple(raw["materials"]),
                  samples_path=paths["samples"], sample_input=raw["sample_input"],
                  calibration_sheet_path=paths["calibration_sheet"],
                  albedo_source=s["reflector"]["albedo_source"], raw=raw)


def read_config_file(path: str | Path) -> Config:
    """Read a YAML configuration file and validate it (relative paths resolve against the cwd)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: configuration file not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return load_config(data)
