"""The channels a step edge cannot resolve, fitted together with a printed colour chart (paper Sect. 6).

A channel whose step-edge statistic is flat along mu (status ``flat_mu``: too absorbing for the
samples' thicknesses) is still bounded by the step edge; a chart of patches printed from known
recipes (volume fractions of the materials) adds what the step edge lacks. A patch is optically
thick, so its reflectance factor in a band is the table's R(alpha, g) (:mod:`stepedge.render.chart`)
at the mixture's alpha and g (:func:`stepedge.render.chart.mix_media`), which depend on every
material in the recipe's medium in that band. The problem channels lie in different bands, so per
band this is a low-dimensional fit: the materials the step edge resolves keep their media, and the
unresolved one (or ones) is fitted to

    chi2(mu, alpha) = chi2_edge(mu, alpha) + sum_p (R_p(mu, alpha) - m_p)^2 / (sd_p^2 + se_p^2)

with ``chi2_edge`` the step edge's statistic of that channel (:mod:`stepedge.fit.chi2`), ``m_p`` and
``sd_p`` a patch's measured reflectance factor and its standard deviation and ``se_p`` the table's
Monte Carlo error there, at the step edge's g (the paper kept g fixed too). The search is brute force
over the dictionary's (mu, alpha) records at that g, then refined continuously (Nelder-Mead in log mu
and logit alpha, the step edge's statistic on its continuous model :func:`stepedge.fit.chi2.chi2_at`);
several unresolved channels in one band are searched in turn until their choice holds. The intervals
are those of the step edge's statistic (:func:`stepedge.fit.intervals.chi2_threshold`, with the
dictionary's own Monte Carlo spread :func:`stepedge.fit.chi2.dictionary_spread`): every quantity
over the (mu, alpha) whose total statistic is within the threshold of its minimum, on a lattice of a
tenth of a grid step around the consistent records. The channel's status is ``from_chart``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stepedge.capture.profiles import Profiles
from stepedge.config import FitSettings
from stepedge.fit.chi2 import (
    QUANTITIES,
    ChannelData,
    channel_data,
    chi2_at,
    dictionary_spread,
    grid_chi2,
    quantity_values,
    theta_axes,
)
from stepedge.fit.intervals import Interval, chi2_threshold
from stepedge.fit.measurement import measurement_sigma
from stepedge.fit.results import ChannelFit
from stepedge.fit.search import PreparedDictionary, validate_measurement
from stepedge.fit.slices import Uncertainty
from stepedge.medium import Medium
from stepedge.render.chart import ChartPatch, ChartTable

__all__ = [
    "FROM_CHART",
    "ChartPatch",
    "ChartChannel",
    "ChartFit",
    "predict_patches",
    "chart_chi2",
    "fit_band_from_chart",
    "fit_measurement_from_chart",
    "known_jacobian",
    "interval_sd",
]

#: The status of a channel whose value comes from the chart (with the step edge)
FROM_CHART = "from_chart"
#: Lattice points per grid step of the intervals' sub-grid
_SUBSTEPS = 10


@dataclass(frozen=True, eq=False)
class ChartChannel:
    """An unresolved channel of the step edge: the material and its statistic's data
    (:class:`stepedge.fit.chi2.ChannelData`)."""

    material: str
    data: ChannelData


@dataclass(frozen=True)
class ChartFit:
    """A channel fitted with the chart: its best record ``medium`` at the step edge's g, its uncertainty
    (intervals of the total statistic, ``method`` "chart"), its status, the patches used and the
    chart's and step edge's parts of the statistic at the refined estimate."""

    material: str
    channel: str
    medium: Medium
    uncertainty: Uncertainty
    status: tuple[str, ...]
    patches: tuple[str, ...]
    chi2_chart: float
    chi2_edge: float

    def channel_fit(self, step_edge: ChannelFit) -> ChannelFit:
        """The step edge's fit of the channel with this one's value, intervals and status."""
        return dataclasses.replace(step_edge, medium=self.medium, uncertainty=self.uncertainty, status=self.status)


def predict_patches(
    table: ChartTable, patches: Sequence[ChartPatch], media: Mapping[str, Sequence[Medium]] | Mapping[str, Medium]
) -> tuple[np.ndarray, np.ndarray]:
    """The predicted reflectance factor of every patch (patches, n) for ``n`` candidate media per material
    (a material's medium, or a sequence of ``n`` of them, broadcast), by the mixture rule, and the table's
    Monte Carlo error there."""
    names = sorted({m for p in patches for m in p.fractions})
    cand = {m: ([media[m]] if isinstance(media[m], Medium) else list(media[m])) for m in names}
    n = max(len(v) for v in cand.values())
    mu_s = {m: np.broadcast_to([c.mu_s_per_mm for c in cand[m]], (n,)) for m in names}
    mu_a = {m: np.broadcast_to([c.mu_a_per_mm for c in cand[m]], (n,)) for m in names}
    gs = {m: np.broadcast_to([c.g for c in cand[m]], (n,)) for m in names}
    alpha, g = [], []
    for p in patches:
        s = sum(f * mu_s[m] for m, f in p.fractions.items())
        a = sum(f * mu_a[m] for m, f in p.fractions.items())
        sg = sum(f * mu_s[m] * gs[m] for m, f in p.fractions.items())
        alpha.append(np.where(s + a > 0, s / np.maximum(s + a, 1e-300), 0.0))
        g.append(np.where(s > 0, sg / np.maximum(s, 1e-300), 0.0))
    alpha_a, g_a = np.array(alpha), np.array(g)
    return table.reflectance(alpha_a, g_a), table.reflectance_stderr(alpha_a, g_a)


def chart_chi2(
    table: ChartTable,
    patches: Sequence[ChartPatch],
    band: str,
    media: Mapping[str, Sequence[Medium]] | Mapping[str, Medium],
    known_jacobian: np.ndarray | None = None,
    scale: float = 1.0,
) -> np.ndarray:
    """The chart's statistic in ``band`` for ``n`` candidate media (n,): ``r^T V^-1 r`` of the patches'
    residuals, with ``V = scale * (D + J J^T)``: ``D`` their measured variance plus the table's Monte Carlo
    variance, ``J`` (patches, k) the change of every prediction under each known material's parameter moved
    by its standard deviation (:func:`known_jacobian`; common to all patches, so it is a covariance, not
    a per-patch variance) and ``scale`` the chart's Birge ratio. Evaluated by Woodbury's identity."""
    pred, se = predict_patches(table, patches, media)
    m = np.array([[p.reflectance[band]] for p in patches])
    d = np.array([[p.sd[band] ** 2] for p in patches]) + se**2  # (patches, n)
    r = pred - m
    chi = (r * r / d).sum(axis=0)
    if known_jacobian is not None and known_jacobian.size:
        jac = np.asarray(known_jacobian, float)  # (patches, k)
        y = jac.T @ (r / d)  # (k, n)
        gram = np.einsum("pk,pn,pl->nkl", jac, 1.0 / d, jac) + np.eye(jac.shape[1])[None]
        sol = np.linalg.solve(gram, y.T[..., None])[..., 0]  # (n, k)
        chi = chi - (y.T * sol).sum(axis=1)
    return chi / scale


def known_jacobian(
    table: ChartTable,
    patches: Sequence[ChartPatch],
    known: Mapping[str, Medium],
    known_sd: Mapping[str, tuple[float, float]],
    fixed: Mapping[str, Medium],
) -> np.ndarray:
    """The change (patches, k) of every patch's prediction under each known material's parameters moved by
    their standard deviation in log mu and in logit alpha (``known_sd``, from the step edge's intervals),
    one at a time (the unresolved materials at ``fixed``): the linearised effect of the known media's own
    uncertainty, which the chart's statistic marginalises (:func:`chart_chi2`)."""
    base_media = {**fixed, **known}
    base, _ = predict_patches(table, patches, base_media)
    cols = []
    for name, (sd_lmu, sd_lal) in known_sd.items():
        if name not in known:
            continue
        k = known[name]
        lmu, lal = np.log(k.mu_per_mm), np.log(max(k.alpha, 1e-12) / max(1.0 - k.alpha, 1e-12))
        for d in ((sd_lmu, 0.0), (0.0, sd_lal)):
            moved = dict(base_media)
            moved[name] = _medium(k.g, lmu + d[0], lal + d[1])
            pred, _ = predict_patches(table, patches, moved)
            cols.append((pred - base)[:, 0])
    return np.column_stack(cols) if cols else np.zeros((len(patches), 0))


def interval_sd(lo: float, hi: float, confidence: float, *, logit: bool) -> float:
    """The standard deviation, in log (or logit) units, of a quantity whose interval at ``confidence`` is
    [lo, hi] (two-sided normal)."""
    from scipy import stats

    f = (lambda v: np.log(max(v, 1e-12) / max(1.0 - v, 1e-12))) if logit else (lambda v: np.log(max(v, 1e-300)))
    return float(abs(f(hi) - f(lo)) / (2.0 * stats.norm.ppf(0.5 + confidence / 2.0)))


def _medium(g: float, log_mu: float, logit_alpha: float) -> Medium:
    v = quantity_values(np.array([g, log_mu, logit_alpha]))
    return Medium(mu_per_mm=float(v["mu_per_mm"]), alpha=float(v["alpha"]), g=float(v["g"]))


@dataclass(frozen=True, eq=False)
class _Band:
    """One band's search: the records at the step edge's g, as media, and the patches that use them."""

    prepared: PreparedDictionary
    table: ChartTable
    used: Sequence[ChartPatch]
    band: str
    g: float
    records: np.ndarray
    candidates: list[Medium]
    jacobian: np.ndarray | None = None
    scale: float = 1.0

    def total(self, data: ChannelData, material: str, others: Mapping[str, Medium], theta: np.ndarray) -> np.ndarray:
        """The total statistic of ``material``'s channel at points ``theta`` (n, 2) in (log mu, logit alpha)."""
        th = np.atleast_2d(theta)
        edge = chi2_at(self.prepared, data, np.column_stack([np.full(th.shape[0], self.g), th]))
        media: dict[str, Sequence[Medium] | Medium] = dict(others)
        media[material] = [_medium(self.g, a, b) for a, b in th]
        return edge + chart_chi2(self.table, self.used, self.band, media, self.jacobian, self.scale)

    def records_total(self, edge: np.ndarray, material: str, others: Mapping[str, Medium]) -> np.ndarray:
        media: dict[str, Sequence[Medium] | Medium] = dict(others)
        media[material] = self.candidates
        return edge + chart_chi2(self.table, self.used, self.band, media, self.jacobian, self.scale)


def _search(b: _Band, known: Mapping[str, Medium], unresolved: Sequence[ChartChannel], rounds: int) -> dict[str, int]:
    """Brute force over the records: from the step edge's own best records, each unresolved channel in
    turn over every record, the others held, until the choice holds."""
    edge = {c.material: grid_chi2(b.prepared, c.data, b.records) for c in unresolved}
    choice = {c.material: int(np.argmin(edge[c.material])) for c in unresolved}
    for _ in range(rounds):
        before = dict(choice)
        for c in unresolved:
            others = dict(known)
            others.update({m: b.candidates[i] for m, i in choice.items() if m != c.material})
            choice[c.material] = int(np.argmin(b.records_total(edge[c.material], c.material, others)))
        if choice == before:
            break
    return choice


def _region(
    b: _Band, c: ChartChannel, others: Mapping[str, Medium], x: np.ndarray, level: float
) -> tuple[dict[str, Interval], bool]:
    """The intervals of every quantity over the (mu, alpha) whose total statistic is within ``level``: a
    lattice of a tenth of a grid step over the consistent records' box (and a step around it); whether
    the region reaches the grid's edge."""
    _, lmu, lal = theta_axes(b.prepared)
    step = np.array([np.median(np.diff(lmu)), np.median(np.diff(lal))])
    lo, hi = np.array([lmu.min(), lal.min()]), np.array([lmu.max(), lal.max()])
    ok = b.records_total(grid_chi2(b.prepared, c.data, b.records), c.material, others) <= level
    pts = np.array([[np.log(m.mu_per_mm), np.log(m.alpha / (1.0 - m.alpha))] for m in b.candidates])[ok]
    pts = np.vstack([pts, x])
    box_lo = np.maximum(pts.min(axis=0) - step, lo)
    box_hi = np.minimum(pts.max(axis=0) + step, hi)
    n = np.maximum(3, np.ceil((box_hi - box_lo) / step * _SUBSTEPS).astype(int) + 1)
    la, lb = np.meshgrid(
        np.linspace(box_lo[0], box_hi[0], n[0]), np.linspace(box_lo[1], box_hi[1], n[1]), indexing="ij"
    )
    lattice = np.column_stack([la.ravel(), lb.ravel()])
    inside = lattice[b.total(c.data, c.material, others, lattice) <= level]
    region = np.vstack([inside, x])
    values = quantity_values(np.column_stack([np.full(region.shape[0], b.g), region]))
    intervals = {q: Interval(lo=float(values[q].min()), hi=float(values[q].max())) for q in QUANTITIES}
    at_edge = bool(np.any(region <= lo + 1e-9) or np.any(region >= hi - 1e-9))
    return intervals, at_edge


def _fit_channel(b: _Band, c: ChartChannel, others: Mapping[str, Medium], best: int, confidence: float) -> ChartFit:
    """One unresolved channel from its best record: refined (Nelder-Mead), its intervals and status."""
    from scipy.optimize import minimize

    m0 = b.candidates[best]
    x0 = np.array([np.log(m0.mu_per_mm), np.log(m0.alpha / (1.0 - m0.alpha))])
    _, lmu, lal = theta_axes(b.prepared)
    lo, hi = np.array([lmu.min(), lal.min()]), np.array([lmu.max(), lal.max()])
    opt = minimize(
        lambda x: float(b.total(c.data, c.material, others, np.clip(x, lo, hi))[0]),
        x0,
        method="Nelder-Mead",
        options={"xatol": 1e-4, "fatol": 1e-4},
    )
    x = np.clip(opt.x, lo, hi)
    chi_min = float(b.total(c.data, c.material, others, x)[0])
    start = float(b.total(c.data, c.material, others, x0)[0])
    if start < chi_min:
        x, chi_min = x0, start
    dof = int(c.data.a.size + len(b.used) - 2)
    spread = dictionary_spread(b.prepared, c.data, int(b.records[best]))
    threshold, birge = chi2_threshold(confidence, chi_min, dof, spread)
    intervals, at_edge = _region(b, c, others, x, chi_min + threshold)
    refined = _medium(b.g, float(x[0]), float(x[1]))
    uncertainty = Uncertainty(
        confidence=confidence,
        intervals=intervals,
        refined=refined,
        chi2_min=chi_min,
        dof=dof,
        birge=birge,
        g_lo=b.g,
        g_hi=b.g,
        at_grid_edge=at_edge,
        refined_on_subgrid=True,
        method="chart",
        intervals_at_g=intervals,
    )
    edge_min = float(chi2_at(b.prepared, c.data, np.array([[b.g, x[0], x[1]]]))[0])
    return ChartFit(
        material=c.material,
        channel=b.band,
        medium=m0,
        uncertainty=uncertainty,
        status=(FROM_CHART,) + (("interval_at_grid_edge",) if at_edge else ()),
        patches=tuple(p.patch_id for p in b.used),
        chi2_chart=chi_min - edge_min,
        chi2_edge=edge_min,
    )


def fit_band_from_chart(
    prepared: PreparedDictionary,
    table: ChartTable,
    patches: Sequence[ChartPatch],
    band: str,
    known: Mapping[str, Medium],
    unresolved: Sequence[ChartChannel],
    *,
    g: float,
    confidence: float,
    known_sd: Mapping[str, tuple[float, float]] | None = None,
    rounds: int = 4,
) -> list[ChartFit]:
    """The unresolved channels of ``band`` fitted with the chart (module docstring): the materials of
    ``known`` keep their media (the step edge's refined ones), the ``unresolved`` are searched at the step
    edge's ``g``. ``known_sd`` (material -> sd of log mu and of logit alpha) is the known media's own
    uncertainty, marginalised in the chart's statistic (:func:`known_jacobian`); where the chart's part of
    the statistic at the best records exceeds its number of patches, the patches' variances are widened by
    that ratio (the chart's Birge ratio) and the search repeated. Returns their fits (:class:`ChartFit`),
    status ``from_chart``, with the intervals of the total statistic.

    Raises
    ------
    ValueError
        A patch whose recipe names a material neither known nor unresolved, or no patch with a material
        of the unresolved channels.
    """
    names = {c.material for c in unresolved}
    used = [p for p in patches if names & set(p.fractions)]
    if not used:
        raise ValueError(f"band {band}: no chart patch contains {sorted(names)}: the chart cannot resolve them")
    for p in used:
        missing = set(p.fractions) - names - set(known)
        if missing:
            raise ValueError(f"chart patch {p.patch_id}: {sorted(missing)} have no medium in band {band}")
    gi = int(np.argmin(np.abs(prepared.g - g)))
    g0 = float(prepared.g[gi])
    n_mu, n_al = prepared.mu_per_mm.size, prepared.alpha.size
    mu_r, al_r = np.repeat(prepared.mu_per_mm, n_al), np.tile(prepared.alpha, n_mu)
    b = _Band(
        prepared=prepared,
        table=table,
        used=used,
        band=band,
        g=g0,
        records=gi * n_mu * n_al + np.arange(n_mu * n_al),
        candidates=[Medium(mu_per_mm=float(m), alpha=float(a), g=g0) for m, a in zip(mu_r, al_r, strict=True)],
    )
    choice = _search(b, known, unresolved, rounds)
    if known_sd:
        fixed = {m: b.candidates[i] for m, i in choice.items()}
        b = dataclasses.replace(b, jacobian=known_jacobian(table, used, known, known_sd, fixed))
        choice = _search(b, known, unresolved, rounds)
    media: dict[str, Sequence[Medium] | Medium] = {**known, **{m: b.candidates[i] for m, i in choice.items()}}
    ratio = float(chart_chi2(table, used, band, media, b.jacobian)[0]) / len(used)
    if ratio > 1.0:
        b = dataclasses.replace(b, scale=ratio)
        choice = _search(b, known, unresolved, rounds)
    current = {m: b.candidates[i] for m, i in choice.items()}
    fits = []
    for c in unresolved:
        others = dict(known)
        others.update({m: v for m, v in current.items() if m != c.material})
        fit = _fit_channel(b, c, others, choice[c.material], confidence)
        current[c.material] = fit.uncertainty.refined
        fits.append(fit)
    return fits


def _record_index(prepared: PreparedDictionary, medium: Medium) -> int:
    """The flattened (g, mu, alpha) index of the record nearest ``medium``."""
    gi = int(np.argmin(np.abs(prepared.g - medium.g)))
    mi = int(np.argmin(np.abs(np.log(prepared.mu_per_mm / medium.mu_per_mm))))
    ai = int(np.argmin(np.abs(prepared.alpha - medium.alpha)))
    return (gi * prepared.mu_per_mm.size + mi) * prepared.alpha.size + ai


def fit_measurement_from_chart(
    prepared: PreparedDictionary,
    measurements: Sequence[Profiles],
    fits: Sequence[ChannelFit],
    table: ChartTable,
    patches: Sequence[ChartPatch],
    *,
    gamma: float,
    settings: FitSettings,
) -> list[ChartFit]:
    """Every ``flat_mu`` channel of ``fits`` (the step edge's constrained fits of every material) whose
    material is in the chart, fitted with the chart band by band (:func:`fit_band_from_chart`), the other
    materials of the band at their refined step-edge media, at the g of the flat channel's fit. The step
    edge's statistic is built as the intervals' (:func:`stepedge.fit.chi2.channel_data` at the global
    ``gamma``, the noise of :func:`stepedge.fit.measurement.measurement_sigma`)."""
    in_chart = {m for p in patches for m in p.fractions}
    by_material = {m.material: m for m in measurements}
    out: list[ChartFit] = []
    bands = list(dict.fromkeys(f.channel for f in fits))
    for band in bands:
        here = [f for f in fits if f.channel == band]
        flat = [f for f in here if "flat_mu" in f.status and f.material in in_chart]
        if not flat:
            continue
        known = {f.material: f.uncertainty.refined for f in here if f not in flat}
        conf = settings.interval.confidence
        known_sd = {
            f.material: (
                interval_sd(
                    f.uncertainty.intervals["mu_per_mm"].lo,
                    f.uncertainty.intervals["mu_per_mm"].hi,
                    conf,
                    logit=False,
                ),
                interval_sd(f.uncertainty.intervals["alpha"].lo, f.uncertainty.intervals["alpha"].hi, conf, logit=True),
            )
            for f in here
            if f not in flat and f.uncertainty.intervals
        }
        c = list(prepared.channel).index(band)
        unresolved = []
        for f in flat:
            meas = by_material[f.material]
            t_idx = validate_measurement(prepared, meas)
            sigma = measurement_sigma(meas, prepared, settings.interval.min_sigma)
            data = channel_data(
                prepared, c, t_idx, meas.values[:, c], sigma[:, c], gamma, _record_index(prepared, f.medium)
            )
            unresolved.append(ChartChannel(material=f.material, data=data))
        names = set(known) | {f.material for f in flat}
        usable = [p for p in patches if set(p.fractions) <= names]
        out += fit_band_from_chart(
            prepared,
            table,
            usable,
            band,
            known,
            unresolved,
            g=flat[0].medium.g,
            confidence=settings.interval.confidence,
            known_sd=known_sd,
        )
    return out
