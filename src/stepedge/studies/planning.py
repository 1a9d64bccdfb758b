"""Planning the samples before they are printed: which thicknesses make every expected channel
discriminable, what each adds, and which calibrations matter most there.

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021, Sect. 6: strongly absorbing channels give flat
profiles at the paper's 0.5 and 1 mm samples, and the paper's remedy, a thinner sample, is chosen after
the fact. Here it is chosen first, with the fit's own flatness criterion (:mod:`stepedge.fit.flatness`,
``fit.flat``): for an expected medium (a record) on a channel and a set ``T`` of thicknesses, each probed
neighbour (mu times and over ``mu_factor``, 1 - alpha times and over ``coalbedo_factor``) has the ratio

    r = sum_{t in T} s_t / sum_{t in T} delta_t,

``s_t`` the Eq. 2 separation of the two records at thickness ``t`` and ``delta_t`` the expected Eq. 2
distance that the camera's noise (combined with the records' Monte Carlo stderr) produces on the record;
an axis is flat when a neighbour on it has ``r < noise_factor``, and the point is discriminable when no
axis of ``fit.flat.axes`` is flat: exactly :func:`stepedge.fit.flatness.assess_flatness` with the planned
noise as the measurement's sd and gamma 1 (the terms are :func:`stepedge.fit.flatness.flatness_terms`).
The plan evaluates every set of two up to ``planning.max_thicknesses`` of the candidate thicknesses and
recommends the one that makes the most expected points discriminable (all of them when it can), then
the smaller set, then the larger worst ratio. A point it leaves flat gets the set it would recommend for
that point alone (:func:`stepedge.fit.flatness.resolving_set`), the same choice the fit reports for its
fitted record over the dictionary's thicknesses (``suggested_thickness_mm``).

The records come from a small dictionary rendered for the plan (:func:`planning_grid`: geometric in mu
with ratio ``mu_factor`` and in 1 - alpha with ratio ``coalbedo_factor`` around the centre of each
expected range, one step beyond it, so that the probed neighbours are the criterion's own), or from the
workflow's dictionary.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from stepedge.config import Config, ExpectedRange, FlatnessSettings, PlanningNoise, PlanningSettings, band_names
from stepedge.fit.flatness import (
    MIN_SET_SIZE,
    PointTerms,
    axis_ratios,
    flatness_terms,
    is_discriminable,
    judged_ratio,
    resolving_set,
)
from stepedge.fit.measurement import MeasurementResult
from stepedge.fit.search import PreparedDictionary, prepare_dictionary
from stepedge.render.dictionary import n_shards, render_shard

__all__ = [
    "PlanTarget",
    "PointTerms",
    "SetOutcome",
    "Contribution",
    "SamplePlan",
    "targets_from_ranges",
    "targets_from_result",
    "planning_grid",
    "planning_config",
    "render_planning_dictionary",
    "noise_sd",
    "plan_neighbours",
    "point_terms",
    "axis_ratios",
    "is_discriminable",
    "point_way",
    "thickness_indices",
    "plan_samples",
    "calibration_priorities",
]

#: Relative tolerance of a lattice point on a range's end, and of two lattices' points being one.
LATTICE_RTOL = 1e-6


@dataclass(frozen=True, kw_only=True)
class PlanTarget:
    """An expected region of one channel's parameters: ``mu_per_mm`` and ``alpha`` as (lo, hi)."""

    label: str
    channel: str
    mu_per_mm: tuple[float, float]
    alpha: tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class SetOutcome:
    """One set of thicknesses: how many expected points it makes discriminable (per target label:
    (discriminable, points)) and its worst ratio (the smallest over points of the ratio on the worst
    judged axis, in noise distances)."""

    thicknesses_mm: tuple[float, ...]
    n_points: int
    n_discriminable: int
    worst_ratio: float
    per_target: Mapping[str, tuple[int, int]]

    @property
    def all_discriminable(self) -> bool:
        return self.n_discriminable == self.n_points


@dataclass(frozen=True, kw_only=True)
class Contribution:
    """What one thickness of the recommended set adds: the set without it and the thickness alone."""

    thickness_mm: float
    without: SetOutcome
    alone: SetOutcome
    adds_points: int


