"""Setup sensitivity ("robustness") study, paper Sect. 6.1 and Fig. 11.

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021. A second dictionary at one anisotropy (``g = 0.4``)
over a dense (mu_s, mu_a) range at the sample
thicknesses 0.1, 0.2, 0.5 and 1 mm, and for every record its positive and negative *differential*
profiles along seven setup parameters: gel thickness and IOR, reflector white and black albedo,
reflector roughness, sample (surface) roughness and sample thickness. This module renders those
records (:func:`render_thickness`); :mod:`stepedge.studies.robustness_analysis` turns them into Eq. 2
distances, the sensitivity maps of Fig. 11, a ranking and calibration advice.

Grid. With the fast renderer one path set per (t, mu) yields every albedo, so the grid is a
tensor grid in (mu, alpha) -- ``mu`` geometric, ``alpha`` evenly spaced in ``logit(alpha)`` -- and
is *displayed* over (mu_a, mu_s) = (mu (1 - alpha), mu alpha). In log-log (mu_a, mu_s) axes such a
grid is a smooth curvilinear mesh (``log mu_s - log mu_a = logit alpha``, ``mu = mu_s + mu_a``),
dense where printing materials live (mu_a << mu_s). One path set per (t, mu) and perturbed setup
serves a whole row of the map.

Renderer and common random numbers. Everything is rendered with the fast renderer
(:mod:`stepedge.render.fastpath`): a glossy reflector is geometry there (its coating is an albedo-free
interface), so the reflector-roughness row needs no other estimator. Every profile of a (t, mu) --
base and perturbed -- uses the same seed (the base thickness's :func:`stepedge.seeds.set_seed`),
so a perturbation of zero gives exactly the base profile and small perturbations give strongly
correlated Monte Carlo noise. The two reflector albedo perturbations need no new paths at all: the
albedo enters only in :func:`stepedge.render.fastpath.accumulate`, so the base path set is accumulated once
more per albedo variant. Gel thickness/IOR, reflector and sample roughness need one more path set
per (t, mu) and side (a tracer of their own), sample thickness one more per side (same tracer,
slab moved). The reflector-roughness row can have a base of its own
(``robustness.reflector_roughness_base``, e.g. the paper's 0.15 when the setup's reflector is
Lambertian); that base is rendered with the same seeds. Along that row the print is the same print
(``robustness.reflector_roughness_holds: measured``, the default): its reflectance factor in air, what
a calibration measures, is held fixed and the base albedo under the coating is solved again at every
roughness (:class:`SamePrint`), so only the gloss changes; ``base`` holds the base albedo instead.

Sides that a bound clamps to zero (e.g. a roughness of 0 cannot go down) are not rendered; their
distance is 0 and their normalised distance NaN, and the sensitivity of the parameter is the mean of
its remaining sides. Distances are averaged over the three channels.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from stepedge.config import RenderSettings, RobustnessSettings, Setup
from stepedge.progress import Progress
from stepedge.render.fastpath import FastTracer, accumulate, events_per_path
from stepedge.render.scene import KernelCensus
from stepedge.seeds import pass_seed, set_seed

__all__ = [
    "PARAMETERS",
    "LABELS",
    "UNITS",
    "Side",
    "base_value",
    "plan_sides",
    "perturb",
    "RobustnessEngine",
    "render_profiles",
    "ThicknessRecords",
    "render_thickness",
]

log = logging.getLogger(__name__)

#: The seven salient setup parameters of the paper (rows of Fig. 11), in its order.
PARAMETERS = (
    "gel_thickness",
    "gel_ior",
    "reflector_white",
    "reflector_black",
    "reflector_roughness",
    "sample_roughness",
    "sample_thickness",
)
LABELS = {
    "gel_thickness": "gel thickness",
    "gel_ior": "gel IOR",
    "reflector_white": "reflector white albedo",
    "reflector_black": "reflector black albedo",
    "reflector_roughness": "reflector roughness",
    "sample_roughness": "sample roughness",
    "sample_thickness": "sample thickness",
}
UNITS = {
    "gel_thickness": "mm",
    "gel_ior": "",
    "reflector_white": "",
    "reflector_black": "",
    "reflector_roughness": "",
    "sample_roughness": "",
    "sample_thickness": "mm",
}

# ------------------------------------------------------------------------------------- perturbations


@dataclass(frozen=True)
class Side:
    """One differential profile's perturbation: ``delta`` is the signed change actually applied (after
    clamping to the parameter's bounds; 0 when clamped away), ``value`` the perturbed value."""

    parameter: str
    sign: int
    delta: float
    value: float


