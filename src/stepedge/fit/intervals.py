"""How far a fit can be trusted: a calibrated statistic beside Eq. 2, sub-grid estimates and intervals.

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021, fit by Eq. 1 with the distance of Eq. 2; its
Sect. 6.1 names "interpolating several closest fits" as the way past the grid. Eq. 2 is the fit
criterion, but its value has no scale: it weighs a profile norm and a gradient norm and knows nothing
of the noise. The intervals use a likelihood instead.

The statistic, chi-square beside Eq. 2 on the records and on a continuous model between them, is
:mod:`stepedge.fit.chi2`.

The profile over g. At every g of a lattice (the grid g and the points between them) the statistic
is minimised over (log mu, logit alpha) by damped Newton steps (:func:`fit_slices`), from the best
records that are local minima at the grid g and, between them, from the neighbours' minima carried
along their families of similar media; each minimum (a slice) keeps its quadratic model.

The interval. Profile likelihood: for a quantity ``q`` (mu, alpha, g, mu_a = mu (1 - alpha),
mu_s = mu alpha, mu_s' = mu alpha (1 - g)) the interval is the range of ``q`` over the points with
``chi2 - chi2_min <= T``: over the slices' consistent ellipses, evaluated exactly on their boundary
(:func:`slice_extent`), joined with the consistent grid records' cells (half a grid step on either
side, in g along the family of similar media, :func:`grid_cell_points`). The join is needed: the
continuous model mixes neighbouring records, whose Monte Carlo errors are independent, and a mixture
can fit better than the truth by averaging those errors out, while the records themselves cannot.
``T = k^2 * chi2_1^-1(confidence) + z(confidence) * s``: ``k^2 = max(1, chi2_min / dof)`` (a Birge
ratio) widens it when the best fit is worse than the noise model explains (a systematic error of the
setup, a calibration error or an outlier the noise model lacks; a ratio far above 1 is reported as
``poor_fit``), and ``s`` (:func:`stepedge.fit.chi2.dictionary_spread`) is how much two records' statistics differ from
their own Monte Carlo errors alone: where the dictionary is about as noisy as the measurement, a record
near the truth is otherwise excluded by its own noise (measured: 109 of 120 synthetic intervals held
the truth without it, 117 with it; on ``tests/test_coverage.py``'s truth through drawn setups, which it
was not tuned on, g's intervals held it in 180 of 216 channels without it, 216 with it). Why
chi-square: its distribution under the noise model is known, so the threshold has a confidence;
``tests/test_intervals.py`` checks the coverage on off-grid truth,
``tests/test_validation.py`` on profiles rendered by stock volpath at off-grid g, and
``tests/test_coverage.py`` on 216 channels through setups drawn from the budget's sds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stepedge.fit.chi2 import (
    QUANTITIES,
    ChannelData,
    chi2_at,
    quantity_values,
    similar_theta,
    theta_axes,
    theta_bounds,
)
from stepedge.fit.search import PreparedDictionary

__all__ = [
    "GRange",
    "Interval",
    "Laplace",
    "chi2_threshold",
    "fit_slices",
    "distinct_minima",
    "slice_extent",
    "extent_intervals",
    "grid_local_minima",
    "record_theta",
    "grid_cell_points",
    "grid_steps",
]
#: Monotonicity of each quantity in (g, log mu, logit alpha): the corner of a sub-grid box that gives
#: its smallest value is ``theta - sign * h / 2``.
_SIGNS = {
    "mu_per_mm": (0, 1, 0),
    "alpha": (0, 0, 1),
    "g": (1, 0, 0),
    "mu_a_per_mm": (0, 1, -1),
    "mu_s_per_mm": (0, 1, 1),
    "mu_s_reduced_per_mm": (-1, 1, 1),
}


@dataclass(frozen=True)
class GRange:
    """The anisotropies a region may use: the dictionary g between ``lo`` and ``hi`` (inclusive),
    or the single value ``lo == hi``."""

    lo: float
    hi: float


@dataclass(frozen=True)
class Interval:
    lo: float
    hi: float


def chi2_threshold(confidence: float, chi2_min: float, dof: int, spread: float = 0.0) -> tuple[float, float]:
    """(threshold, Birge ratio k^2): ``k^2 * chi2_1^-1(confidence) + z(confidence) * spread``, with
    ``k^2 = max(1, chi2_min / dof)`` and ``spread`` the standard deviation that the dictionary's own
    Monte Carlo error gives a difference of the statistic between two records
    (:func:`stepedge.fit.chi2.dictionary_spread`)."""
    from scipy import stats  # imported where used: see stepedge.capture.line_spread

    k2 = max(1.0, chi2_min / max(dof, 1))
    return float(k2 * stats.chi2.ppf(confidence, 1) + stats.norm.ppf(confidence) * spread), float(k2)


# ------------------------------------------------------------------------------ profile over g


@dataclass(frozen=True, eq=False)
class Laplace:
    """A continuous minimum of one channel's statistic at a fixed g and the quadratic model around it:
    ``chi2(theta) ~ chi2_min + (theta - theta_hat)^T (H / 2) (theta - theta_hat)`` over the free axes
    ``free`` (indices into (g, log mu, logit alpha); g is never free); ``step`` the grid step on each
    axis; ``at_bound`` whether the minimum lies on the grid's edge."""

    theta_hat: np.ndarray
    chi2_min: float
    hessian: np.ndarray
    free: tuple[int, ...]
    step: np.ndarray
    at_bound: bool = False

    @property
    def g(self) -> float:
        return float(self.theta_hat[0])

    @property
    def valid(self) -> bool:
        """Positive definite: the quadratic model has a bounded region."""
        if not self.free:
            return True
        return bool(np.all(np.linalg.eigvalsh(self.hessian) > 0))

    def half_widths(self, threshold: float) -> np.ndarray:
        """Half-width of the consistent ellipse on each free axis."""
        cov = np.linalg.inv(self.hessian / 2.0)
        return np.sqrt(threshold * np.diag(cov))


