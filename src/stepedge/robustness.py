"""Setup sensitivity ("robustness") study, paper Sect. 6.1 and Fig. 11.

A second dictionary at one anisotropy (``g = 0.4``) over a dense (mu_s, mu_a) range at the sample
thicknesses 0.1, 0.2, 0.5 and 1 mm, and for every record its positive and negative *differential*
profiles along seven setup parameters: gel thickness and IOR, reflector white and black albedo,
reflector roughness, sample (surface) roughness and sample thickness. The Eq. 2 profile distance
(:func:`stepedge.fit.profile_distance`, ``lambda`` = ``fit.lambda``, the fit's gradient estimator)
between each differential profile and its base, divided by the size of the perturbation, gives the
sensitivity maps of Fig. 11, a ranking of the parameters, and the accuracy to which each parameter
must be known to keep the error below a target distance (first order: ``target / sensitivity``).

Grid. With the fast renderer one path set per (t, mu) yields every albedo, so the grid is a
tensor grid in (mu, alpha) -- ``mu`` geometric, ``alpha`` evenly spaced in ``logit(alpha)`` -- and
is *displayed* over (mu_a, mu_s) = (mu (1 - alpha), mu alpha). In log-log (mu_a, mu_s) axes such a
grid is a smooth curvilinear mesh (``log mu_s - log mu_a = logit alpha``, ``mu = mu_s + mu_a``),
dense where printing materials live (mu_a << mu_s). One path set per (t, mu) and perturbed setup
serves a whole row of the map.

Renderers and common random numbers. Every profile of a (t, mu) -- base and perturbed -- uses the
same seed (the base thickness's :func:`stepedge.fastpath.set_seed`; per record for volpath), so a
perturbation of zero gives exactly the base profile and small perturbations give strongly correlated
Monte Carlo noise. The two reflector albedo perturbations need no new paths at all: the fast
renderer's albedo enters only in :func:`stepedge.fastpath.accumulate`, so the base path set is
accumulated once more per albedo variant. Gel thickness/IOR and sample roughness need one more
path set per (t, mu) and side (a scene of their own), sample thickness one more per side (same
scene, slab moved). The fast renderer refuses a glossy reflector (roughness > 0: the roughplastic
BSDF's weight and lobe choice depend on the albedo), so **every profile that involves a reflector
roughness > 0 -- the reflector-roughness row, and everything if the setup's reflector is glossy --
falls back to stock Mitsuba volpath** (:class:`stepedge.render.RecordRenderer`, one record at a
time, ``spp = robustness.volpath_spp``), and that row's base is rendered with volpath too, with the
same per-record seeds, so that the difference is not the difference of two estimators.

Sides that a bound clamps to zero (e.g. a roughness of 0 cannot go down) are not rendered; their
distance is 0 and their normalised distance NaN, and the sensitivity of the parameter is the mean of
its remaining sides. Distances are averaged over the three channels.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from stepedge.config import Config, RenderSettings, Setup
from stepedge.fit import GRADIENT_SPACING

__all__ = [
    "PARAMETERS",
    "LABELS",
    "UNITS",
    "DEFAULT_DELTAS",
    "PRESETS",
    "DEFAULTS",
    "RobustnessSettings",
    "Side",
    "ThicknessRecords",
    "settings_from_config",
    "logit_space",
    "plan_sides",
    "perturb",
    "render_profiles",
    "render_thickness",
    "save_records",
    "load_records",
    "record_distances",
    "distance_frame",
    "sensitivity_maps",
    "ranking_frame",
    "ranking_markdown",
    "advice",
    "advice_markdown",
    "figure_robustness",
    "estimated_runtime_min",
    "robustness_render_stage",
    "robustness_analyse_stage",
]

log = logging.getLogger(__name__)

#: The seven salient setup parameters of the paper (rows of Fig. 11), in its order.
PARAMETERS = ("gel_thickness", "gel_ior", "reflector_white", "reflector_black", "reflector_roughness",
              "sample_roughness", "sample_thickness")
LABELS = {"gel_thickness": "gel thickness", "gel_ior": "gel IOR", "reflector_white": "reflector white albedo",
          "reflector_black": "reflector black albedo", "reflector_roughness": "reflector roughness",
          "sample_roughness": "sample roughness", "sample_thickness": "sample thickness"}
UNITS = {"gel_thickness": "mm", "gel_ior": "", "reflector_white": "", "reflector_black": "",
         "reflector_roughness": "", "sample_roughness": "", "sample_thickness": "mm"}
#: Default perturbations (+-): plausible calibration uncertainties of each parameter.
DEFAULT_DELTAS = {"gel_thickness": 0.01, "gel_ior": 0.02, "reflector_white": 0.01, "reflector_black": 0.01,
                  "reflector_roughness": 0.05, "sample_roughness": 0.02, "sample_thickness": 0.02}

#: Grid and sampling of the two layouts; explicit ``robustness`` keys override them.
#: demo: 4 t x 5 mu x 5 alpha = 100 base records (~1.5k profiles), about 2-3 minutes on 2 cores.
#: paper: 4 t x 25 mu x 20 alpha = 2000 base records, 30k profiles in all, like the paper's study.
PRESETS: dict[str, dict[str, Any]] = {
    "demo": {"mu": (1.0, 30.0, 5), "alpha": (0.5, 0.999, 5), "paths_per_set": 16384, "passes": 4,
             "volpath_spp": 32},
    "paper": {"mu": (1.0, 30.0, 25), "alpha": (0.5, 0.9995, 20), "paths_per_set": 262144, "passes": 16,
              "volpath_spp": 1024},
}

#: The ``robustness`` config section and its defaults (mirrored by docs/robustness-schema.yaml).
DEFAULTS: dict[str, Any] = {
    "size": "demo",
    "g": 0.4,
    "t_mm": [0.1, 0.2, 0.5, 1.0],
    "mu_per_mm": None,
    "alpha": None,
    "paths_per_set": None,
    "passes": None,
    "volpath_spp": None,
    "seed": None,
    "perturbed": list(PARAMETERS),
    "deltas": dict(DEFAULT_DELTAS),
    "reflector_roughness_base": None,
    "noise_correction": True,
    "target": {"mode": "noise", "distance": 0.05, "noise_sigma": 0.002},
}


def logit_space(lo: float, hi: float, n: int) -> tuple[float, ...]:
    """``n`` albedos from ``lo`` to ``hi`` evenly spaced in logit(alpha) (dense towards alpha = 1)."""
    if n == 1:
        return (float(lo),)
    z = np.linspace(math.log(lo / (1 - lo)), math.log(hi / (1 - hi)), n)
    return tuple(float(f"{v:.6g}") for v in 1.0 / (1.0 + np.exp(-z)))


def _geom_space(lo: float, hi: float, n: int) -> tuple[float, ...]:
    if n == 1:
        return (float(lo),)
    return tuple(float(f"{v:.5g}") for v in np.geomspace(lo, hi, n))


@dataclass(frozen=True)
class RobustnessSettings:
    """The ``robustness`` config section with the layout's defaults filled in."""

    size: str
    g: float
    t_mm: tuple[float, ...]
    mu_per_mm: tuple[float, ...]
    alpha: tuple[float, ...]
    paths_per_set: int
    passes: int
    volpath_spp: int
    seed: int
    perturbed: tuple[str, ...]
    deltas: Mapping[str, float]
    reflector_roughness_base: float | None
    target_mode: str
    target_distance: float
    noise_sigma: float
    noise_correction: bool = True

    @classmethod
    def from_mapping(cls, section: Mapping[str, Any] | None, render: RenderSettings) -> "RobustnessSettings":
        """Validate the section (unknown keys and bad values raise ValueError naming the key)."""
        raw = dict(section or {})
        unknown = sorted(set(raw) - set(DEFAULTS))
        if unknown:
            raise ValueError(f"unknown key(s) robustness.{', robustness.'.join(unknown)}")
        s = copy.deepcopy(DEFAULTS)
        for k, v in raw.items():
            if k in ("deltas", "target") and v is not None:
                extra = sorted(set(v) - set(s[k]))
                if extra:
                    raise ValueError(f"unknown key(s) robustness.{k}.{', '.join(extra)}")
                s[k].update(v)
            else:
                s[k] = v
        if s["size"] not in PRESETS:
            raise ValueError(f"robustness.size must be one of {sorted(PRESETS)}, got {s['size']!r}")
        p = PRESETS[s["size"]]
        mu = tuple(float(v) for v in s["mu_per_mm"]) if s["mu_per_mm"] is not None else _geom_space(*p["mu"])
        alpha = tuple(float(v) for v in s["alpha"]) if s["alpha"] is not None else logit_space(*p["alpha"])
        t = tuple(float(v) for v in s["t_mm"])
        for name, vals, lo, hi in (("mu_per_mm", mu, 0.0, math.inf), ("alpha", alpha, 0.0, 1.0),
                                   ("t_mm", t, 0.0, math.inf)):
            if not vals or any(not (lo < v <= hi) for v in vals):
                raise ValueError(f"robustness.{name}: need a non-empty list of values in ({lo}, {hi}], got {vals}")
            if any(b <= a for a, b in zip(vals, vals[1:])):
                raise ValueError(f"robustness.{name}: values must be strictly increasing, got {vals}")
        if not -1 < float(s["g"]) < 1:
            raise ValueError(f"robustness.g must be in (-1, 1), got {s['g']}")
        perturbed = tuple(s["perturbed"])
        bad = [q for q in perturbed if q not in PARAMETERS]
        if bad or not perturbed or len(set(perturbed)) != len(perturbed):
            raise ValueError(f"robustness.perturbed: a non-empty subset of {list(PARAMETERS)}, got {list(perturbed)}")
        deltas = {k: float(v) for k, v in s["deltas"].items()}
        if any(v < 0 for v in deltas.values()):
            raise ValueError(f"robustness.deltas must be non-negative, got {deltas}")
        paths = int(s["paths_per_set"] if s["paths_per_set"] is not None else p["paths_per_set"])
        passes = int(s["passes"] if s["passes"] is not None else p["passes"])
        if passes < 2 or paths % passes:
            raise ValueError(f"robustness.paths_per_set ({paths}) must be a multiple of robustness.passes ({passes}) >= 2")
        vspp = int(s["volpath_spp"] if s["volpath_spp"] is not None else p["volpath_spp"])
        if vspp < 2:
            raise ValueError(f"robustness.volpath_spp must be >= 2, got {vspp}")
        tgt = s["target"]
        if tgt["mode"] not in ("noise", "fixed"):
            raise ValueError(f"robustness.target.mode must be 'noise' or 'fixed', got {tgt['mode']!r}")
        if not (float(tgt["distance"]) > 0 and float(tgt["noise_sigma"]) > 0):
            raise ValueError("robustness.target.distance and noise_sigma must be positive")
        rrb = s["reflector_roughness_base"]
        if rrb is not None and not 0 <= float(rrb) <= 1:
            raise ValueError(f"robustness.reflector_roughness_base must be in [0, 1] or null, got {rrb}")
        return cls(size=s["size"], g=float(s["g"]), t_mm=t, mu_per_mm=mu, alpha=alpha, paths_per_set=paths,
                   passes=passes, volpath_spp=vspp, seed=int(s["seed"] if s["seed"] is not None else render.seed),
                   perturbed=perturbed, deltas=deltas,
                   reflector_roughness_base=None if rrb is None else float(rrb), target_mode=str(tgt["mode"]),
                   target_distance=float(tgt["distance"]), noise_sigma=float(tgt["noise_sigma"]),
                   noise_correction=bool(s["noise_correction"]))

    @property
    def n_records(self) -> int:
        """Base records of the study (every one has up to 14 differential profiles)."""
        return len(self.t_mm) * len(self.mu_per_mm) * len(self.alpha)

    def fast_settings(self, render: RenderSettings) -> RenderSettings:
        return dataclasses.replace(render, integrator="fast", paths_per_set=self.paths_per_set, passes=self.passes)

    def volpath_settings(self, render: RenderSettings) -> RenderSettings:
        return dataclasses.replace(render, integrator="volpath", spp=self.volpath_spp,
                                   spp_per_pass=math.gcd(self.volpath_spp, 1024))


