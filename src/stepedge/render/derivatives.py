"""The records' derivatives with respect to the setup parameters of the uncertainty budget (config
``setup.uncertainty``), rendered with the records' own path sets (common random numbers).

The reflector albedos' are exact and free: the records are polynomials in the albedos, differentiated
in the accumulation itself (:func:`stepedge.render.fastpath.accumulate`). A geometric parameter's (the
sample thickness, the gel's thickness and index, the sample's index and roughness) is a central
difference: every pass traced again at the parameter moved by +-step with the pass's own seed. The
records themselves keep their bytes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from stepedge.config import RenderSettings, Setup

__all__ = ["ALBEDO_PARAMETERS", "DERIVATIVE_STEPS", "perturbed_setup", "difference_sides", "SetupDerivatives"]


#: The reflector albedo derivatives, free from every path set: channel c's is with respect to band c's albedo.
ALBEDO_PARAMETERS = ("reflector_white", "reflector_black")

#: The step of each geometric derivative's central difference (``thickness`` and ``gel_thickness`` in
#: mm); the albedos' are exact (:func:`accumulate`), their step 0.
DERIVATIVE_STEPS = {
    "reflector_white": 0.0,
    "reflector_black": 0.0,
    "thickness": 5e-3,
    "gel_thickness": 5e-3,
    "gel_ior": 1e-2,
    "sample_ior": 1e-2,
    "sample_roughness": 1e-2,
}


def perturbed_setup(setup: Setup, name: str, delta: float) -> Setup:
    """The stack with the geometric parameter ``name`` (not ``thickness``, a grid axis) moved by ``delta``."""
    if name == "gel_thickness":
        return dataclasses.replace(
            setup, gel=dataclasses.replace(setup.gel, thickness_mm=setup.gel.thickness_mm + delta)
        )
    if name == "gel_ior":
        return dataclasses.replace(setup, gel=dataclasses.replace(setup.gel, ior=setup.gel.ior + delta))
    if name == "sample_ior":
        return dataclasses.replace(setup, sample=dataclasses.replace(setup.sample, ior=setup.sample.ior + delta))
    if name == "sample_roughness":
        rough = setup.sample.roughness + delta
        return dataclasses.replace(setup, sample=dataclasses.replace(setup.sample, roughness=rough))
    raise ValueError(f"no geometric setup parameter {name!r}")


def difference_sides(setup: Setup, name: str) -> tuple[float, float]:
    """The (minus, plus) offsets of ``name``'s difference: central, but one-sided (0, step) at a
    roughness below its step (a roughness cannot be negative)."""
    h = DERIVATIVE_STEPS[name]
    if name == "sample_roughness" and setup.sample.roughness < h:
        return 0.0, h
    return -h, h


class SetupDerivatives:
    """The derivatives ``names`` of a renderer's records: the side tracers of each geometric parameter
    other than the thickness (built once with ``tracer_factory(setup, settings)``) and its sides."""

    def __init__(
        self, setup: Setup, settings: RenderSettings, names: Sequence[str], tracer_factory: Callable[..., Any]
    ) -> None:
        self.names = tuple(names)
        unknown = [d for d in self.names if d not in DERIVATIVE_STEPS]
        if unknown:
            raise ValueError(f"no record derivative for setup parameter(s) {unknown}")
        self.sides: dict[str, tuple[float, float]] = {}
        self.tracers: dict[str, tuple[Any, Any]] = {}
        for name in self.names:
            if name in ALBEDO_PARAMETERS:
                continue
            if name == "thickness":
                self.sides[name] = (-DERIVATIVE_STEPS[name], DERIVATIVE_STEPS[name])
                continue
            lo, hi = difference_sides(setup, name)
            self.sides[name] = (lo, hi)
            self.tracers[name] = tuple(
                None if d == 0.0 else tracer_factory(perturbed_setup(setup, name, d), settings) for d in (lo, hi)
            )

    def of_pass(
        self,
        tracer: Any,
        accumulate: Callable[[Any], np.ndarray],
        mean: np.ndarray,
        albedo: dict[str, np.ndarray],
        trace: tuple[int, int, float],
        point: tuple[float, float, float],
    ) -> np.ndarray:
        """One pass's derivatives (alpha, parameter, channel, pixel) of its records ``mean``: ``albedo`` the
        albedos' (from the accumulation), ``trace`` the pass's (seed, paths, alpha bound), ``point`` its
        (t_mm, g, mu_per_mm); ``tracer`` traces the records, ``accumulate`` turns paths into records."""
        seed, n, alpha_max = trace
        t_mm, g, mu = point
        out = np.empty((mean.shape[0], len(self.names), *mean.shape[1:]))
        for i, name in enumerate(self.names):
            if name in ALBEDO_PARAMETERS:
                out[:, i] = albedo[name]
                continue
            lo, hi = self.sides[name]
            sides = []
            for k, d in enumerate((lo, hi)):
                if d == 0.0:
                    sides.append(mean)
                    continue
                if name == "thickness":
                    hits = tracer._hits_per_lane  # the records' tracer sizes its hit buffer by its last trace
                    tracer.update(t_mm=t_mm + d, g=g, mu_per_mm=mu)
                    side = tracer.trace(seed, n, alpha_max)
                    tracer.update(t_mm=t_mm, g=g, mu_per_mm=mu)
                    tracer._hits_per_lane = hits
                else:
                    other = self.tracers[name][k]
                    other.update(t_mm=t_mm, g=g, mu_per_mm=mu)
                    side = other.trace(seed, n, alpha_max)
                sides.append(accumulate(side))
            out[:, i] = (sides[1] - sides[0]) / (hi - lo)
        return out
