"""The interval statistic (stepedge.fit.intervals) and what the measurement makes of it: coverage on
off-grid truth, a noise model that is never zero, the status reasons and the anisotropy per material."""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pytest
from synthetic_dictionary import clean_measurement_profiles, make_dictionary, paper_grid, small_grid

from stepedge.capture.profiles import Profiles
from stepedge.config import FitSettings
from stepedge.fit.chi2 import _interpolation, _model, channel_data, chi2_at, grid_chi2, similar_theta, theta_axes
from stepedge.fit.intervals import record_theta
from stepedge.fit.measurement import fit_measurements, measurement_sigma
from stepedge.fit.search import prepare_dictionary
from stepedge.render.mc_error import contrast_basis

#: The coverage test: measurements with off-grid truth, their channels each an interval per quantity.
COVERAGE_MEASUREMENTS = 40
CONFIDENCE = 0.95
#: Realistic noise: the dictionary's Monte Carlo error like the fast renderer's (low rank, shared by a
#: path set) at about the measurement's level, the measurement's white and Poisson-like.
DICTIONARY_REL_STDERR = 0.002
MEASUREMENT_REL_SD = 0.002
MEASUREMENT_FLOOR = 1e-4
#: The intervals may not be decorative: the median half-width of mu_s' stays below this (relative).
MAX_MEDIAN_HALF_WIDTH = 0.25


def _settings(**section) -> FitSettings:
    return FitSettings.from_section(section)


def _prepare(d, settings):
    return prepare_dictionary(
        d.records,
        t_mm=d.t_mm,
        g=d.g,
        mu_per_mm=d.mu_per_mm,
        alpha=d.alpha,
        channel=d.channel,
        x_mm=d.x_mm,
        stderr=d.stderr,
        error_cov=d.error_cov,
        error_sharing="path_set",
        gradient=settings.gradient,
    )


@lru_cache(maxsize=1)
def _paper_dictionary():
    d = make_dictionary(**paper_grid(), seed=11, lowrank=True, common="path_set", rel_stderr=DICTIONARY_REL_STDERR)
    return d, _prepare(d, _settings())


@lru_cache(maxsize=1)
def _small_dictionary():
    d = make_dictionary(**small_grid(), seed=3, lowrank=True, common="path_set", rel_stderr=DICTIONARY_REL_STDERR)
    return d, _prepare(d, _settings())


def _measure(d, mu, alpha, g, rng, name="M", sd_given=True):
    prof = clean_measurement_profiles(d, mu, alpha, g)
    sd = MEASUREMENT_REL_SD * np.sqrt(np.clip(prof, 1e-4, None)) + MEASUREMENT_FLOOR
    noisy = prof + sd * rng.standard_normal(prof.shape)
    return Profiles(
        material=name,
        thickness_mm=tuple(float(t) for t in d.t_mm),
        values=noisy,
        x_mm=d.x_mm,
        stderr=sd if sd_given else None,
        bands=("R", "G", "B"),
    )


def _truth(mu, alpha, g):
    return {
        "mu_per_mm": mu,
        "alpha": alpha,
        "mu_a_per_mm": mu * (1 - alpha),
        "mu_s_per_mm": mu * alpha,
        "mu_s_reduced_per_mm": mu * alpha * (1 - g),
    }