def settings_from_config(config: Config, section: Mapping[str, Any] | None = None) -> RobustnessSettings:
    """The study's settings: ``section`` if given, else ``config.raw['robustness']`` (defaults if absent)."""
    if section is None:
        section = config.raw.get("robustness")
    return RobustnessSettings.from_mapping(section, config.render)


# ------------------------------------------------------------------------------------- perturbations


@dataclass(frozen=True)
class Side:
    """One differential profile's perturbation: ``delta`` is the signed change actually applied (after
    clamping to the parameter's bounds; 0 when clamped away), ``value`` the perturbed value."""

    parameter: str
    sign: int
    delta: float
    value: float


def _albedo_room(rgb: Sequence[float], sign: int, delta: float) -> float:
    """The largest change <= delta that keeps every channel of an albedo within [0, 1]."""
    room = 1.0 - max(rgb) if sign > 0 else min(rgb)
    return min(delta, max(room, 0.0))


def base_value(setup: Setup, parameter: str, t_mm: float) -> float:
    """The unperturbed value of a parameter (albedos: the channel mean)."""
    return {"gel_thickness": setup.gel.thickness_mm, "gel_ior": setup.gel.ior,
            "reflector_white": float(np.mean(setup.reflector.white_rgb)),
            "reflector_black": float(np.mean(setup.reflector.black_rgb)),
            "reflector_roughness": setup.reflector.roughness, "sample_roughness": setup.sample.roughness,
            "sample_thickness": t_mm}[parameter]


