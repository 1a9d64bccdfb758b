"""A channel's statistic profiled over (mu, alpha) at each g of a lattice, its likelihood slices, and the
uncertainty drawn from them: the g consistent with the data and the channel's intervals.

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021. A slice is one continuous minimum of the
statistic (:mod:`stepedge.fit.chi2`) over (log mu, logit alpha) at one g
(:func:`stepedge.fit.intervals.fit_slices`); the slices of every g of the lattice (the grid g and the
points between them), seeded from the best records that are local minima and carried between g along
their families of similar media (Eqs. 5-7), are a channel's profile likelihood over g.
:mod:`stepedge.fit.measurement` explains how the intervals
of a material's channels use them under each ``fit.g.mode``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from stepedge.fit.chi2 import ChannelData, medium_at, similar_theta, theta_bounds
from stepedge.fit.intervals import (
    GRange,
    Interval,
    Laplace,
    chi2_threshold,
    distinct_minima,
    extent_intervals,
    fit_slices,
    grid_cell_points,
    grid_local_minima,
    grid_steps,
    record_theta,
    slice_extent,
)
from stepedge.fit.search import PreparedDictionary
from stepedge.medium import Medium

__all__ = [
    "Uncertainty",
    "LikelihoodSlices",
    "ChannelLikelihood",
    "G_LATTICE_STEPS",
    "BASIN_STARTS",
    "g_lattice",
    "likelihood_slices",
    "add_slices",
    "g_consistent",
    "channel_uncertainty",
]


@dataclass(frozen=True)
class Uncertainty:
    """How far one channel's fit can be trusted (:mod:`stepedge.fit.intervals`).

    ``intervals`` maps every quantity of :data:`stepedge.fit.chi2.QUANTITIES` to its interval at
    ``confidence``; ``refined`` is the sub-grid estimate; ``chi2_min`` and ``dof`` the statistic at it,
    ``birge`` the widening ``max(1, chi2_min / dof)``; ``g_lo``/``g_hi`` the anisotropies the
    intervals range over; ``at_grid_edge`` whether the consistent region touches the grid's edge;
    ``method`` what bounds the region: ``quadratic`` (compact: the continuous minima's quadratic models,
    with the consistent grid records' half cells) or ``grid`` (extended: the grid records dominate);
    ``refined_on_subgrid`` whether the refined estimate is a continuous minimum; ``intervals_at_g``
    the intervals at the refined estimate's g alone (what the data say of mu and alpha were g known:
    the flatness reasons are judged on them, while ``intervals`` include the uncertainty of g);
    ``shares`` each covariance term's share of the estimate's uncertainty (:attr:`dominant`).
    """

    confidence: float
    intervals: Mapping[str, Interval]
    refined: Medium
    chi2_min: float
    dof: int
    birge: float
    g_lo: float
    g_hi: float
    at_grid_edge: bool
    refined_on_subgrid: bool
    method: str = "quadratic"
    intervals_at_g: Mapping[str, Interval] = field(default_factory=dict)
    shares: Mapping[str, float] = field(default_factory=dict)

    def interval(self, quantity: str) -> Interval:
        return self.intervals[quantity]

    @property
    def dominant(self) -> str:
        """The term of the statistic's covariance with the largest share of the estimate's uncertainty
        (``noise``, ``dictionary``, ``thickness``, ``reflector_white``, ...; ``shares``,
        :func:`stepedge.fit.chi2.uncertainty_shares`), or ``""`` when not known."""
        known = {k: v for k, v in self.shares.items() if v == v}
        return max(known, key=known.get) if known else ""


@dataclass(eq=False)
class LikelihoodSlices:
    """A channel's statistic profiled over (mu, alpha): the distinct continuous minima (slices) at every
    g it has been fitted at (the lattice, and any g an interval needs besides)."""

    slices: list[Laplace]

    def at(self, g: float) -> list[Laplace]:
        return [s for s in self.slices if abs(s.g - g) <= 1e-9]

    def gs(self) -> np.ndarray:
        return np.unique(np.round([s.g for s in self.slices], 12))

    def min_at(self, g: float) -> float:
        return min(s.chi2_min for s in self.at(g))


#: Points per grid step in g on which each channel's statistic is profiled.
G_LATTICE_STEPS = 2


#: Continuous minimisations per g (from the best grid records that are local minima, carried to each g
#: along their families of similar media).
BASIN_STARTS = 3


def g_lattice(prepared: PreparedDictionary, substeps: int) -> np.ndarray:
    g = prepared.g
    if g.size == 1:
        return g.astype(np.float64)
    f = np.linspace(0.0, 1.0, substeps + 1)[:-1]
    return np.concatenate([g[i] + f * (g[i + 1] - g[i]) for i in range(g.size - 1)] + [g[-1:]])


def _dedupe_starts(prepared: PreparedDictionary, starts: np.ndarray) -> np.ndarray:
    """The starts less those at the same g within half a grid step of an earlier one."""
    steps = grid_steps(prepared)
    kept: list[np.ndarray] = []
    for s in starts:
        if any(abs(k[0] - s[0]) <= 1e-12 and np.all(np.abs(k[1:] - s[1:]) <= 0.5 * steps[1:]) for k in kept):
            continue
        kept.append(s)
    return np.array(kept)


def likelihood_slices(
    prepared: PreparedDictionary, data: ChannelData, grid: np.ndarray, lattice: np.ndarray
) -> LikelihoodSlices:
    """The channel's statistic profiled over (mu, alpha) at every g of ``lattice``: at each grid g,
    continuous minima from its best records that are local minima; between them, from the minima at
    the neighbouring grid g carried along their families of similar media (Eqs. 5-7)."""
    seeds = []
    for i in range(prepared.g.size):
        recs = prepared.g_records(i)
        seeds.append(record_theta(prepared, grid_local_minima(prepared, grid[recs], recs, BASIN_STARTS)))
    profile = LikelihoodSlices(
        distinct_minima(fit_slices(prepared, data, _dedupe_starts(prepared, np.concatenate(seeds))))
    )
    add_slices(prepared, data, profile, lattice, per_side=1)
    return profile


def add_slices(
    prepared: PreparedDictionary, data: ChannelData, profile: LikelihoodSlices, g_values, per_side: int = 2
) -> None:
    """Fit the profile at the g of ``g_values`` it lacks, from the best ``per_side`` minima at the
    nearest fitted g on either side, carried along their families of similar media."""
    have = profile.gs()
    new = [float(g) for g in g_values if not np.any(np.abs(have - g) <= 1e-9)]
    if not new:
        return
    starts = []
    for g in new:
        below, above = have[have < g], have[have > g]
        for near in ([below.max()] if below.size else []) + ([above.min()] if above.size else []):
            best = sorted(profile.at(float(near)), key=lambda s: s.chi2_min)[:per_side]
            starts += [similar_theta(s.theta_hat, g) for s in best]
    profile.slices += distinct_minima(fit_slices(prepared, data, _dedupe_starts(prepared, np.array(starts))))


def g_consistent(
    lattice: np.ndarray, profile: np.ndarray, n_dof: int, confidence: float, spread: float
) -> tuple[float, float, float]:
    """(lo, hi, best) of the g whose profiled statistic is within the threshold of its minimum; the
    ends where the profile crosses the threshold between lattice points (linearly), ``best`` at the
    vertex of the parabola through the lowest lattice point and its neighbours."""
    i_best = int(np.argmin(profile))
    level = float(profile[i_best]) + chi2_threshold(confidence, float(profile[i_best]), n_dof, spread)[0]
    ok = np.flatnonzero(profile <= level)

    def crossing(i_in: int, i_out: int) -> float:
        p_in, p_out = profile[i_in], profile[i_out]
        f = (level - p_in) / (p_out - p_in) if p_out > p_in else 0.0
        return float(lattice[i_in] + np.clip(f, 0.0, 1.0) * (lattice[i_out] - lattice[i_in]))

    lo = crossing(ok[0], ok[0] - 1) if ok[0] > 0 else float(lattice[0])
    hi = crossing(ok[-1], ok[-1] + 1) if ok[-1] < lattice.size - 1 else float(lattice[-1])
    best = float(lattice[i_best])
    if 0 < i_best < lattice.size - 1:
        x, y = lattice[i_best - 1 : i_best + 2], profile[i_best - 1 : i_best + 2]
        den = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2])
        a = (x[2] * (y[1] - y[0]) + x[1] * (y[0] - y[2]) + x[0] * (y[2] - y[1])) / den
        b = (x[2] ** 2 * (y[0] - y[1]) + x[1] ** 2 * (y[2] - y[0]) + x[0] ** 2 * (y[1] - y[2])) / den
        if a > 0:
            best = float(np.clip(-b / (2 * a), x[0], x[2]))
    return lo, hi, best


class ChannelLikelihood(Protocol):
    """What :func:`channel_uncertainty` reads of a channel: its data, the statistic at every record
    (``grid``), the dictionary's spread of it and its likelihood slices."""

    data: ChannelData
    grid: np.ndarray
    spread: float
    slices: LikelihoodSlices


