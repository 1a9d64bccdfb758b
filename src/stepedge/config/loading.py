"""A whole configuration: validated against the schema, checked across keys, and built into a :class:`Config`
of records."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema

from stepedge.config.bands import DEFAULT_BANDS, Band, band_names, bands_of, check_bands
from stepedge.config.capture import CalibrationSettings, ProfileSettings
from stepedge.config.deprecated import translate_renamed_keys
from stepedge.config.errors import ConfigError
from stepedge.config.fit import FitSettings
from stepedge.config.grid import ExportSettings, Grid, RenderSettings, sheet_thicknesses_mm
from stepedge.config.schema import (
    build_record,
    check_finite,
    check_increasing,
    error_key,
    fill_defaults,
    load_schema,
    problems_message,
)
from stepedge.config.setup import RING_RESOLUTION_DEG, ReflectorAlbedos, Setup
from stepedge.config.studies import PlanningSettings, RobustnessSettings, planning_settings, robustness_settings
from stepedge.config.yaml_files import check_config_file

__all__ = ["Config", "uses_calibration", "check_band_usage", "load_config", "read_config_file"]


@dataclass(frozen=True, kw_only=True)
class Config:
    bands: tuple[Band, ...]
    setup: Setup
    grid: Grid
    render: RenderSettings
    calibration: CalibrationSettings
    profile: ProfileSettings
    fit: FitSettings
    export: ExportSettings
    robustness: RobustnessSettings
    planning: PlanningSettings
    materials: tuple[str, ...]
    material_codes: Mapping[str, str]
    samples_path: str | None
    sample_input: str
    calibration_sheet_path: str | None
    albedo_source: str
    #: the reflector's albedos in both meanings (:class:`ReflectorAlbedos`); ``setup.reflector`` holds
    #: the base albedos once they are solved (:func:`stepedge.render.bare_print.resolve_reflector`)
    reflector_albedos: ReflectorAlbedos
    raw: Mapping[str, Any]
    #: the colour-chart sheet (``chart_sheet``), resolved; None: no chart
    chart_sheet_path: str | None = None


def uses_calibration(config: Config) -> bool:
    """Whether the measurement uses the calibration: raw captures (their reflectance scale), or the
    calibrated reflector albedos."""
    return (config.sample_input == "raw" and config.samples_path is not None) or config.albedo_source == "calibration"


def check_band_usage(config: Config) -> None:
    """What the bands allow of the rest of the (whole) configuration: colour raw photographs give the
    camera's R, G, B, other bands come from monochrome raws (one per band, the sheets say which); the
    colour-checker calibration of such bands needs each band's wavelength (volpath renders any number
    of bands, three at a time: :func:`stepedge.render.volpath.band_groups`).

    Raises
    ------
    ConfigError
        Naming the key that conflicts with ``bands``.
    """
    names = band_names(config.bands)
    if names == DEFAULT_BANDS:
        return
    if uses_calibration(config):  # the colour checker is calibrated in these bands
        for i, band in enumerate(config.bands):
            if band.wavelength_nm is None:
                raise ConfigError(
                    f"bands.{i}.wavelength_nm: band {band.name!r} has no wavelength; the colour-checker "
                    "calibration of a band other than the camera's R, G, B weights the reference "
                    "spectra by a band of fwhm_nm about it ({name: ..., wavelength_nm: ...})"
                )


def _check_cross_keys(raw: Mapping[str, Any]) -> None:
    """The checks a schema cannot express, each naming its key."""
    check_bands(raw)
    _check_material_names(raw["materials"])
    s, gr, r, fit = raw["setup"], raw["grid"], raw["render"], raw["fit"]
    for name in ("mu_per_mm", "alpha", "g", "t_mm"):
        if gr[name] is not None:  # grid.t_mm null: the sample sheet's thicknesses, sorted
            check_increasing(f"grid.{name}", gr[name])
    ill = s["illumination"]
    if ill["kind"] == "ring":
        if not ill["theta_min_deg"] < ill["theta_max_deg"]:
            raise ConfigError(
                "setup.illumination: theta_min_deg must be smaller than theta_max_deg, got "
                f"{ill['theta_min_deg']} and {ill['theta_max_deg']}"
            )
        for key in ("theta_min_deg", "theta_max_deg"):
            steps = ill[key] / RING_RESOLUTION_DEG
            if abs(steps - round(steps)) > 1e-6:
                raise ConfigError(
                    f"setup.illumination.{key}: must be a multiple of {RING_RESOLUTION_DEG} deg, got {ill[key]}"
                )
    if r["integrator"] == "fast" and r["paths_per_set"] % r["passes"]:
        raise ConfigError(
            f"render.paths_per_set ({r['paths_per_set']}) must be a multiple of render.passes ({r['passes']})"
        )
    if r["spp"] % r["spp_per_pass"]:
        raise ConfigError(f"render.spp ({r['spp']}) must be a multiple of render.spp_per_pass ({r['spp_per_pass']})")
    if fit["g"]["mode"] == "fixed" and fit["g"]["value"] is None:
        raise ConfigError("fit.g.value: fit.g.mode 'fixed' needs a value")
    if fit["g"]["mode"] == "fixed" and not any(
        math.isclose(fit["g"]["value"], g, rel_tol=0, abs_tol=1e-9) for g in gr["g"]
    ):
        raise ConfigError(
            f"fit.g.value: {fit['g']['value']} is not one of the dictionary's g (grid.g: "
            f"{list(gr['g'])}); the fit can only be constrained to a rendered g"
        )
    gam = fit["gamma"]
    if gam["mode"] == "search" and not gam["min"] <= gam["max"]:
        raise ConfigError(f"fit.gamma: min ({gam['min']}) must not exceed max ({gam['max']})")


def _check_material_names(materials: Sequence[str]) -> None:
    """Material names unique even where case is not: each names a results folder
    (``results/materials/<name>``), and ``Cyan`` and ``cyan`` are one folder on a case-insensitive file system."""
    by_folder: dict[str, str] = {}
    for name in materials:
        other = by_folder.setdefault(name.casefold(), name)
        if other != name:
            raise ConfigError(
                f"materials: {other!r} and {name!r} differ only in case; their results folders "
                "would be one on a case-insensitive file system: name each material once"
            )


def load_config(data: Mapping[str, Any] | None, base_dir: str | Path = ".", *, source: str | None = None) -> Config:
    """Validate a configuration mapping and return it as typed records.

    Parameters
    ----------
    data : mapping
        The configuration as read from YAML (may be partial; defaults fill the rest). A renamed key
        (``setup.reflector.white_rgb``) is read under its new name (``white_albedo``), with a warning.
    base_dir : path
        Directory against which relative paths in the configuration are resolved.
    source : str, optional
        Where ``data`` comes from, named in the warnings.

    Warns
    -----
    ConfigDeprecationWarning
        For a key given under its old name (:mod:`stepedge.config.deprecated`).

    Raises
    ------
    ConfigError
        Naming the key and the problem: an unknown key, a value of the wrong type or out of range,
        an empty or non-increasing grid, a ring with theta_min >= theta_max, a missing sample or
        calibration sheet, or one without a thickness to take ``grid.t_mm`` from. Without ``grid.t_mm``
        and without a sheet, ``grid.t_mm`` is empty: the workflow refuses to plan a dictionary of no
        thickness (:func:`stepedge.pipeline.workflow.make_plan`), a rule's own sections need none.
    """
    raw: dict[str, Any] = translate_renamed_keys(data, source)
    check_finite(raw, "")
    schema = load_schema()
    fill_defaults(raw, schema)
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(raw), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        raise ConfigError(problems_message("invalid configuration", [error_key(e) for e in errors]))
    _check_cross_keys(raw)
    paths: dict[str, str | None] = {}
    if raw.get("chart_sheet") is None:
        # no chart: the validated configuration (and its digest in every result's provenance) is what it
        # was before the chart existed
        raw.pop("chart_sheet", None)
    for key in ("samples", "calibration_sheet", "chart_sheet"):
        value = raw.get(key)
        if value is not None:
            p = Path(value)
            if not p.is_absolute():
                p = Path(base_dir) / p
            if not p.is_file():
                raise ConfigError(f"{key}: file {p} does not exist")
            value = str(p)
        paths[key] = value
    albedo_source = raw["setup"]["reflector"]["albedo_source"]
    if albedo_source == "calibration" and paths["calibration_sheet"] is None:
        raise ConfigError("setup.reflector.albedo_source: 'calibration' needs a calibration_sheet")
    if raw["grid"]["t_mm"] is None and paths["samples"] is not None:  # the thicknesses as measured
        raw["grid"]["t_mm"] = list(sheet_thicknesses_mm(paths["samples"]))
    render = build_record(RenderSettings, raw["render"], "render")
    setup = build_record(Setup, raw["setup"], "setup")
    return Config(
        bands=bands_of(raw["bands"]),
        setup=setup,
        grid=build_record(Grid, {**raw["grid"], "t_mm": raw["grid"]["t_mm"] or []}, "grid"),
        render=render,
        calibration=build_record(CalibrationSettings, raw["calibration"], "calibration"),
        profile=build_record(ProfileSettings, raw["profile"], "profile"),
        fit=build_record(FitSettings, raw["fit"], "fit"),
        export=build_record(ExportSettings, raw["export"], "export"),
        robustness=robustness_settings(raw["robustness"], render.seed),
        planning=planning_settings(raw["planning"], band_names(bands_of(raw["bands"]))),
        materials=tuple(raw["materials"]),
        material_codes=dict(raw["material_codes"]),
        samples_path=paths["samples"],
        sample_input=raw["sample_input"],
        calibration_sheet_path=paths["calibration_sheet"],
        albedo_source=albedo_source,
        reflector_albedos=setup.reflector.given_albedos(),
        raw=raw,
        chart_sheet_path=paths["chart_sheet"],
    )


def read_config_file(path: str | Path) -> Config:
    """Read a YAML configuration file strictly (:func:`check_config_file`) and validate it (relative
    paths resolve against the cwd)."""
    return load_config(check_config_file(path), source=str(path))