def plan_sides(setup: Setup, parameter: str, delta: float, t_mm: float) -> tuple[Side, Side]:
    """The + and - perturbation of ``parameter`` by ``delta``, clamped to its physical bounds."""
    out = []
    for sign in (1, -1):
        v0 = base_value(setup, parameter, t_mm)
        if parameter == "reflector_white":
            d = _albedo_room(setup.reflector.white_rgb, sign, delta)
        elif parameter == "reflector_black":
            d = _albedo_room(setup.reflector.black_rgb, sign, delta)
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
        return setup.replace_reflector(tuple(v + delta for v in r.white_rgb), r.black_rgb)  # type: ignore[arg-type]
    if parameter == "reflector_black":
        return setup.replace_reflector(r.white_rgb, tuple(v + delta for v in r.black_rgb))  # type: ignore[arg-type]
    if parameter == "reflector_roughness":
        return dataclasses.replace(setup, reflector=dataclasses.replace(r, roughness=r.roughness + delta))
    if parameter == "sample_roughness":
        return dataclasses.replace(setup, sample=dataclasses.replace(smp, roughness=smp.roughness + delta))
    if parameter == "sample_thickness":
        return setup
    raise ValueError(f"unknown setup parameter {parameter!r}; expected one of {PARAMETERS}")


def _method(setup: Setup) -> str:
    return "volpath" if setup.reflector.roughness > 0 else "fast"


# ----------------------------------------------------------------------------------------- rendering


class _Engine:
    """Renders (n_alpha, 3, pixel) profiles for (setup, t, mu), one tracer/renderer per distinct scene.

    Fast: one path set per (scene, t, mu) accumulated for every requested albedo variant (the base
    seed of the (t, mu) for all of them). Volpath: record by record, per-record seeds.
    """

    def __init__(self, render: RenderSettings, settings: RobustnessSettings) -> None:
        self.render_settings, self.settings = render, settings
        self._fast: dict[Setup, Any] = {}
        self._volpath: dict[Setup, Any] = {}

    def _tracer(self, setup: Setup) -> Any:
        from stepedge.fastpath import FastTracer

        unit = setup.replace_reflector((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))
        if unit not in self._fast:
            self._fast[unit] = FastTracer(unit, self.settings.fast_settings(self.render_settings))
        return self._fast[unit]

    def render(self, setups: Sequence[Setup], t_render: float, t_seed: float, mu: float,
               method: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(mean, stderr, half) per setup; the setups must differ at most in their reflector albedos when
        fast. ``half`` is half the difference of the means of the two halves of the samples (first and
        second half of the passes; two volpath renders of half the spp): zero-mean noise with the
        variance of ``mean``, from the same random numbers, for the Monte Carlo floor of a difference."""
        from stepedge.fastpath import accumulate, set_seed
        from stepedge.render import RecordRenderer, derive_seed

        st, alphas = self.settings, self.settings.alpha
        rec = setups[0].record
        if method == "fast":
            tracer = self._tracer(setups[0])
            tracer.update(t_render, mu, st.g)
            seed = set_seed(st.seed, t_seed, st.g, mu)
            per_pass = st.paths_per_set // st.passes
            acc = [[] for _ in setups]
            for p in range(st.passes):
                ps = tracer.trace(derive_seed(seed, "pass", p), per_pass, max(alphas))
                for j, s in enumerate(setups):
                    acc[j].append(accumulate(ps, alphas, s.reflector.black_rgb, s.reflector.white_rgb,
                                             rec.pixels, rec.width_mm))
            out = []
            h = st.passes // 2
            for a in acc:
                m = np.stack(a)
                half = 0.5 * (m[:h].mean(axis=0) - m[h:2 * h].mean(axis=0))
                out.append((m.mean(axis=0), m.std(axis=0, ddof=1) / math.sqrt(st.passes), half))
            return out
        out = []
        for s in setups:
            if s not in self._volpath:
                self._volpath[s] = RecordRenderer(s, st.volpath_settings(self.render_settings))
            rr = self._volpath[s]
            mean = np.empty((len(alphas), 3, rec.pixels))
            se, half = np.empty_like(mean), np.empty_like(mean)
            for i, a in enumerate(alphas):
                seed = derive_seed(st.seed, "robustness", t_seed, st.g, mu, a)
                ra = rr.render(t_render, mu, a, st.g, derive_seed(seed, "half", 0))
                rb = rr.render(t_render, mu, a, st.g, derive_seed(seed, "half", 1))
                mean[i] = 0.5 * (ra.mean + rb.mean)
                se[i] = 0.5 * np.sqrt(ra.stderr ** 2 + rb.stderr ** 2)
                half[i] = 0.5 * (ra.mean - rb.mean)
            out.append((mean, se, half))
        return out


def render_profiles(setup: Setup, render: RenderSettings, settings: RobustnessSettings, t_mm: float, mu: float,
                    parameter: str | None = None, delta: float = 0.0, method: str | None = None,
                    engine: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """One (t, mu) row of records (alpha, channel, pixel) with ``parameter`` perturbed by ``delta``
    (``None``: the base), with the base's seed: ``delta = 0`` reproduces the base bytes exactly.
    ``method`` defaults to fast unless a reflector roughness > 0 is involved."""
    s = setup if parameter is None else perturb(setup, parameter, delta)
    t_render = t_mm + delta if parameter == "sample_thickness" else t_mm
    method = method or ("volpath" if "volpath" in (_method(setup), _method(s)) else "fast")
    engine = engine or _Engine(render, settings)
    mean, stderr, _ = engine.render([s], t_render, t_mm, mu, method)[0]
    return mean, stderr


@dataclass
class ThicknessRecords:
    """Base and differential profiles of one thickness.

    base, base_stderr : (mu, alpha, channel, pixel), the study's base (fast unless the reflector is glossy)
    row_base : (parameter, mu, alpha, channel, pixel), each row's own base (= base, except a row whose
        differential profiles need volpath: its base is rendered with volpath and the same seeds)
    profiles : (parameter, side, mu, alpha, channel, pixel), side 0 is +delta, side 1 is -delta
    row_base_half, profiles_half : the same shapes, half-sample noise of each profile (see _Engine.render);
        ``row_base + profiles_half - row_base_half`` is a "null" differential profile with the Monte
        Carlo noise of the difference and no signal
    deltas, values : (parameter, side) the signed change applied (0: clamped away, not rendered) and
        the perturbed value; base_values (parameter,); methods (parameter,) "fast" or "volpath"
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


