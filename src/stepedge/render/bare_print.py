"""What a reflector albedo means: the bare print's reflectance factor in air, and the base albedo under its coating.

The calibration (paper Sect. 5.2) measures the bare reflector's reflectance factor in air, under the
setup's light and camera. For a Lambertian print (``setup.reflector.roughness`` 0) that is the albedo
the dictionary renders. A glossy print is modelled as a Lambertian base of albedo rho under a clear
coating (:func:`stepedge.render.setup.stack_interfaces`), and its reflectance factor in air,
R(rho), is not rho: the coating reflects part of the light away from the camera, and traps part of
the rest by total internal reflection, which meets the base again. This module renders the bare
print in air with the fast renderer (:class:`stepedge.render.fastpath.FastTracer` over a stack of the
coating alone, with air above) and solves R(rho) = measured for the base albedo, per band.

Every path of the bare print carries its weight W times rho**n for its n hits of the base, so one
path set gives the whole response as a polynomial, R(rho) = sum_n c_n rho**n with c_n the mean
weight of the paths with n hits (:class:`InAirResponse`); it increases with rho, and the solve is a
bisection on [0, 1]. The largest reachable value is R(1): a measured value above it (beyond its
Monte Carlo error) cannot be a print of this model, and :func:`solve_base_albedo` refuses it, naming
what would change it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stepedge.config import RenderSettings, Setup
from stepedge.render.setup import COATING, Interface
from stepedge.seeds import derive_seed, pass_seed

__all__ = [
    "IN_AIR_PATHS",
    "IN_AIR_PASSES",
    "ReflectorAlbedoError",
    "InAirResponse",
    "bare_print_interfaces",
    "in_air_response",
    "solve_base_albedo",
]

#: Paths and passes of the bare print's response: a standard error of about 5e-4 on R(1) under the
#: ring (an escaping path sees the ring or not).
IN_AIR_PATHS = 1 << 22
IN_AIR_PASSES = 16


class ReflectorAlbedoError(ValueError):
    """A measured reflector albedo the print's model cannot reach."""


def bare_print_interfaces(setup: Setup, thickness_mm: float = 0.0) -> tuple[Interface, ...]:
    """The bare glossy print in air: its coating's interface (coating IOR below, air above); the
    thickness argument (a tracer's stack signature) is ignored."""
    refl = setup.reflector
    return (
        Interface(
            name=COATING,
            z_mm=refl.coating_thickness_mm,
            ior_below=refl.coating_ior,
            ior_above=1.0,
            medium_below=False,
            medium_above=False,
            roughness=refl.roughness,
            microfacet=setup.interfaces,
        ),
    )


@dataclass(frozen=True)
class InAirResponse:
    """The bare print's reflectance factor in air as a polynomial in its base albedo:
    R(rho) = sum_n coefficients[n] rho**n, with the coefficients of every pass (``per_pass``) for its
    standard error. A Lambertian print has R(rho) = rho exactly (``per_pass`` None)."""

    coefficients: np.ndarray
    per_pass: np.ndarray | None
    paths: int

    def reflectance(self, rho: float) -> float:
        return float(np.polynomial.polynomial.polyval(rho, self.coefficients))

    def stderr(self, rho: float) -> float:
        if self.per_pass is None:
            return 0.0
        values = np.polynomial.polynomial.polyval(rho, self.per_pass.T)
        return float(values.std(ddof=1) / np.sqrt(values.size))

    @property
    def max_reachable(self) -> float:
        return self.reflectance(1.0)

    def base_albedo(self, measured: float) -> float:
        """The base albedo whose print reads ``measured`` in air (``measured`` <= R(1))."""
        if measured <= 0.0:
            return 0.0
        lo, hi = 0.0, 1.0
        for _ in range(60):  # R is a polynomial with non-negative coefficients: increasing on [0, 1]
            mid = 0.5 * (lo + hi)
            if self.reflectance(mid) < measured:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)


def in_air_response(
    setup: Setup,
    settings: RenderSettings,
    *,
    paths: int = IN_AIR_PATHS,
    passes: int = IN_AIR_PASSES,
    seed: int | None = None,
) -> InAirResponse:
    """Render the bare print in air under the setup's light and camera (the fast renderer, at the
    settings' variant, max_depth and Russian roulette). The seed defaults to one derived from the
    render seed, so the response is a function of the setup and settings."""
    if setup.reflector.roughness <= 0:
        return InAirResponse(coefficients=np.array([0.0, 1.0]), per_pass=None, paths=0)
    from stepedge.render.fastpath import FastTracer

    tracer = FastTracer(setup, dataclasses.replace(settings, integrator="fast"), stack=bare_print_interfaces)
    tracer.update(t_mm=1.0, g=0.0, mu_per_mm=1.0)
    base_seed = derive_seed(int(settings.seed), "bare print in air") if seed is None else int(seed)
    rows = []
    for p in range(passes):
        ps = tracer.trace(pass_seed(base_seed, p), paths // passes, 1.0)
        n_hits = np.bincount(ps.hit_path, minlength=ps.weight.size)
        rows.append(np.bincount(n_hits, weights=ps.weight) / max(ps.n_paths, 1))
    width = max(r.size for r in rows)
    per_pass = np.stack([np.pad(r, (0, width - r.size)) for r in rows])
    return InAirResponse(coefficients=per_pass.mean(axis=0), per_pass=per_pass, paths=paths // passes * passes)


def solve_base_albedo(
    response: InAirResponse, measured: Sequence[float], bands: Sequence[str], *, what: str, setup: Setup
) -> tuple[float, ...]:
    """The base albedo of every band whose print reads ``measured`` in air; a value beyond the
    model's reach (above R(1) by more than 3 standard errors) raises :class:`ReflectorAlbedoError`
    naming the band, the value and the largest reachable one. ``what`` names the albedos in the
    message (e.g. ``setup.reflector.white_albedo``)."""
    top = response.max_reachable
    allowance = 3.0 * response.stderr(1.0)
    out = []
    for band, value in zip(bands, measured, strict=True):
        if value > top + allowance:
            refl = setup.reflector
            raise ReflectorAlbedoError(
                f"{what} band {band}: {value:.4g} measured in air, but a print of this model reaches at most "
                f"{top:.4f} (a white base under a coating of IOR {refl.coating_ior:g} and GGX roughness "
                f"{refl.roughness:g}, {setup.interfaces} interfaces, under the setup's light). Check the "
                "calibration, or change the model: a lower setup.reflector.coating_ior or roughness reflects "
                "less light away from the camera; setup.reflector.albedo_meaning: base takes the value as the "
                "base albedo itself"
            )
        out.append(min(response.base_albedo(min(value, top)), 1.0))
    return tuple(out)