@dataclass(frozen=True, kw_only=True)
class SamplePlan:
    """The plan: every set evaluated, the recommended one, what each of its thicknesses adds, the points
    at it (``points``: label, channel, mu_per_mm, alpha, ratio per axis, discriminable), the maps of the
    figure (``maps`` (n_candidate, n_mu, n_alpha), each thickness alone, and ``recommended_map``: the
    worst channel's ratio on the worst judged axis) and the calibrations that matter most there."""

    targets: tuple[PlanTarget, ...]
    candidates_mm: tuple[float, ...]
    g: float
    noise: PlanningNoise
    flat: FlatnessSettings
    records: str
    sets: tuple[SetOutcome, ...]
    recommended: SetOutcome
    contributions: tuple[Contribution, ...]
    points: tuple[Mapping[str, Any], ...]
    mu_axis: np.ndarray
    alpha_axis: np.ndarray
    maps: np.ndarray
    recommended_map: np.ndarray
    calibrations: tuple[Mapping[str, Any], ...] = ()
    calibration_note: str = ""


# ------------------------------------------------------------------------------------------ targets


def targets_from_ranges(ranges: Sequence[ExpectedRange]) -> tuple[PlanTarget, ...]:
    """The targets of ``planning.ranges``."""
    return tuple(
        PlanTarget(label=r.label, channel=r.channel, mu_per_mm=tuple(r.mu_per_mm), alpha=tuple(r.alpha)) for r in ranges
    )


def targets_from_result(result: MeasurementResult, *, source: str = "table1") -> tuple[PlanTarget, ...]:
    """One target per fitted channel of a previous measurement (the constrained fits), over its intervals
    of mu and alpha (its fitted record where an interval is missing); alpha below 1."""
    out = []
    for f in result.constrained:
        iv = f.uncertainty.intervals
        ranges = {}
        for key, value in (("mu_per_mm", f.medium.mu_per_mm), ("alpha", f.medium.alpha)):
            i = iv.get(key)
            lo, hi = (i.lo, i.hi) if i is not None and np.isfinite(i.lo) and np.isfinite(i.hi) else (value, value)
            ranges[key] = (min(lo, value), max(hi, value))
        a_lo, a_hi = ranges["alpha"]
        cap = 1.0 - 1e-6
        ranges["alpha"] = (max(0.0, min(a_lo, cap)), max(0.0, min(a_hi, cap)))
        ranges["mu_per_mm"] = (max(ranges["mu_per_mm"][0], 1e-6), ranges["mu_per_mm"][1])
        out.append(PlanTarget(label=f"{f.material} {f.channel}", channel=f.channel, **ranges))
    if not out:
        raise ValueError(f"{source}: the results hold no fitted channels to plan for")
    return tuple(out)


# ------------------------------------------------------------------------------------------ records


def _lattice(lo: float, hi: float, factor: float) -> np.ndarray:
    """Geometric points ``c * factor**k`` around the range's geometric centre ``c``, covering [lo, hi]
    and one step beyond either end."""
    centre, step = math.sqrt(lo * hi), math.log(factor)
    k_lo = math.floor(math.log(lo / centre) / step + 1e-9) - 1
    k_hi = math.ceil(math.log(hi / centre) / step - 1e-9) + 1
    return np.array([float(f"{v:.12g}") for v in centre * factor ** np.arange(k_lo, k_hi + 1, dtype=np.float64)])


def _merge(values: Sequence[np.ndarray]) -> np.ndarray:
    """The sorted union of positive lattices, points within ``LATTICE_RTOL`` taken as one."""
    v = np.sort(np.concatenate(values))
    keep = np.concatenate([[True], np.diff(np.log(v)) > LATTICE_RTOL])
    return v[keep]


def planning_grid(targets: Sequence[PlanTarget], flat: FlatnessSettings) -> tuple[np.ndarray, np.ndarray]:
    """(mu_per_mm, alpha) axes of the plan's records: the union of each target's lattices (geometric in mu
    with ratio ``flat.mu_factor``, in 1 - alpha with ratio ``flat.coalbedo_factor``), alpha increasing."""
    mu = _merge([_lattice(*t.mu_per_mm, flat.mu_factor) for t in targets])
    co = _merge([_lattice(1.0 - t.alpha[1], 1.0 - t.alpha[0], flat.coalbedo_factor) for t in targets])
    co = co[co <= 1.0 + LATTICE_RTOL]
    return mu, np.sort([float(f"{v:.12g}") for v in np.clip(1.0 - co, 0.0, None)])