def test_statistic_is_the_dense_gaussian_chi2():
    """The Woodbury forms (grid records and sub-grid points) equal r^T C^-1 r with C built densely."""
    d, p = _small_dictionary()
    rng = np.random.default_rng(0)
    m = _measure(d, 5.5, 0.93, 0.3, rng)
    c = 1
    data = channel_data(p, c, np.array([0, 1]), m.values[:, c], m.stderr[:, c], 0.97, 500)
    recs = np.array([5, 500, 783])
    dense = []
    for r in recs:
        total = 0.0
        for j in range(2):
            b = p.profiles[j, c, r]
            v = p.error_cov[j, c, r]
            basis = np.stack([np.ones(b.size), contrast_basis(b)], axis=1)
            cov = np.diag(1 / data.weights[j]) + basis @ np.array([[v[0], v[1]], [v[1], v[2]]]) @ basis.T
            res = 0.97 * data.a[j] - b
            total += res @ np.linalg.solve(cov, res)
        dense.append(total)
    np.testing.assert_allclose(grid_chi2(p, data, recs), dense, rtol=1e-9)
    # at a record the continuous model is the record itself
    np.testing.assert_allclose(chi2_at(p, data, record_theta(p, recs)), dense, rtol=1e-9)
    # between records: the interpolated profile with its error built record by record (records of one
    # path set, one (t, g, mu), share their random numbers) and the interpolation's error direction
    theta = np.array([[0.31, np.log(5.3), np.log(0.93 / 0.07)]])
    idx, w, lin = (v.reshape(-1) for v in _interpolation(p, theta))
    ig, im, _ = np.unravel_index(idx, p.grid_shape)
    same = (ig[:, None] == ig[None, :]) & (im[:, None] == im[None, :])
    total = 0.0
    for j in range(2):
        rec = p.profiles[j, c, idx]
        b, e = w @ rec, (w - lin) @ rec
        basis = np.stack([np.ones(b.size), contrast_basis(b)], axis=1)
        v = p.error_cov[j, c, idx]
        fac = np.zeros((idx.size, 2, 2))
        fac[:, 0, 0] = np.sqrt(v[:, 0])
        fac[:, 1, 0] = v[:, 1] / np.sqrt(v[:, 0])
        fac[:, 1, 1] = np.sqrt(v[:, 2] - fac[:, 1, 0] ** 2)
        coef = np.zeros((2, 2))
        for k in range(idx.size):
            for kk in np.flatnonzero(same[k]):
                coef += w[k] * w[kk] * fac[k] @ fac[kk].T
        cov = np.diag(1 / data.weights[j]) + basis @ coef @ basis.T + np.outer(e, e)
        res = 0.97 * data.a[j] - b
        total += res @ np.linalg.solve(cov, res)
    np.testing.assert_allclose(chi2_at(p, data, theta), [total], rtol=1e-8)


def test_compact_linear_interpolant_is_the_dense_one():
    """The statistic's linear interpolant on its own eight records (``_model``) has the weights the
    dense one gives the same records, everywhere in the grid (inside, on its edges, beyond them)."""
    _, p = _small_dictionary()
    g, lmu, lal = (np.asarray(ax) for ax in theta_axes(p))
    rng = np.random.default_rng(3)
    n = 400
    theta = np.stack(
        [
            rng.uniform(g[0] - 0.05, g[-1] + 0.05, n),
            rng.uniform(lmu[0] - 0.2, lmu[-1] + 0.2, n),
            rng.uniform(lal[0] - 0.5, lal[-1] + 0.5, n),
        ],
        axis=1,
    )
    theta[:40, 1:] = record_theta(p, rng.integers(0, p.n_record, 40))[:, 1:]  # on nodes
    model = _model(p, theta, dense_linear=True)
    for i in range(n):
        dense = np.zeros(p.n_record)
        np.add.at(dense, model.recs[i].ravel(), model.lin[i].ravel())
        compact = np.zeros(p.n_record)
        np.add.at(compact, model.lin_recs[i].ravel(), model.lin_w[i].ravel())
        np.testing.assert_allclose(compact, dense, rtol=0, atol=1e-15)
        assert abs(model.lin_w[i].sum() - 1.0) < 1e-12


def test_model_follows_similar_media():
    """Between two anisotropies the model interpolates along families of similar media (Eqs. 5-7):
    with the g = 0.4 records left out, it predicts them from the other anisotropies better than the
    same interpolation at fixed (mu, alpha) (noise-free records: the interpolation's error alone)."""
    d = make_dictionary(**small_grid(), rel_stderr=0.0)
    p = _prepare(d, _settings())
    keep = np.array([0, 1, 3])
    shape = p.grid_shape

    def drop(arr):
        a = arr.reshape(arr.shape[:2] + shape + arr.shape[3:])[:, :, keep]
        return a.reshape(arr.shape[:2] + (-1,) + arr.shape[3:])

    q = dataclasses.replace(p, g=p.g[keep], profiles=drop(p.profiles))
    rng = np.random.default_rng(5)
    err_similar, err_fixed = [], []
    for _ in range(60):
        im, ia = rng.integers(2, shape[1] - 2), rng.integers(2, shape[2] - 4)
        truth = p.profiles[:, 1, np.ravel_multi_index((2, im, ia), shape)]
        idx, w, _ = (
            v.reshape(-1) for v in _interpolation(q, record_theta(p, [np.ravel_multi_index((2, im, ia), shape)]))
        )
        err_similar.append(np.abs(np.einsum("k,tkp->tp", w, q.profiles[:, 1, idx]) - truth).max())
        lagrange = [np.prod([(0.4 - q.g[m]) / (q.g[n] - q.g[m]) for m in range(3) if m != n]) for n in range(3)]
        fixed = sum(
            lw * q.profiles[:, 1, np.ravel_multi_index((n, im, ia), q.grid_shape)] for n, lw in enumerate(lagrange)
        )
        err_fixed.append(np.abs(fixed - truth).max())
    # measured: 0.65 of the fixed interpolation's median error, better on 68 % of the records
    assert np.median(err_similar) < 0.75 * np.median(err_fixed), (np.median(err_similar), np.median(err_fixed))
    assert np.mean(np.array(err_similar) < np.array(err_fixed)) > 0.6
    # and the family it follows keeps mu_a and mu_s'
    th = similar_theta(np.array([0.2, np.log(6.0), np.log(0.95 / 0.05)]), 0.6)
    mu, alpha = np.exp(th[1]), 1 / (1 + np.exp(-th[2]))
    np.testing.assert_allclose([mu * (1 - alpha), mu * alpha * 0.4], [6.0 * 0.05, 6.0 * 0.95 * 0.8], rtol=1e-12)


