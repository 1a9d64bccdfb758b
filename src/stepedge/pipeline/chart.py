"""Rule chart_table: the semi-infinite patch's reflectance factor R(alpha, g), rendered once per setup
for a configured colour chart (:mod:`stepedge.render.chart`)."""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

from stepedge.capture.raw import load_raw
from stepedge.config import Config, ConfigError, band_names, load_config
from stepedge.formats.chart_sheet import check_patch_windows, load_chart_sheet
from stepedge.formats.chart_table import write_chart_table
from stepedge.render.chart import render_chart_table, table_g

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["chart_table_stage", "check_chart_inputs"]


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