def _albedo_room(albedo: Sequence[float], sign: int, delta: float) -> float:
    """The largest change <= delta that keeps every band of an albedo within [0, 1]."""
    room = 1.0 - max(albedo) if sign > 0 else min(albedo)
    return min(delta, max(room, 0.0))


def base_value(setup: Setup, parameter: str, t_mm: float) -> float:
    """The unperturbed value of a parameter (albedos: the channel mean)."""
    return {
        "gel_thickness": setup.gel.thickness_mm,
        "gel_ior": setup.gel.ior,
        "reflector_white": float(np.mean(setup.reflector.white_albedo)),
        "reflector_black": float(np.mean(setup.reflector.black_albedo)),
        "reflector_roughness": setup.reflector.roughness,
        "sample_roughness": setup.sample.roughness,
        "sample_thickness": t_mm,
    }[parameter]


def plan_sides(setup: Setup, parameter: str, delta: float, t_mm: float) -> tuple[Side, Side]:
    """The + and - perturbation of ``parameter`` by ``delta``, clamped to its physical bounds."""
    out = []
    for sign in (1, -1):
        v0 = base_value(setup, parameter, t_mm)
        if parameter == "reflector_white":
            d = _albedo_room(setup.reflector.white_albedo, sign, delta)
        elif parameter == "reflector_black":
            d = _albedo_room(setup.reflector.black_albedo, sign, delta)
        elif parameter in ("reflector_roughness", "sample_roughness"):
            d = min(delta, 1.0 - v0) if sign > 0 else min(delta, v0)
        elif parameter == "gel_ior":
            d = delta if sign > 0 else min(delta, v0 - 1.0 - 1e-3)
        else:  # lengths stay positive (at least a tenth of the base)
            d = delta if sign > 0 else min(delta, 0.9 * v0)
        d = max(float(d), 0.0)
        out.append(Side(parameter, sign, sign * d, v0 + sign * d))
    return out[0], out[1]


def perturb(setup: Setup, parameter: str, delta: float) -> Setup:
    """The setup with ``parameter`` changed by ``delta`` (sample thickness is not part of the setup:
    returned unchanged; albedos change on every channel)."""
    r, gel, smp = setup.reflector, setup.gel, setup.sample
    if parameter == "gel_thickness":
        return dataclasses.replace(setup, gel=dataclasses.replace(gel, thickness_mm=gel.thickness_mm + delta))
    if parameter == "gel_ior":
        return dataclasses.replace(setup, gel=dataclasses.replace(gel, ior=gel.ior + delta))
    if parameter == "reflector_white":
        return setup.replace_reflector(
            white_albedo=tuple(v + delta for v in r.white_albedo), black_albedo=r.black_albedo
        )
    if parameter == "reflector_black":
        return setup.replace_reflector(
            white_albedo=r.white_albedo, black_albedo=tuple(v + delta for v in r.black_albedo)
        )
    if parameter == "reflector_roughness":
        return dataclasses.replace(setup, reflector=dataclasses.replace(r, roughness=r.roughness + delta))
    if parameter == "sample_roughness":
        return dataclasses.replace(setup, sample=dataclasses.replace(smp, roughness=smp.roughness + delta))
    if parameter == "sample_thickness":
        return setup
    raise ValueError(f"unknown setup parameter {parameter!r}; expected one of {PARAMETERS}")


# ----------------------------------------------------------------------------------------- rendering