def planning_config(config: Config, settings: PlanningSettings, targets: Sequence[PlanTarget]) -> Config:
    """The configuration of the plan's fast-renderer dictionary: the setup as configured, the planning
    grid at ``planning.thicknesses_mm`` and ``planning.g``, the plan's paths per set and passes."""
    mu, alpha = planning_grid(targets, config.fit.flat)
    grid = dataclasses.replace(
        config.grid,
        t_mm=tuple(settings.thicknesses_mm),
        g=(float(settings.g),),
        mu_per_mm=tuple(float(v) for v in mu),
        alpha=tuple(float(v) for v in alpha),
    )
    render = dataclasses.replace(
        config.render,
        integrator="fast",
        paths_per_set=settings.paths_per_set,
        passes=settings.passes,
        shard_size=max(1, len(mu)),
    )
    return dataclasses.replace(config, grid=grid, render=render)


def render_planning_dictionary(config: Config) -> PreparedDictionary:
    """Render every record of ``config`` (:func:`planning_config`) in this process and prepare it for the
    flatness criterion and the fit."""
    shards = [render_shard(config, i) for i in range(n_shards(config))]
    channels = band_names(config.bands)
    shape = config.grid.shape + (len(channels), config.setup.record.pixels)
    mean = np.concatenate([s.mean for s in shards]).reshape(shape)
    stderr = np.concatenate([s.stderr for s in shards]).reshape(shape)
    cov = np.concatenate([s.error_cov for s in shards]).reshape(shape[:5] + (3,))
    gr = config.grid
    return prepare_dictionary(
        mean,
        t_mm=gr.t_mm,
        g=gr.g,
        mu_per_mm=gr.mu_per_mm,
        alpha=gr.alpha,
        channel=channels,
        x_mm=config.setup.record.x_mm(),
        gradient=config.fit.gradient,
        stderr=stderr,
        error_cov=cov,
        error_sharing="path_set",
    )


# ------------------------------------------------------------------------------------------ criterion


def noise_sd(profiles: np.ndarray, noise: PlanningNoise) -> np.ndarray:
    """Per-pixel sd of a measured profile: ``sqrt(sd_reflectance^2 + (sd_relative * P)^2)``."""
    p = np.asarray(profiles, dtype=np.float64)
    return np.sqrt(noise.sd_reflectance**2 + (noise.sd_relative * p) ** 2)


def plan_neighbours(prepared: PreparedDictionary, record: int, flat: FlatnessSettings) -> list[tuple[str, int]]:
    """(axis, record) of the neighbours the plan probes: the records (same g) at ``mu * mu_factor**(+-1)``
    and at ``(1 - alpha) * coalbedo_factor**(+-1)``, those of :func:`stepedge.fit.flatness.probe_neighbours`
    on a grid of those steps. On the plan's merged lattices the nearest record on a side may be much
    closer than the factor (another target's lattice), so a side counts only with a record within a
    quarter step (in log) of the factor; none there, no probe on that side."""
    ig, im, ia = np.unravel_index(int(record), prepared.grid_shape)
    out = []
    for axis, values, i, factor in (
        ("mu", prepared.mu_per_mm, im, flat.mu_factor),
        ("coalbedo", np.clip(1.0 - prepared.alpha, 1e-12, None), ia, flat.coalbedo_factor),
    ):
        lv, step = np.log(values), math.log(factor)
        for side in (-1, 1):
            j = int(np.argmin(np.abs(lv - (lv[i] + side * step))))
            if j != i and abs(lv[j] - lv[i] - side * step) <= 0.25 * step:
                idx = (ig, j, ia) if axis == "mu" else (ig, im, j)
                out.append((axis, int(np.ravel_multi_index(idx, prepared.grid_shape))))
    return out