def test_intervals_cover_off_grid_truth_at_their_confidence():
    """At least 40 measurements with off-grid truth (paper grid, g fixed at 0.4): the 95 % intervals
    hold the truth in at least the stated share less two binomial standard errors, and are not wider
    than needed (median half-width of mu_s')."""
    d, p = _paper_dictionary()
    rng = np.random.default_rng(2024)
    settings = _settings(gamma={"mode": "fixed", "value": 1.0}, g={"mode": "fixed", "value": 0.4})
    hits: dict[str, list[bool]] = {}
    widths = []
    for k in range(COVERAGE_MEASUREMENTS):
        mu = float(np.exp(rng.uniform(np.log(1.6), np.log(20.0))))
        alpha = float(1 / (1 + np.exp(-rng.uniform(np.log(0.15 / 0.85), np.log(0.998 / 0.002)))))
        res = fit_measurements(p, [_measure(d, mu, alpha, 0.4, rng, f"M{k}")], settings)
        truth = _truth(mu, alpha, 0.4)
        for f in res.constrained:
            for q, v in truth.items():
                iv = f.uncertainty.intervals[q]
                hits.setdefault(q, []).append(iv.lo <= v <= iv.hi)
            iv = f.uncertainty.intervals["mu_s_reduced_per_mm"]
            widths.append(0.5 * (iv.hi - iv.lo) / truth["mu_s_reduced_per_mm"])
    n = len(hits["mu_per_mm"])
    assert n >= 3 * COVERAGE_MEASUREMENTS
    lower = CONFIDENCE - 2 * np.sqrt(CONFIDENCE * (1 - CONFIDENCE) / n)
    for q, h in hits.items():
        assert np.mean(h) >= lower, (q, np.mean(h), lower)
    assert np.median(widths) < MAX_MEDIAN_HALF_WIDTH, np.median(widths)


def test_noise_is_never_zero():
    """A profile without sd, an exactly flat one and one whose sd is zero all reach the fit with a
    positive noise: the estimate from the profile itself, or the floor fit.interval.min_sigma."""
    d, p = _small_dictionary()
    settings = _settings()
    flat = np.full((2, 3, 200), 0.3)
    for sd in (None, np.zeros_like(flat)):
        m = Profiles(material="F", thickness_mm=(0.5, 1.0), values=flat, x_mm=d.x_mm, stderr=sd, bands=("R", "G", "B"))
        sigma = measurement_sigma(m, p, settings.interval.min_sigma)
        assert np.all(sigma >= settings.interval.min_sigma)
    rng = np.random.default_rng(1)
    m = _measure(d, 4.0, 0.9, 0.4, rng, sd_given=False)
    sigma = measurement_sigma(m, p, settings.interval.min_sigma)
    assert np.all(sigma > 0)
    # the wavelet estimate from the profile itself is about the noise that was added
    true_sd = MEASUREMENT_REL_SD * np.sqrt(np.clip(clean_measurement_profiles(d, 4.0, 0.9, 0.4), 1e-4, None)) + 1e-4
    assert 0.5 < np.median(sigma / true_sd) < 1.5
    data = channel_data(p, 0, np.array([0, 1]), flat[:, 0], sigma[:, 0], 1.0, 0)
    assert np.all(np.isfinite(data.weights)) and np.all(data.weights > 0)
    clean = make_dictionary(**small_grid(), seed=3, rel_stderr=0.0)
    exact = prepare_dictionary(
        clean.records,
        t_mm=clean.t_mm,
        g=clean.g,
        mu_per_mm=clean.mu_per_mm,
        alpha=clean.alpha,
        channel=clean.channel,
        x_mm=clean.x_mm,
        gradient=settings.gradient,
    )
    with pytest.raises(ValueError, match="noise of a measured profile is zero"):
        channel_data(exact, 0, np.array([0, 1]), flat[:, 0], np.zeros((2, 200)), 1.0, 0)


