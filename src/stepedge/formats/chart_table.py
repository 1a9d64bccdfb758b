"""The colour chart's patch table, ``results/dictionary/chart_table.json`` (schema
``stepedge.chart_table/1``): the reflectance factor of a semi-infinite patch R(alpha, g) per pass
(:class:`stepedge.render.chart.ChartTable`), with the key of the setup it was rendered for.

Written by the ``chart_table`` rule (only when a chart is configured); read by the fit of the channels
the step edge cannot resolve. :func:`read_chart_table` checks what it reads: the schema, the axes
(increasing, alpha in [0, 1), g in (-1, 1)), the shape of the values against the axes, finite values
in [0, 1] and, given the key of the current setup (:func:`stepedge.render.chart.table_key`), that the
table is this setup's; every refusal names the file and what to do. Floats are written as Python's
shortest repr, which reads back to the same doubles.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from stepedge.io import atomic_output
from stepedge.render.chart import ChartTable

__all__ = ["CHART_TABLE_SCHEMA", "ChartTableError", "table_to_dict", "write_chart_table", "read_chart_table"]

CHART_TABLE_SCHEMA = "stepedge.chart_table/1"


class ChartTableError(ValueError):
    """A chart table file that is not a whole table of this setup."""


def table_to_dict(table: ChartTable) -> dict[str, Any]:
    """JSON-compatible layout: the key, the model, the axes and the values of every pass (passes, g, alpha)."""
    return {
        "schema": CHART_TABLE_SCHEMA,
        "key": table.key,
        "model": dict(table.model),
        "paths": table.paths,
        "alphas": [float(a) for a in table.alphas],
        "g": [float(g) for g in table.g],
        "per_pass": [[[float(v) for v in row] for row in block] for block in table.per_pass],
    }


def write_chart_table(path: str | Path, table: ChartTable) -> None:
    """Write the table atomically."""
    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(table_to_dict(table), indent=1) + "\n")


def read_chart_table(path: str | Path, *, key: str | None = None) -> ChartTable:
    """Read and check a table written by :func:`write_chart_table`; with ``key``, refuse a table rendered
    for another setup (:class:`ChartTableError` naming the file and the problem)."""
    path = Path(path)
    again = "delete it and rerun the workflow (rule chart_table renders it again)"
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ChartTableError(f"{path}: not a readable JSON file ({exc}): {again}") from exc
    if not isinstance(d, dict) or d.get("schema") != CHART_TABLE_SCHEMA:
        raise ChartTableError(f"{path}: not a {CHART_TABLE_SCHEMA} file: {again}")
    try:
        alphas = np.asarray(d["alphas"], float)
        g = np.asarray(d["g"], float)
        per_pass = np.asarray(d["per_pass"], float)
        table = ChartTable(
            alphas=alphas, g=g, per_pass=per_pass, paths=int(d["paths"]), model=dict(d["model"]), key=str(d["key"])
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ChartTableError(f"{path}: incomplete table ({exc!r}): {again}") from exc
    if alphas.ndim != 1 or alphas.size < 4 or not np.all(np.diff(alphas) > 0) or alphas[0] < 0 or alphas[-1] >= 1:
        raise ChartTableError(f"{path}: alphas must be at least 4 increasing values in [0, 1): {again}")
    if g.ndim != 1 or g.size < 1 or not np.all(np.diff(g) > 0) or np.any(np.abs(g) >= 1):
        raise ChartTableError(f"{path}: g must be increasing values in (-1, 1): {again}")
    if per_pass.ndim != 3 or per_pass.shape[1:] != (g.size, alphas.size) or per_pass.shape[0] < 2:
        raise ChartTableError(
            f"{path}: per_pass has shape {per_pass.shape}, not (passes >= 2, {g.size} g, {alphas.size} alphas): {again}"
        )
    if not np.all(np.isfinite(per_pass)) or per_pass.min() < 0 or per_pass.max() > 1:
        raise ChartTableError(f"{path}: reflectance factors must be finite and in [0, 1]: {again}")
    if key is not None and table.key != key:
        raise ChartTableError(
            f"{path}: rendered for another setup, render setting or g axis (key {table.key[:12]}, this setup's "
            f"{key[:12]}): {again}"
        )
    return table