def point_terms(
    prepared: PreparedDictionary,
    record: int,
    channel_index: int,
    noise: PlanningNoise,
    flat: FlatnessSettings,
    lambda_: float,
    target: str = "",
) -> PointTerms:
    """The flatness terms of one record on one channel at every dictionary thickness
    (:func:`stepedge.fit.flatness.flatness_terms`) at the planned noise, towards :func:`plan_neighbours`."""
    best = prepared.profiles[:, channel_index, record]
    probes = plan_neighbours(prepared, record, flat)
    return flatness_terms(prepared, record, channel_index, noise_sd(best, noise), probes, lambda_, target)


def thickness_indices(
    prepared: PreparedDictionary, thicknesses_mm: Sequence[float], key: str = "planning.thicknesses_mm"
) -> list[int]:
    """The dictionary index of each thickness; a thickness the dictionary lacks is an error naming ``key``."""
    out = []
    for t in thicknesses_mm:
        hit = np.flatnonzero(np.isclose(prepared.t_mm, t, rtol=0, atol=1e-9))
        if hit.size == 0:
            raise ValueError(
                f"{key}: {t:g} mm is not a thickness of the dictionary (its t_mm: {[float(v) for v in prepared.t_mm]})"
            )
        out.append(int(hit[0]))
    return out


def _target_records(prepared: PreparedDictionary, target: PlanTarget, ig: int) -> np.ndarray:
    """The records at ``g[ig]`` within the target's ranges (the one nearest its centre when none is)."""
    mu, co = prepared.mu_per_mm, 1.0 - prepared.alpha
    lo, hi = target.mu_per_mm
    in_mu = np.flatnonzero((mu >= lo * (1 - LATTICE_RTOL)) & (mu <= hi * (1 + LATTICE_RTOL)))
    co_lo, co_hi = 1.0 - target.alpha[1], 1.0 - target.alpha[0]
    in_a = np.flatnonzero((co >= co_lo * (1 - LATTICE_RTOL) - 1e-12) & (co <= co_hi * (1 + LATTICE_RTOL) + 1e-12))
    if not in_mu.size:
        in_mu = np.array([int(np.argmin(np.abs(np.log(mu) - 0.5 * math.log(lo * hi))))])
    if not in_a.size:
        in_a = np.array([int(np.argmin(np.abs(prepared.alpha - 0.5 * sum(target.alpha))))])
    return np.array([np.ravel_multi_index((ig, im, ia), prepared.grid_shape) for im in in_mu for ia in in_a])


def _outcome(
    points: Sequence[PointTerms], t_idx: Sequence[int], thicknesses: Sequence[float], flat: FlatnessSettings
) -> SetOutcome:
    per: dict[str, list[int]] = {}
    n_disc, worst = 0, math.inf
    for p in points:
        r = judged_ratio(axis_ratios(p, t_idx), flat)
        ok = r >= flat.noise_factor
        n_disc += ok
        worst = min(worst, r)
        entry = per.setdefault(p.target, [0, 0])
        entry[0] += ok
        entry[1] += 1
    return SetOutcome(
        thicknesses_mm=tuple(float(t) for t in thicknesses),
        n_points=len(points),
        n_discriminable=int(n_disc),
        worst_ratio=float(worst),
        per_target={k: (int(v[0]), int(v[1])) for k, v in per.items()},
    )


def point_way(resolving_mm: Sequence[float]) -> str:
    """What makes a point the recommended set leaves flat discriminable, from its
    :func:`stepedge.fit.flatness.resolving_set` over the candidates: that set (fewest samples, then the
    widest margin: what the plan would recommend for that point alone), or, where none is (too
    absorbing for every thickness that can be made: the paper's Cyan R, Magenta G, Yellow B), the
    colour chart (``chart_sheet``; :mod:`stepedge.fit.chart`)."""
    if resolving_mm:
        return "samples at " + ", ".join(f"{t:g}" for t in resolving_mm) + " mm"
    return "colour chart (chart_sheet): no set of the candidate thicknesses resolves it"