def test_status_reasons():
    d, p = _small_dictionary()
    rng = np.random.default_rng(5)
    fixed = {"g": {"mode": "fixed", "value": 0.4}}
    # an absorbing channel: mu is not determined
    res = fit_measurements(
        p,
        [_measure(d, 12.0, 0.05, 0.4, rng, "absorbing"), _measure(d, 4.0, 0.9, 0.4, rng, "good")],
        _settings(gamma={"mode": "fixed", "value": 1.0}, **fixed),
    )
    by = {(f.material, f.channel): f for f in res.constrained}
    assert "flat_mu" in by[("absorbing", "G")].status
    assert by[("good", "G")].status == ("ok",), by[("good", "G")].status
    # gamma pinned to an end of its range (the profiles need 0.7): a warning on every channel
    m = _measure(d, 4.0, 0.9, 0.4, rng)
    bright = Profiles(
        material="bright",
        thickness_mm=m.thickness_mm,
        values=m.values / 0.7,
        x_mm=m.x_mm,
        stderr=m.stderr / 0.7,
        bands=m.bands,
    )
    res = fit_measurements(p, [bright], _settings(gamma={"min": 0.8, "max": 1.0, "step": 0.01}, **fixed))
    assert res.gamma == pytest.approx(0.8)
    assert res.gamma_at_bound and all("gamma_at_bound" in f.status for f in res.constrained)
    # a profile the dictionary cannot explain (a bump the setup does not make): a poor fit
    m = _measure(d, 4.0, 0.9, 0.4, rng)
    bump = m.values + 0.05 * np.exp(-(((d.x_mm - 2.0) / 0.3) ** 2))
    bad = Profiles(
        material="bump", thickness_mm=m.thickness_mm, values=bump, x_mm=m.x_mm, stderr=m.stderr, bands=m.bands
    )
    res = fit_measurements(p, [bad], _settings(gamma={"mode": "fixed", "value": 1.0}, **fixed))
    assert all("poor_fit" in f.status for f in res.constrained)
    assert all(f.uncertainty.birge > 4 for f in res.constrained)
    # a medium beyond the grid's largest mu
    res = fit_measurements(
        p, [_measure(d, 26.0, 0.95, 0.4, rng, "dense")], _settings(gamma={"mode": "fixed", "value": 1.0}, **fixed)
    )
    assert any("interval_at_grid_edge" in f.status for f in res.constrained)
    # reasons found before the fit travel into the status
    res = fit_measurements(
        p,
        [_measure(d, 4.0, 0.9, 0.4, rng, "M")],
        _settings(gamma={"mode": "fixed", "value": 1.0}, **fixed),
        extra_status={("M", "B"): ("captures_disagree",)},
    )
    assert [f.status for f in res.constrained if f.channel == "B"] == [("captures_disagree",)]
    # as do the channels whose captures disagreed, carried by the measurement itself
    m = _measure(d, 4.0, 0.9, 0.4, rng, "M")
    m = dataclasses.replace(m, disagreeing=(("G",),) + ((),) * (len(m.thickness_mm) - 1))
    res = fit_measurements(p, [m], _settings(gamma={"mode": "fixed", "value": 1.0}, **fixed))
    assert [f.channel for f in res.constrained if "captures_disagree" in f.status] == ["G"]


def test_anisotropy_per_material():
    """Two materials whose g differ: Eq. 4 within each material recovers each g, where one shared g
    cannot; the intervals of the shared g range over its uncertainty."""
    d, p = _small_dictionary()
    rng = np.random.default_rng(9)
    ms = [_measure(d, 6.0, 0.95, 0.2, rng, "low_g"), _measure(d, 6.0, 0.95, 0.6, rng, "high_g")]
    per = fit_measurements(p, ms, _settings(gamma={"mode": "fixed", "value": 1.0}, g={"mode": "per_material"}))
    got = {f.material: f.medium.g for f in per.constrained}
    assert got == {"low_g": 0.2, "high_g": 0.6}
    assert set(per.g_objective_by_material) == {"low_g", "high_g"}
    for f in per.constrained:
        u = f.uncertainty
        assert u.intervals["g"].lo <= f.medium.g <= u.intervals["g"].hi
    shared = fit_measurements(p, ms, _settings(gamma={"mode": "fixed", "value": 1.0}))
    assert len({f.medium.g for f in shared.constrained}) == 1
    assert shared.g_lo <= shared.g_selected <= shared.g_hi