def _offsets(n: int) -> np.ndarray:
    """Central-difference stencil offsets: zero, +-e_i, and +-e_i +-e_j (i < j)."""
    pts = [np.zeros(n)]
    for i in range(n):
        for sgn in (1, -1):
            e = np.zeros(n)
            e[i] = sgn
            pts.append(e)
    for i in range(n):
        for j in range(i):
            for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                e = np.zeros(n)
                e[i], e[j] = si, sj
                pts.append(e)
    return np.array(pts)


def _derivatives(f: np.ndarray, n: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Gradients (N, n) and Hessians (N, n, n) from values (N, m) on :func:`_offsets` scaled by h."""
    f0 = f[:, 0]
    grad = np.empty((f.shape[0], n))
    hess = np.empty((f.shape[0], n, n))
    for i in range(n):
        fp, fm = f[:, 1 + 2 * i], f[:, 2 + 2 * i]
        grad[:, i] = (fp - fm) / (2 * h)
        hess[:, i, i] = (fp - 2 * f0 + fm) / (h * h)
    k = 1 + 2 * n
    for i in range(n):
        for j in range(i):
            fpp, fpm, fmp, fmm = (f[:, k + q] for q in range(4))
            k += 4
            hess[:, i, j] = hess[:, j, i] = (fpp - fpm - fmp + fmm) / (4 * h * h)
    return grad, hess


def grid_steps(prepared: PreparedDictionary) -> np.ndarray:
    """The smallest grid step on each axis of theta (1 on a single-valued axis)."""
    return np.array([float(np.diff(ax).min()) if ax.size > 1 else 1.0 for ax in theta_axes(prepared)])


def fit_slices(
    prepared: PreparedDictionary, data: ChannelData, starts: np.ndarray, iterations: int = 40
) -> list[Laplace]:
    """Minimise the continuous statistic over (log mu, logit alpha) at each start's own g, all starts
    (n, 3) together: damped Newton steps on central differences (a trust region of at most one grid
    step), the Hessian taken at the minimum."""
    starts = np.atleast_2d(np.asarray(starts, dtype=np.float64))
    bounds = np.array(theta_bounds(prepared))
    steps = grid_steps(prepared)
    free = [k for k in (1, 2) if bounds[k, 1] > bounds[k, 0]]
    n = len(free)
    scale = steps[free]
    lo, hi = bounds[free, 0] / scale, bounds[free, 1] / scale
    h = 1.0 / 64.0
    offs = _offsets(n) * h

    def values(rows: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """Statistic on the stencils around xs (r, n) of the given rows: (r, m)."""
        pts = np.clip(xs[:, None, :] + offs[None], lo, hi)  # (r, m, n)
        th = np.repeat(starts[rows][:, None, :], offs.shape[0], axis=1)
        th[..., free] = pts * scale
        return chi2_at(prepared, data, th.reshape(-1, 3)).reshape(rows.size, offs.shape[0])

    x = np.clip(starts[:, free] / scale, lo, hi)
    if n == 0:
        f = chi2_at(prepared, data, starts)
        return [
            Laplace(theta_hat=starts[i].copy(), chi2_min=float(f[i]), hessian=np.zeros((0, 0)), free=(), step=steps)
            for i in range(starts.shape[0])
        ]
    all_rows = np.arange(starts.shape[0])
    fs = values(all_rows, x)
    radius = np.full(starts.shape[0], 0.5)
    active = np.ones(starts.shape[0], dtype=bool)
    for _ in range(iterations):
        rows = np.flatnonzero(active)
        if not rows.size:
            break
        grad, hess = _derivatives(fs[rows], n, h)
        step = np.empty((rows.size, n))
        pd = np.all(np.linalg.eigvalsh(hess) > 0, axis=1)
        if pd.any():
            step[pd] = -np.linalg.solve(hess[pd], grad[pd][..., None])[..., 0]
        if (~pd).any():
            diag = np.abs(np.diagonal(hess[~pd], axis1=1, axis2=2))
            step[~pd] = -grad[~pd] / np.maximum(diag, 1e-12 + np.abs(grad[~pd]).max(axis=1, keepdims=True))
        norm = np.linalg.norm(step, axis=1)
        step *= np.minimum(1.0, radius[rows] / np.maximum(norm, 1e-300))[:, None]
        x_new = np.clip(x[rows] + step, lo, hi)
        moved = np.linalg.norm(x_new - x[rows], axis=1) >= 1e-2  # a hundredth of a grid step
        active[rows[~moved]] = False
        rows, x_new = rows[moved], x_new[moved]
        if not rows.size:
            break
        fs_new = values(rows, x_new)
        better = fs_new[:, 0] < fs[rows, 0]
        acc = rows[better]
        x[acc], fs[acc] = x_new[better], fs_new[better]
        radius[acc] = np.minimum(2 * radius[acc], 1.0)
        rej = rows[~better]
        radius[rej] /= 4
        active[rej[radius[rej] < 1e-4]] = False
    _, hess = _derivatives(fs, n, h)
    hess = hess / np.outer(scale, scale)[None]
    out = []
    for i in range(starts.shape[0]):
        th = starts[i].copy()
        th[free] = x[i] * scale
        edge = bool(np.any(x[i] <= lo + 1e-9) or np.any(x[i] >= hi - 1e-9))
        out.append(
            Laplace(
                theta_hat=th, chi2_min=float(fs[i, 0]), hessian=hess[i], free=tuple(free), step=steps, at_bound=edge
            )
        )
    return out


def distinct_minima(slices: Sequence[Laplace]) -> list[Laplace]:
    """The slices less those within half a grid step of a better one at the same g."""
    kept: list[Laplace] = []
    for lap in sorted(slices, key=lambda s: s.chi2_min):
        if any(k.g == lap.g and np.all(np.abs(k.theta_hat - lap.theta_hat) <= 0.5 * lap.step) for k in kept):
            continue
        kept.append(lap)
    return kept


#: Points on the boundary of a slice's consistent ellipse at which the quantities are evaluated.
_ELLIPSE_POINTS = 96


def slice_extent(lap: Laplace, radius: float, bounds: Sequence[tuple[float, float]]) -> tuple[np.ndarray, bool]:
    """Points (k, 3) of one slice's consistent region ``{delta^T (H/2) delta <= radius}``: its minimum
    and the boundary of the ellipse, clipped to the grid; with whether the region reaches the grid's
    edge. Every reported quantity is monotone along the axes, so its extremes over the region are on
    that boundary; they are evaluated exactly there, not on a linearisation. A direction the model does
    not bound (a Hessian that is not positive definite there) runs to the grid's edge."""
    lo_b = np.array([b[0] for b in bounds])
    hi_b = np.array([b[1] for b in bounds])
    free = list(lap.free)
    if not free or radius <= 0:
        return lap.theta_hat[None].copy(), lap.at_bound
    evals, evecs = np.linalg.eigh(lap.hessian / 2.0)
    span = hi_b[free] - lo_b[free]
    reach = np.where(evals > 0, np.sqrt(radius / np.where(evals > 0, evals, 1.0)), np.inf)
    reach = np.minimum(reach, 2.0 * np.linalg.norm(span))  # beyond the grid: clipped anyway
    if len(free) == 1:
        u = np.array([[1.0], [-1.0]])
    else:
        ang = np.linspace(0.0, 2 * np.pi, _ELLIPSE_POINTS, endpoint=False)
        u = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    delta = (u * reach[None]) @ evecs.T
    pts = np.repeat(lap.theta_hat[None], delta.shape[0] + 1, axis=0)
    pts[1:, free] += delta
    edge = bool(
        lap.at_bound or np.any(pts[:, free] <= lo_b[free] + 1e-12) or np.any(pts[:, free] >= hi_b[free] - 1e-12)
    )
    return np.clip(pts, lo_b, hi_b), edge


def extent_intervals(points: np.ndarray) -> dict[str, Interval]:
    """The range of every quantity over points (k, 3)."""
    vals = quantity_values(np.asarray(points, dtype=np.float64))
    return {q: Interval(lo=float(vals[q].min()), hi=float(vals[q].max())) for q in QUANTITIES}


__all__ += [
    "Laplace",
    "chi2_at",
    "similar_theta",
    "grid_steps",
    "fit_slices",
    "distinct_minima",
    "slice_extent",
    "extent_intervals",
]


def grid_local_minima(prepared: PreparedDictionary, chi: np.ndarray, records: np.ndarray, limit: int) -> np.ndarray:
    """The best ``limit`` of the records (among ``records``, with statistic ``chi``) that are no worse than
    any grid neighbour on the three axes: the starting points of separate basins."""
    shape = prepared.grid_shape
    full = np.full(int(np.prod(shape)), np.inf)
    full[records] = chi
    grid = full.reshape(shape)
    is_min = np.isfinite(grid)
    for axis in range(3):
        if shape[axis] < 2:
            continue
        for shift in (1, -1):
            nb = np.roll(grid, shift, axis=axis)
            edge = [slice(None)] * 3
            edge[axis] = 0 if shift == 1 else -1
            nb[tuple(edge)] = np.inf
            is_min &= grid <= nb
    flat = np.flatnonzero(is_min.ravel())
    return flat[np.argsort(full[flat], kind="stable")[:limit]]


def record_theta(prepared: PreparedDictionary, records: np.ndarray) -> np.ndarray:
    """(n, 3) theta of flat record indices."""
    ig, im, ia = np.unravel_index(np.asarray(records), prepared.grid_shape)
    g_ax, lmu, lal = theta_axes(prepared)
    return np.stack([g_ax[ig], lmu[im], lal[ia]], axis=1)


__all__ += ["grid_local_minima", "record_theta"]


def grid_cell_points(
    prepared: PreparedDictionary, records: np.ndarray, g_range: GRange, pad_steps: float = 0.5
) -> tuple[np.ndarray, bool]:
    """Points (k, 3) spanning the cells of ``records``: each record's box of ``pad_steps`` grid steps
    on either side in log mu and logit alpha, and in g along its family of similar media (Eqs. 5-7),
    g clipped to ``g_range``. The continuous model can fit between records by mixing their independent
    Monte Carlo errors, which the records themselves cannot; where the dictionary's noise is comparable
    to the measurement's, the consistent records' cells keep the intervals honest. Every quantity is
    monotone in (log mu, logit alpha) at a fixed g, so its extremes over a box are at the box's corners
    (for each g). Returns (points clipped to the grid, whether a record is on the edge of the mu or
    alpha axis or a similar medium left the grid)."""
    if not len(records):
        return np.zeros((0, 3)), False
    th = record_theta(prepared, records)
    axes = theta_axes(prepared)
    idx = np.unravel_index(np.asarray(records), prepared.grid_shape)
    lo = np.empty_like(th)
    hi = np.empty_like(th)
    for k, ax in enumerate(axes):
        if ax.size == 1:
            lo[:, k] = hi[:, k] = ax[0]
            continue
        i = idx[k]
        lo[:, k] = th[:, k] - pad_steps * (th[:, k] - ax[np.maximum(i - 1, 0)])
        hi[:, k] = th[:, k] + pad_steps * (ax[np.minimum(i + 1, ax.size - 1)] - th[:, k])
    g_lo = np.clip(lo[:, 0], g_range.lo, g_range.hi)
    g_hi = np.clip(hi[:, 0], g_range.lo, g_range.hi)
    corners = []
    for cm in (lo[:, 1], hi[:, 1]):
        for ca in (lo[:, 2], hi[:, 2]):
            box = np.stack([th[:, 0], cm, ca], axis=1)
            for gv in (g_lo, np.clip(th[:, 0], g_range.lo, g_range.hi), g_hi):
                corners.append(similar_theta(box, gv))
    _, im, ia = idx
    edge = bool(np.any((im == 0) | (im == prepared.grid_shape[1] - 1) | (ia == 0) | (ia == prepared.grid_shape[2] - 1)))
    pts = np.concatenate(corners)
    bounds = np.array(theta_bounds(prepared))
    clipped = np.clip(pts, bounds[:, 0], bounds[:, 1])
    return clipped, edge or bool(np.any(np.abs(clipped - pts) > 1e-9))


__all__ += ["grid_cell_points"]
