"""Writers for fit results (Table 1 layout: CSV, Markdown, JSON) and Mitsuba 3 media.

All file I/O of the fit lives here; :mod:`stepedge.fit` is pure. Mitsuba is not imported: media are
emitted as plain dicts (``mi.load_dict``-ready) and as XML text.

Units. The dictionary's ``mu`` is per millimetre. A Mitsuba scene modelled in units of
``scene_unit_mm`` millimetres (1 for a scene in mm, 1000 for metres) needs
``sigma_t = mu_per_mm * scene_unit_mm`` per scene unit.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any, Literal
from xml.sax.saxutils import quoteattr

import pandas as pd

from stepedge.fit import (
    ChannelFit,
    FlatnessReport,
    Measurement,
    MeasurementResult,
    RecordMatch,
    measurement_from_frame,
)

__all__ = [
    "result_to_dict",
    "result_from_dict",
    "write_results_json",
    "read_results_json",
    "results_frame",
    "runner_up_frame",
    "table1_markdown",
    "write_results_csv",
    "write_results_markdown",
    "mitsuba_media",
    "mitsuba_document",
    "mitsuba_xml",
    "write_mitsuba_json",
    "write_mitsuba_xml",
    "read_measurement_csv",
]

Which = Literal["constrained", "free"]


# ---------------------------------------------------------------- JSON round trip

def result_to_dict(result: MeasurementResult) -> dict[str, Any]:
    """Plain-JSON dict of a :class:`MeasurementResult` (floats, lists, dicts)."""
    return asdict(result)


def _fit_from_dict(d: Mapping[str, Any]) -> ChannelFit:
    fl = dict(d["flatness"])
    fl["neighbour_ratios"] = tuple(tuple(r) for r in fl["neighbour_ratios"])
    return ChannelFit(
        material=d["material"], channel=d["channel"], mu_per_mm=d["mu_per_mm"], alpha=d["alpha"],
        g=d["g"], fit_error=d["fit_error"],
        runner_up=tuple(RecordMatch(**r) for r in d["runner_up"]), flatness=FlatnessReport(**fl))


def result_from_dict(d: Mapping[str, Any]) -> MeasurementResult:
    """Inverse of :func:`result_to_dict`."""
    return MeasurementResult(
        gamma=d["gamma"], gamma_grid=tuple(d["gamma_grid"]), gamma_objective=tuple(d["gamma_objective"]),
        g_grid=tuple(d["g_grid"]), g_objective=tuple(d["g_objective"]), g_selected=d["g_selected"],
        lambda_=d["lambda_"], constrained=tuple(_fit_from_dict(f) for f in d["constrained"]),
        free=tuple(_fit_from_dict(f) for f in d["free"]))


def write_results_json(result: MeasurementResult, path: str | Path) -> None:
    """Write the full result (gamma curve, g curve, both fit sets with runner-ups and flatness)."""
    Path(path).write_text(json.dumps(result_to_dict(result), indent=1))


def read_results_json(path: str | Path) -> MeasurementResult:
    """Read what :func:`write_results_json` wrote."""
    return result_from_dict(json.loads(Path(path).read_text()))


# ---------------------------------------------------------------- tables

def _fits(result: MeasurementResult, which: Which) -> tuple[ChannelFit, ...]:
    if which not in ("constrained", "free"):
        raise ValueError(f"which must be 'constrained' or 'free', got {which!r}")
    return result.constrained if which == "constrained" else result.free


def results_frame(result: MeasurementResult, which: Which = "constrained",
                  codes: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Long table in the layout of ``table1-vero.csv`` (one row per material and channel).

    Columns: material, code, channel, mu_per_mm, alpha, g, fit_error, flagged, gamma,
    suggested_thickness_mm.
    """
    codes = dict(codes or {})
    rows = [{
        "material": f.material, "code": codes.get(f.material, f.material[:1].upper()),
        "channel": f.channel, "mu_per_mm": f.mu_per_mm, "alpha": f.alpha, "g": f.g,
        "fit_error": f.fit_error, "flagged": f.flagged, "gamma": result.gamma,
        "suggested_thickness_mm": f.flatness.suggested_thickness_mm,
    } for f in _fits(result, which)]
    return pd.DataFrame(rows)


def runner_up_frame(result: MeasurementResult, which: Which = "constrained") -> pd.DataFrame:
    """The best records of every fit, rank 1 first (columns material, channel, rank, mu_per_mm,
    alpha, g, distance)."""
    rows = [{"material": f.material, "channel": f.channel, "rank": k + 1, **asdict(r)}
            for f in _fits(result, which) for k, r in enumerate(f.runner_up)]
    return pd.DataFrame(rows)


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def table1_markdown(result: MeasurementResult, which: Which = "constrained",
                    codes: Mapping[str, str] | None = None) -> str:
    """Markdown table laid out like the paper's Table 1; flagged channels in bold, their fit error N/A."""
    df = results_frame(result, which, codes)
    chans = list(dict.fromkeys(df["channel"]))
    head = (["Material"] + [f"mu [1/mm] {c}" for c in chans] + [f"alpha {c}" for c in chans]
            + [f"Fit error {c}" for c in chans])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for mat in dict.fromkeys(df["material"]):
        part = df[df["material"] == mat].set_index("channel")
        code = part["code"].iloc[0]

        def cell(c: str, col: str) -> str:
            if c not in part.index:
                return ""
            r = part.loc[c]
            if col == "fit_error" and r["flagged"]:
                return "N/A"
            text = _fmt(float(r[col]))
            return f"**{text}**" if r["flagged"] else text

        cells = ([f"{mat} ({code})"] + [cell(c, "mu_per_mm") for c in chans]
                 + [cell(c, "alpha") for c in chans] + [cell(c, "fit_error") for c in chans])
        lines.append("| " + " | ".join(cells) + " |")
    gs = sorted(set(df["g"]))
    g_text = f"g = {_fmt(gs[0])}" if len(gs) == 1 else "g free"
    lines.append("")
    lines.append(f"Constrained to {g_text}; gamma = {_fmt(result.gamma)}, lambda = {_fmt(result.lambda_)}. "
                 "Bold: channel flagged as not discriminable (Sect. 6).")
    return "\n".join(lines) + "\n"