def test_refined_estimate_is_closer_than_the_grid_record():
    d, p = _small_dictionary()
    rng = np.random.default_rng(3)
    settings = _settings(gamma={"mode": "fixed", "value": 1.0}, g={"mode": "fixed", "value": 0.4})
    err_grid, err_ref = [], []
    for _ in range(8):
        mu = float(np.exp(rng.uniform(np.log(2.0), np.log(12.0))))
        alpha = float(1 / (1 + np.exp(-rng.uniform(np.log(0.5 / 0.5), np.log(0.99 / 0.01)))))
        res = fit_measurements(p, [_measure(d, mu, alpha, 0.4, rng)], settings)
        for f in res.constrained:
            err_grid.append(abs(np.log(f.medium.mu_per_mm / mu)))
            err_ref.append(abs(np.log(f.uncertainty.refined.mu_per_mm / mu)))
    assert np.median(err_ref) < np.median(err_grid)


def test_the_g_range_restricts_the_region():
    d, p = _small_dictionary()
    rng = np.random.default_rng(4)
    m = _measure(d, 6.0, 0.95, 0.3, rng)
    res = fit_measurements(
        p,
        [m],
        _settings(gamma={"mode": "fixed", "value": 1.0}, g={"mode": "fixed", "value": 0.4}),
        g_uncertainty=(0.2, 0.4, 0.3),
    )
    for f in res.constrained:
        assert (f.uncertainty.g_lo, f.uncertainty.g_hi) == (0.2, 0.4)
        assert 0.2 - 1e-9 <= f.uncertainty.refined.g <= 0.4 + 1e-9
        assert f.uncertainty.intervals["g"].lo >= 0.2 - 1e-9 and f.uncertainty.intervals["g"].hi <= 0.4 + 1e-9


def test_one_user_profile_is_judged_like_two_captures():
    """The same data given as two captures (combined, their standard error of the mean) and as one
    user profile per thickness without uncertainty columns (its noise estimated from the profile
    itself): the same status on every channel, and intervals alike (mu_s' ends within 25 %)."""
    from stepedge.capture.combine import combine_captures
    from stepedge.capture.profile import ExtractedProfile

    d, p = _small_dictionary()
    rng = np.random.default_rng(12)
    settings = _settings(gamma={"mode": "fixed", "value": 1.0}, g={"mode": "fixed", "value": 0.4})
    compared = 0
    for mu, alpha in ((3.3, 0.93), (7.7, 0.985), (5.2, 0.45), (2.2, 0.996)):
        clean = clean_measurement_profiles(d, mu, alpha, 0.4)  # (t, c, px)
        sd = MEASUREMENT_REL_SD * np.sqrt(np.clip(clean, 1e-4, None)) + MEASUREMENT_FLOOR
        combined = []
        for j, t in enumerate(d.t_mm):
            caps = [
                ExtractedProfile(
                    x_mm=d.x_mm,
                    values=(clean[j] + sd[j] * rng.standard_normal(sd[j].shape)).T,
                    stderr=np.zeros_like(clean[j].T),
                    edge=None,
                    pixel_pitch_um=float("nan"),
                )
                for _ in range(2)
            ]
            combined.append(combine_captures(caps, float(t), sd="sem", smoothing_px=10))
        profiles = np.stack([c.values.T for c in combined])
        as_captures = Profiles(
            material="M",
            thickness_mm=tuple(float(t) for t in d.t_mm),
            values=profiles,
            x_mm=d.x_mm,
            stderr=np.stack([c.stderr.T for c in combined]),
            bands=("R", "G", "B"),
        )
        as_user = Profiles(
            material="M",
            thickness_mm=as_captures.thickness_mm,
            values=profiles,
            x_mm=d.x_mm,
            stderr=None,
            bands=("R", "G", "B"),
        )
        a = fit_measurements(p, [as_captures], settings)
        b = fit_measurements(p, [as_user], settings)
        for fa, fb in zip(a.constrained, b.constrained):
            assert fa.status == fb.status, (mu, alpha, fa.channel, fa.status, fb.status)
            ia, ib = fa.uncertainty.intervals["mu_s_reduced_per_mm"], fb.uncertainty.intervals["mu_s_reduced_per_mm"]
            assert abs(np.log(ia.lo / ib.lo)) < np.log(1.25) and abs(np.log(ia.hi / ib.hi)) < np.log(1.25), (
                mu,
                alpha,
                fa.channel,
                ia,
                ib,
            )
            compared += 1
    assert compared == 12