def render_thickness(setup: Setup, render: RenderSettings, settings: RobustnessSettings, t_mm: float,
                     progress: bool = True) -> ThicknessRecords:
    """Render the base records and every differential profile of one thickness."""
    t0 = time.perf_counter()
    n_mu, n_a, n_p = len(settings.mu_per_mm), len(settings.alpha), setup.record.pixels
    params = settings.perturbed
    engine = _Engine(render, settings)
    # requests: (scene key, t_render, method) -> list of setups (albedo variants for fast)
    groups: dict[tuple[Any, float, str], list[Setup]] = {}

    def request(s: Setup, t_render: float, method: str) -> tuple[tuple[Any, float, str], int]:
        key_setup = s if method == "volpath" else s.replace_reflector((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))
        key = (key_setup, float(t_render), method)
        lst = groups.setdefault(key, [])
        if s not in lst:
            lst.append(s)
        return key, lst.index(s)

    base_req = request(setup, t_mm, _method(setup))
    rows: list[tuple[Any, list[Any]]] = []
    deltas = np.zeros((len(params), 2))
    values = np.zeros((len(params), 2))
    base_values = np.zeros(len(params))
    methods = []
    for i, q in enumerate(params):
        row_setup = setup
        if q == "reflector_roughness" and settings.reflector_roughness_base is not None:
            row_setup = dataclasses.replace(setup, reflector=dataclasses.replace(
                setup.reflector, roughness=settings.reflector_roughness_base))
        sides = plan_sides(row_setup, q, settings.deltas[q], t_mm)
        pert = [perturb(row_setup, q, sd.delta) for sd in sides]
        method = "volpath" if any(_method(s) == "volpath" for s in (row_setup, *pert)) else "fast"
        methods.append(method)
        base_values[i] = base_value(row_setup, q, t_mm)
        row_req = base_req if (row_setup == setup and method == base_req[0][2]) else \
            request(row_setup, t_mm, method)
        side_reqs = []
        for j, (sd, ps) in enumerate(zip(sides, pert)):
            deltas[i, j], values[i, j] = sd.delta, sd.value
            t_render = t_mm + sd.delta if q == "sample_thickness" else t_mm
            side_reqs.append(None if sd.delta == 0 else request(ps, t_render, method))
        rows.append((row_req, side_reqs))
    results: dict[tuple[Any, float, str], np.ndarray] = {}
    stderrs: dict[tuple[Any, float, str], np.ndarray] = {}
    halves: dict[tuple[Any, float, str], np.ndarray] = {}
    for key, setups in groups.items():
        arr = np.empty((len(setups), n_mu, n_a, 3, n_p))
        err, hlf = np.empty_like(arr), np.empty_like(arr)
        for k, mu in enumerate(settings.mu_per_mm):
            for j, (m, e, h) in enumerate(engine.render(setups, key[1], t_mm, mu, key[2])):
                arr[j, k], err[j, k], hlf[j, k] = m, e, h
        results[key], stderrs[key], halves[key] = arr, err, hlf
        if progress:
            log.info("t = %g mm: %s set at t_render %g (%d variants) done after %.1f s", t_mm, key[2], key[1],
                     len(setups), time.perf_counter() - t0)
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
        t_mm=float(t_mm), g=settings.g, mu_per_mm=np.asarray(settings.mu_per_mm), alpha=np.asarray(settings.alpha),
        x_mm=np.asarray(setup.record.x_mm()), parameters=tuple(params), base=base,
        base_stderr=stderrs[base_req[0]][base_req[1]], row_base=row_base, profiles=profiles, deltas=deltas,
        values=values, base_values=base_values, methods=tuple(methods), row_base_half=row_half,
        profiles_half=prof_half, seconds=time.perf_counter() - t0)


def save_records(rec: ThicknessRecords, path: str | Path) -> None:
    """Write one thickness's records (profiles in float32, everything else exact) as compressed npz."""
    with open(path, "wb") as fh:
        np.savez_compressed(
            fh, t_mm=rec.t_mm, g=rec.g, mu_per_mm=rec.mu_per_mm, alpha=rec.alpha, x_mm=rec.x_mm,
            parameters=np.array(rec.parameters), base=rec.base.astype(np.float32),
            base_stderr=rec.base_stderr.astype(np.float32), row_base=rec.row_base.astype(np.float32),
            profiles=rec.profiles.astype(np.float32), deltas=rec.deltas, values=rec.values,
            base_values=rec.base_values, methods=np.array(rec.methods),
            row_base_half=rec.row_base_half.astype(np.float32), profiles_half=rec.profiles_half.astype(np.float32),
            seconds=rec.seconds)


def load_records(path: str | Path) -> ThicknessRecords:
    with np.load(path) as z:
        return ThicknessRecords(
            t_mm=float(z["t_mm"]), g=float(z["g"]), mu_per_mm=z["mu_per_mm"], alpha=z["alpha"], x_mm=z["x_mm"],
            parameters=tuple(str(p) for p in z["parameters"]), base=z["base"].astype(np.float64),
            base_stderr=z["base_stderr"].astype(np.float64), row_base=z["row_base"].astype(np.float64),
            profiles=z["profiles"].astype(np.float64), deltas=z["deltas"], values=z["values"],
            base_values=z["base_values"], methods=tuple(str(m) for m in z["methods"]),
            row_base_half=z["row_base_half"].astype(np.float64), profiles_half=z["profiles_half"].astype(np.float64),
            seconds=float(z["seconds"]))


# ------------------------------------------------------------------------------------------ analysis


