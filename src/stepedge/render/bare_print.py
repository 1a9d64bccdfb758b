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
bisection on [0, 1]. The largest reachable value is R(1), the smallest R(0) (what the coating alone
sends into the camera): a measured value beyond them (and their Monte Carlo error) cannot be a print
of this model, and :func:`solve_base_albedo` refuses it, naming what would change it.

:func:`resolve_reflector` turns a configuration's albedos into the base albedos the dictionary renders
(``config.reflector_albedos`` keeps both meanings); a Lambertian print, or
``setup.reflector.albedo_meaning: base``, takes the value as it is, with no render. The response is a
function of :func:`response_model` alone, and its key (:func:`response_key`) says whether a cached one
(:mod:`stepedge.formats.reflector_response`) is this setup's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stepedge.config import Config, ReflectorAlbedos, RenderSettings, Setup, band_names
from stepedge.io import import_closure, source_hash
from stepedge.provenance import json_sha256
from stepedge.render.setup import Interface, coating_interface, trace_model
from stepedge.seeds import derive_seed, pass_seed

__all__ = [
    "IN_AIR_PATHS",
    "IN_AIR_PASSES",
    "ReflectorAlbedoError",
    "InAirResponse",
    "bare_print_interfaces",
    "response_model",
    "response_key",
    "in_air_response",
    "solve_base_albedo",
    "solve_reflector",
    "resolve_reflector",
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
    return (coating_interface(setup, 1.0),)


@dataclass(frozen=True)
class InAirResponse:
    """The bare print's reflectance factor in air as a polynomial in its base albedo:
    R(rho) = sum_n coefficients[n] rho**n, with the coefficients of every pass (``per_pass``) for its
    standard error. A Lambertian print has R(rho) = rho exactly (``per_pass`` None)."""

    coefficients: np.ndarray
    per_pass: np.ndarray | None
    paths: int
    #: what determines the response (:func:`response_model`), and its digest (:func:`response_key`)
    model: Mapping[str, Any] = field(default_factory=dict)
    key: str = ""

    def reflectance(self, rho: float) -> float:
        return float(np.polynomial.polynomial.polyval(rho, self.coefficients))

    def slope(self, rho: float) -> float:
        """dR/d(rho) at ``rho``: how much the measured value moves per unit of the base albedo (the chain
        rule that turns a measured albedo's sd into its base's)."""
        return float(np.polynomial.polynomial.polyval(rho, np.polynomial.polynomial.polyder(self.coefficients)))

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


def response_model(
    setup: Setup, settings: RenderSettings, *, paths: int = IN_AIR_PATHS, passes: int = IN_AIR_PASSES
) -> dict[str, Any]:
    """Everything that determines the bare print's response in air, JSON-compatible: the reflector's
    coating and roughness, the interfaces' model, the light, the render settings the fast renderer
    takes (variant, max_depth, rr_depth, seed), the path count and the renderer's code."""
    refl = setup.reflector
    return {
        "roughness": refl.roughness,
        "coating_ior": refl.coating_ior,
        "coating_thickness_mm": refl.coating_thickness_mm,
        **trace_model(setup, settings),
        "paths": paths,
        "passes": passes,
        "code": source_hash(*import_closure("render.bare_print", "render.fastpath")),
    }


def response_key(setup: Setup, settings: RenderSettings) -> str:
    """SHA-256 of :func:`response_model`: a cached response with this key is this setup's."""
    return json_sha256(response_model(setup, settings))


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
    model = response_model(setup, settings, paths=paths, passes=passes)
    if seed is not None:  # not the setup's own response: its key says so
        model["seed"] = {"explicit": int(seed)}
    key = json_sha256(model)
    if setup.reflector.roughness <= 0:
        return InAirResponse(coefficients=np.array([0.0, 1.0]), per_pass=None, paths=0, model=model, key=key)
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
    return InAirResponse(
        coefficients=per_pass.mean(axis=0),
        per_pass=per_pass,
        paths=paths // passes * passes,
        model=model,
        key=key,
    )


def solve_base_albedo(
    response: InAirResponse, measured: Sequence[float], bands: Sequence[str], *, what: str
) -> tuple[float, ...]:
    """The base albedo of every band whose print reads ``measured`` in air; a value beyond the
    model's reach (above R(1), or below R(0), the light the coating alone sends into the camera, by more
    than 3 standard errors) raises :class:`ReflectorAlbedoError` naming the band, the value and the
    reachable range. ``what`` names the albedos in the message (e.g. ``setup.reflector.white_albedo``)."""
    top, bottom = response.max_reachable, response.reflectance(0.0)
    m = response.model
    model = (
        f"a print of this model (a base under a coating of IOR {m.get('coating_ior', 0.0):g} and GGX roughness "
        f"{m.get('roughness', 0.0):g}, {m.get('interfaces', '?')} interfaces, under the setup's light)"
    )
    advice = (
        "Check the calibration, or change the model: a lower setup.reflector.coating_ior or roughness "
        "reflects less light away from the camera (setup.interfaces: multiple_scattering keeps the light a "
        "single-scattering rough interface loses); setup.reflector.albedo_meaning: base takes the value as "
        "the base albedo itself"
    )
    out = []
    for band, value in zip(bands, measured, strict=True):
        if value > top + 3.0 * response.stderr(1.0):
            raise ReflectorAlbedoError(
                f"{what} band {band}: {value:.4g} measured in air, but {model.replace('(a base', '(a white base')} "
                f"reaches at most {top:.4f}.\n{advice}"
            )
        if value < bottom - 3.0 * response.stderr(0.0):
            raise ReflectorAlbedoError(
                f"{what} band {band}: {value:.4g} measured in air, but {model.replace('(a base', '(a black base')} "
                f"reads at least {bottom:.4f}: its coating alone sends that much of the light into the camera.\n"
                "Check the calibration, or change the model: a lower setup.reflector.roughness sends less of "
                "the light into the camera off the coating; setup.reflector.albedo_meaning: base takes the "
                "value as the base albedo itself"
            )
        out.append(min(response.base_albedo(min(max(value, bottom), top)), 1.0))
    return tuple(out)


def solve_reflector(
    given: ReflectorAlbedos, response: InAirResponse, bands: Sequence[str], *, what: str
) -> ReflectorAlbedos:
    """The base albedos of a glossy print's measured ones (``given`` unsolved), or ``given`` as it is
    when solved already (a Lambertian print, or the base given). ``what`` names where the measured
    values come from (a config key, or the calibration file) in the refusal."""
    if given.solved:
        return given
    assert given.white_measured is not None and given.black_measured is not None
    white = solve_base_albedo(response, given.white_measured, bands, what=f"{what}white_albedo")
    black = solve_base_albedo(response, given.black_measured, bands, what=f"{what}black_albedo")
    return dataclasses.replace(given, white_base=white, black_base=black, max_reachable=response.max_reachable)


def resolve_reflector(config: Config, response: InAirResponse | None = None, *, what: str | None = None) -> Config:
    """The configuration whose ``setup.reflector`` holds the base albedos, the ones rendered, with both
    meanings in ``config.reflector_albedos``. A glossy print's measured albedos are solved through the
    bare print's ``response`` in air (rendered here when None; a response of another setup is refused);
    a Lambertian print or a given base needs no render.

    Raises
    ------
    ReflectorAlbedoError
        For a measured value beyond the model's reach (:func:`solve_base_albedo`).
    """
    given = config.reflector_albedos
    if given.solved:
        albedos = given
    else:
        if response is None:
            response = in_air_response(config.setup, config.render)
        elif response.key != response_key(config.setup, config.render):
            raise ValueError(
                "the bare print's response in air was rendered for another reflector or render setting "
                "(its key differs): render it again for this setup"
            )
        where = what if what is not None else "setup.reflector."
        albedos = solve_reflector(given, response, band_names(config.bands), what=where)
    assert albedos.white_base is not None and albedos.black_base is not None
    setup = config.setup.replace_reflector(white_albedo=albedos.white_base, black_albedo=albedos.black_base)
    return dataclasses.replace(config, setup=setup, reflector_albedos=albedos)
