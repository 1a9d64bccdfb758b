"""The setup's uncertainty budget in the fit: the sd of each sample's thickness, gamma's own uncertainty
(Eq. 3) and each covariance term's share of a channel's estimate.

The budget itself enters the interval statistic (:mod:`stepedge.fit.chi2`) as low-rank columns of the
covariance of the stacked residual, one per uncertain setup parameter: the records' derivative with
respect to it (rendered with the records' own path sets, the store's ``derivatives``) at the channel's
reference record times its sd (config ``setup.uncertainty``), and the measured profiles times
gamma's sd.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from stepedge.capture.profiles import Profiles
from stepedge.fit.chi2 import ChannelData, channel_data, grids_chi2, medium_at, model_profiles, theta_bounds
from stepedge.fit.search import PreparedDictionary

__all__ = [
    "global_columns",
    "NOISE_TERMS",
    "GAMMA_PROFILE_STEP",
    "GAMMA_PROFILE_RECORDS",
    "thickness_sd",
    "gamma_sd",
    "uncertainty_shares",
    "dominant_uncertainty",
]


def thickness_sd(prepared: PreparedDictionary, meas: Profiles) -> np.ndarray:
    """The sd of each of a measurement's sample thicknesses (mm): the sample sheet's
    ``thickness_sd_mm`` where the measurement carries one, else ``setup.uncertainty.thickness_mm``."""
    given = meas.thickness_sd_mm  # empty when the sheet gives none; NaN at a thickness it gives none for
    out = np.full(len(meas.thickness_mm), prepared.thickness_sd_mm)
    if len(given):
        values = np.array([np.nan if v is None else float(v) for v in given])
        out = np.where(np.isfinite(values), values, out)
    return out


#: The step (relative) either side of the selected gamma at which the summed statistic is profiled for
#: gamma's own uncertainty, and the best records per channel it is profiled over.
GAMMA_PROFILE_STEP = 0.005
GAMMA_PROFILE_RECORDS = 4096


def gamma_sd(prepared: PreparedDictionary, channels: Sequence[Any], gamma: float) -> float:
    """Gamma's own standard deviation (Eq. 3's estimate): the summed statistic of every channel, each at
    its best record (profiled over its ``GAMMA_PROFILE_RECORDS`` best at the selected gamma), at gamma
    and gamma (1 +- ``GAMMA_PROFILE_STEP``), a parabola through the three, and ``sqrt(2 / curvature)``
    (the change of gamma that raises the summed statistic by 1). NaN where the curvature is not positive.
    ``channels``: the measurement's channels, each with its measurement ``meas``, band index ``c``,
    thickness indices ``t_idx``, noise ``sigma``, best record ``free_best`` and statistic ``grid`` at gamma."""
    if not channels:
        return float("nan")
    h = GAMMA_PROFILE_STEP * gamma
    sums = [0.0, 0.0, 0.0]
    for ch in channels:
        keep = np.argsort(ch.grid)[:GAMMA_PROFILE_RECORDS]
        datas = [
            channel_data(
                prepared,
                ch.c,
                ch.t_idx,
                ch.meas.values[:, ch.c],
                ch.sigma[:, ch.c],
                gamma + step,
                ch.free_best,
                thickness_sd_mm=thickness_sd(prepared, ch.meas),
            )
            for step in (-h, h)
        ]
        lo, hi = grids_chi2(prepared, datas, keep)  # the records gathered once for both gammas
        sums[0] += float(lo.min())
        sums[1] += float(ch.grid.min())
        sums[2] += float(hi.min())
    curvature = (sums[0] + sums[2] - 2.0 * sums[1]) / (h * h)
    return float(np.sqrt(2.0 / curvature)) if curvature > 0 else float("nan")


#: What each term of the statistic's covariance is called in a channel's uncertainty shares.
NOISE_TERMS = ("noise", "dictionary")


def uncertainty_shares(prepared: PreparedDictionary, data: ChannelData, theta: np.ndarray) -> dict[str, float]:
    """How much each term of the statistic's covariance contributes to the uncertainty of the channel's
    estimate of (log mu, logit alpha) at ``theta`` (g held): with ``J`` the continuous model's
    derivatives there, ``C`` the whole covariance of the stacked residual and ``C_X`` one term of it,
    term X's share is ``tr(F^-1 J^T C^-1 C_X C^-1 J)``, ``F = J^T C^-1 J``: the elasticity of the
    linearised fit's generalised variance ``det F^-1`` to that term's variance (a term 1 % larger makes it
    ``share`` % larger), so the largest share names what, improved, narrows the interval most. The
    shares do not depend on how the parameters are written and sum to 2; a term so large that the fit
    projects its direction out has a small share (improving it a little changes nothing).
    Terms: ``noise`` (the measurement's, ``gamma^2 sigma^2``), ``dictionary`` (the records' Monte Carlo
    error, low-rank and per pixel), and each parameter of the setup's budget (``thickness`` every
    sample's together)."""
    th = np.clip(np.asarray(theta, dtype=np.float64).reshape(3), *np.array(theta_bounds(prepared)).T)
    bounds = np.array(theta_bounds(prepared))
    n_t, n_p = data.a.shape
    cols = []
    for ax in (1, 2):
        h = 1e-3
        lo, hi = th.copy(), th.copy()
        lo[ax] = max(th[ax] - h, bounds[ax, 0])
        hi[ax] = min(th[ax] + h, bounds[ax, 1])
        b = model_profiles(prepared, data, np.stack([lo, hi]))
        cols.append(((b[1] - b[0]) / max(hi[ax] - lo[ax], 1e-12)).reshape(-1))
    jac = np.stack(cols, axis=1)  # (n_t px, 2)
    record = prepared.record_index(medium_at(th))
    c = data.channel_index
    noise = np.zeros((n_t * n_p, n_t * n_p))
    mc = np.zeros_like(noise)
    noise_var = data.noise_var if data.noise_var is not None else 1.0 / data.weights
    for j, ti in enumerate(data.t_idx):
        blk = slice(j * n_p, (j + 1) * n_p)
        b = prepared.profiles[ti, c, record]
        v0, v01, v1 = (float(x) for x in prepared.error_cov[ti, c, record])
        basis = np.stack([np.ones(n_p), b - b.mean()], axis=1)
        noise[blk, blk] = np.diag(noise_var[j])
        mc[blk, blk] = (
            np.diag(1.0 / data.weights[j] - noise_var[j]) + basis @ np.array([[v0, v01], [v01, v1]]) @ basis.T
        )
    terms = {"noise": noise, "dictionary": mc}
    if data.has_budget:
        u = data.budget.transpose(1, 0, 2).reshape(data.budget.shape[1], -1)  # (k, n_t px)
        for name in dict.fromkeys(data.budget_names):
            pick = u[[i for i, n in enumerate(data.budget_names) if n == name]]
            terms[name] = pick.T @ pick
    cov = sum(terms.values())
    cj = np.linalg.solve(cov, jac)  # C^-1 J
    fisher = jac.T @ cj
    if not np.all(np.isfinite(fisher)) or abs(np.linalg.det(fisher)) <= 0:
        return {k: float("nan") for k in terms}
    finv = np.linalg.inv(fisher)
    return {k: float(np.trace(finv @ (cj.T @ v @ cj))) for k, v in terms.items()}


