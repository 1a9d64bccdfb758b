"""The setup's uncertainty budget in the interval statistic (stepedge.fit.chi2): the low-rank Woodbury
forms over the stacked thicknesses against dense covariances, on a synthetic dictionary whose
derivatives are those of its own analytic model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from synthetic_dictionary import WHITE_RGB, make_dictionary, pixel_centres_mm, prepare_synthetic, synthetic_profiles

from stepedge.fit.budget import dominant_uncertainty, uncertainty_shares
from stepedge.fit.chi2 import (
    channel_data,
    chi2_at,
    dictionary_spread,
    grid_chi2,
    theta_axes,
)

N_PIXEL = 40
GRID = {
    "t_mm": np.array([0.5, 1.0]),
    "g": np.array([0.0, 0.3, 0.6]),
    "mu_per_mm": np.array([1.0, 2.0, 3.0, 4.5, 6.0, 9.0]),
    "alpha": np.array([0.3, 0.6, 0.8, 0.9, 0.95, 0.99]),
}


def _derivatives(grid=GRID) -> np.ndarray:
    """(t, g, mu, alpha, parameter, channel, px): d/dt and d/d(white albedo) of the analytic model."""
    x = pixel_centres_mm(N_PIXEL)
    tt, gg, mm, aa = np.meshgrid(*grid.values(), indexing="ij")
    out = np.empty(tt.shape + (2, 3, N_PIXEL))
    h = 1e-4
    for c in range(3):
        up = synthetic_profiles(x, tt + h, mm, aa, gg, WHITE_RGB[c])
        down = synthetic_profiles(x, tt - h, mm, aa, gg, WHITE_RGB[c])
        out[..., 0, c, :] = (up - down) / (2 * h)
        up = synthetic_profiles(x, tt, mm, aa, gg, WHITE_RGB[c] + h)
        down = synthetic_profiles(x, tt, mm, aa, gg, WHITE_RGB[c] - h)
        out[..., 1, c, :] = (up - down) / (2 * h)
    return out.astype(np.float32)


@pytest.fixture(scope="module")
def budget_case():
    d = make_dictionary(**GRID, n_pixel=N_PIXEL, lowrank=True, common="path_set", seed=4)
    prepared = prepare_synthetic(
        d,
        error_cov=d.error_cov,
        derivatives=_derivatives(),
        derivative_parameters=("thickness", "reflector_white"),
        setup_sd={"reflector_white": [0.004, 0.006, 0.005]},
        thickness_sd_mm=0.01,
    )
    rng = np.random.default_rng(9)
    x = pixel_centres_mm(N_PIXEL)
    truth = synthetic_profiles(x, d.t_mm[:, None], 3.7, 0.93, 0.3)[:, 0]  # (t, px)
    sigma = np.full_like(truth, 0.003)
    meas = truth + sigma * rng.standard_normal(truth.shape) + 0.004 * synthetic_profiles(x, 1.0, 3.7, 0.93, 0.3)
    ref = int(np.ravel_multi_index((1, 3, 4), prepared.grid_shape))
    data = channel_data(prepared, 1, np.arange(2), meas / 0.97, sigma / 0.97, 0.97, ref, thickness_sd_mm=[0.01, 0.02])
    return prepared, data


def _dense(prepared, data, record: int) -> tuple[np.ndarray, np.ndarray, list]:
    """The stacked residual and its dense covariance at ``record``, and each thickness's low-rank basis."""
    c, gam = data.channel_index, data.gamma
    n_t, n_p = data.a.shape
    cov = np.zeros((n_t * n_p, n_t * n_p))
    res = np.empty(n_t * n_p)
    bases = []
    for j, ti in enumerate(data.t_idx):
        b = prepared.profiles[ti, c, record]
        v0, v01, v1 = prepared.error_cov[ti, c, record]
        basis = np.stack([np.ones(n_p), b - b.mean()], axis=1)
        blk = slice(j * n_p, (j + 1) * n_p)
        cov[blk, blk] = np.diag(1.0 / data.weights[j]) + basis @ np.array([[v0, v01], [v01, v1]]) @ basis.T
        res[blk] = gam * data.a[j] - b
        bases.append((blk, basis, np.array([[v0, v01], [v01, v1]])))
    u = data.budget.transpose(1, 0, 2).reshape(data.budget.shape[1], -1).T
    return res, cov + u @ u.T, bases


def test_the_budget_has_a_column_per_thickness_and_one_per_albedo(budget_case):
    _, data = budget_case
    assert data.budget_names == ("thickness", "thickness", "reflector_white")
    assert data.budget.shape == (2, 3, N_PIXEL)
    # each thickness's column is zero at the other thickness
    assert not data.budget[1, 0].any() and not data.budget[0, 1].any()
    assert data.budget[0, 0].any() and data.budget[1, 1].any()