def _points(
    prepared: PreparedDictionary, targets: Sequence[PlanTarget], ig: int, terms: Callable[[int, int], PointTerms]
) -> list[PointTerms]:
    """The expected points: every record of each target's ranges (:func:`_target_records`) on its channel."""
    channels = list(prepared.channel)
    points: list[PointTerms] = []
    for tg in targets:
        if tg.channel not in channels:
            raise ValueError(
                f"planning: target {tg.label!r} is on channel {tg.channel!r}, not one of the dictionary's {channels}"
            )
        c = channels.index(tg.channel)
        points += [dataclasses.replace(terms(int(r), c), target=tg.label) for r in _target_records(prepared, tg, ig)]
    return points


def _contributions(
    points: Sequence[PointTerms], best: SetOutcome, t_of: Mapping[float, int], flat: FlatnessSettings
) -> tuple[Contribution, ...]:
    """What each thickness of the recommended set adds: the set without it, and the thickness alone."""
    out = []
    for t in best.thicknesses_mm:
        rest = [u for u in best.thicknesses_mm if u != t]
        without = _outcome(points, [t_of[u] for u in rest], rest, flat)
        alone = _outcome(points, [t_of[t]], [t], flat)
        out.append(
            Contribution(
                thickness_mm=t, without=without, alone=alone, adds_points=best.n_discriminable - without.n_discriminable
            )
        )
    return tuple(out)


def _point_rows(
    prepared: PreparedDictionary,
    points: Sequence[PointTerms],
    best: SetOutcome,
    t_of: Mapping[float, int],
    flat: FlatnessSettings,
    max_thicknesses: int,
) -> tuple[Mapping[str, Any], ...]:
    """Every expected point at the recommended set: its ratios, whether it is discriminable there and,
    where not, the smallest set of the candidates that is (``resolving_thicknesses_mm``) and the way."""
    best_idx = [t_of[t] for t in best.thicknesses_mm]
    rows = []
    for p in points:
        ratios = axis_ratios(p, best_idx)
        discriminable = judged_ratio(ratios, flat) >= flat.noise_factor
        resolving = () if discriminable else resolving_set(p, prepared.t_mm, list(t_of.values()), flat, max_thicknesses)
        rows.append(
            {
                "target": p.target,
                "channel": p.channel,
                "mu_per_mm": p.mu_per_mm,
                "alpha": p.alpha,
                "ratio": ratios,
                "discriminable": discriminable,
                "resolving_thicknesses_mm": list(resolving),
                "way": "" if discriminable else point_way(resolving),
            }
        )
    return tuple(rows)


def _maps(
    prepared: PreparedDictionary,
    used: Sequence[int],
    ig: int,
    t_of: Mapping[float, int],
    best: SetOutcome,
    flat: FlatnessSettings,
    terms: Callable[[int, int], PointTerms],
) -> tuple[np.ndarray, np.ndarray]:
    """The figure's maps over every record at ``g[ig]``, the worst of the ``used`` channels: the judged
    ratio of each candidate thickness alone (n_candidate, n_mu, n_alpha) and of the recommended set."""
    n_mu, n_a = prepared.mu_per_mm.size, prepared.alpha.size
    maps = np.full((len(t_of), n_mu, n_a), np.inf)
    rec_map = np.full((n_mu, n_a), np.inf)
    best_idx = [t_of[t] for t in best.thicknesses_mm]
    for im in range(n_mu):
        for ia in range(n_a):
            rec = int(np.ravel_multi_index((ig, im, ia), prepared.grid_shape))
            for c in used:
                pt = terms(rec, c)
                for j, ti in enumerate(t_of.values()):
                    maps[j, im, ia] = min(maps[j, im, ia], judged_ratio(axis_ratios(pt, [ti]), flat))
                rec_map[im, ia] = min(rec_map[im, ia], judged_ratio(axis_ratios(pt, best_idx), flat))
    return maps, rec_map


