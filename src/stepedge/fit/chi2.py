"""The statistic of the intervals (:mod:`stepedge.fit.intervals`): chi-square of one channel against
every record and, between records, against a continuous model of them.

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021, fit by Eq. 1 with the distance of Eq. 2, whose
value has no scale; this statistic weighs the residuals by the noise.

The statistic. For one channel of one material, with ``a_t`` the measured profile at thickness ``t``
(scaled by the global gamma), ``b_t(nu)`` the record and ``r_t = gamma a_t - b_t``:

    chi2(nu) = sum_t r_t^T C_t^-1 r_t,   C_t = diag(gamma^2 sigma_t^2 + rho_t) + B_t Sigma_t B_t^T

* ``sigma_t`` is the measured profile's per-pixel noise (never zero; :mod:`stepedge.fit.measurement`);
* the record's Monte Carlo error is low-rank (:mod:`stepedge.render.mc_error`): ``B_t = [1, s_t]`` with
  ``s_t = b_t - mean(b_t)``, ``Sigma_t`` the covariance of its coefficients measured at render time,
  and ``rho_t`` the per-pixel variance the stderr leaves over. Treating that error as independent per
  pixel (the stderr alone) would understate it many times over: it is a common offset and a contrast
  change, the same directions in which neighbouring records differ.

``chi2`` is evaluated exactly (Woodbury, three matrix-vector products per thickness) at every record,
and between records on a continuous model (:func:`_interpolation`): at each of the four grid g around
a point, the similar medium (Eqs. 5-7: the same mu_a and mu_s') interpolated cubically in (log mu,
logit alpha) among that g's records, and Lagrange weights in g across them. Profiles change slowly
along a family of similar media and fast across it: interpolating in g at fixed (mu, alpha) mixed
records of very different reduced scattering and put the continuous minima of media between two
grid g on the wrong side of the valley. The records' low-rank error is propagated (records of one
path set share it, path sets are independent), and the interpolation's own error enters as one more
direction of the covariance (the difference to the linear-in-g, bilinear interpolant, unit variance).
The data resolve neighbouring records by hundreds in chi-square (400 pixels), so the model must be
accurate at a fraction of a grid step.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy import sparse

from stepedge.fit.search import PreparedDictionary
from stepedge.medium import Medium
from stepedge.render.mc_error import residual_variance

__all__ = [
    "QUANTITIES",
    "ChannelData",
    "theta_axes",
    "channel_data",
    "grid_chi2",
    "grids_chi2",
    "profiles_chi2",
    "chi2_at",
    "dictionary_spread",
    "similar_theta",
    "quantity_values",
    "medium_at",
    "theta_bounds",
    "dof",
    "model_profiles",
]

#: The reported quantities, each an interval and a refined value.
QUANTITIES = ("mu_per_mm", "alpha", "g", "mu_a_per_mm", "mu_s_per_mm", "mu_s_reduced_per_mm")


_LOGIT_EPS = 1e-12


@dataclass(frozen=True, eq=False)
class ChannelData:
    """One channel of one measurement, prepared for the statistic.

    ``a`` (n_t, px) the measured profiles at the sample thicknesses ``t_idx`` (dictionary indices),
    ``weights`` (n_t, px) ``1 / (gamma^2 sigma^2 + rho)``, with ``rho`` the residual Monte Carlo variance
    of the reference record; ``dof`` the number of pixels less the free parameters. ``budget`` (n_t, k,
    px) the setup's uncertainty budget, one column per uncertain parameter (its record derivative at
    the reference record times its sd, over the stacked thicknesses), named by ``budget_names``;
    ``noise_var`` (n_t, px) the measurement's part of the diagonal, ``gamma^2 sigma^2``.
    """

    channel_index: int
    t_idx: np.ndarray
    a: np.ndarray
    weights: np.ndarray
    gamma: float
    cells: dict = field(default_factory=dict, repr=False)
    budget: np.ndarray | None = field(default=None, repr=False)
    budget_names: tuple[str, ...] = ()
    noise_var: np.ndarray | None = field(default=None, repr=False)

    @property
    def has_budget(self) -> bool:
        """Whether the setup's uncertainty budget adds columns to the statistic's covariance."""
        return self.budget is not None and self.budget.shape[1] > 0

    @property
    def weighted_budget(self) -> np.ndarray:
        """``W_t u_t`` for every budget column (n_t, k, px)."""
        if "wu" not in self.cells:
            self.cells["wu"] = self.budget * self.weights[:, None, :]
        return self.cells["wu"]

    @property
    def budget_gram(self) -> np.ndarray:
        """``U^T W U`` over the stacked thicknesses (k, k)."""
        if "uwu" not in self.cells:
            self.cells["uwu"] = np.einsum("tkp,tlp->kl", self.weighted_budget, self.budget)
        return self.cells["uwu"]


def dictionary_spread(prepared: PreparedDictionary, data: ChannelData, record: int) -> float:
    """The standard deviation of the statistic's difference between two records with independent
    Monte Carlo errors, at ``record``: ``chi2`` moves by ``-2 r^T C^-1 e`` under a record error ``e``
    (covariance ``B Sigma B^T``), whose variance is ``4 u^T Sigma u`` with ``u = B^T C^-1 r``; two
    records add theirs. Where the dictionary is as noisy as the measurement, records differ by several
    units of chi-square from their noise alone, and the threshold must allow for it (a record near the
    truth is otherwise excluded by its own noise, and the region is the noise's, not the data's)."""
    c, gam = data.channel_index, data.gamma
    parts = []
    for j, ti in enumerate(data.t_idx):
        w, a = data.weights[j], data.a[j]
        b = prepared.profiles[ti, c, record]
        v0, v01, v1 = (float(x) for x in prepared.error_cov[ti, c, record])
        basis = np.stack([np.ones_like(b), b - b.mean()])
        res = gam * a - b
        m = (basis * w) @ basis.T
        y = (basis * w) @ res
        sigma = np.array([[v0, v01], [v01, v1]])
        parts.append((np.eye(2) + m @ sigma, y, sigma, basis))
    v = None
    if data.has_budget:
        # the budget's coupling: C^-1 r = D^-1 (r - U v), v = (I + U^T D^-1 U)^-1 U^T D^-1 r
        k = data.budget.shape[1]
        q, p = np.zeros(k), np.eye(k) + data.budget_gram
        for j, (kmat, y, sigma, basis) in enumerate(parts):
            wu = data.weighted_budget[j]
            x = basis @ wu.T  # (2, k)
            res = gam * data.a[j] - prepared.profiles[data.t_idx[j], c, record]
            t = sigma @ np.linalg.inv(kmat)
            q += wu @ res - x.T @ t @ y
            p -= x.T @ t @ x
        v = np.linalg.solve(p, q)
    total = 0.0
    for j, (kmat, y, sigma, basis) in enumerate(parts):
        rhs = y if v is None else y - (basis @ data.weighted_budget[j].T) @ v
        u = np.linalg.solve(kmat, rhs)  # B^T C^-1 r
        total += 8.0 * float(u @ sigma @ u)
    return float(np.sqrt(total))


def channel_data(
    prepared: PreparedDictionary,
    channel_index: int,
    t_idx: np.ndarray,
    profiles: np.ndarray,
    sigma: np.ndarray,
    gamma: float,
    reference: int,
    thickness_sd_mm: Sequence[float] | None = None,
    extra_budget: tuple[tuple[str, ...], np.ndarray] | None = None,
) -> ChannelData:
    """The measured channel (profiles and sigma at the sample thicknesses, (n_t, px)) with the
    weights of the statistic, the residual Monte Carlo variance and the setup's uncertainty budget
    (:meth:`stepedge.fit.search.PreparedDictionary.budget_columns`, each sample thickness's sd from
    ``thickness_sd_mm``) taken at record ``reference``; ``extra_budget`` (names, columns (n_t, k, px))
    adds columns of the caller's (gamma's)."""
    c = channel_index
    a = np.asarray(profiles, dtype=np.float64)
    var = (gamma * np.asarray(sigma, dtype=np.float64)) ** 2
    noise_var = var
    names, cols = prepared.budget_columns(t_idx, c, reference, thickness_sd_mm)
    if extra_budget is not None and extra_budget[1].shape[1] > 0:
        names, cols = names + tuple(extra_budget[0]), np.concatenate([cols, extra_budget[1]], axis=1)
    if prepared.stderr is not None:
        b = prepared.profiles[t_idx, c, reference]
        var = var + residual_variance(b, prepared.stderr[t_idx, c, reference], prepared.error_cov[t_idx, c, reference])
    if not np.all(var > 0):
        raise ValueError("the noise of a measured profile is zero somewhere: the interval statistic needs it")
    return ChannelData(
        channel_index=c,
        t_idx=np.asarray(t_idx),
        a=a,
        weights=1.0 / var,
        gamma=float(gamma),
        budget=cols,
        budget_names=tuple(names),
        noise_var=noise_var,
    )


def _woodbury(rwr, y0, y1, m00, m01, m11, v0, v01, v1):
    """``r^T C^-1 r`` from the diagonal part ``r^T W r`` and the rank-2 part (module docstring):
    ``rwr - y^T Sigma (I + M Sigma)^-1 y`` with ``y = B^T W r``, ``M = B^T W B``."""
    k00 = 1.0 + m00 * v0 + m01 * v01
    k01 = m00 * v01 + m01 * v1
    k10 = m01 * v0 + m11 * v01
    k11 = 1.0 + m01 * v01 + m11 * v1
    det = k00 * k11 - k01 * k10
    z0 = (k11 * y0 - k01 * y1) / det
    z1 = (k00 * y1 - k10 * y0) / det
    return rwr - (y0 * (v0 * z0 + v01 * z1) + y1 * (v01 * z0 + v1 * z1))


def _records_chi2(
    data: ChannelData,
    j: int,
    profiles: np.ndarray,
    squared: np.ndarray,
    means: np.ndarray,
    error_cov: np.ndarray,
    budget: list | None = None,
) -> np.ndarray:
    """The statistic's part of thickness ``j`` for records ``profiles`` (n, px), with their squares,
    pixel means and low-rank error coefficients (n, 3): three matrix-vector products. With ``budget``
    (a list ``[q, P]``, accumulated in place) the thickness's share of ``q = U^T D^-1 r`` (n, k) and
    ``P = U^T D^-1 U - U^T W U`` (n, k, k), ``D`` the thickness's own covariance (one more product per
    column; with it the products with the records are one, ``[W a, W 1, W U]``)."""
    gam = data.gamma
    w, a = data.weights[j], data.a[j]
    aw = a * w
    if budget is None:
        sab, s1b = profiles @ aw, profiles @ w
    else:
        wu = data.weighted_budget[j]  # (k, px)
        proj = profiles @ np.concatenate([aw[None], w[None], wu]).T  # (n, 2 + k)
        sab, s1b, bwu = proj[:, 0], proj[:, 1], proj[:, 2:]  # b^T W a, b^T W 1, b^T W u
    sbb = squared @ w
    w1 = float(w.sum())
    rwr = gam * gam * float(a @ aw) - 2.0 * gam * sab + sbb
    y0 = gam * float(aw.sum()) - s1b
    y1 = (gam * sab - sbb) - means * y0
    m01 = s1b - means * w1
    m11 = sbb - 2.0 * means * s1b + means * means * w1
    v0, v01, v1 = error_cov[:, 0], error_cov[:, 1], error_cov[:, 2]
    if budget is not None:
        s1u = wu.sum(axis=1)  # (k,): row 0 of X = B^T W U, the same for every record
        x1 = bwu - means[:, None] * s1u  # (n, k): row 1 of X
        t00, t01, t11 = _sigma_kinv(w1, m01, m11, v0, v01, v1)  # Sigma (I + M Sigma)^-1, symmetric
        ty0, ty1 = t00 * y0 + t01 * y1, t01 * y0 + t11 * y1  # T y
        budget[0] = budget[0] + (gam * (wu @ a) - bwu) - (s1u * ty0[:, None] + x1 * ty1[:, None])
        tx0 = t00[:, None] * s1u + t01[:, None] * x1  # (T X) rows, (n, k)
        tx1 = t01[:, None] * s1u + t11[:, None] * x1
        budget[1] = budget[1] - (s1u[None, :, None] * tx0[:, None, :] + x1[:, :, None] * tx1[:, None, :])
    return _woodbury(rwr, y0, y1, w1, m01, m11, v0, v01, v1)


def _sigma_kinv(m00, m01, m11, v0, v01, v1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Sigma (I + M Sigma)^-1 = (Sigma^-1 + M)^-1`` of the rank-2 Monte Carlo part (:func:`_woodbury`),
    symmetric: its entries (00, 01, 11)."""
    k00 = 1.0 + m00 * v0 + m01 * v01
    k01 = m00 * v01 + m01 * v1
    k10 = m01 * v0 + m11 * v01
    k11 = 1.0 + m01 * v01 + m11 * v1
    det = k00 * k11 - k01 * k10
    return (v0 * k11 - v01 * k10) / det, (v01 * k00 - v0 * k01) / det, (v1 * k00 - v01 * k01) / det