def test_grid_statistic_with_the_budget_equals_the_dense_quadratic_form(budget_case):
    prepared, data = budget_case
    chi = grid_chi2(prepared, data)
    rng = np.random.default_rng(1)
    for record in rng.choice(prepared.n_record, 12, replace=False):
        res, cov, _ = _dense(prepared, data, int(record))
        want = float(res @ np.linalg.solve(cov, res))
        assert chi[record] == pytest.approx(want, rel=1e-9, abs=1e-9)
    # the budget only widens the covariance: the statistic never grows
    plain = type(data)(
        channel_index=data.channel_index, t_idx=data.t_idx, a=data.a, weights=data.weights, gamma=data.gamma
    )
    assert (chi <= grid_chi2(prepared, plain) + 1e-9).all()
    assert (chi < grid_chi2(prepared, plain) - 1.0).any()


def test_continuous_statistic_at_a_record_is_the_records(budget_case):
    prepared, data = budget_case
    g, lmu, lal = theta_axes(prepared)
    records = np.array([5, 40, 77])
    ig, im, ia = np.unravel_index(records, prepared.grid_shape)
    theta = np.stack([g[ig], lmu[im], lal[ia]], axis=1)
    np.testing.assert_allclose(chi2_at(prepared, data, theta), grid_chi2(prepared, data, records), rtol=1e-9)


def test_continuous_statistic_is_the_minimum_over_the_budgets_parameters(budget_case):
    """Woodbury's low-rank term is a profile: ``r^T (D + U U^T)^-1 r = min_d (r - U d)^T D^-1 (r - U d)
    + d^T d``. The statistic without the budget, at measurements moved by ``U d / gamma``, is a quadratic
    in ``d``; its exact minimum (from 1 + 2k + k(k-1)/2 evaluations) must equal the budget's statistic."""
    prepared, data = budget_case
    plain_of = lambda a: type(data)(  # noqa: E731
        channel_index=data.channel_index, t_idx=data.t_idx, a=a, weights=data.weights, gamma=data.gamma
    )
    theta = np.array([[0.17, np.log(3.3), 2.1], [0.45, np.log(5.2), 1.3]])
    k = data.budget.shape[1]

    def f(d: np.ndarray) -> np.ndarray:
        return chi2_at(prepared, plain_of(data.a - np.einsum("k,tkp->tp", d, data.budget) / data.gamma), theta)

    f0 = f(np.zeros(k))
    grad = np.zeros((theta.shape[0], k))
    hess = np.zeros((theta.shape[0], k, k))
    e = np.eye(k)
    fp = [f(e[i]) for i in range(k)]
    fm = [f(-e[i]) for i in range(k)]
    for i in range(k):
        grad[:, i] = (fp[i] - fm[i]) / 2
        hess[:, i, i] = fp[i] + fm[i] - 2 * f0
    for i in range(k):
        for j in range(i + 1, k):
            hess[:, i, j] = hess[:, j, i] = (
                f(e[i] + e[j]) - f0 - grad[:, i] - grad[:, j] - 0.5 * (hess[:, i, i] + hess[:, j, j])
            )
    # min over d of f0 + grad d + d^T (hess / 2) d + d^T d
    a = hess / 2 + np.eye(k)
    want = f0 - 0.25 * np.einsum("sk,sk->s", grad, np.linalg.solve(a, grad[..., None])[..., 0])
    np.testing.assert_allclose(chi2_at(prepared, data, theta), want, rtol=1e-7)


def test_dictionary_spread_with_the_budget_equals_its_dense_form(budget_case):
    prepared, data = budget_case
    record = 77
    res, cov, bases = _dense(prepared, data, record)
    cr = np.linalg.solve(cov, res)
    total = 0.0
    for blk, basis, sigma in bases:
        u = basis.T @ cr[blk]
        total += 8.0 * float(u @ sigma @ u)
    assert dictionary_spread(prepared, data, record) == pytest.approx(np.sqrt(total), rel=1e-9)