def plan_samples(
    prepared: PreparedDictionary,
    targets: Sequence[PlanTarget],
    settings: PlanningSettings,
    flat: FlatnessSettings,
    lambda_: float,
    *,
    records: str = "fast",
    advice: Mapping[str, Any] | None = None,
) -> SamplePlan:
    """The plan (module docstring) over the candidate thicknesses ``settings.thicknesses_mm`` of
    ``prepared``, at the dictionary g nearest ``settings.g``.

    Raises
    ------
    ValueError
        A candidate thickness the dictionary lacks, or a target channel it has not.
    """
    if not targets:
        raise ValueError("planning: no expected parameters to plan for")
    cand = list(settings.thicknesses_mm)
    t_of = dict(zip(cand, thickness_indices(prepared, cand)))
    ig = int(np.argmin(np.abs(prepared.g - settings.g)))
    cache: dict[tuple[int, int], PointTerms] = {}

    def terms(rec: int, c: int) -> PointTerms:
        if (rec, c) not in cache:
            cache[(rec, c)] = point_terms(prepared, rec, c, settings.noise, flat, lambda_)
        return cache[(rec, c)]

    points = _points(prepared, targets, ig, terms)
    sets = [
        _outcome(points, [t_of[t] for t in combo], combo, flat)
        for k in range(MIN_SET_SIZE, settings.max_thicknesses + 1)
        for combo in itertools.combinations(cand, k)
    ]
    best = max(sets, key=lambda s: (s.n_discriminable, -len(s.thicknesses_mm), s.worst_ratio))
    used = sorted({list(prepared.channel).index(t.channel) for t in targets})
    maps, rec_map = _maps(prepared, used, ig, t_of, best, flat, terms)
    calibrations, note = calibration_priorities(advice, best.thicknesses_mm) if advice is not None else ((), "")
    return SamplePlan(
        targets=tuple(targets),
        candidates_mm=tuple(float(t) for t in cand),
        g=float(prepared.g[ig]),
        noise=settings.noise,
        flat=flat,
        records=records,
        sets=tuple(sets),
        recommended=best,
        contributions=_contributions(points, best, t_of, flat),
        points=_point_rows(prepared, points, best, t_of, flat, settings.max_thicknesses),
        mu_axis=prepared.mu_per_mm.copy(),
        alpha_axis=prepared.alpha.copy(),
        maps=maps,
        recommended_map=rec_map,
        calibrations=calibrations,
        calibration_note=note,
    )


# ------------------------------------------------------------------------------------------ calibrations


def calibration_priorities(
    advice: Mapping[str, Any], thicknesses_mm: Sequence[float]
) -> tuple[tuple[Mapping[str, Any], ...], str]:
    """The setup's calibrations ranked by their effect at the planned thicknesses, from the robustness
    study's advice (``results/robustness/advice.json``, :func:`stepedge.studies.robustness_analysis.advice`):
    each parameter's median Eq. 2 distance at the study's perturbation and its worst-case required
    accuracy, over the study's thicknesses nearest to the planned ones (most effect first), and a note
    saying which study thicknesses stood in for which planned ones."""
    params = advice.get("parameters")
    if not isinstance(params, Mapping) or not params:
        raise ValueError("robustness advice: no 'parameters' (not a results/robustness/advice.json?)")
    study_t = sorted({float(k) for p in params.values() for k in p.get("per_thickness", {})})
    if not study_t:
        raise ValueError("robustness advice: no per-thickness results")
    used = {t: min(study_t, key=lambda s: abs(s - t)) for t in thicknesses_mm}
    stand_in = [f"{s:g} mm for {t:g} mm" for t, s in used.items() if not math.isclose(s, t, abs_tol=1e-9)]
    rows = []
    for name, p in params.items():
        per = [p["per_thickness"].get(f"{s:g}", {}) for s in sorted(set(used.values()))]
        effect = [v["median_distance_at_delta"] for v in per if v.get("median_distance_at_delta") is not None]
        need = [v["required_accuracy_worst"] for v in per if v.get("required_accuracy_worst") is not None]
        rows.append(
            {
                "parameter": name,
                "label": p.get("label", name),
                "unit": p.get("unit", ""),
                "delta": p.get("delta"),
                "median_distance_at_delta": float(np.max(effect)) if effect else None,
                "required_accuracy_worst": float(np.min(need)) if need else None,
            }
        )
    rows.sort(key=lambda r: -(r["median_distance_at_delta"] or 0.0))
    note = ("the study's thicknesses " + ", ".join(stand_in) + " stand in") if stand_in else ""
    return tuple(rows), note
