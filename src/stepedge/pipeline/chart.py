"""Rules chart_table and fit_chart: the semi-infinite patch's reflectance factor R(alpha, g), rendered once
per setup for a configured colour chart (:mod:`stepedge.render.chart`), and the channels the step edge
left flat fitted with the chart's patches (:mod:`stepedge.fit.chart`); the chart's inputs checked
before any job."""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

from stepedge.capture.chart import measure_patch
from stepedge.capture.raw import load_raw
from stepedge.config import Config, ConfigError, band_names, load_config
from stepedge.fit.chart import fit_measurement_from_chart
from stepedge.fit.results import GlobalFitValues
from stepedge.formats.calibration_json import read_calibration_json, read_flat_field_npz, reflectance_scale
from stepedge.formats.chart_fit import write_chart_fit_json
from stepedge.formats.chart_sheet import check_patch_windows, load_chart_sheet
from stepedge.formats.chart_table import read_chart_table, write_chart_table
from stepedge.formats.results_json import read_global_fit_json, read_material_fit_json
from stepedge.render.chart import ChartPatch, render_chart_table, table_g, table_key

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["chart_table_stage", "check_chart_inputs", "chart_patches", "fit_chart_stage"]


def check_chart_inputs(config: Config) -> tuple[str, ...]:
    """The chart's input files (its sheet, then its captures), every row checked before any job
    (:func:`stepedge.formats.chart_sheet.load_chart_sheet`; a raw patch's window inside its developed
    image); none without ``chart_sheet``.

    Raises
    ------
    ConfigError
        Naming the sheet, the row and the problem.
    """
    if config.chart_sheet_path is None:
        return ()
    if config.sample_input == "raw" and config.calibration_sheet_path is None:
        raise ConfigError("chart_sheet: raw chart captures need a calibration_sheet (the edges' calibration)")
    try:
        sheet = load_chart_sheet(
            config.chart_sheet_path,
            materials=config.materials,
            bands=band_names(config.bands),
            sample_input=config.sample_input,
        )
        check_patch_windows(sheet, lambda p: load_raw(p, saturation="keep").image.shape[:2])
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return (str(sheet.path), *(str(c) for c in sheet.captures))


def chart_table_stage(rule: Rule) -> None:
    """Render the chart table for the setup's surface and light over ``grid.g``
    (with points between, :func:`stepedge.render.chart.table_g`) (``params["config"]``:
    setup, render and grid.g) and write it to ``output["table"]``, atomically; the log gets its cost."""
    config = load_config(rule.params["config"])
    start = time.perf_counter()
    table = render_chart_table(config.setup, config.render, table_g(config.grid.g))
    seconds = time.perf_counter() - start
    logging.getLogger("stepedge").info(
        "chart table: %d g x %d alphas, %d paths per g, %.1f s (%.1f s per g)",
        table.g.size,
        table.alphas.size,
        table.paths,
        seconds,
        seconds / table.g.size,
    )
    write_chart_table(rule.output["table"], table)


def chart_patches(config: Config, calibration_json: str | None, flat_field_npz: str | None) -> list[ChartPatch]:
    """The chart's patches as measured: from the sheet (``sample_input: profiles``), or from their raw
    captures with the edges' calibration and flat field (:func:`stepedge.capture.chart.measure_patch`)."""
    assert config.chart_sheet_path is not None
    bands = band_names(config.bands)
    sheet = load_chart_sheet(
        config.chart_sheet_path, materials=config.materials, bands=bands, sample_input=config.sample_input
    )
    if config.sample_input == "profiles":
        return [ChartPatch(r.patch, dict(r.fractions), dict(r.reflectance), dict(r.sd)) for r in sheet.rows]
    if calibration_json is None:
        raise ValueError("raw chart captures need the calibration (calibration_sheet)")
    scale = reflectance_scale(read_calibration_json(calibration_json), bands)
    flat = read_flat_field_npz(flat_field_npz) if flat_field_npz else None
    images = {c: load_raw(c, bands=bands).image for c in sheet.captures}
    return [
        measure_patch(
            images[r.capture],
            patch=r.patch,
            fractions=dict(r.fractions),
            x_px=r.x_px,
            y_px=r.y_px,
            size_px=r.size_px,
            scale=scale,
            bands=bands,
            flat_relative=flat,
        )
        for r in sheet.rows
        if r.capture is not None
    ]


def fit_chart_stage(rule: Rule) -> None:
    """The channels the step edge left flat (``flat_mu``), fitted with the chart (:mod:`stepedge.fit.chart`).

    ``rule``: input ``store``, ``calibration`` and ``reflector`` (the dictionary's, optional),
    ``chart_calibration`` and ``flat_field`` (the edges' calibration, for raw patches), ``table``,
    ``measurement``, ``fits`` and ``profiles`` (one per material); output ``fit``; params ``config``,
    ``materials``."""
    from stepedge.pipeline.fit import checked_dictionary, prepare, read_measurements

    config, d = checked_dictionary(
        rule.params["config"], rule.input["store"], rule.path("calibration"), rule.path("reflector")
    )
    glob = read_global_fit_json(rule.input["measurement"])
    prepared = prepare(config, d, glob.blur_sigma_mm, rule.path("calibration"), rule.path("reflector"))
    measurements = read_measurements(rule.params["materials"], rule.paths("profiles"))
    step_edge = [f for p in rule.paths("fits") for f in read_material_fit_json(p).constrained]
    table = read_chart_table(rule.input["table"], key=table_key(config.setup, config.render, table_g(config.grid.g)))
    patches = chart_patches(config, rule.path("chart_calibration"), rule.path("flat_field"))
    chart = fit_measurement_from_chart(
        prepared, measurements, step_edge, table, patches, gamma=glob.gamma, settings=config.fit
    )
    by_key = {(f.material, f.channel): f for f in step_edge}
    fits = [c.channel_fit(by_key[(c.material, c.channel)]) for c in chart]
    for c in chart:
        logging.getLogger("stepedge").info(
            "%s %s from the chart (%d patches): mu %.4g in [%.4g, %.4g] per mm, alpha %.5g, chi2 chart %.1f, "
            "step edge %.1f",
            c.material,
            c.channel,
            len(c.patches),
            c.uncertainty.refined.mu_per_mm,
            c.uncertainty.intervals["mu_per_mm"].lo,
            c.uncertainty.intervals["mu_per_mm"].hi,
            c.uncertainty.refined.alpha,
            c.chi2_chart,
            c.chi2_edge,
        )
    write_chart_fit_json(rule.output["fit"], fits, chart, GlobalFitValues.of(glob))