def dominant_uncertainty(shares: dict[str, float]) -> str:
    """The term with the largest share (:func:`uncertainty_shares`), or ``""`` when none is known."""
    known = {k: v for k, v in shares.items() if np.isfinite(v)}
    return max(known, key=known.get) if known else ""


def global_columns(
    prepared: PreparedDictionary,
    meas: Profiles,
    c: int,
    t_idx: np.ndarray,
    reference: int,
    gamma_sd_value: float | None,
    line_spread_mm: tuple[float, float] | None,
) -> tuple[tuple[str, ...], np.ndarray] | None:
    """The budget's columns (names, (n_t, k, px)) of the global estimates every channel shares: gamma's
    (the residual ``gamma a - b`` moves by ``a d(gamma)``) and the line spread's (the blurred record
    ``b`` at ``reference`` moves by ``db/d(sigma)``,
    :meth:`stepedge.fit.search.PreparedDictionary.line_spread_derivative`, times the sd's standard
    deviation); None where neither has one."""
    names, cols = [], []
    if gamma_sd_value is not None and np.isfinite(gamma_sd_value) and gamma_sd_value > 0:
        names.append("gamma")
        cols.append(np.asarray(meas.values[:, c], dtype=np.float64) * gamma_sd_value)
    if (
        line_spread_mm is not None
        and line_spread_mm[0] > 0
        and np.isfinite(line_spread_mm[1])
        and line_spread_mm[1] > 0
    ):
        if abs(line_spread_mm[0] - prepared.derivative_blur_mm) > 1e-12 * max(line_spread_mm[0], 1.0):
            blurred = prepared.derivative_blur_mm
            raise ValueError(f"line spread {line_spread_mm[0]} mm given, but the records are blurred by {blurred} mm")
        names.append("blur")
        cols.append(prepared.line_spread_derivative(t_idx, c, reference) * line_spread_mm[1])
    if not names:
        return None
    return tuple(names), np.stack(cols, axis=1)