def _gradient_kwargs(fit: Mapping[str, Any] | None) -> tuple[float, dict[str, Any]]:
    from stepedge.fit import FitConfig

    fc = FitConfig.from_mapping(fit)
    return fc.lambda_, {"wavelet": fc.wavelet, "level": fc.wavelet_level, "threshold_sigmas": fc.threshold_sigmas}


def _components(pa: np.ndarray, ps: np.ndarray, dx: float, **gradient_kwargs: Any) -> tuple[np.ndarray, np.ndarray]:
    """The two norms of Eq. 2: ||PA - PS|| and || |grad PA| - |grad PS| || (fit's gradient estimator)."""
    from stepedge.fit import wavelet_gradient_magnitude

    ga = wavelet_gradient_magnitude(pa, dx, **gradient_kwargs)
    gs = wavelet_gradient_magnitude(ps, dx, **gradient_kwargs)
    return np.linalg.norm(pa - ps, axis=-1), np.linalg.norm(ga - gs, axis=-1)


def record_distances(rec: ThicknessRecords, lambda_: float = 20.0, **gradient_kwargs: Any) -> np.ndarray:
    """Eq. 2 distance (:func:`stepedge.fit.profile_distance`) of every differential profile to its row's
    base, mean over channels: (parameter, side, mu, alpha). A clamped side (delta 0) is its base: 0."""
    from stepedge.fit import profile_distance

    dx = GRADIENT_SPACING  # the fit's Eq. 2 gradients are per record pixel
    base = np.broadcast_to(rec.row_base[:, None], rec.profiles.shape)
    d = profile_distance(rec.profiles, base, dx, lambda_, **gradient_kwargs)  # (param, side, mu, alpha, ch)
    return d.mean(axis=-1)