def write_results_csv(result: MeasurementResult, path: str | Path, which: Which = "constrained",
                      codes: Mapping[str, str] | None = None) -> None:
    """Write :func:`results_frame` as CSV."""
    results_frame(result, which, codes).to_csv(path, index=False, float_format="%.10g")  # explicit: colour sets numpy legacy printing


def write_results_markdown(result: MeasurementResult, path: str | Path, which: Which = "constrained",
                           codes: Mapping[str, str] | None = None) -> None:
    """Write :func:`table1_markdown`."""
    Path(path).write_text(table1_markdown(result, which, codes))


# ---------------------------------------------------------------- Mitsuba 3

def mitsuba_media(result: MeasurementResult, which: Which = "constrained",
                  scene_unit_mm: float = 1.0) -> dict[str, dict[str, Any]]:
    """Mitsuba 3 ``homogeneous`` media, one per material, ready for ``mi.load_dict``.

    ``sigma_t`` is ``mu_per_mm * scene_unit_mm`` per scene unit, ``albedo`` the fitted alpha, both as
    ``rgb`` in the dictionary's channel order; the phase function is ``hg`` with the material's ``g``.

    Raises
    ------
    ValueError
        If the channels of a material have different g (Mitsuba's hg takes one g): use the constrained
        fits, or a fixed g.
    """
    if not (scene_unit_mm > 0 and math.isfinite(scene_unit_mm)):
        raise ValueError("scene_unit_mm must be positive")
    media: dict[str, dict[str, Any]] = {}
    by_mat: dict[str, list[ChannelFit]] = {}
    for f in _fits(result, which):
        by_mat.setdefault(f.material, []).append(f)
    for mat, fits in by_mat.items():
        gs = {f.g for f in fits}
        if len(gs) != 1:
            raise ValueError(f"material {mat!r}: channels have different g {sorted(gs)}; "
                             "Mitsuba's hg phase needs one g (export the constrained fits)")
        media[mat] = {
            "type": "homogeneous",
            "sigma_t": {"type": "rgb", "value": [f.mu_per_mm * scene_unit_mm for f in fits]},
            "albedo": {"type": "rgb", "value": [f.alpha for f in fits]},
            "phase": {"type": "hg", "g": fits[0].g},
        }
    return media


def mitsuba_document(result: MeasurementResult, which: Which = "constrained",
                     scene_unit_mm: float = 1.0) -> dict[str, Any]:
    """Media plus their unit: ``{"scene_unit_mm", "sigma_t_unit", "gamma", "media": {...}}``."""
    return {
        "scene_unit_mm": scene_unit_mm,
        "sigma_t_unit": f"1/scene unit (scene unit = {scene_unit_mm:g} mm)",
        "gamma": result.gamma,
        "media": mitsuba_media(result, which, scene_unit_mm),
    }


def _xml_id(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]", "_", name)
    return s if re.match(r"[A-Za-z_]", s) else f"m_{s}"


def mitsuba_xml(media: Mapping[str, Mapping[str, Any]], scene_unit_mm: float = 1.0) -> str:
    """Mitsuba 3 XML equivalent of :func:`mitsuba_media` (a ``<scene>`` holding the ``<medium>``s)."""
    out = ['<scene version="3.0.0">',
           f"    <!-- sigma_t per scene unit; scene unit = {scene_unit_mm:g} mm "
           f"(sigma_t = mu [1/mm] * {scene_unit_mm:g}) -->"]
    for name, m in media.items():
        st = ", ".join(repr(float(v)) for v in m["sigma_t"]["value"])
        al = ", ".join(repr(float(v)) for v in m["albedo"]["value"])
        out += [f'    <medium type="homogeneous" id={quoteattr(_xml_id(name))}>',
                f'        <rgb name="sigma_t" value="{st}"/>',
                f'        <rgb name="albedo" value="{al}"/>',
                '        <phase type="hg">',
                f'            <float name="g" value="{float(m["phase"]["g"])!r}"/>',
                "        </phase>",
                "    </medium>"]
    out.append("</scene>")
    return "\n".join(out) + "\n"


def write_mitsuba_json(result: MeasurementResult, path: str | Path, which: Which = "constrained",
                       scene_unit_mm: float = 1.0) -> None:
    """Write :func:`mitsuba_document` as JSON."""
    Path(path).write_text(json.dumps(mitsuba_document(result, which, scene_unit_mm), indent=1))


def write_mitsuba_xml(result: MeasurementResult, path: str | Path, which: Which = "constrained",
                      scene_unit_mm: float = 1.0) -> None:
    """Write :func:`mitsuba_xml` for the result's media."""
    Path(path).write_text(mitsuba_xml(mitsuba_media(result, which, scene_unit_mm), scene_unit_mm))


# ---------------------------------------------------------------- input

def read_measurement_csv(path: str | Path, material: str) -> Measurement:
    """Read one material's profiles (columns ``thickness_mm,x_mm,R,G,B[,R_sd,G_sd,B_sd]``)."""
    return measurement_from_frame(material, pd.read_csv(path))
