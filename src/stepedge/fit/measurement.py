"""The whole measurement: gamma by Eq. 3, g by Eq. 4, every channel by Eq. 1, with its intervals,
refined estimate and status.

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021, Sects. 4.2, 5.6 and 6. The closed-form
objective and sweeps are in :mod:`stepedge.fit.search`, the thickness advice in :mod:`stepedge.fit.flatness`,
the statistic behind the intervals in :mod:`stepedge.fit.intervals`. Results are reported both at the
constrained ``g`` (Eq. 4 over all materials, within each material, or fixed) and with ``g`` free.

The uncertainty of ``g``. Each channel's statistic is profiled over (mu, alpha) on a lattice of g
(:func:`stepedge.fit.intervals.fit_slices`, the model following families of similar media along g). With
``fit.g.mode: select`` the anisotropy is one for all materials: the g consistent with the data are
those whose profile, summed over every material and channel, is within the threshold of its minimum;
with ``per_material`` the sum runs over the material's channels; with ``fixed`` there is none (the user
fixed it) unless a global fit gave its range; with ``free`` each channel is profiled over g alone. A
channel's constrained intervals are the union over that set of g of its consistent (mu, alpha) at each
g, so mu, alpha and mu_s widen as much as the anisotropy is uncertain, while mu_a and mu_s' (which
similar media share, Eqs. 5-7) stay as narrow as the data make them.

Status. Every channel gets ``ok`` or its reasons: ``flat_mu`` / ``flat_coalbedo`` (the interval at
the refined g reaches the probed neighbours, mu times and over ``fit.flat.mu_factor``, 1 - alpha times and over
``fit.flat.coalbedo_factor``, on the axes of ``fit.flat.axes``), ``interval_at_grid_edge``,
``gamma_at_bound`` (gamma on an end of its search range), ``poor_fit`` (a chi-square this large or
larger at the channel's degrees of freedom has a probability below ``fit.interval.poor_fit_p``,
:func:`poor_fit_p_value`) and ``captures_disagree`` (the profile
stage combined captures that disagreed beyond their noise, ``profile.capture_agreement.mode: warn``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from stepedge.capture.profiles import Profiles
from stepedge.config import FitSettings
from stepedge.fit.budget import gamma_sd, global_columns, thickness_sd, uncertainty_shares
from stepedge.fit.chi2 import ChannelData, channel_data, dictionary_spread, dof, grid_chi2
from stepedge.fit.distance import estimate_noise_sigma
from stepedge.fit.flatness import FlatnessReport, assess_flatness
from stepedge.fit.intervals import GRange, chi2_threshold
from stepedge.fit.results import (
    STATUS_REASONS,
    ChannelFit,
    GlobalFit,
    GlobalFitValues,
    MaterialFit,
    MeasurementResult,
    RecordMatch,
    measurement_result,
)
from stepedge.fit.search import (
    PreparedDictionary,
    g_objective,
    gamma_grid,
    gamma_objective,
    min_objective_sweep,
    objective_at_gamma,
    quadratic_coefficients,
    validate_measurement,
)
from stepedge.fit.slices import (
    G_LATTICE_STEPS,
    LikelihoodSlices,
    Uncertainty,
    channel_uncertainty,
    g_consistent,
    g_lattice,
    likelihood_slices,
)

__all__ = [
    "RecordMatch",
    "Uncertainty",
    "ChannelFit",
    "GlobalFit",
    "GlobalFitValues",
    "MaterialFit",
    "MeasurementResult",
    "measurement_result",
    "STATUS_REASONS",
    "measurement_sigma",
    "poor_fit_p_value",
    "select_gamma",
    "G_MODES",
    "fit_global",
    "fit_measurements",
    "at_global_gamma_and_g",
]


def measurement_sigma(meas: Profiles, prepared: PreparedDictionary, min_sigma: float) -> np.ndarray:
    """The per-pixel noise sd of a measurement, shaped like its profiles: one estimate, its own ``sd``
    when it has one (the profile stage's: the standard error of the captures' mean, or one capture's
    own), else (no sd, or one that is zero all along a profile: a profile file without its ``_sd``
    columns) the white noise estimated from each profile (the wavelet MAD of
    :func:`stepedge.fit.distance.estimate_noise_sigma`); ``min_sigma`` only keeps it from zero.

    Not the largest of several estimates: each is unbiased for the noise it sees, and their maximum
    is biased upwards, which pulls every chi-square below its degrees of freedom and hides a poor fit."""
    p = np.asarray(meas.values, dtype=np.float64)
    est = np.broadcast_to(estimate_noise_sigma(p, prepared.gradient.wavelet)[..., None], p.shape)
    if meas.stderr is None:
        return np.maximum(est, min_sigma)
    own = np.asarray(meas.stderr, dtype=np.float64)
    none = ~np.any(own > 0, axis=-1, keepdims=True)  # a profile whose sd is all zero gives none
    return np.maximum(np.where(none, est, own), min_sigma)


def poor_fit_p_value(chi2_min: float, n_dof: int) -> float:
    """The probability of a chi-square of ``chi2_min`` or more at ``n_dof`` degrees of freedom, were the
    noise model right (the upper tail of the chi-square distribution, :func:`scipy.stats.chi2.sf`)."""
    from scipy import stats  # where used: planning a run imports this module

    return float(stats.chi2.sf(chi2_min, max(int(n_dof), 1)))


@dataclass
class _Channel:
    """Work state of one channel while the measurement is assembled."""

    meas: Profiles
    c: int
    t_idx: np.ndarray
    sigma: np.ndarray
    objective: np.ndarray
    free_best: int
    data: ChannelData | None = None
    grid: np.ndarray | None = None
    slices: LikelihoodSlices | None = None
    g_likelihood: np.ndarray | None = None
    spread: float = 0.0
    flatness: dict[int, FlatnessReport] = dataclasses.field(default_factory=dict)
    shares: dict[bytes, dict[str, float]] = dataclasses.field(default_factory=dict)


def _status(
    unc: Uncertainty, settings: FitSettings, gamma_at_bound: bool, extra: Sequence[str] = ()
) -> tuple[str, ...]:
    reasons = []
    ref = unc.refined
    judged = unc.intervals_at_g or unc.intervals
    mu = judged["mu_per_mm"]
    if "mu" in settings.flat.axes and (
        mu.hi >= ref.mu_per_mm * settings.flat.mu_factor or mu.lo <= ref.mu_per_mm / settings.flat.mu_factor
    ):
        reasons.append("flat_mu")
    al = judged["alpha"]
    co, co_lo, co_hi = 1.0 - ref.alpha, 1.0 - al.hi, 1.0 - al.lo
    if "coalbedo" in settings.flat.axes and (
        co_hi >= co * settings.flat.coalbedo_factor or co_lo <= co / settings.flat.coalbedo_factor
    ):
        reasons.append("flat_coalbedo")
    if unc.at_grid_edge:
        reasons.append("interval_at_grid_edge")
    if gamma_at_bound:
        reasons.append("gamma_at_bound")
    if poor_fit_p_value(unc.chi2_min, unc.dof) < settings.interval.poor_fit_p:
        reasons.append("poor_fit")
    reasons += [r for r in extra if r not in reasons]
    return tuple(r for r in STATUS_REASONS if r in reasons) or ("ok",)


def _record_fit(
    prepared: PreparedDictionary, ch: _Channel, candidates: np.ndarray, gamma: float, settings: FitSettings
) -> tuple[int, tuple[RecordMatch, ...], FlatnessReport]:
    vals = ch.objective[candidates]
    order = np.argsort(vals, kind="stable")[: max(1, settings.n_runner_up)]
    best = int(candidates[order[0]])
    matches = tuple(RecordMatch(medium=prepared.medium(candidates[i]), distance=float(vals[i])) for i in order)
    if best not in ch.flatness:  # the free and the constrained fit often share their best record
        ch.flatness[best] = assess_flatness(
            prepared, best, ch.c, ch.t_idx, ch.sigma[:, ch.c], gamma, settings.flat, settings.lambda_
        )
    return best, matches, ch.flatness[best]


def select_gamma(coeffs: Sequence[np.ndarray], settings: FitSettings) -> tuple[float, np.ndarray, np.ndarray, bool]:
    """Gamma by Eq. 3 (or the fixed value) from the measurements' quadratic coefficients
    (:func:`stepedge.fit.search.quadratic_coefficients`): (gamma, the gammas searched, Eq. 3's curve over
    them, whether gamma is on an end of the search range)."""
    lam, gs = settings.lambda_, settings.gamma
    if gs.mode == "search":
        gammas = gamma_grid(gs.min, gs.max, gs.step)
        curve = gamma_objective([min_objective_sweep(q, gammas, lam) for q in coeffs], gammas)
        i_gamma = int(np.argmin(curve))
        return float(gammas[i_gamma]), gammas, curve, bool(gammas.size > 1 and i_gamma in (0, gammas.size - 1))
    gammas = np.array([gs.value])
    curve = gamma_objective([objective_at_gamma(q, gs.value, lam).min(axis=1, keepdims=True) for q in coeffs], gammas)
    return float(gs.value), gammas, curve, False


def _g_range_of(
    prepared: PreparedDictionary, chs: Sequence[_Channel], lattice: np.ndarray, confidence: float
) -> tuple[GRange, float]:
    """The g consistent with the channels: from their profiled statistic on the lattice, and from the
    grid records alone (each consistent grid g widened by half a step on either side; the same guard
    against a continuous model that averages independent path sets' errors). (range, its best g)."""
    n_dof = sum(dof(c.data, 2) for c in chs) - 1
    prof = np.sum([c.g_likelihood for c in chs], axis=0)
    spread = float(np.sqrt(sum(c.spread**2 for c in chs)))
    lo, hi, best = g_consistent(lattice, prof, n_dof, confidence, spread)
    per_g = np.sum([c.grid.reshape(prepared.g.size, -1).min(axis=1) for c in chs], axis=0)
    thr = chi2_threshold(confidence, float(per_g.min()), n_dof, spread)[0]
    ok = np.flatnonzero(per_g <= per_g.min() + thr)
    g_ax = prepared.g
    if g_ax.size > 1:
        lo = min(lo, float(g_ax[ok[0]] - 0.5 * (g_ax[ok[0]] - g_ax[max(ok[0] - 1, 0)])))
        hi = max(hi, float(g_ax[ok[-1]] + 0.5 * (g_ax[min(ok[-1] + 1, g_ax.size - 1)] - g_ax[ok[-1]])))
    return GRange(lo, hi), best


@dataclass(frozen=True)
class _GContext:
    """What every ``fit.g.mode`` decides from: the dictionary, the channels by material, Eq. 4's choice
    over all materials (``g_index``, or the fixed value's) and within each, the g lattice."""

    prepared: PreparedDictionary
    channels: Mapping[str, Sequence[_Channel]]
    g_index: int
    g_index_by_material: Mapping[str, int]
    lattice: np.ndarray
    confidence: float
    g_uncertainty: tuple[float, float, float] | None


@dataclass(frozen=True)
class _GChoice:
    """What a ``fit.g.mode`` decides: the dictionary g of each material's constrained records
    (``g_index``), the range of g its constrained intervals run over (``g_range``; None with g free),
    and the global range of consistent g and its best value as reported (NaN where the mode has none)."""

    g_index: Mapping[str, int]
    g_range: Mapping[str, GRange | None]
    g_lo: float = float("nan")
    g_hi: float = float("nan")
    g_best: float = float("nan")


def _holding(rng: GRange, g: float) -> GRange:
    """The range widened to hold ``g`` (Eq. 4's choice, the g the constrained records are fitted at)."""
    return GRange(min(rng.lo, g), max(rng.hi, g))


def _g_select(ctx: _GContext) -> _GChoice:
    """``select``: one g for all materials, Eq. 4's; consistent are the g whose statistic summed over
    every material and channel is within the threshold of its minimum."""
    rng, best = _g_range_of(
        ctx.prepared, [c for chs in ctx.channels.values() for c in chs], ctx.lattice, ctx.confidence
    )
    rng = _holding(rng, float(ctx.prepared.g[ctx.g_index]))
    return _GChoice(
        g_index={m: ctx.g_index for m in ctx.channels},
        g_range={m: rng for m in ctx.channels},
        g_lo=rng.lo,
        g_hi=rng.hi,
        g_best=best,
    )


def _g_per_material(ctx: _GContext) -> _GChoice:
    """``per_material``: each material's own Eq. 4 choice, consistent within its channels."""
    ranges = {
        m: _holding(
            _g_range_of(ctx.prepared, chs, ctx.lattice, ctx.confidence)[0],
            float(ctx.prepared.g[ctx.g_index_by_material[m]]),
        )
        for m, chs in ctx.channels.items()
    }
    return _GChoice(g_index=dict(ctx.g_index_by_material), g_range=ranges)


def _g_fixed(ctx: _GContext) -> _GChoice:
    """``fixed``: the user's g, with the range a global fit gave it (``g_uncertainty``), else none."""
    if ctx.g_uncertainty is not None:
        rng, best = GRange(ctx.g_uncertainty[0], ctx.g_uncertainty[1]), ctx.g_uncertainty[2]
    else:
        gv = float(ctx.prepared.g[ctx.g_index])
        rng, best = GRange(gv, gv), gv
    return _GChoice(
        g_index={m: ctx.g_index for m in ctx.channels},
        g_range={m: rng for m in ctx.channels},
        g_lo=rng.lo,
        g_hi=rng.hi,
        g_best=best,
    )


def _g_free(ctx: _GContext) -> _GChoice:
    """``free``: no constraint; the constrained fits are the free ones."""
    return _GChoice(g_index={m: ctx.g_index for m in ctx.channels}, g_range={m: None for m in ctx.channels})


#: How each ``fit.g.mode`` chooses the anisotropy the constrained fits are made at.
G_MODES = {"select": _g_select, "per_material": _g_per_material, "fixed": _g_fixed, "free": _g_free}


def _g_index(prepared: PreparedDictionary, g_curve: np.ndarray, settings: FitSettings) -> int:
    """The dictionary g of Eq. 4 over all materials, or that of the fixed value."""
    if settings.g.mode != "fixed":
        return int(np.argmin(g_curve))
    hit = np.flatnonzero(np.isclose(prepared.g, settings.g.value, atol=1e-9))
    if hit.size == 0:
        raise ValueError(f"fit.g.value {settings.g.value} is not a dictionary g ({list(prepared.g)})")
    return int(hit[0])


def _prepare_channels(
    prepared: PreparedDictionary,
    meas: Profiles,
    objective: np.ndarray,
    gamma: float,
    settings: FitSettings,
    lattice: np.ndarray,
    gamma_sd_value: float | None = None,
    line_spread_mm: tuple[float, float] | None = None,
) -> list[_Channel]:
    """Every channel of one material: its data, grid statistic, dictionary spread and likelihood slices over g."""
    t_idx = validate_measurement(prepared, meas)
    sigma = measurement_sigma(meas, prepared, settings.interval.min_sigma)
    t_sd = thickness_sd(prepared, meas)
    out = []
    for c in range(objective.shape[0]):
        ch = _Channel(
            meas=meas, c=c, t_idx=t_idx, sigma=sigma, objective=objective[c], free_best=int(np.argmin(objective[c]))
        )
        extra = global_columns(prepared, meas, c, t_idx, ch.free_best, gamma_sd_value, line_spread_mm)
        ch.data = channel_data(
            prepared,
            c,
            t_idx,
            meas.values[:, c],
            sigma[:, c],
            gamma,
            ch.free_best,
            thickness_sd_mm=t_sd,
            extra_budget=extra,
        )
        ch.grid = grid_chi2(prepared, ch.data)
        ch.spread = dictionary_spread(prepared, ch.data, int(np.argmin(ch.grid)))
        ch.slices = likelihood_slices(prepared, ch.data, ch.grid, lattice)
        ch.g_likelihood = np.array([ch.slices.min_at(float(g)) for g in lattice])
        out.append(ch)
    return out


def _channel_fit(
    prepared: PreparedDictionary,
    ch: _Channel,
    candidates: np.ndarray,
    unc: Uncertainty,
    gamma: float,
    settings: FitSettings,
    status: tuple[str, ...],
) -> ChannelFit:
    best, matches, flat = _record_fit(prepared, ch, candidates, gamma, settings)
    return ChannelFit(
        material=ch.meas.material,
        channel=ch.meas.bands[ch.c],
        medium=prepared.medium(best),
        fit_error=float(ch.objective[best]),
        runner_up=matches,
        flatness=flat,
        uncertainty=unc,
        status=status,
    )


def _with_shares(prepared: PreparedDictionary, ch: _Channel, unc: Uncertainty) -> Uncertainty:
    """The uncertainty with each covariance term's share at its refined estimate (:func:`uncertainty_shares`)."""
    r = unc.refined
    theta = np.array([r.g, np.log(r.mu_per_mm), np.log(max(r.alpha, 1e-12) / max(1.0 - r.alpha, 1e-12))])
    key = theta.tobytes()  # the free and the constrained estimate are often the same
    if key not in ch.shares:
        ch.shares[key] = uncertainty_shares(prepared, ch.data, theta)
    return dataclasses.replace(unc, shares=dict(ch.shares[key]))


def _fit_channel(
    prepared: PreparedDictionary,
    ch: _Channel,
    g_range: GRange | None,
    g_index: int,
    lattice: np.ndarray,
    gamma: float,
    settings: FitSettings,
    at_bound: bool,
    extra: Sequence[str],
) -> tuple[ChannelFit, ChannelFit]:
    """One channel's fits by Eq. 1, (free, constrained): free over every record and g, constrained at the
    dictionary g ``g_index`` with intervals over ``g_range`` (None: g free, the constrained fit is the
    free one)."""
    n_free = 3 if prepared.g.size > 1 else 2
    full = GRange(float(prepared.g.min()), float(prepared.g.max()))
    conf = settings.interval.confidence
    n_dof = dof(ch.data, n_free)
    g_own = g_consistent(lattice, ch.g_likelihood, n_dof, conf, ch.spread) if lattice.size > 1 else ()
    unc_free = _with_shares(
        prepared, ch, channel_uncertainty(prepared, ch, full, n_dof, conf, conditional=False, extra_g=g_own)
    )
    free = _channel_fit(
        prepared,
        ch,
        np.arange(prepared.n_record),
        unc_free,
        gamma,
        settings,
        _status(unc_free, settings, at_bound, extra),
    )
    if g_range is None:
        return free, free
    n_dof = dof(ch.data, 2 + (g_range.hi > g_range.lo))
    unc = _with_shares(
        prepared, ch, channel_uncertainty(prepared, ch, g_range, n_dof, conf, conditional=True, extra_g=g_own[2:])
    )
    return free, _channel_fit(
        prepared, ch, prepared.g_records(g_index), unc, gamma, settings, _status(unc, settings, at_bound, extra)
    )


def _extra_status(
    measurements: Sequence[Profiles], extra_status: Mapping[tuple[str, str], Sequence[str]] | None
) -> dict[tuple[str, str], tuple[str, ...]]:
    """The reasons found before the fit, with ``captures_disagree`` for the channels whose captures were
    combined although they disagreed (``profile.capture_agreement.mode: warn``)."""
    out = {k: tuple(v) for k, v in (extra_status or {}).items()}
    for m in measurements:
        for ch in m.captures_disagree:
            out[(m.material, ch)] = out.get((m.material, ch), ()) + ("captures_disagree",)
    return out


@dataclass(frozen=True)
class _GlobalPart:
    """The global fit with what the channel fits go on from: the channels and the g mode's choice."""

    glob: GlobalFit
    gamma_at_bound: bool
    lattice: np.ndarray
    channels: Mapping[str, Sequence[_Channel]]
    choice: _GChoice


def _global_part(
    prepared: PreparedDictionary,
    measurements: Sequence[Profiles],
    settings: FitSettings,
    g_uncertainty: tuple[float, float, float] | None,
    with_channels: bool,
    gamma_sd_value: float | None = None,
    line_spread_mm: tuple[float, float] | None = None,
) -> _GlobalPart:
    """Gamma by Eq. 3, g by Eq. 4 and the g mode's choice (:data:`G_MODES`). ``with_channels``: every
    channel prepared for its fit (its likelihood slices over g); without, only where the global range
    of consistent g needs them (``select``), and a mode with no global range reports none."""
    if not measurements:
        raise ValueError("no measurements to fit")
    names = [m.material for m in measurements]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate material names: {names}")
    coeffs = quadratic_coefficients(prepared, list(measurements))
    gamma, gammas, curve, at_bound = select_gamma(coeffs, settings)
    objectives = [objective_at_gamma(q, gamma, settings.lambda_) for q in coeffs]
    g_curve = g_objective(objectives, prepared.grid_shape)
    by_material = {
        m.material: tuple(float(v) for v in g_objective([o], prepared.grid_shape))
        for m, o in zip(measurements, objectives)
    }
    ig_global = _g_index(prepared, g_curve, settings)
    mode = settings.g.mode
    lattice = g_lattice(prepared, G_LATTICE_STEPS)
    prepare_all = with_channels or mode == "select"
    channels = {
        m.material: _prepare_channels(prepared, m, o, gamma, settings, lattice, gamma_sd_value, line_spread_mm)
        if prepare_all
        else []
        for m, o in zip(measurements, objectives)
    }
    if gamma_sd_value is None and settings.gamma.mode == "search" and prepare_all:
        gamma_sd_value = gamma_sd(prepared, [c for chs in channels.values() for c in chs], gamma)
    choose = G_MODES[mode] if with_channels or mode in ("select", "fixed") else _g_free
    choice = choose(
        _GContext(
            prepared=prepared,
            channels=channels,
            g_index=ig_global,
            g_index_by_material={m: int(np.argmin(by_material[m])) for m in names},
            lattice=lattice,
            confidence=settings.interval.confidence,
            g_uncertainty=g_uncertainty,
        )
    )
    glob = GlobalFit(
        gamma=gamma,
        gamma_grid=tuple(float(v) for v in gammas),
        gamma_objective=tuple(float(v) for v in curve),
        g_grid=tuple(float(v) for v in prepared.g),
        g_objective=tuple(float(v) for v in g_curve),
        g_selected=float(prepared.g[ig_global]),
        lambda_=float(settings.lambda_),
        g_mode=mode,
        g_objective_by_material=by_material,
        g_lo=choice.g_lo,
        g_hi=choice.g_hi,
        g_best=choice.g_best,
        gamma_at_bound=bool(at_bound),
        confidence=settings.interval.confidence,
        gamma_sd=float("nan") if gamma_sd_value is None else float(gamma_sd_value),
    )
    return _GlobalPart(glob=glob, gamma_at_bound=bool(at_bound), lattice=lattice, channels=channels, choice=choice)


def fit_global(prepared: PreparedDictionary, measurements: Sequence[Profiles], settings: FitSettings) -> GlobalFit:
    """The global part of the measurement: gamma by Eq. 3 and g by Eq. 4 over every material and channel,
    with the range of consistent g (``fit.g.mode: select``); no channel's fit, interval or status."""
    with threadpool_limits(limits=1, user_api="blas"):  # small products: threads only contend
        return _global_part(prepared, measurements, settings, None, with_channels=False).glob


def fit_measurements(
    prepared: PreparedDictionary,
    measurements: Sequence[Profiles],
    settings: FitSettings,
    extra_status: Mapping[tuple[str, str], Sequence[str]] | None = None,
    g_uncertainty: tuple[float, float, float] | None = None,
    gamma_sd_value: float | None = None,
    line_spread_mm: tuple[float, float] | None = None,
) -> MeasurementResult:
    """The whole measurement: gamma by Eq. 3 (:func:`select_gamma`), g by Eq. 4 (:data:`G_MODES`, by
    ``fit.g.mode``), fits by Eq. 1 constrained and free, each with its intervals, refined estimate and status.

    Parameters
    ----------
    prepared : PreparedDictionary
    measurements : sequence of Profiles
        One per material; each may have its own set of thicknesses (all present in the dictionary).
    settings : FitSettings
    extra_status : mapping, optional
        Reasons found before the fit, per (material, channel), e.g. ``captures_disagree``.
    g_uncertainty : (lo, hi, best), optional
        With ``fit.g.mode: fixed``, the range of g consistent with a global fit and its best value
        (one material refitted at the global result, :func:`at_global_gamma_and_g`).
    gamma_sd_value : float, optional
        Gamma's own standard deviation (a global fit's, :func:`gamma_sd`): it enters every channel's
        statistic as one more column of the setup's budget (the measured profiles times it). Without
        it, with gamma searched, it is estimated and reported (``gamma_sd``) but not propagated.
    line_spread_mm : (sigma_mm, sd_mm), optional
        The line spread the records were blurred with and its standard deviation
        (:func:`stepedge.fit.blur.blur_estimate`): one more column of every channel's budget, ``blur``.

    Returns
    -------
    MeasurementResult
    """
    constrained, free = [], []
    with threadpool_limits(limits=1, user_api="blas"):  # small products: threads only contend
        part = _global_part(prepared, measurements, settings, g_uncertainty, True, gamma_sd_value, line_spread_mm)
        extra = _extra_status(measurements, extra_status)
        choice = part.choice
        for m, chs in part.channels.items():
            for ch in chs:
                fr, co = _fit_channel(
                    prepared,
                    ch,
                    choice.g_range[m],
                    choice.g_index[m],
                    part.lattice,
                    part.glob.gamma,
                    settings,
                    part.gamma_at_bound,
                    extra.get((m, ch.meas.bands[ch.c]), ()),
                )
                free.append(fr)
                constrained.append(co)
    return measurement_result(part.glob, constrained, free)


def at_global_gamma_and_g(settings: FitSettings, result: GlobalFit) -> FitSettings:
    """The fit settings that refit one material at a global result's gamma. The anisotropy stays
    global (``g`` fixed at the selected value, with the global range of consistent g as its
    uncertainty) except under ``per_material`` and ``free``, which need only the material itself."""
    gamma = dataclasses.replace(settings.gamma, mode="fixed", value=result.gamma)
    if settings.g.mode in ("per_material", "free"):
        return dataclasses.replace(settings, gamma=gamma)
    return dataclasses.replace(
        settings, gamma=gamma, g=dataclasses.replace(settings.g, mode="fixed", value=result.g_selected)
    )
