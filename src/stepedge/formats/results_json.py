"""The fit's JSON files: ``results/fit/measurement.json``, the global fit (schema
``stepedge.global_fit/1``: gamma, g and their curves, the camera's line spread), each material's
``results/materials/<M>/fit.json`` (schema ``stepedge.material_fit/2``: ``material``, ``at``, the global
fit it was made at by its values alone, ``gamma, g_selected, blur_sigma_mm``, and that material's channel
fits, ``constrained`` and ``free``) and ``results/table1.json`` (schema ``stepedge.measurement/3``: the
global fit's fields and the channel fits of all materials).

Each channel fit is flat: ``material, channel, mu_per_mm, alpha, g, fit_error, runner_up`` (a list of
``mu_per_mm, alpha, g, distance``), ``flatness`` (:class:`stepedge.fit.flatness.FlatnessReport`),
``status`` (a list: ``["ok"]`` or the reasons) and ``uncertainty``: ``confidence``, ``intervals``
(quantity -> ``[lo, hi]``), ``refined`` (``mu_per_mm, alpha, g``), ``chi2_min``, ``dof``, ``birge``,
``g_lo``, ``g_hi``, ``at_grid_edge``, ``refined_on_subgrid``, ``method``, ``intervals_at_g`` (the
intervals at the refined g alone). The document's ``blur`` holds the camera's line spread the records
were blurred with (``mode``, ``sigma_mm``, the search's ``grid_mm`` and ``objective``, and a measured
sd's standard error ``sigma_mm_stderr``).

``results/table1.json`` also carries ``provenance`` (:class:`stepedge.provenance.Provenance`): the
software versions, the command, the config's and the dictionary's digests and the SHA-256 of every input
file (``inputs``: ``role, path, sha256``); :func:`read_provenance` reads it back.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from stepedge.fit.blur import blur_estimate_of
from stepedge.fit.flatness import FlatnessReport
from stepedge.fit.intervals import Interval
from stepedge.fit.measurement import (
    ChannelFit,
    GlobalFit,
    GlobalFitValues,
    MaterialFit,
    MeasurementResult,
    RecordMatch,
    measurement_result,
)
from stepedge.fit.results import g_constraint
from stepedge.fit.slices import Uncertainty
from stepedge.medium import Medium
from stepedge.provenance import InputFile, Provenance

__all__ = [
    "SCHEMA",
    "GLOBAL_SCHEMA",
    "MATERIAL_SCHEMA",
    "material_fit_to_dict",
    "material_fit_from_dict",
    "write_material_fit_json",
    "read_material_fit_json",
    "global_fit_to_dict",
    "global_fit_from_dict",
    "result_to_dict",
    "result_from_dict",
    "provenance_to_dict",
    "provenance_from_dict",
    "write_global_fit_json",
    "read_global_fit_json",
    "write_results_json",
    "read_results_json",
    "read_provenance",
]

SCHEMA = "stepedge.measurement/3"
GLOBAL_SCHEMA = "stepedge.global_fit/1"
MATERIAL_SCHEMA = "stepedge.material_fit/2"


def _num(v: float) -> float | None:
    """JSON has no NaN: a missing number is null."""
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


def _nan(v: float | None) -> float:
    return float("nan") if v is None else float(v)


def _medium(d: Mapping[str, Any]) -> Medium:
    return Medium(mu_per_mm=float(d["mu_per_mm"]), alpha=float(d["alpha"]), g=float(d["g"]))


def _uncertainty_to_dict(u: Uncertainty) -> dict[str, Any]:
    return {
        "confidence": u.confidence,
        "intervals": {q: [v.lo, v.hi] for q, v in u.intervals.items()},
        "refined": dataclasses.asdict(u.refined),
        "chi2_min": u.chi2_min,
        "dof": u.dof,
        "birge": u.birge,
        "g_lo": u.g_lo,
        "g_hi": u.g_hi,
        "at_grid_edge": u.at_grid_edge,
        "refined_on_subgrid": u.refined_on_subgrid,
        "method": u.method,
        "intervals_at_g": {q: [v.lo, v.hi] for q, v in u.intervals_at_g.items()},
        "shares": dict(u.shares),
        "dominant_uncertainty": u.dominant,
    }


def _uncertainty_from_dict(d: Mapping[str, Any]) -> Uncertainty:
    return Uncertainty(
        confidence=d["confidence"],
        intervals={q: Interval(lo=v[0], hi=v[1]) for q, v in d["intervals"].items()},
        refined=_medium(d["refined"]),
        chi2_min=d["chi2_min"],
        dof=d["dof"],
        birge=d["birge"],
        g_lo=d["g_lo"],
        g_hi=d["g_hi"],
        at_grid_edge=d["at_grid_edge"],
        refined_on_subgrid=d["refined_on_subgrid"],
        method=d["method"],
        intervals_at_g={q: Interval(lo=v[0], hi=v[1]) for q, v in d["intervals_at_g"].items()},
        shares={str(k): float(v) for k, v in d.get("shares", {}).items()},
    )


def _fit_to_dict(f: ChannelFit) -> dict[str, Any]:
    return {
        "material": f.material,
        "channel": f.channel,
        **dataclasses.asdict(f.medium),
        "fit_error": f.fit_error,
        "status": list(f.status),
        "uncertainty": _uncertainty_to_dict(f.uncertainty),
        "runner_up": [{**dataclasses.asdict(r.medium), "distance": r.distance} for r in f.runner_up],
        "flatness": dataclasses.asdict(f.flatness),
    }


def _fit_from_dict(d: Mapping[str, Any]) -> ChannelFit:
    fl = dict(d["flatness"])
    fl["neighbour_ratios"] = tuple(tuple(r) for r in fl["neighbour_ratios"])
    fl["resolving_thicknesses_mm"] = tuple(float(t) for t in fl["resolving_thicknesses_mm"])
    return ChannelFit(
        material=d["material"],
        channel=d["channel"],
        medium=_medium(d),
        fit_error=d["fit_error"],
        runner_up=tuple(RecordMatch(medium=_medium(r), distance=r["distance"]) for r in d["runner_up"]),
        flatness=FlatnessReport(**fl),
        uncertainty=_uncertainty_from_dict(d["uncertainty"]),
        status=tuple(d["status"]),
    )


def global_fit_to_dict(glob: GlobalFit) -> dict[str, Any]:
    """Plain-JSON dict of a :class:`GlobalFit` (``results/fit/measurement.json``)."""
    return {"schema": GLOBAL_SCHEMA, **_global_fields(glob)}


def _global_fields(glob: GlobalFit | MeasurementResult) -> dict[str, Any]:
    return {
        "gamma": glob.gamma,
        "gamma_grid": list(glob.gamma_grid),
        "gamma_objective": list(glob.gamma_objective),
        "g_grid": list(glob.g_grid),
        "g_objective": list(glob.g_objective),
        "g_selected": glob.g_selected,
        "lambda_": glob.lambda_,
        "g_mode": glob.g_mode,
        "g_objective_by_material": {m: list(v) for m, v in glob.g_objective_by_material.items()},
        "g_lo": _num(glob.g_lo),
        "g_hi": _num(glob.g_hi),
        "g_best": _num(glob.g_best),
        "gamma_at_bound": glob.gamma_at_bound,
        "gamma_sd": _num(glob.gamma_sd),
        "confidence": glob.confidence,
        "blur": {
            "mode": glob.blur_mode,
            "sigma_mm": glob.blur_sigma_mm,
            "grid_mm": list(glob.blur_grid_mm),
            "objective": list(glob.blur_objective),
            "sigma_mm_stderr": glob.blur_sigma_mm_stderr,
            **_blur_estimate(glob),
        },
    }


def _blur_estimate(glob: GlobalFit | MeasurementResult) -> dict[str, Any]:
    """The line spread's standard deviation and interval at the fit's confidence (derived: read back from
    the other fields), where it has them."""
    est = blur_estimate_of(glob)
    return {"sd_mm": None if est is None else est[0], "interval_mm": None if est is None else [est[1], est[2]]}


def global_fit_from_dict(d: Mapping[str, Any]) -> GlobalFit:
    """Inverse of :func:`global_fit_to_dict`."""
    if d.get("schema") != GLOBAL_SCHEMA:
        raise ValueError(f"not a {GLOBAL_SCHEMA} document (schema {d.get('schema')!r})")
    return _global_from_fields(d)


def _global_from_fields(d: Mapping[str, Any]) -> GlobalFit:
    return GlobalFit(
        gamma=d["gamma"],
        gamma_grid=tuple(d["gamma_grid"]),
        gamma_objective=tuple(d["gamma_objective"]),
        g_grid=tuple(d["g_grid"]),
        g_objective=tuple(d["g_objective"]),
        g_selected=d["g_selected"],
        lambda_=d["lambda_"],
        g_mode=d["g_mode"],
        g_objective_by_material={m: tuple(v) for m, v in d["g_objective_by_material"].items()},
        g_lo=_nan(d["g_lo"]),
        g_hi=_nan(d["g_hi"]),
        g_best=_nan(d["g_best"]),
        gamma_at_bound=d["gamma_at_bound"],
        gamma_sd=_nan(d.get("gamma_sd")),
        confidence=d["confidence"],
        blur_mode=d["blur"]["mode"],
        blur_sigma_mm=float(d["blur"]["sigma_mm"]),
        blur_grid_mm=tuple(d["blur"]["grid_mm"]),
        blur_objective=tuple(d["blur"]["objective"]),
        blur_sigma_mm_stderr=d["blur"].get("sigma_mm_stderr"),
    )


def result_to_dict(result: MeasurementResult) -> dict[str, Any]:
    """Plain-JSON dict of a :class:`MeasurementResult` (floats, lists, dicts): the global fit's fields,
    the g the constrained fits share once (``g_constrained``: ``mode, value, lo, hi``, null with g free
    or per material; :func:`stepedge.fit.results.g_constraint`) and the channel fits."""
    gc = g_constraint(result)
    return {
        "schema": SCHEMA,
        **_global_fields(result),
        "g_constrained": None if gc is None else dataclasses.asdict(gc),
        "constrained": [_fit_to_dict(f) for f in result.constrained],
        "free": [_fit_to_dict(f) for f in result.free],
    }


def result_from_dict(d: Mapping[str, Any]) -> MeasurementResult:
    """Inverse of :func:`result_to_dict`."""
    if d.get("schema") != SCHEMA:
        raise ValueError(f"not a {SCHEMA} document (schema {d.get('schema')!r})")
    return measurement_result(
        _global_from_fields(d), [_fit_from_dict(f) for f in d["constrained"]], [_fit_from_dict(f) for f in d["free"]]
    )


def material_fit_to_dict(fit: MaterialFit) -> dict[str, Any]:
    """Plain-JSON dict of a :class:`MaterialFit` (``results/materials/<M>/fit.json``)."""
    return {
        "schema": MATERIAL_SCHEMA,
        "material": fit.material,
        "at": dataclasses.asdict(fit.at),
        "constrained": [_fit_to_dict(f) for f in fit.constrained],
        "free": [_fit_to_dict(f) for f in fit.free],
    }


def material_fit_from_dict(d: Mapping[str, Any]) -> MaterialFit:
    """Inverse of :func:`material_fit_to_dict`."""
    if d.get("schema") != MATERIAL_SCHEMA:
        raise ValueError(f"not a {MATERIAL_SCHEMA} document (schema {d.get('schema')!r})")
    at = d["at"]
    return MaterialFit(
        material=d["material"],
        at=GlobalFitValues(
            gamma=float(at["gamma"]), g_selected=float(at["g_selected"]), blur_sigma_mm=float(at["blur_sigma_mm"])
        ),
        constrained=tuple(_fit_from_dict(f) for f in d["constrained"]),
        free=tuple(_fit_from_dict(f) for f in d["free"]),
    )


def provenance_to_dict(p: Provenance) -> dict[str, Any]:
    """Plain-JSON dict of a :class:`Provenance`."""
    return {
        "software": dict(p.software),
        "command": p.command,
        "config_digest": p.config_digest,
        "dictionary_digest": p.dictionary_digest,
        "dictionary_content_sha256": p.dictionary_content_sha256,
        "inputs": [dataclasses.asdict(f) for f in p.inputs],
    }


def provenance_from_dict(d: Mapping[str, Any]) -> Provenance:
    """Inverse of :func:`provenance_to_dict`."""
    return Provenance(
        software=dict(d["software"]),
        command=d["command"],
        config_digest=d["config_digest"],
        dictionary_digest=d["dictionary_digest"],
        dictionary_content_sha256=d["dictionary_content_sha256"],
        inputs=tuple(InputFile(**f) for f in d["inputs"]),
    )


def _write_doc(doc: Mapping[str, Any], path: str | Path) -> None:
    Path(path).write_text(json.dumps(doc, indent=1, allow_nan=False))


def _read_doc(path: str | Path, from_dict: Callable[[Mapping[str, Any]], Any]) -> Any:
    """``from_dict`` of the JSON document at ``path``; an unreadable file or one of another layout is
    refused, naming it."""
    path = Path(path)
    try:
        return from_dict(json.loads(path.read_text()))
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: {exc}") from None


def write_results_json(result: MeasurementResult, path: str | Path, provenance: Provenance | None = None) -> None:
    """Write the full result (gamma curve, g curve, both fit sets with runner-ups and flatness), with its
    provenance when given."""
    doc = result_to_dict(result)
    if provenance is not None:
        doc["provenance"] = provenance_to_dict(provenance)
    _write_doc(doc, path)


def read_provenance(path: str | Path) -> Provenance | None:
    """The provenance a results JSON carries (``results/table1.json``), or None when it has none."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        return provenance_from_dict(doc["provenance"]) if "provenance" in doc else None
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: provenance unreadable ({exc})") from None


def write_global_fit_json(glob: GlobalFit, path: str | Path) -> None:
    """Write the global fit (``results/fit/measurement.json``)."""
    _write_doc(global_fit_to_dict(glob), path)


def read_global_fit_json(path: str | Path) -> GlobalFit:
    """Read what :func:`write_global_fit_json` wrote; a file of another layout is refused, naming it."""
    return _read_doc(path, global_fit_from_dict)


def write_material_fit_json(fit: MaterialFit, path: str | Path) -> None:
    """Write one material's fit (``results/materials/<M>/fit.json``)."""
    _write_doc(material_fit_to_dict(fit), path)


def read_material_fit_json(path: str | Path) -> MaterialFit:
    """Read what :func:`write_material_fit_json` wrote; a file of another layout is refused, naming it."""
    return _read_doc(path, material_fit_from_dict)


def read_results_json(path: str | Path) -> MeasurementResult:
    """Read what :func:`write_results_json` wrote; a file of another layout is refused, naming it."""
    return _read_doc(path, result_from_dict)