def test_uncertainty_shares_split_the_estimates_variance_and_name_the_largest_term(budget_case):
    prepared, data = budget_case
    theta = np.array([0.3, np.log(3.7), np.log(0.93 / 0.07)])
    shares = uncertainty_shares(prepared, data, theta)
    assert set(shares) == {"noise", "dictionary", "thickness", "reflector_white"}
    assert sum(shares.values()) == pytest.approx(2.0, rel=1e-8)
    assert all(v >= -1e-12 for v in shares.values())
    # each share is the elasticity of the estimate's generalised variance, det F^-1, to that term's variance:
    # a term whose variance grows by 1 % (relative) grows det F^-1 by its share per cent
    base = np.log(_det_finv(prepared, data, theta, {}))
    eps = 1e-4
    for name in ("thickness", "reflector_white"):
        got = (np.log(_det_finv(prepared, data, theta, {name: 1 + eps})) - base) / eps
        assert got == pytest.approx(shares[name], rel=1e-3, abs=1e-6)
    quiet = dataclasses.replace(data, budget=None, budget_names=(), cells={})
    assert set(uncertainty_shares(prepared, quiet, theta)) == {"noise", "dictionary"}
    assert dominant_uncertainty(shares) == max(shares, key=shares.get)


def _det_finv(prepared, data, theta, scale):
    """det (J^T C^-1 J)^-1 of the linearised fit with budget terms' variances scaled by ``scale``."""
    from stepedge.fit.chi2 import model_profiles

    cols = []
    for ax in (1, 2):
        lo, hi = theta.copy(), theta.copy()
        lo[ax] -= 1e-3
        hi[ax] += 1e-3
        b = model_profiles(prepared, data, np.stack([lo, hi]))
        cols.append(((b[1] - b[0]) / 2e-3).reshape(-1))
    jac = np.stack(cols, axis=1)
    from stepedge.fit.chi2 import medium_at

    record = prepared.record_index(medium_at(theta))
    _, cov, _ = _dense(prepared, data, record)
    u = data.budget.transpose(1, 0, 2).reshape(data.budget.shape[1], -1)
    for i, name in enumerate(data.budget_names):
        cov = cov + (scale.get(name, 1.0) - 1.0) * np.outer(u[i], u[i])
    return 1.0 / np.linalg.det(jac.T @ np.linalg.solve(cov, jac))


def test_a_thickness_off_by_its_sd_is_covered_with_the_budget_and_missed_without():
    """Truth rendered (the analytic model) at each sample's thickness drawn from its sd, the fit given the
    nominal thickness: the records consistent with the data (the statistic within the intervals'
    threshold, :func:`stepedge.fit.intervals.chi2_threshold`) hold the true medium in at least 90 % of
    200 draws with the budget (the lower 95 % binomial bound above 0.85), and in 20 fewer or more without it
    (198 and 157 of 200 at this seed)."""
    from scipy import stats

    from stepedge.fit.intervals import chi2_threshold

    grid = {
        "t_mm": GRID["t_mm"],
        "g": np.array([0.3]),
        "mu_per_mm": np.arange(3.5, 5.51, 0.25),
        "alpha": np.array([0.92, 0.93, 0.94, 0.95, 0.96, 0.97]),
    }
    d = make_dictionary(**grid, n_pixel=N_PIXEL, lowrank=True, common="path_set", seed=11, rel_stderr=0.0005)
    sd_t = 0.02
    prepared = prepare_synthetic(
        d,
        error_cov=d.error_cov,
        derivatives=_derivatives(grid),
        derivative_parameters=("thickness", "reflector_white"),
        thickness_sd_mm=sd_t,
    )
    x = pixel_centres_mm(N_PIXEL)
    rng = np.random.default_rng(2024)
    truth = (0, 4, 3)  # g 0.3, mu 4.5, alpha 0.95
    true_record = int(np.ravel_multi_index(truth, prepared.grid_shape))
    g_t, mu_t, a_t = grid["g"][truth[0]], grid["mu_per_mm"][truth[1]], grid["alpha"][truth[2]]
    sigma = np.full((2, N_PIXEL), 0.003)
    covered = {True: 0, False: 0}
    n = 200
    for _ in range(n):
        t_true = d.t_mm + sd_t * rng.standard_normal(2)
        meas = synthetic_profiles(x, t_true[:, None], mu_t, a_t, g_t, WHITE_RGB[1])[:, 0]
        meas = meas + sigma * rng.standard_normal(meas.shape)
        for budget in (True, False):
            data = channel_data(prepared, 1, np.arange(2), meas, sigma, 1.0, true_record, thickness_sd_mm=None)
            if not budget:
                data = dataclasses.replace(data, budget=None, budget_names=(), cells={})
            chi = grid_chi2(prepared, data)
            thr = chi2_threshold(0.95, float(chi.min()), meas.size - 3)[0]
            covered[budget] += bool(chi[true_record] <= chi.min() + thr)
    lower = stats.beta.ppf(0.05, covered[True], n - covered[True] + 1)
    assert covered[True] >= 0.9 * n and lower > 0.85, covered
    assert covered[False] < covered[True] - 20, covered