class RobustnessEngine:
    """Renders (n_alpha, 3, pixel) profiles for (setup, t, mu), one fast tracer per distinct stack
    (setups that differ only in their reflector albedos share it). One path set per (stack, t, mu),
    accumulated for every requested albedo variant, with the base seed of the (t, mu)."""

    def __init__(self, render: RenderSettings, settings: RobustnessSettings) -> None:
        self.render_settings, self.settings = render, settings
        self._fast: dict[Setup, Any] = {}

    def _tracer(self, setup: Setup) -> Any:
        unit = setup.unit_reflector()
        if unit not in self._fast:
            self._fast[unit] = FastTracer(unit, self.settings.fast_settings(self.render_settings))
        return self._fast[unit]

    def render(
        self, setups: Sequence[Setup], t_render: float, t_seed: float, mu: float
    ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(mean, stderr, half) per setup; the setups may differ only in their reflector albedos.
        ``half`` is half the difference of the means of the two halves of the passes: zero-mean noise
        with the variance of ``mean``, from the same random numbers, for the Monte Carlo floor of a
        difference."""
        st, alphas = self.settings, self.settings.alpha
        rec = setups[0].record
        tracer = self._tracer(setups[0])
        tracer.update(t_mm=t_render, g=st.g, mu_per_mm=mu)
        seed = set_seed(st.seed, t_mm=t_seed, g=st.g, mu_per_mm=mu)
        per_pass = st.paths_per_set // st.passes
        acc: list[list[np.ndarray]] = [[] for _ in setups]
        for p in range(st.passes):
            ps = tracer.trace(pass_seed(seed, p), per_pass, max(alphas))
            for j, s in enumerate(setups):
                acc[j].append(
                    accumulate(ps, alphas, s.reflector.black_albedo, s.reflector.white_albedo, rec.pixels, rec.width_mm)
                )
        out = []
        h = st.passes // 2
        for a in acc:
            m = np.stack(a)
            half = 0.5 * (m[:h].mean(axis=0) - m[h : 2 * h].mean(axis=0))
            out.append((m.mean(axis=0), m.std(axis=0, ddof=1) / math.sqrt(st.passes), half))
        return out


def render_profiles(
    setup: Setup,
    render: RenderSettings,
    settings: RobustnessSettings,
    t_mm: float,
    mu: float,
    parameter: str | None = None,
    delta: float = 0.0,
    engine: Any = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One (t, mu) row of records (alpha, channel, pixel) with ``parameter`` perturbed by ``delta``
    (``None``: the base), with the base's seed: ``delta = 0`` reproduces the base bytes exactly."""
    s = setup if parameter is None else perturb(setup, parameter, delta)
    t_render = t_mm + delta if parameter == "sample_thickness" else t_mm
    engine = engine or RobustnessEngine(render, settings)
    mean, stderr, _ = engine.render([s], t_render, t_mm, mu)[0]
    return mean, stderr


@dataclass
class ThicknessRecords:
    """Base and differential profiles of one thickness.

    base, base_stderr : (mu, alpha, channel, pixel), the study's base
    row_base : (parameter, mu, alpha, channel, pixel), each row's own base (= base, except the
        reflector-roughness row with a base roughness of its own: rendered with the same seeds)
    profiles : (parameter, side, mu, alpha, channel, pixel), side 0 is +delta, side 1 is -delta
    row_base_half, profiles_half : the same shapes, half-sample noise of each profile (see RobustnessEngine.render);
        ``row_base + profiles_half - row_base_half`` is a "null" differential profile with the Monte
        Carlo noise of the difference and no signal
    deltas, values : (parameter, side) the signed change applied (0: clamped away, not rendered) and
        the perturbed value; base_values (parameter,); methods (parameter,) the renderer of each row
        ("fast")
    """

    t_mm: float
    g: float
    mu_per_mm: np.ndarray
    alpha: np.ndarray
    x_mm: np.ndarray
    parameters: tuple[str, ...]
    base: np.ndarray
    base_stderr: np.ndarray
    row_base: np.ndarray
    profiles: np.ndarray
    deltas: np.ndarray
    values: np.ndarray
    base_values: np.ndarray
    methods: tuple[str, ...]
    row_base_half: np.ndarray
    profiles_half: np.ndarray
    seconds: float = 0.0


def _render_groups(
    engine: RobustnessEngine,
    groups: dict[tuple[Any, float], list[Setup]],
    labels: dict[tuple[Any, float], str],
    render: RenderSettings,
    settings: RobustnessSettings,
    *,
    t_mm: float,
    n_pixels: int,
    progress: bool,
    t0: float,
) -> tuple[dict, dict, dict]:
    """Every path set of one thickness: for each (stack, rendered thickness) its albedo variants'
    records, standard errors and half-pass records, each (variant, mu, alpha, channel, pixel); the
    log's time counts from ``t0`` (``time.perf_counter``)."""
    n_mu, n_a, n_p = len(settings.mu_per_mm), len(settings.alpha), n_pixels
    results: dict[tuple[Any, float], np.ndarray] = {}
    stderrs: dict[tuple[Any, float], np.ndarray] = {}
    halves: dict[tuple[Any, float], np.ndarray] = {}
    jobs = [(key, k, mu) for key in groups for k, mu in enumerate(settings.mu_per_mm)]
    reporter = (
        Progress("set", [events_per_path(mu * key[1], render.max_depth) for key, _, mu in jobs], "paths", log)
        if progress
        else None
    )
    census = KernelCensus().start(render.variant) if progress else KernelCensus()
    if progress:
        log.info(
            "t = %g mm: %d path sets (%d stacks x %d mu) of %d paths, %d albedos each",
            t_mm,
            len(jobs),
            len(groups),
            n_mu,
            settings.paths_per_set,
            n_a,
        )
    for key, setups in groups.items():
        arr = np.empty((len(setups), n_mu, n_a, 3, n_p))
        err, hlf = np.empty_like(arr), np.empty_like(arr)
        for k, mu in enumerate(settings.mu_per_mm):
            t_set = time.perf_counter()
            for j, (m, e, h) in enumerate(engine.render(setups, key[1], t_mm, mu)):
                arr[j, k], err[j, k], hlf[j, k] = m, e, h
            if reporter is not None:
                reporter.step(
                    f"({labels[key]}, t {key[1]:g} mm, mu {mu:g}/mm, {len(setups)} albedo variants)",
                    settings.paths_per_set,
                    time.perf_counter() - t_set,
                )
                census.take()
        results[key], stderrs[key], halves[key] = arr, err, hlf
    if progress:
        log.info("t = %g mm: %d path sets in %.1f s; %s", t_mm, len(jobs), time.perf_counter() - t0, census.summary())
    return results, stderrs, halves


class SamePrint:
    """Setups of another reflector roughness with the print's reflectance factor in air held fixed: the base
    albedo under the coating solved again (:mod:`stepedge.render.bare_print`), each stack's response in air
    rendered once."""

    def __init__(self, render: RenderSettings) -> None:
        self.render = render
        self._responses: dict[Setup, Any] = {}

    def response(self, setup: Setup) -> Any:
        from stepedge.render.bare_print import in_air_response

        unit = setup.unit_reflector()
        if unit not in self._responses:
            self._responses[unit] = in_air_response(setup, self.render)
        return self._responses[unit]

    def same_print(self, reference: Setup, setup: Setup) -> Setup:
        """``setup`` with the base albedos whose bare print reads in air what ``reference``'s does."""
        from stepedge.render.bare_print import solve_base_albedo

        if setup.reflector == reference.reflector:
            return setup
        ref, new = self.response(reference), self.response(setup)
        refl = reference.reflector
        bands = [str(i) for i in range(len(refl.white_albedo))]
        what = f"robustness, the reflector-roughness row at GGX {setup.reflector.roughness:g}: "
        white = solve_base_albedo(new, [ref.reflectance(v) for v in refl.white_albedo], bands, what=what + "white")
        black = solve_base_albedo(new, [ref.reflectance(v) for v in refl.black_albedo], bands, what=what + "black")
        return setup.replace_reflector(white_albedo=white, black_albedo=black)


def render_thickness(
    setup: Setup, render: RenderSettings, settings: RobustnessSettings, t_mm: float, progress: bool = True
) -> ThicknessRecords:
    """Render the base records and every differential profile of one thickness; with ``progress``,
    one log line per path set (which stack and mu, paths per second, elapsed, ETA) and the kernels."""
    t0 = time.perf_counter()
    n_mu, n_a, n_p = len(settings.mu_per_mm), len(settings.alpha), setup.record.pixels
    params = settings.perturbed
    engine = RobustnessEngine(render, settings)
    in_air = SamePrint(render)
    # requests: (stack, t_render) -> list of setups (its albedo variants)
    groups: dict[tuple[Any, float], list[Setup]] = {}
    labels: dict[tuple[Any, float], str] = {}

    def request(s: Setup, t_render: float, label: str) -> tuple[tuple[Any, float], int]:
        key = (s.unit_reflector(), float(t_render))
        lst = groups.setdefault(key, [])
        labels.setdefault(key, label)
        if s not in lst:
            lst.append(s)
        return key, lst.index(s)

    base_req = request(setup, t_mm, "base")
    rows: list[tuple[Any, list[Any]]] = []
    deltas = np.zeros((len(params), 2))
    values = np.zeros((len(params), 2))
    base_values = np.zeros(len(params))
    for i, q in enumerate(params):
        row_setup = setup
        if q == "reflector_roughness" and settings.reflector_roughness_base is not None:
            row_setup = dataclasses.replace(
                setup, reflector=dataclasses.replace(setup.reflector, roughness=settings.reflector_roughness_base)
            )
        sides = plan_sides(row_setup, q, settings.deltas[q], t_mm)
        pert = [perturb(row_setup, q, sd.delta) for sd in sides]
        if q == "reflector_roughness" and settings.reflector_roughness_holds == "measured":
            # the same print as a calibration would measure it: only the gloss changes
            row_setup = in_air.same_print(setup, row_setup)
            pert = [in_air.same_print(setup, ps) for ps in pert]
        base_values[i] = base_value(row_setup, q, t_mm)
        row_req = base_req if row_setup == setup else request(row_setup, t_mm, f"{q} base {base_values[i]:g}")
        side_reqs = []
        for j, (sd, ps) in enumerate(zip(sides, pert)):
            deltas[i, j], values[i, j] = sd.delta, sd.value
            t_render = t_mm + sd.delta if q == "sample_thickness" else t_mm
            side_reqs.append(None if sd.delta == 0 else request(ps, t_render, f"{q} {sd.value:g}"))
        rows.append((row_req, side_reqs))
    results, stderrs, halves = _render_groups(
        engine, groups, labels, render, settings, t_mm=t_mm, n_pixels=n_p, progress=progress, t0=t0
    )
    base = results[base_req[0]][base_req[1]]
    row_base = np.empty((len(params), n_mu, n_a, 3, n_p))
    profiles = np.empty((len(params), 2, n_mu, n_a, 3, n_p))
    row_half, prof_half = np.empty_like(row_base), np.empty_like(profiles)
    for i, (row_req, side_reqs) in enumerate(rows):
        row_base[i] = results[row_req[0]][row_req[1]]
        row_half[i] = halves[row_req[0]][row_req[1]]
        for j, req in enumerate(side_reqs):
            profiles[i, j] = row_base[i] if req is None else results[req[0]][req[1]]
            prof_half[i, j] = row_half[i] if req is None else halves[req[0]][req[1]]
    return ThicknessRecords(
        t_mm=float(t_mm),
        g=settings.g,
        mu_per_mm=np.asarray(settings.mu_per_mm),
        alpha=np.asarray(settings.alpha),
        x_mm=np.asarray(setup.record.x_mm()),
        parameters=tuple(params),
        base=base,
        base_stderr=stderrs[base_req[0]][base_req[1]],
        row_base=row_base,
        profiles=profiles,
        deltas=deltas,
        values=values,
        base_values=base_values,
        methods=tuple("fast" for _ in params),
        row_base_half=row_half,
        profiles_half=prof_half,
        seconds=time.perf_counter() - t0,
    )
