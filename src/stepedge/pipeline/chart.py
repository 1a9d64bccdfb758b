"""Rule chart_table: the semi-infinite patch's reflectance factor R(alpha, g), rendered once per setup
for a configured colour chart (:mod:`stepedge.render.chart`)."""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

from stepedge.config import load_config
from stepedge.formats.chart_table import write_chart_table
from stepedge.render.chart import render_chart_table, table_g

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["chart_table_stage"]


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