def channel_uncertainty(
    prepared: PreparedDictionary,
    ch: ChannelLikelihood,
    g_range: GRange,
    n_dof: int,
    confidence: float,
    conditional: bool,
    extra_g: Sequence[float] = (),
) -> Uncertainty:
    """The intervals of one channel over the anisotropies of ``g_range``: the union of the consistent
    ellipses of its slices (:func:`stepedge.fit.intervals.slice_extent`) and of the consistent grid records'
    cells (:func:`stepedge.fit.intervals.grid_cell_points`).

    ``conditional`` (a g constrained by other channels, or by the user): at each g the points within
    the threshold of that g's own minimum, the union over the range; a single channel's statistic may
    rise across a range that the material's channels together leave open, and each of its g then has
    its own consistent (mu, alpha). Otherwise (g free): the points within the threshold of the
    minimum over the range (profile likelihood). The ends of the range and ``extra_g`` (within it) are
    fitted besides the lattice; the refined estimate is the best slice in the range."""
    profile, data = ch.slices, ch.data
    extra = [g_range.lo, g_range.hi] + [float(np.clip(g, g_range.lo, g_range.hi)) for g in extra_g if np.isfinite(g)]
    add_slices(prepared, data, profile, extra)
    gs = [float(g) for g in profile.gs() if g_range.lo - 1e-9 <= g <= g_range.hi + 1e-9]
    slices = [s for g in gs for s in profile.at(g)]
    chi_min = min(s.chi2_min for s in slices)
    thr, birge = chi2_threshold(confidence, chi_min, n_dof, ch.spread)
    bounds = theta_bounds(prepared)
    points, edge, compact = [], False, True
    best = min(slices, key=lambda s: s.chi2_min)
    at_best: list[np.ndarray] = []
    for g in gs:
        base = profile.min_at(g) if conditional else chi_min
        at_g = profile.at(g)
        any_valid = any(s.valid for s in at_g)
        for s in at_g:
            radius = base + thr - s.chi2_min
            if radius < 0:
                continue
            if not s.valid and any_valid:  # a saddle or an unfinished descent beside a proper minimum
                pts, e = s.theta_hat[None], s.at_bound
            else:
                pts, e = slice_extent(s, radius, bounds)
                compact = compact and s.valid and bool(np.all(s.half_widths(radius) < s.step[list(s.free)]))
            points.append(pts)
            edge = edge or e
            if abs(g - best.g) <= 1e-9 and s.chi2_min <= best.chi2_min + thr:
                at_best.append(
                    slice_extent(s, best.chi2_min + thr - s.chi2_min, bounds)[0]
                    if s.valid or not any_valid
                    else s.theta_hat[None]
                )
    # the grid records at the dictionary g within the range (the nearest g when the range lies between two)
    in_g = np.flatnonzero((prepared.g >= g_range.lo - 1e-9) & (prepared.g <= g_range.hi + 1e-9))
    if not in_g.size:
        in_g = np.array([int(np.argmin(np.abs(prepared.g - 0.5 * (g_range.lo + g_range.hi))))])
    per_g = [prepared.g_records(int(i)) for i in in_g]
    grid_min = min(float(ch.grid[r].min()) for r in per_g)
    grid_thr = chi2_threshold(confidence, grid_min, n_dof, ch.spread)[0]
    for recs in per_g:
        base = float(ch.grid[recs].min()) if conditional else grid_min
        pts, e = grid_cell_points(prepared, recs[ch.grid[recs] <= base + grid_thr], g_range)
        if pts.size:
            points.append(pts)
            edge = edge or e
    intervals = extent_intervals(np.concatenate(points))
    return Uncertainty(
        confidence=confidence,
        intervals=intervals,
        refined=medium_at(best.theta_hat),
        chi2_min=chi_min,
        dof=n_dof,
        birge=birge,
        g_lo=g_range.lo,
        g_hi=g_range.hi,
        at_grid_edge=edge,
        refined_on_subgrid=True,
        method="quadratic" if compact else "grid",
        intervals_at_g=extent_intervals(np.concatenate(at_best)),
    )