def _budget_correction(data: ChannelData, q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``q^T (I + P)^-1 q`` (n,) with ``P`` completed by ``U^T W U``: what the setup's budget takes off
    the statistic of the thicknesses taken apart (Woodbury over the stacked residual)."""
    k = q.shape[1]
    full = np.eye(k) + data.budget_gram + p
    z = np.linalg.solve(full, q[..., None])[..., 0]
    return np.einsum("nk,nk->n", q, z)


def _new_budget(data: ChannelData, n: int) -> list | None:
    if not data.has_budget:
        return None
    k = data.budget.shape[1]
    return [np.zeros((n, k)), np.zeros((n, k, k))]


def grid_chi2(prepared: PreparedDictionary, data: ChannelData, records: np.ndarray | None = None) -> np.ndarray:
    """The statistic at every record (or at ``records``): three matrix-vector products per thickness,
    and one more per column of the setup's budget, whose low-rank covariance couples the thicknesses
    (Woodbury over the stacked residual)."""
    return grids_chi2(prepared, [data], records)[0]


def grids_chi2(
    prepared: PreparedDictionary, datas: Sequence[ChannelData], records: np.ndarray | None = None
) -> list[np.ndarray]:
    """:func:`grid_chi2` of several measurements of one channel at the same thicknesses (e.g. at
    other gammas) at the same records, which are gathered once."""
    c, t_idx = datas[0].channel_index, datas[0].t_idx
    if any(d.channel_index != c or not np.array_equal(d.t_idx, t_idx) for d in datas):
        raise ValueError("grids_chi2: every measurement must be of one channel at the same thicknesses")
    sel = slice(None) if records is None else np.asarray(records)
    n = prepared.n_record if records is None else np.asarray(records).size
    totals: list = [0.0] * len(datas)
    budgets = [_new_budget(d, n) for d in datas]
    for j, ti in enumerate(t_idx):
        rows = [v[ti, c][sel] for v in (prepared.profiles, prepared.squared, prepared.means, prepared.error_cov)]
        for i, d in enumerate(datas):
            totals[i] = totals[i] + _records_chi2(d, j, *rows, budgets[i])
    out = []
    for d, total, budget in zip(datas, totals, budgets):
        if budget is not None:
            total = total - _budget_correction(d, *budget)
        out.append(np.maximum(total, 0.0))
    return out


def profiles_chi2(data: ChannelData, profiles: np.ndarray, error_cov: np.ndarray) -> np.ndarray:
    """The statistic of arbitrary record profiles (n_t, n, px) at the channel's thicknesses, with their
    low-rank error coefficients (n_t, n, 3) (records changed after preparation, e.g. blurred)."""
    total = 0.0
    budget = _new_budget(data, np.shape(profiles)[1])
    for j in range(len(data.t_idx)):
        p = np.asarray(profiles[j], dtype=np.float64)
        cov = np.asarray(error_cov[j], dtype=np.float64)
        total = total + _records_chi2(data, j, p, p * p, p.mean(axis=1), cov, budget)
    if budget is not None:
        total = total - _budget_correction(data, *budget)
    return np.maximum(total, 0.0)


#: Each prepared dictionary's axes in theta (:func:`theta_axes`), computed once.
_AXES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def theta_axes(prepared: PreparedDictionary) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid's axes in theta: (g, log mu, logit alpha), read-only (computed once per dictionary)."""
    if prepared not in _AXES:
        axes = (prepared.g.astype(np.float64), np.log(prepared.mu_per_mm), _logit(prepared.alpha))
        for ax in axes:
            ax.setflags(write=False)
        _AXES[prepared] = axes
    return _AXES[prepared]


def _logit(alpha: np.ndarray) -> np.ndarray:
    a = np.asarray(alpha, dtype=np.float64)
    return np.log(np.clip(a, _LOGIT_EPS, 1 - _LOGIT_EPS) / np.clip(1 - a, _LOGIT_EPS, 1))


def _lagrange_rows(nodes: np.ndarray, x: np.ndarray, use: np.ndarray | None = None) -> np.ndarray:
    """Lagrange weights (S, n) at ``x`` (S,) of the polynomial through each row's ``nodes`` (S, n),
    over the nodes where ``use`` (S, n) holds (zero weight elsewhere)."""
    n = nodes.shape[1]
    off = ~np.eye(n, dtype=bool)[None]
    pair = off if use is None else off & use[:, None, :]
    den = np.where(pair, nodes[:, :, None] - nodes[:, None, :], 1.0)
    fac = np.where(pair, (x[:, None, None] - nodes[:, None, :]) / den, 1.0)
    w = np.prod(fac, axis=2)
    return w if use is None else np.where(use, w, 0.0)


def _stencil_rows(axis: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For coordinates ``x`` (S,) on a grid axis: the indices (S, k) of the (up to) four nodes around
    each one's cell, the position of the cell's lower node in them and the fraction within the cell."""
    n = axis.size
    k = min(n, 4)
    if n == 1:
        return np.zeros((x.size, 1), np.int64), np.zeros(x.size, np.int64), np.zeros(x.size)
    i = np.clip(np.searchsorted(axis, x, side="right") - 1, 0, n - 2)
    f = np.clip((x - axis[i]) / (axis[i + 1] - axis[i]), 0.0, 1.0)
    start = np.clip(i - 1, 0, n - k)
    return start[:, None] + np.arange(k)[None], i - start, f


def _linear_rows(size: int, pos: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Linear interpolation weights (S, size) on a stencil: ``1 - f`` at ``pos``, ``f`` at ``pos + 1``."""
    out = np.zeros((pos.size, size))
    rows = np.arange(pos.size)
    if size == 1:
        out[:, 0] = 1.0
        return out
    out[rows, pos] = 1.0 - f
    out[rows, pos + 1] += f
    return out


def similar_theta(theta: np.ndarray, g_new: np.ndarray | float) -> np.ndarray:
    """The media similar to ``theta`` (..., 3) at anisotropy ``g_new`` (Eqs. 5-7: the same absorption
    ``mu_a`` and reduced scattering ``mu_s (1 - g)``), in (g, log mu, logit alpha)."""
    gn = np.asarray(g_new, dtype=np.float64)
    shape = np.broadcast_shapes(np.shape(theta)[:-1], gn.shape)
    th = np.broadcast_to(np.asarray(theta, dtype=np.float64), shape + (3,))
    gn = np.broadcast_to(gn, shape)
    v = quantity_values(th)
    mu_s = v["mu_s_reduced_per_mm"] / (1.0 - gn)
    mu = v["mu_a_per_mm"] + mu_s
    return np.stack([gn, np.log(mu), _logit(mu_s / mu)], axis=-1)


class _Model(NamedTuple):
    """The continuous model's records and weights at S points (:func:`_interpolation`): the cubic's
    ``recs`` and ``w`` (S, kg, km, ka), the linear-in-g, bilinear-in-(mu, alpha) weights ``lin`` on the
    same records, and the same linear interpolant compactly, its records ``lin_recs`` and weights
    ``lin_w`` (S, 2, 2, 2) (one node on a single-valued axis)."""

    recs: np.ndarray
    w: np.ndarray
    lin: np.ndarray | None
    lin_recs: np.ndarray
    lin_w: np.ndarray


def _interpolation(prepared: PreparedDictionary, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Records and weights of the continuous model at points ``theta`` (S, 3), all (S, kg, km, ka).

    Along g the model follows similarity (Eqs. 5-7): at each of the (up to) four grid anisotropies
    around the point it takes the similar medium (same mu_a and mu_s') and interpolates it cubically
    in (log mu, logit alpha) among that anisotropy's records; Lagrange weights in g combine them. Grid
    anisotropies whose similar medium lies outside the grid drop out of the g polynomial (the two that
    bracket the point always stay, clipped to the grid). Profiles change slowly along a family of
    similar media and fast across it, so this is accurate where interpolation at fixed (mu, alpha)
    mixes records of very different reduced scattering (a point between g = 0.7 and 0.9 at mu 3.3
    is the similar medium of mu 2.2 at 0.7 and 6.6 at 0.9). Returns (records, cubic weights, the
    linear-in-g, bilinear-in-(mu, alpha) weights of the same interpolation): the difference of the two
    is the interpolation's error direction."""
    model = _model(prepared, theta, dense_linear=True)
    return model.recs, model.w, model.lin


def _compact_linear(idx: np.ndarray, pos: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The nodes (..., 2) of a linear interpolation on stencils ``idx`` (..., k) and their weights
    ``1 - f`` and ``f`` (one node of weight 1 on a single-node stencil)."""
    if idx.shape[-1] == 1:
        return idx, np.ones(idx.shape)
    lo = np.take_along_axis(idx, pos[..., None], axis=-1)
    return np.concatenate([lo, lo + 1], axis=-1), np.stack([1.0 - f, f], axis=-1)


def _model(prepared: PreparedDictionary, theta: np.ndarray, dense_linear: bool = False) -> _Model:
    """:func:`_interpolation` with the linear interpolant given compactly (:class:`_Model`); on the
    cubic's records too (``lin``) with ``dense_linear``, else ``lin`` is None."""
    g_ax, lmu, lal = theta_axes(prepared)
    _, n_mu, n_alpha = prepared.grid_shape
    th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    s = th.shape[0]
    g_idx, g_pos, g_f = _stencil_rows(g_ax, th[:, 0])
    kg = g_idx.shape[1]
    sim = similar_theta(th[:, None, :], g_ax[g_idx])  # (S, kg, 3)
    tol = 1e-9
    inside = (
        (sim[..., 1] >= lmu[0] - tol)
        & (sim[..., 1] <= lmu[-1] + tol)
        & (sim[..., 2] >= lal[0] - tol)
        & (sim[..., 2] <= lal[-1] + tol)
    )
    rows = np.arange(s)
    inside[rows, g_pos] = True  # the two g that bracket the point always stay
    inside[rows, np.minimum(g_pos + 1, kg - 1)] = True
    wg = _lagrange_rows(g_ax[g_idx], th[:, 0], inside) if kg > 1 else np.ones((s, 1))
    xm = np.clip(sim[..., 1], lmu[0], lmu[-1]).ravel()
    xa = np.clip(sim[..., 2], lal[0], lal[-1]).ravel()
    m_idx, m_pos, m_f = _stencil_rows(lmu, xm)
    a_idx, a_pos, a_f = _stencil_rows(lal, xa)
    km, ka = m_idx.shape[1], a_idx.shape[1]
    wm = (_lagrange_rows(lmu[m_idx], xm) if km > 1 else np.ones((xm.size, 1))).reshape(s, kg, km)
    wa = (_lagrange_rows(lal[a_idx], xa) if ka > 1 else np.ones((xa.size, 1))).reshape(s, kg, ka)
    w = wg[:, :, None, None] * wm[:, :, :, None] * wa[:, :, None, :]
    lin = None
    if dense_linear:
        lg = _linear_rows(kg, g_pos, g_f)
        lm = _linear_rows(km, m_pos, m_f).reshape(s, kg, km)
        la = _linear_rows(ka, a_pos, a_f).reshape(s, kg, ka)
        lin = lg[:, :, None, None] * lm[:, :, :, None] * la[:, :, None, :]
    m_idx, a_idx = m_idx.reshape(s, kg, km), a_idx.reshape(s, kg, ka)
    recs = (g_idx[:, :, None, None] * n_mu + m_idx[:, :, :, None]) * n_alpha + a_idx[:, :, None, :]  # C order
    # the linear interpolant on its own nodes: the two g around the point, at each the two mu and alpha
    gl, gw = _compact_linear(np.broadcast_to(np.arange(kg), (s, kg)), g_pos, g_f)  # stencil positions in g
    at_g = (rows[:, None], gl)
    ml, mw = _compact_linear(m_idx[at_g], m_pos.reshape(s, kg)[at_g], m_f.reshape(s, kg)[at_g])
    al, aw = _compact_linear(a_idx[at_g], a_pos.reshape(s, kg)[at_g], a_f.reshape(s, kg)[at_g])
    lin_w = gw[:, :, None, None] * mw[:, :, :, None] * aw[:, :, None, :]
    lin_recs = (g_idx[at_g][:, :, None, None] * n_mu + ml[:, :, :, None]) * n_alpha + al[:, :, None, :]
    return _Model(recs=recs, w=w, lin=lin, lin_recs=lin_recs, lin_w=lin_w)


def _cov_factors(cov: np.ndarray) -> np.ndarray:
    """Lower-triangular factors of the coefficient covariances ``[var c0, cov, var c1]`` (..., 3): their
    entries ``[a00, a10, a11]`` (..., 3), ``[[a00, 0], [a10, a11]]`` times its transpose the covariance."""
    v0, v01, v1 = (np.asarray(cov[..., k], dtype=np.float64) for k in range(3))
    a00 = np.sqrt(np.maximum(v0, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        a10 = np.where(a00 > 0, v01 / np.where(a00 > 0, a00, 1.0), 0.0)
    a11 = np.sqrt(np.maximum(v1 - a10 * a10, 0.0))
    return np.stack([a00, a10, a11], axis=-1)


#: Points of the continuous model evaluated together (bounds the gathered records' memory).
_CHUNK = 1024


def _chi2_interpolated(prepared: PreparedDictionary, data: ChannelData, model: _Model) -> np.ndarray:
    """The statistic of the interpolated records (:func:`_interpolation`), with their low-rank error
    propagated (a path set, every alpha of one (t, g, mu), shares its error; path sets are independent)
    and the interpolation's error ``e = b_cubic - b_linear`` as a third direction of unit variance (the
    cubic's error is taken to be at most its difference to the lower order; zero at the records).
    The cubic and the linear interpolant (on its own eight records) are one sparse product with each
    thickness's records; the rest is 3 x 3 algebra per point and thickness, all thicknesses together."""
    recs, w = model.recs, model.w
    s = recs.shape[0]
    c, gam = data.channel_index, data.gamma
    rf, wf = recs.reshape(s, -1), w.reshape(s, -1)
    lr, lw = model.lin_recs.reshape(s, -1), model.lin_w.reshape(s, -1)
    k, kl = rf.shape[1], lr.shape[1]
    # the cubic's and the linear interpolant's weights as one sparse (2S, n_record) matrix
    vals, cols = np.concatenate([wf.ravel(), lw.ravel()]), np.concatenate([rf.ravel(), lr.ravel()]).astype(np.int32)
    ptr = np.concatenate([np.arange(0, s * k, k), np.arange(s * k, s * (k + kl) + 1, kl)]).astype(np.int32)
    mix = sparse.csr_matrix((vals, cols, ptr), shape=(2 * s, prepared.n_record))
    both = np.stack([mix @ prepared.profiles[ti, c] for ti in data.t_idx], axis=1)  # (2S, n_t, px)
    b = both[:s]
    n_t, n_px = data.a.shape
    basis = np.empty((s, n_t, 3, n_px))  # B = [1, b - mean(b), e] per point and thickness
    basis[:, :, 0] = 1.0
    np.subtract(b, b.mean(axis=2, keepdims=True), out=basis[:, :, 1])
    np.subtract(b, both[s:], out=basis[:, :, 2])  # e = b_cubic - b_linear
    res = gam * data.a - b  # (S, n_t, px)
    bw = basis * data.weights[:, None, :]
    m = bw @ basis.transpose(0, 1, 3, 2)  # B^T W B (S, n_t, 3, 3)
    y = (bw @ res[..., None])[..., 0]  # B^T W r (S, n_t, 3)
    rwr = (res * data.weights * res).sum(axis=2)  # (S, n_t)
    if "chol" not in data.cells:  # (n_record, n_t, 3)
        data.cells["chol"] = _cov_factors(prepared.error_cov[data.t_idx, c].transpose(1, 0, 2))
    mg = w[..., None, None] * data.cells["chol"][recs]  # (S, kg, km, ka, n_t, 3): [a00, a10, a11]
    if prepared.error_sharing == "path_set":
        mg = mg.sum(axis=3)  # one factor per path set
    mg = mg.reshape(s, -1, n_t, 3)
    gram = np.einsum("snti,sntj->stij", mg, mg)
    sigma = np.zeros((s, n_t, 3, 3))  # the interpolated records' error covariance, e's unit variance
    sigma[..., 0, 0] = gram[..., 0, 0]
    sigma[..., 0, 1] = sigma[..., 1, 0] = gram[..., 0, 1]
    sigma[..., 1, 1] = gram[..., 1, 1] + gram[..., 2, 2]
    sigma[..., 2, 2] = 1.0
    kmat = np.eye(3) + m @ sigma
    if not data.has_budget:
        z = np.linalg.solve(kmat, y[..., None])[..., 0]
        chi = rwr - np.einsum("sti,stij,stj->st", y, sigma, z)
        return np.maximum(chi.sum(axis=1), 0.0)
    # one solve for y and X = B^T W U: Sigma (I + M Sigma)^-1 [y, X]
    x = bw @ data.budget.transpose(0, 2, 1)[None]  # (S, n_t, 3, k)
    tz = sigma @ np.linalg.solve(kmat, np.concatenate([y[..., None], x], axis=3))
    ty, tx = tz[..., 0], tz[..., 1:]
    total = (rwr - (y * ty).sum(axis=2)).sum(axis=1)
    q = np.einsum("stp,tkp->sk", res, data.weighted_budget) - (tx * y[..., None]).sum(axis=(1, 2))
    p = -(x.transpose(0, 1, 3, 2) @ tx).sum(axis=1)
    return np.maximum(total - _budget_correction(data, q, p), 0.0)


def quantity_values(theta: np.ndarray) -> dict[str, np.ndarray]:
    """Every quantity of :data:`QUANTITIES` at points ``theta`` (..., 3) in (g, log mu, logit alpha)."""
    g = theta[..., 0]
    mu = np.exp(theta[..., 1])
    alpha = 1.0 / (1.0 + np.exp(-theta[..., 2]))
    return {
        "mu_per_mm": mu,
        "alpha": alpha,
        "g": g,
        "mu_a_per_mm": mu * (1 - alpha),
        "mu_s_per_mm": mu * alpha,
        "mu_s_reduced_per_mm": mu * alpha * (1 - g),
    }


def medium_at(theta: np.ndarray) -> Medium:
    v = quantity_values(np.asarray(theta, dtype=np.float64))
    return Medium(mu_per_mm=float(v["mu_per_mm"]), alpha=float(v["alpha"]), g=float(v["g"]))


def theta_bounds(prepared: PreparedDictionary) -> list[tuple[float, float]]:
    """(lo, hi) of the grid on each axis of theta."""
    return [(float(ax.min()), float(ax.max())) for ax in theta_axes(prepared)]


def dof(data: ChannelData, free_parameters: int) -> int:
    """Pixels of the channel's profiles less its free parameters."""
    return int(data.a.size - free_parameters)


def chi2_at(prepared: PreparedDictionary, data: ChannelData, theta: np.ndarray) -> np.ndarray:
    """The statistic of the continuous model (:func:`_interpolation`) at points ``theta`` (n, 3) in
    (g, log mu, logit alpha), clipped to the grid; at a record it is the record's (:func:`grid_chi2`)."""
    th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    bounds = np.array(theta_bounds(prepared))
    th = np.clip(th, bounds[:, 0], bounds[:, 1])
    out = np.empty(th.shape[0])
    for k in range(0, th.shape[0], _CHUNK):
        part = th[k : k + _CHUNK]
        out[k : k + _CHUNK] = _chi2_interpolated(prepared, data, _model(prepared, part))
    return out


def model_profiles(prepared: PreparedDictionary, data: ChannelData, theta: np.ndarray) -> np.ndarray:
    """The continuous model's profiles (S, n_t, px) at points ``theta`` (S, 3) (:func:`_interpolation`)."""
    model = _model(prepared, theta)
    recs, w = model.recs, model.w
    s = recs.shape[0]
    rf, wf = recs.reshape(s, -1), w.reshape(s, -1)
    c = data.channel_index
    return np.stack([np.einsum("sk,skp->sp", wf, prepared.profiles[ti, c][rf]) for ti in data.t_idx], axis=1)
