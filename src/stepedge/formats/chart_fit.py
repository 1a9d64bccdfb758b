"""The chart fit, ``results/fit/chart.json`` (schema ``stepedge.chart_fit/1``): the channels the step edge
left flat, fitted with the colour chart (:mod:`stepedge.fit.chart`), as Table 1's channel fits (status
``from_chart``, the chart's intervals) with what the chart contributed (its patches and its part of the
statistic). Written by the ``fit_chart`` rule, read by the ``tables`` rule, which puts these fits in
place of the step edge's."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stepedge.fit.chart import ChartFit
from stepedge.fit.results import ChannelFit, GlobalFitValues, MaterialFit
from stepedge.formats.results_json import material_fit_from_dict, material_fit_to_dict
from stepedge.io import atomic_output

__all__ = ["CHART_FIT_SCHEMA", "write_chart_fit_json", "read_chart_fit_json"]

CHART_FIT_SCHEMA = "stepedge.chart_fit/1"


def write_chart_fit_json(
    path: str | Path, fits: Sequence[ChannelFit], chart: Sequence[ChartFit], at: GlobalFitValues
) -> None:
    """Write the chart's channel fits (made at the global fit ``at``) and their chart parts atomically."""
    doc: dict[str, Any] = {
        "schema": CHART_FIT_SCHEMA,
        "fits": material_fit_to_dict(MaterialFit(material="chart", at=at, constrained=tuple(fits), free=())),
        "chart": [
            {
                "material": c.material,
                "channel": c.channel,
                "patches": list(c.patches),
                "chi2_chart": c.chi2_chart,
                "chi2_edge": c.chi2_edge,
            }
            for c in chart
        ],
    }
    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1) + "\n")


def read_chart_fit_json(path: str | Path) -> MaterialFit:
    """The channel fits of a file written by :func:`write_chart_fit_json`, as a material fit whose
    ``constrained`` are the chart's channels and ``at`` the global fit (ValueError naming the file)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        if doc.get("schema") != CHART_FIT_SCHEMA:
            raise ValueError(f"not a {CHART_FIT_SCHEMA} file")
        return material_fit_from_dict(doc["fits"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"{path}: unreadable chart fit ({exc}): delete it and rerun") from exc