def record_distances_corrected(rec: ThicknessRecords, lambda_: float = 20.0,
                               **gradient_kwargs: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(raw, floor, corrected) distances, each (parameter, side, mu, alpha), channel means.

    raw: Eq. 2 as in :func:`record_distances`. floor: Eq. 2 of the "null" differential profile
    ``base + (half_pert - half_base)`` -- the Monte Carlo noise of the difference, from the same random
    numbers, without signal. corrected: each norm of Eq. 2 debiased in quadrature,
    ``sqrt(max(a^2 - a0^2, 0)) + lambda sqrt(max(b^2 - b0^2, 0))`` (the noise adds in quadrature to an
    independent signal), so that a Monte Carlo-limited difference does not pass for a sensitivity.
    """
    dx = GRADIENT_SPACING  # the fit's Eq. 2 gradients are per record pixel
    base = np.broadcast_to(rec.row_base[:, None], rec.profiles.shape)
    null = base + (rec.profiles_half - rec.row_base_half[:, None])
    a, b = _components(rec.profiles, base, dx, **gradient_kwargs)
    a0, b0 = _components(null, base, dx, **gradient_kwargs)
    raw = (a + lambda_ * b).mean(axis=-1)
    floor = (a0 + lambda_ * b0).mean(axis=-1)
    corr = (np.sqrt(np.maximum(a ** 2 - a0 ** 2, 0.0)) + lambda_ * np.sqrt(np.maximum(b ** 2 - b0 ** 2, 0.0)))
    return raw, floor, corr.mean(axis=-1)


def _normalised(dist: np.ndarray, deltas: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(deltas[:, :, None, None] != 0, dist / np.abs(deltas)[:, :, None, None], np.nan)


def sensitivity_maps(rec: ThicknessRecords, dist: np.ndarray) -> np.ndarray:
    """Normalised sensitivity (parameter, mu, alpha): the mean of d/|delta| over the sides not clamped away."""
    import warnings

    norm = _normalised(dist, rec.deltas)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(norm, axis=1)


def distance_frame(recs: Sequence[ThicknessRecords], dists: Sequence[np.ndarray],
                   raws: Sequence[np.ndarray] | None = None, floors: Sequence[np.ndarray] | None = None):
    """Long table: one row per differential profile (t, parameter, side, mu, alpha): the distance used
    (and its normalisation by |delta|), with the raw Eq. 2 distance and its Monte Carlo floor if given."""
    import pandas as pd

    rows = []
    raws = raws if raws is not None else dists
    floors = floors if floors is not None else [np.full_like(d, np.nan) for d in dists]
    for rec, dist, raw, floor in zip(recs, dists, raws, floors):
        norm = _normalised(dist, rec.deltas)
        for i, q in enumerate(rec.parameters):
            for j, side in enumerate(("+", "-")):
                for k, mu in enumerate(rec.mu_per_mm):
                    for a, al in enumerate(rec.alpha):
                        rows.append((rec.t_mm, q, side, rec.deltas[i, j], rec.values[i, j], rec.methods[i],
                                     float(mu), float(al), float(mu * al), float(mu * (1 - al)),
                                     float(dist[i, j, k, a]), float(norm[i, j, k, a]), float(raw[i, j, k, a]),
                                     float(floor[i, j, k, a])))
    return pd.DataFrame(rows, columns=["t_mm", "parameter", "side", "delta", "perturbed_value", "method",
                                       "mu_per_mm", "alpha", "mu_s_per_mm", "mu_a_per_mm", "distance",
                                       "normalised_distance", "raw_distance", "mc_floor"])


def _at_delta(rec: ThicknessRecords, dist: np.ndarray) -> np.ndarray:
    """Distance at the configured delta (mean over the sides not clamped away), (parameter, mu, alpha)."""
    import warnings

    d = np.where((rec.deltas != 0)[:, :, None, None], dist, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(d, axis=1)


def ranking_frame(recs: Sequence[ThicknessRecords], dists: Sequence[np.ndarray],
                  raws: Sequence[np.ndarray] | None = None, floors: Sequence[np.ndarray] | None = None):
    """Parameters ranked by their effect, per thickness and overall ("all"): median and max over the grid
    of the normalised sensitivity (distance / |delta|) and of the distance at the configured delta.
    Rows are sorted by scope, then by median normalised sensitivity, largest first (rank 1)."""
    import pandas as pd

    rows = []

    def resolved(rec, raw, floor):  # (parameter, mu*alpha*sides): raw distance above twice its MC floor
        ok = (rec.deltas != 0)[:, :, None, None] & np.ones_like(raw, bool)
        res = np.where(ok, raw > 2 * floor, np.nan)
        return res.reshape(res.shape[0], -1)

    raws = raws if raws is not None else dists
    floors = floors if floors is not None else [np.zeros_like(d) for d in dists]
    per_t = [(f"{rec.t_mm:g}", sensitivity_maps(rec, d), _at_delta(rec, d), rec, resolved(rec, r, f))
             for rec, d, r, f in zip(recs, dists, raws, floors)]
    scopes = per_t + [("all", np.concatenate([s for _, s, _, _, _ in per_t], axis=1),
                       np.concatenate([a for _, _, a, _, _ in per_t], axis=1), recs[0],
                       np.concatenate([r for *_, r in per_t], axis=1))]
    for scope, sens, at, rec, res in scopes:
        block = []
        for i, q in enumerate(rec.parameters):
            s, a = sens[i][np.isfinite(sens[i])], at[i][np.isfinite(at[i])]
            rs = res[i][np.isfinite(res[i])]
            block.append({"scope": scope, "parameter": q, "delta": float(np.max(np.abs(rec.deltas[i]))),
                          "unit": UNITS[q],
                          "median_normalised": float(np.median(s)) if s.size else float("nan"),
                          "max_normalised": float(np.max(s)) if s.size else float("nan"),
                          "median_distance": float(np.median(a)) if a.size else float("nan"),
                          "max_distance": float(np.max(a)) if a.size else float("nan"),
                          "resolved_fraction": float(rs.mean()) if rs.size else float("nan"),
                          "method": rec.methods[i]})
        block.sort(key=lambda r: (-r["median_normalised"] if np.isfinite(r["median_normalised"]) else math.inf))
        for k, r in enumerate(block):
            r["rank"] = k + 1
        rows.extend(block)
    cols = ["scope", "rank", "parameter", "delta", "unit", "median_normalised", "max_normalised", "median_distance",
            "max_distance", "resolved_fraction", "method"]
    return pd.DataFrame(rows)[cols]


def ranking_markdown(frame) -> str:
    lines = ["# Setup sensitivity ranking (Fig. 11)", "",
             "Normalised sensitivity = Eq. 2 profile distance / |delta| (mean of the + and - side, channel mean); "
             "distance = at the configured delta. Median and max over the (mu_a, mu_s) grid. resolved = share "
             "of differential profiles whose raw distance exceeds twice its Monte Carlo floor (below that the "
             "entry is limited by the paths per set).", ""]
    for scope, block in frame.groupby("scope", sort=False):
        title = "all thicknesses" if scope == "all" else f"t = {scope} mm"
        lines += [f"## {title}", "", "| rank | parameter | delta | median d/delta | max d/delta | median d | max d | resolved | renderer |",
                  "|---:|---|---:|---:|---:|---:|---:|---:|---|"]
        for r in block.itertuples():
            lines.append(f"| {r.rank} | {LABELS[r.parameter]} | {r.delta:g} {r.unit} | {r.median_normalised:.4g} | "
                         f"{r.max_normalised:.4g} | {r.median_distance:.4g} | {r.max_distance:.4g} | "
                         f"{100 * r.resolved_fraction:.0f} % | {r.method} |")
        lines.append("")
    return "\n".join(lines)


def target_maps(recs: Sequence[ThicknessRecords], settings: RobustnessSettings, lambda_: float,
                **gradient_kwargs: Any) -> list[np.ndarray]:
    """Target distance per base record (mu, alpha): fixed, or the Eq. 2 distance that white noise of
    ``target.noise_sigma`` per pixel produces on the base profile (fit.noise_distance, channel mean)."""
    from stepedge.fit import noise_distance

    out = []
    for rec in recs:
        if settings.target_mode == "fixed":
            out.append(np.full(rec.base.shape[:2], settings.target_distance))
            continue
        dx = GRADIENT_SPACING  # the fit's Eq. 2 gradients are per record pixel
        out.append(noise_distance(rec.base, settings.noise_sigma, dx, lambda_, **gradient_kwargs).mean(axis=-1))
    return out


def advice(recs: Sequence[ThicknessRecords], dists: Sequence[np.ndarray], settings: RobustnessSettings,
           targets: Sequence[np.ndarray]) -> dict[str, Any]:
    """What to calibrate first and how accurately: required accuracy = target / sensitivity (first order),
    per record; reported as the worst case (minimum) and median over the grid, per thickness and overall."""
    import warnings

    params = recs[0].parameters
    sens = [sensitivity_maps(r, d) for r, d in zip(recs, dists)]
    at = [_at_delta(r, d) for r, d in zip(recs, dists)]
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        req = [np.where(s > 0, t[None] / s, np.inf) for s, t in zip(sens, targets)]
    out: dict[str, Any] = {
        "grid": {"t_mm": [r.t_mm for r in recs], "g": settings.g, "mu_per_mm": list(settings.mu_per_mm),
                 "alpha": list(settings.alpha),
                 "mu_s_per_mm": [float(min(settings.mu_per_mm) * min(settings.alpha)),
                                 float(max(settings.mu_per_mm) * max(settings.alpha))],
                 "mu_a_per_mm": [float(min(settings.mu_per_mm) * (1 - max(settings.alpha))),
                                 float(max(settings.mu_per_mm) * (1 - min(settings.alpha)))]},
        "target": {"mode": settings.target_mode,
                   "distance": settings.target_distance if settings.target_mode == "fixed" else None,
                   "noise_sigma": settings.noise_sigma if settings.target_mode == "noise" else None,
                   "median": float(np.median(np.concatenate([t.ravel() for t in targets]))),
                   "min": float(np.min(np.concatenate([t.ravel() for t in targets])))},
        "parameters": {},
    }
    for i, q in enumerate(params):
        s_all = np.concatenate([s[i].ravel() for s in sens])
        a_all = np.concatenate([a[i].ravel() for a in at])
        r_all = np.concatenate([r[i].ravel() for r in req])
        fin = np.isfinite(s_all)
        delta = float(settings.deltas[q])
        worst = float(np.min(r_all[fin])) if fin.any() else float("inf")
        per_t = {}
        for r, s, rq, a in zip(recs, sens, req, at):
            ok = np.isfinite(s[i])
            per_t[f"{r.t_mm:g}"] = {
                "median_sensitivity": float(np.median(s[i][ok])) if ok.any() else None,
                "required_accuracy_worst": float(np.min(rq[i][ok])) if ok.any() else None,
                "required_accuracy_median": float(np.median(rq[i][ok])) if ok.any() else None,
                "median_distance_at_delta": float(np.nanmedian(a[i])) if ok.any() else None}
        out["parameters"][q] = {
            "label": LABELS[q], "unit": UNITS[q], "delta": delta, "method": recs[0].methods[i],
            "median_sensitivity": float(np.median(s_all[fin])) if fin.any() else None,
            "max_sensitivity": float(np.max(s_all[fin])) if fin.any() else None,
            "median_distance_at_delta": float(np.median(a_all[fin])) if fin.any() else None,
            "max_distance_at_delta": float(np.max(a_all[fin])) if fin.any() else None,
            "required_accuracy_worst": worst,
            "required_accuracy_median": float(np.median(r_all[fin])) if fin.any() else float("inf"),
            "delta_within_worst_case_accuracy": bool(delta <= worst),
            "per_thickness": per_t,
        }
    by_effect = sorted((q for q in params if out["parameters"][q]["median_distance_at_delta"] is not None),
                       key=lambda q: -out["parameters"][q]["median_distance_at_delta"])
    out["most_important_at_deltas"] = by_effect
    out["thinnest_most_sensitive"] = {q: max(out["parameters"][q]["per_thickness"].items(),
                                             key=lambda kv: kv[1]["median_sensitivity"] or 0)[0] for q in params}
    return out


def advice_markdown(adv: Mapping[str, Any]) -> str:
    g = adv["grid"]
    tg = adv["target"]
    target = (f"a fixed distance of {tg['distance']:g}" if tg["mode"] == "fixed" else
              f"the distance white noise of sigma = {tg['noise_sigma']:g} (reflectance) per pixel produces on each "
              f"base profile (median {tg['median']:.3g}, smallest {tg['min']:.3g})")
    order = adv["most_important_at_deltas"]
    p = adv["parameters"]
    lines = [
        "# Setup calibration advice (robustness study, Sect. 6.1)", "",
        f"Material range: mu_s {g['mu_s_per_mm'][0]:.3g}-{g['mu_s_per_mm'][1]:.3g} /mm, mu_a "
        f"{g['mu_a_per_mm'][0]:.3g}-{g['mu_a_per_mm'][1]:.3g} /mm (mu {min(g['mu_per_mm']):g}-{max(g['mu_per_mm']):g} /mm, "
        f"alpha {min(g['alpha']):g}-{max(g['alpha']):g}), g = {g['g']:g}, t = {', '.join(f'{t:g}' for t in g['t_mm'])} mm.", "",
        "## What matters most", "",
        "At the configured deltas (your calibration uncertainties), the median Eq. 2 distance they cause over "
        "this range, largest first:", ""]
    for k, q in enumerate(order):
        lines.append(f"{k + 1}. **{p[q]['label']}** (+-{p[q]['delta']:g} {p[q]['unit']}): median distance "
                     f"{p[q]['median_distance_at_delta']:.3g}, max {p[q]['max_distance_at_delta']:.3g}")
    lines += ["", f"Calibrate **{p[order[0]]['label']}** first." if order else "", "",
              "## How accurately each parameter must be known", "",
              f"Target: {target}. Required accuracy = target / (distance per unit of the parameter), to first "
              "order, per record; 'worst case' is the smallest over the whole range (safe for every material "
              "in it), 'median' the typical material. 'ok' means the configured delta is within the worst case.", "",
              "| parameter | delta | required accuracy, worst case | median | ok | worst at t [mm] |",
              "|---|---:|---:|---:|---|---:|"]
    for q, v in p.items():
        worst_t = min(v["per_thickness"].items(), key=lambda kv: kv[1]["required_accuracy_worst"]
                      if kv[1]["required_accuracy_worst"] is not None else math.inf)[0]
        lines.append(f"| {v['label']} | {v['delta']:g} {v['unit']} | {v['required_accuracy_worst']:.3g} {v['unit']} | "
                     f"{v['required_accuracy_median']:.3g} {v['unit']} | {'yes' if v['delta_within_worst_case_accuracy'] else '**no**'} | "
                     f"{worst_t} |")
    lines += ["", "Per thickness (worst-case required accuracy):", "",
              "| parameter | " + " | ".join(f"t = {t:g} mm" for t in g["t_mm"]) + " |",
              "|---|" + "---:|" * len(g["t_mm"])]
    for q, v in p.items():
        cells = [v["per_thickness"][f"{t:g}"]["required_accuracy_worst"] for t in g["t_mm"]]
        lines.append(f"| {v['label']} | " + " | ".join("-" if c is None else f"{c:.3g}" for c in cells) + " |")
    lines += ["", "First-order estimates from finite differences at the configured deltas; where the profile "
              "responds non-linearly (e.g. a roughness at its bound of 0) they hold only near the delta.", ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------- figure


def _corners(v: np.ndarray, transform, inverse) -> np.ndarray:
    """Cell edges of a 1-D axis, midway in the transformed coordinate, extrapolated at the ends."""
    z = transform(np.asarray(v, float))
    if z.size == 1:
        e = np.array([z[0] - 0.5, z[0] + 0.5])
    else:
        mid = 0.5 * (z[1:] + z[:-1])
        e = np.concatenate([[2 * z[0] - mid[0]], mid, [2 * z[-1] - mid[-1]]])
    return inverse(e)


def figure_robustness(recs: Sequence[ThicknessRecords], dists: Sequence[np.ndarray]):
    """Fig. 11: normalised sensitivity maps over (mu_a, mu_s); rows the parameters, columns the thicknesses."""
    from matplotlib.colors import LogNorm

    from stepedge.plots import _pyplot

    plt = _pyplot()
    params = recs[0].parameters
    sens = [sensitivity_maps(r, d) for r, d in zip(recs, dists)]
    mu_e = _corners(recs[0].mu_per_mm, np.log, np.exp)
    al_e = _corners(recs[0].alpha, lambda a: np.log(a / (1 - a)), lambda z: 1 / (1 + np.exp(-z)))
    M, A = np.meshgrid(mu_e, al_e, indexing="ij")
    X, Y = M * (1 - A), M * A  # mu_a, mu_s
    fig, axes = plt.subplots(len(params), len(recs), figsize=(2.3 * len(recs) + 1.2, 1.9 * len(params) + 0.6),
                             squeeze=False, sharex=True, sharey=True)
    for i, q in enumerate(params):
        vals = np.concatenate([s[i].ravel() for s in sens])
        vals = vals[np.isfinite(vals) & (vals > 0)]
        norm = LogNorm(vmin=max(vals.min(), vals.max() * 1e-4), vmax=vals.max()) if vals.size else None
        im = None
        for j, (rec, s) in enumerate(zip(recs, sens)):
            ax = axes[i, j]
            z = np.ma.masked_invalid(np.where(s[i] > 0, s[i], np.nan))
            im = ax.pcolormesh(X, Y, z, cmap="inferno", norm=norm, shading="flat")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.tick_params(labelsize=6)
            if i == 0:
                ax.set_title(f"t = {rec.t_mm:g} mm", fontsize=8)
            if j == 0:
                d = max(abs(rec.deltas[i, 0]), abs(rec.deltas[i, 1]))
                ax.set_ylabel(f"{LABELS[q]}\n(+-{d:g} {UNITS[q]}{', volpath' if rec.methods[i] == 'volpath' else ''})\n"
                              "mu_s [1/mm]", fontsize=6.5)
            if i == len(params) - 1:
                ax.set_xlabel("mu_a [1/mm]", fontsize=7)
        if im is not None and norm is not None:
            cb = fig.colorbar(im, ax=list(axes[i]), fraction=0.03, pad=0.01)
            cb.ax.tick_params(labelsize=6)
            cb.set_label(f"d / delta{' [1/' + UNITS[q] + ']' if UNITS[q] else ''}", fontsize=6)
    fig.suptitle(f"Setup sensitivity (Eq. 2 distance / delta), g = {recs[0].g:g}", fontsize=9)
    return fig


# ---------------------------------------------------------------------------------------- workflow


def estimated_runtime_min(setup: Setup, render: RenderSettings, settings: RobustnessSettings, t_mm: float) -> int:
    """Runtime resource (minutes, 3x margin) of one thickness's render job."""
    from stepedge.workflow import (FAST_EVENTS_PER_SECOND_PER_THREAD, PATHS_PER_SECOND_PER_THREAD,
                                   fast_events_per_path)

    fast_sets = 1 + sum(2 for q in settings.perturbed if q in ("gel_thickness", "gel_ior", "sample_thickness",
                                                                "sample_roughness"))
    seconds = 0.0
    for mu in settings.mu_per_mm:
        ev = fast_events_per_path(mu * (t_mm + 0.05), render.max_depth)
        seconds += fast_sets * (settings.paths_per_set * ev / FAST_EVENTS_PER_SECOND_PER_THREAD + 0.15 * settings.passes)
        if "reflector_roughness" in settings.perturbed:
            paths = 3 * len(settings.alpha) * setup.record.pixels * settings.volpath_spp * ev / 10.0
            seconds += paths / PATHS_PER_SECOND_PER_THREAD + 0.05 * 3 * len(settings.alpha)
    return max(5, math.ceil((3 * seconds / max(render.threads, 1) + 60) / 60))


def _load(config_data: Mapping[str, Any], calibration_json: str | Path | None) -> tuple[Config, RobustnessSettings]:
    """The effective config (calibrated albedos) and the study's settings; the ``robustness`` section is
    read from the raw mapping, so this works whether or not the main schema declares it yet."""
    from stepedge.config import load_schema
    from stepedge.pipeline import effective_config

    data = dict(config_data or {})
    section = data.get("robustness")
    if "robustness" not in load_schema().get("properties", {}):
        data.pop("robustness", None)
    config = effective_config(data, calibration_json)
    return config, settings_from_config(config, section if section is not None else config.raw.get("robustness"))


def thickness_of(settings: RobustnessSettings, label: str) -> float:
    """The configured thickness whose ``f'{t:g}'`` label is ``label`` (the rule's wildcard)."""
    for t in settings.t_mm:
        if f"{t:g}" == str(label):
            return t
    raise ValueError(f"thickness {label!r} is not one of robustness.t_mm {list(settings.t_mm)}")


def robustness_render_stage(config_data: Mapping[str, Any], calibration_json: str | Path | None, thickness: str,
                            records_npz: str | Path) -> None:
    """Rule robustness_render: base and differential profiles of one thickness."""
    from stepedge.pipeline import atomic_output

    config, settings = _load(config_data, calibration_json)
    t = thickness_of(settings, thickness)
    log.info("robustness: t = %g mm, %d mu x %d alpha, %d paths per set, parameters %s", t,
             len(settings.mu_per_mm), len(settings.alpha), settings.paths_per_set, ", ".join(settings.perturbed))
    rec = render_thickness(config.setup, config.render, settings, t)
    log.info("robustness: t = %g mm rendered in %.1f s (methods: %s)", t, rec.seconds,
             dict(zip(rec.parameters, rec.methods)))
    with atomic_output(records_npz) as tmp:
        save_records(rec, tmp)


def analyse(recs: Sequence[ThicknessRecords], settings: RobustnessSettings, fit: Mapping[str, Any] | None):
    """Distances, ranking, advice of rendered records: (dists, distance frame, ranking frame, advice dict)."""
    lam, kw = _gradient_kwargs(fit)
    raws, floors, corrs = zip(*(record_distances_corrected(r, lam, **kw) for r in recs))
    dists = list(corrs if settings.noise_correction else raws)
    targets = target_maps(recs, settings, lam, **kw)
    adv = advice(recs, dists, settings, targets)
    adv["noise_correction"] = settings.noise_correction
    return (dists, distance_frame(recs, dists, raws, floors), ranking_frame(recs, dists, raws, floors), adv)


def robustness_analyse_stage(config_data: Mapping[str, Any], calibration_json: str | Path | None,
                             records_npz: Sequence[str | Path], distances_csv: str | Path, figure_png: str | Path,
                             ranking_csv: str | Path, ranking_md: str | Path, advice_md: str | Path,
                             advice_json: str | Path) -> None:
    """Rule robustness_analyse: Fig. 11, the distance table, the ranking and the calibration advice."""
    from stepedge.pipeline import atomic_output
    from stepedge.plots import save_figure

    config, settings = _load(config_data, calibration_json)
    recs = sorted((load_records(p) for p in records_npz), key=lambda r: r.t_mm)
    dists, frame, ranking, adv = analyse(recs, settings, config.raw.get("fit"))
    adv["render_seconds"] = {f"{r.t_mm:g}": r.seconds for r in recs}
    with contextlib.ExitStack() as stack:
        tmp = [stack.enter_context(atomic_output(p)) for p in
               (distances_csv, ranking_csv, ranking_md, advice_md, advice_json)]
        frame.to_csv(tmp[0], index=False, float_format="%.6g")
        ranking.to_csv(tmp[1], index=False, float_format="%.6g")
        tmp[2].write_text(ranking_markdown(ranking))
        tmp[3].write_text(advice_markdown(adv))
        tmp[4].write_text(json.dumps(adv, indent=1))
        save_figure(figure_robustness(recs, dists), figure_png)
