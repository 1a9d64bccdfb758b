"""The bare print's response in air, ``results/dictionary/reflector_response.json`` (schema
``stepedge.reflector_response/1``): the polynomial R(rho) of a glossy reflector's reflectance factor in
its base albedo, per pass, with the key of the setup it was rendered for, cached once per setup.

Written by the ``reflector_response`` rule; read by every stage that solves the reflector's base
albedos from measured ones (:func:`stepedge.render.bare_print.resolve_reflector`) and by the plan, which
refuses an unreachable albedo before any job. The floats are written as Python's shortest repr, which
reads back to the same doubles: the base albedos solved from the file are those solved in memory.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from stepedge.io import atomic_output
from stepedge.render.bare_print import InAirResponse

__all__ = ["RESPONSE_SCHEMA", "response_to_dict", "write_reflector_response", "read_reflector_response"]

RESPONSE_SCHEMA = "stepedge.reflector_response/1"


def response_to_dict(response: InAirResponse) -> dict[str, Any]:
    """JSON-compatible layout: the key, the model (what determines it), R(1) and its standard error for a
    reader, and the coefficients of every pass."""
    return {
        "schema": RESPONSE_SCHEMA,
        "key": response.key,
        "model": dict(response.model),
        "max_reachable": response.max_reachable,
        "max_reachable_stderr": response.stderr(1.0),
        "paths": response.paths,
        "coefficients": [float(c) for c in response.coefficients],
        "per_pass": None if response.per_pass is None else [[float(c) for c in row] for row in response.per_pass],
    }


def write_reflector_response(path: str | Path, response: InAirResponse) -> None:
    """Write the response atomically."""
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(response_to_dict(response), indent=1) + "\n")


def read_reflector_response(path: str | Path) -> InAirResponse:
    """Read a response written by :func:`write_reflector_response` (ValueError naming the file and the
    problem for anything else)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc}): delete it and rerun") from exc
    if not isinstance(d, dict) or d.get("schema") != RESPONSE_SCHEMA:
        raise ValueError(f"{path}: not a {RESPONSE_SCHEMA} file: delete it and rerun")
    try:
        per_pass = None if d["per_pass"] is None else np.asarray(d["per_pass"], float)
        return InAirResponse(
            coefficients=np.asarray(d["coefficients"], float),
            per_pass=per_pass,
            paths=int(d["paths"]),
            model=dict(d["model"]),
            key=str(d["key"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: incomplete response ({exc!r}): delete it and rerun") from exc
