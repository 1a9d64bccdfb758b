"""The sample plan's files: ``results/planning/plan.json`` (schema ``stepedge.plan/1``) and its
Markdown rendering ``plan.md`` (:mod:`stepedge.studies.planning`).

The JSON holds ``candidates_mm``, ``g``, ``noise`` (``sd_reflectance``, ``sd_relative``), ``flat`` (the
criterion's ``noise_factor``, ``mu_factor``, ``coalbedo_factor``, ``axes``), ``records`` (``fast`` or
``dictionary``), ``targets`` (``label, channel, mu_per_mm: [lo, hi], alpha: [lo, hi]``), ``sets`` (every
set evaluated: ``thicknesses_mm, n_points, n_discriminable, all_discriminable, worst_ratio,
per_target``: label -> ``[discriminable, points]``), ``recommended`` (one of them), ``contributions``
(per recommended thickness: ``thickness_mm, adds_points``, and the sets ``without`` it and ``alone``),
``points`` (the expected points at the recommended set: ``target, channel, mu_per_mm, alpha``,
``resolving_thicknesses_mm`` and ``way`` (for a point it leaves flat: the set of candidates it would
recommend for that point alone, :func:`stepedge.fit.flatness.resolving_set`, the fit's choice too; empty,
and the way the colour chart, where none resolves it), ``ratio`` per axis in noise distances,
``discriminable``), ``calibrations`` (``parameter, label, unit, delta,
median_distance_at_delta, required_accuracy_worst``, most effect first; empty without the robustness
study) with ``calibration_note``, and the figure's axes and maps (``mu_axis``, ``alpha_axis``, ``maps``
per candidate thickness, ``recommended_map``). Infinite ratios are written as null.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from stepedge.io import atomic_output

if TYPE_CHECKING:
    from stepedge.studies.planning import SamplePlan, SetOutcome

__all__ = ["SCHEMA", "plan_to_dict", "plan_markdown", "write_plan", "read_plan_json"]

SCHEMA = "stepedge.plan/1"


def _num(v: Any) -> Any:
    """JSON has no inf or NaN: null."""
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def _set(s: SetOutcome) -> dict[str, Any]:
    return {
        "thicknesses_mm": list(s.thicknesses_mm),
        "n_points": s.n_points,
        "n_discriminable": s.n_discriminable,
        "all_discriminable": s.all_discriminable,
        "worst_ratio": _num(s.worst_ratio),
        "per_target": {k: list(v) for k, v in s.per_target.items()},
    }


def _array(a: np.ndarray) -> Any:
    return [_array(x) for x in a] if np.ndim(a) > 1 else [_num(float(x)) for x in a]


def plan_to_dict(plan: SamplePlan) -> dict[str, Any]:
    """The plan as the JSON document (module docstring)."""
    return {
        "schema": SCHEMA,
        "candidates_mm": list(plan.candidates_mm),
        "g": plan.g,
        "noise": {"sd_reflectance": plan.noise.sd_reflectance, "sd_relative": plan.noise.sd_relative},
        "flat": {
            "noise_factor": plan.flat.noise_factor,
            "mu_factor": plan.flat.mu_factor,
            "coalbedo_factor": plan.flat.coalbedo_factor,
            "axes": list(plan.flat.axes),
        },
        "records": plan.records,
        "targets": [
            {"label": t.label, "channel": t.channel, "mu_per_mm": list(t.mu_per_mm), "alpha": list(t.alpha)}
            for t in plan.targets
        ],
        "sets": [_set(s) for s in plan.sets],
        "recommended": _set(plan.recommended),
        "contributions": [
            {
                "thickness_mm": c.thickness_mm,
                "adds_points": c.adds_points,
                "without": _set(c.without),
                "alone": _set(c.alone),
            }
            for c in plan.contributions
        ],
        "points": [
            {**{k: v for k, v in p.items() if k != "ratio"}, "ratio": {a: _num(r) for a, r in p["ratio"].items()}}
            for p in plan.points
        ],
        "calibrations": [dict(c) for c in plan.calibrations],
        "calibration_note": plan.calibration_note,
        "mu_axis": [float(v) for v in plan.mu_axis],
        "alpha_axis": [float(v) for v in plan.alpha_axis],
        "maps": _array(plan.maps),
        "recommended_map": _array(plan.recommended_map),
    }


def _ratio(v: Any) -> str:
    return "inf" if v is None else f"{v:.2f}"


def _mm(ts: Any) -> str:
    return ", ".join(f"{t:g}" for t in ts) + " mm"


def plan_markdown(doc: Mapping[str, Any]) -> str:
    """``plan.md`` from the JSON document."""
    rec = doc["recommended"]
    fl = doc["flat"]
    verdict = (
        "makes every expected point discriminable"
        if rec["all_discriminable"]
        else f"makes {rec['n_discriminable']} of {rec['n_points']} expected points discriminable (no set of "
        "the candidates does all; see the points below)"
    )
    lines = [
        "# Sample plan",
        "",
        f"**Print {_mm(rec['thicknesses_mm'])}**: this set {verdict}, with the fit's flatness criterion "
        f"(every probed neighbour, mu times and over {fl['mu_factor']:g} and 1 - alpha times and over "
        f"{fl['coalbedo_factor']:g}, at least {fl['noise_factor']:g} noise distances away on the axes "
        f"{', '.join(fl['axes'])}) at a camera noise of {doc['noise']['sd_reflectance']:g} (reflectance factor, "
        f"per pixel) + {doc['noise']['sd_relative']:g} x the profile, g {doc['g']:g}; records from "
        f"{'the fast renderer' if doc['records'] == 'fast' else 'the dictionary'}. Candidates: "
        f"{_mm(doc['candidates_mm'])}.",
        "",
        "## What each thickness adds",
        "",
        "| thickness | points it adds to the set | discriminable without it | alone |",
        "|---|---|---|---|",
    ]
    for c in doc["contributions"]:
        lines.append(
            f"| {c['thickness_mm']:g} mm | {c['adds_points']} | "
            f"{c['without']['n_discriminable']} of {c['without']['n_points']} "
            f"(worst ratio {_ratio(c['without']['worst_ratio'])}) | "
            f"{c['alone']['n_discriminable']} of {c['alone']['n_points']} "
            f"(worst ratio {_ratio(c['alone']['worst_ratio'])}) |"
        )
    lines += ["", "## Every set", "", "| thicknesses | discriminable | worst ratio | per target |", "|---|---|---|---|"]
    for s in doc["sets"]:
        per = "; ".join(f"{k} {v[0]}/{v[1]}" for k, v in s["per_target"].items())
        lines.append(
            f"| {_mm(s['thicknesses_mm'])} | {s['n_discriminable']} of {s['n_points']} | "
            f"{_ratio(s['worst_ratio'])} | {per} |"
        )
    lines += [
        "",
        "## Expected points at the recommended set",
        "",
        "Ratios: the nearest probed neighbour's separation over the noise distance (Sect. 6, "
        "`stepedge.fit.flatness`); below the noise factor the fit flags the channel.",
        "",
        "| target | channel | mu (1/mm) | alpha | ratio along mu | ratio along 1 - alpha | discriminable | the way |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in doc["points"]:
        r = p["ratio"]
        lines.append(
            f"| {p['target']} | {p['channel']} | {p['mu_per_mm']:.4g} | {p['alpha']:.6g} | "
            f"{_ratio(r.get('mu')) if 'mu' in r else '-'} | "
            f"{_ratio(r.get('coalbedo')) if 'coalbedo' in r else '-'} | "
            f"{'yes' if p['discriminable'] else '**no**'} | {p.get('way') or '-'} |"
        )
    lines += ["", "## Calibrations that matter most", ""]
    if doc["calibrations"]:
        lines += [
            "From the robustness study (results/robustness/advice.json) at the recommended thicknesses"
            + (f" ({doc['calibration_note']})" if doc["calibration_note"] else "")
            + ", most effect first:",
            "",
            "| parameter | median distance at the study's delta | delta | worst-case accuracy needed |",
            "|---|---|---|---|",
        ]
        for c in doc["calibrations"]:
            eff = "-" if c["median_distance_at_delta"] is None else f"{c['median_distance_at_delta']:.3g}"
            acc = "-" if c["required_accuracy_worst"] is None else f"{c['required_accuracy_worst']:.3g} {c['unit']}"
            lines.append(f"| {c['label']} | {eff} | {c['delta']:g} {c['unit']} | {acc} |")
    else:
        lines.append("Not ranked: the robustness study was not an input (planning.robustness: false).")
    return "\n".join(lines) + "\n"


def write_plan(plan: SamplePlan, json_path: str | Path, md_path: str | Path) -> None:
    """Write ``plan.json`` and ``plan.md`` (each atomically)."""
    doc = plan_to_dict(plan)
    with atomic_output(json_path) as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    with atomic_output(md_path) as tmp:
        Path(tmp).write_text(plan_markdown(doc))


def read_plan_json(path: str | Path) -> dict[str, Any]:
    """The plan's JSON document, checked to be one."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(
            f"{p}: no sample plan here (make it with: snakemake --cores 2 results/planning/plan.md)"
        )
    doc = json.loads(p.read_text())
    if doc.get("schema") != SCHEMA:
        raise ValueError(f"{p}: not a sample plan (schema {doc.get('schema')!r}, expected {SCHEMA!r})")
    return doc
