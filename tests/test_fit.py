"""Tests of the dictionary fit (Eqs. 1-4) on a small synthetic dictionary."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from synthetic_dictionary import clean_measurement_profiles, small_prepared

from stepedge.capture.profiles import Profiles
from stepedge.config import ConfigError, FitSettings, GradientSettings, load_config
from stepedge.fit.distance import profile_distance, wavelet_gradient_magnitude
from stepedge.fit.measurement import fit_measurements
from stepedge.fit.search import (
    g_objective,
    gamma_grid,
    min_objective_sweep,
    naive_min_objective_sweep,
    objective_at_gamma,
    quadratic_coefficients,
)
from stepedge.formats.profiles_csv import profiles_from_frame

GRADIENT = GradientSettings.from_section()

#: Relative L2 error allowed between the gradient estimate of a noisy step (0.5 % noise) and of the
#: same step without noise, per realisation, for edges of useful contrast (transmitted step >= 0.14).
GRADIENT_NOISE_RTOL = 0.3
#: The same, averaged over realisations.
GRADIENT_NOISE_MEAN_RTOL = 0.2
#: The estimate must beat raw central differences (off by 50-100 % here) at least this many times.
GRADIENT_GAIN_OVER_RAW = 3.0
#: Allowed random shift of the gradient centroid (the edge position) in one noise realisation: 2 px.
EDGE_SHIFT_TOL_MM = 0.1
#: Noise of the synthetic "measurements": 0.5 % of the white level, per pixel.
NOISE_SD = 0.005
#: Closed form vs straightforward evaluation.
SWEEP_RTOL = 1e-9


def _noisy(d, mu, alpha, g, seed, gamma_true=1.0, sd=NOISE_SD, name="M"):
    rng = np.random.default_rng(seed)
    p = clean_measurement_profiles(d, mu, alpha, g) / gamma_true
    p = p + sd * rng.standard_normal(p.shape)
    return _measurement(name, tuple(float(t) for t in d.t_mm), p, d.x_mm, np.full(p.shape, sd))


def _measurement(name, thickness_mm, profiles, x_mm, sd=None):
    return Profiles(
        material=name, thickness_mm=thickness_mm, values=profiles, x_mm=x_mm, stderr=sd, bands=("R", "G", "B")
    )


def _index(values, v):
    return int(np.argmin(np.abs(np.asarray(values) - v)))


def _settings(**section) -> FitSettings:
    return FitSettings.from_section(section)


def _fixed(g, gamma=1.0) -> FitSettings:
    return _settings(gamma={"mode": "fixed", "value": gamma}, g={"mode": "fixed", "value": g})


@pytest.mark.parametrize("mu,alpha,g", [(3.0, 0.9, 0.4), (6.0, 0.98, 0.2), (2.0, 0.5, 0.0), (10.0, 0.995, 0.6)])
def test_on_grid_record_recovered(mu, alpha, g):
    d, p = small_prepared()
    res = fit_measurements(p, [_noisy(d, mu, alpha, g, seed=1)], _fixed(g))
    for f in res.constrained:
        assert f.medium.g == g
        assert abs(_index(p.mu_per_mm, f.medium.mu_per_mm) - _index(p.mu_per_mm, mu)) <= 1, f
        assert abs(_index(p.alpha, f.medium.alpha) - _index(p.alpha, alpha)) <= 1, f
        assert len(f.runner_up) == 5 and f.runner_up[0].distance == f.fit_error
        assert all(a.distance <= b.distance for a, b in zip(f.runner_up, f.runner_up[1:]))


@pytest.mark.parametrize("mu,alpha,g", [(3.5, 0.85, 0.4), (5.5, 0.97, 0.2)])
def test_off_grid_recovered_at_bracketing_record_or_neighbour(mu, alpha, g):
    d, p = small_prepared()
    res = fit_measurements(p, [_noisy(d, mu, alpha, g, seed=2)], _fixed(g))
    lo_mu = np.searchsorted(p.mu_per_mm, mu) - 1
    lo_a = np.searchsorted(p.alpha, alpha) - 1
    for f in res.constrained:
        assert lo_mu - 1 <= _index(p.mu_per_mm, f.medium.mu_per_mm) <= lo_mu + 2, f
        assert lo_a - 1 <= _index(p.alpha, f.medium.alpha) <= lo_a + 2, f


def test_injected_gamma_recovered_within_one_step():
    d, p = small_prepared()
    gamma_true = 0.913
    ms = []
    for k, (ig, im, ia) in enumerate([(2, 4, 7), (2, 8, 9), (1, 2, 5)]):
        rec = np.moveaxis(d.records[:, ig, im, ia], 0, 0).astype(np.float64)  # (t, c, px)
        ms.append(_measurement(f"M{k}", tuple(d.t_mm), rec / gamma_true, d.x_mm))
    cfg = _settings(gamma={"min": 0.85, "max": 1.0, "step": 0.001})
    res = fit_measurements(p, ms, cfg)
    assert abs(res.gamma - gamma_true) <= cfg.gamma.step + 1e-12
    assert len(res.gamma_grid) == 151


def test_injected_gamma_with_noise_recovered_nearby():
    d, p = small_prepared()
    ms = [
        _noisy(d, mu, a, 0.4, seed=10 + k, gamma_true=0.9, name=f"M{k}")
        for k, (mu, a) in enumerate([(3.0, 0.9), (6.0, 0.98), (2.0, 0.8)])
    ]
    res = fit_measurements(
        p, ms, _settings(gamma={"min": 0.8, "max": 1.0, "step": 0.002}, g={"mode": "fixed", "value": 0.4})
    )
    assert abs(res.gamma - 0.9) <= 0.02


def test_gradient_estimate_is_robust_to_noise_and_does_not_shift_edge():
    d, _ = small_prepared()
    dx = float(d.x_mm[1] - d.x_mm[0])
    rng = np.random.default_rng(5)
    for mu, alpha in [(3.0, 0.9), (8.0, 0.99), (2.0, 0.8)]:
        clean = clean_measurement_profiles(d, mu, alpha, 0.4)[:, 1]  # (t, px)
        ref = wavelet_gradient_magnitude(clean, GRADIENT) / dx  # per mm
        raw_ref = np.abs(np.gradient(clean, dx, axis=-1))
        np.testing.assert_allclose(ref, raw_ref, atol=1e-9)  # noise-free profiles pass unchanged
        noisy = clean + NOISE_SD * rng.standard_normal((20,) + clean.shape)
        est = wavelet_gradient_magnitude(noisy, GRADIENT) / dx
        rel = np.linalg.norm(est - ref, axis=-1) / np.linalg.norm(ref, axis=-1)
        raw = np.linalg.norm(np.abs(np.gradient(noisy, dx, axis=-1)) - ref, axis=-1) / np.linalg.norm(ref, axis=-1)
        assert np.all(rel < GRADIENT_NOISE_RTOL), (mu, alpha, rel.max(axis=0))
        assert np.all(rel.mean(axis=0) < GRADIENT_NOISE_MEAN_RTOL), (mu, alpha, rel.mean(axis=0))
        assert np.all(raw.mean(axis=0) > GRADIENT_GAIN_OVER_RAW * rel.mean(axis=0))
    # a symmetric step: the gradient is symmetric about the edge (no shift), also after shrinkage
    x = d.x_mm
    step = 0.5 * (1 + np.tanh(x / 0.2))
    gnoisy = wavelet_gradient_magnitude(step + NOISE_SD * rng.standard_normal((64, x.size)), GRADIENT)
    centre = (gnoisy * x).sum(-1) / gnoisy.sum(-1)
    assert abs(centre.mean()) < dx / 4  # no systematic shift
    assert np.all(np.abs(centre) < EDGE_SHIFT_TOL_MM)


def test_gradient_estimator_is_positively_homogeneous():
    d, _ = small_prepared()
    p = clean_measurement_profiles(d, 3.0, 0.9, 0.4) + NOISE_SD * np.random.default_rng(0).standard_normal((2, 3, 200))
    np.testing.assert_allclose(
        wavelet_gradient_magnitude(0.87 * p, GRADIENT),
        0.87 * wavelet_gradient_magnitude(p, GRADIENT),
        rtol=1e-12,
        atol=1e-14,
    )


def test_closed_form_equals_direct_distance():
    d, p = small_prepared()
    m = _noisy(d, 4.0, 0.95, 0.2, seed=3)
    q = quadratic_coefficients(p, m)
    obj = objective_at_gamma(q, 0.93, 20.0)
    ga = wavelet_gradient_magnitude(0.93 * m.values, GRADIENT)
    for c in range(3):
        direct = sum(
            profile_distance(
                0.93 * m.values[j, c],
                p.profiles[j, c],
                lambda_=20.0,
                gradient=GRADIENT,
                grad_pa=ga[j, c],
                grad_ps=p.gradients[j, c],
            )
            for j in range(2)
        )
        np.testing.assert_allclose(obj[c], direct, rtol=SWEEP_RTOL)


def test_closed_form_gamma_sweep_equals_naive():
    d, p = small_prepared()
    gammas = gamma_grid(0.8, 1.0, 0.01)
    for k, (mu, a, g) in enumerate([(3.0, 0.9, 0.4), (12.0, 0.1, 0.0)]):
        m = _noisy(d, mu, a, g, seed=20 + k, gamma_true=0.9)
        fast = min_objective_sweep(quadratic_coefficients(p, m), gammas, 20.0, anchor_every=4)
        naive = naive_min_objective_sweep(p, m, gammas, 20.0)
        np.testing.assert_allclose(fast, naive, rtol=SWEEP_RTOL)


def test_g_objective_and_modes():
    grid = (3, 2, 2)
    obj = np.arange(24, dtype=float).reshape(2, 12)  # 2 channels
    obj[:, 5] = -1.0  # g index 1
    np.testing.assert_allclose(g_objective([obj], grid), [0 + 12, -2, 8 + 20])
    d, p = small_prepared()
    m = _noisy(d, 3.0, 0.9, 0.4, seed=4)
    sel = fit_measurements(p, [m], _settings(gamma={"mode": "fixed", "value": 1.0}))
    assert sel.g_selected == sel.g_grid[int(np.argmin(sel.g_objective))]
    assert all(f.medium.g == sel.g_selected for f in sel.constrained)
    assert all(f.fit_error >= fr.fit_error for f, fr in zip(sel.constrained, sel.free))
    free = fit_measurements(p, [m], _settings(gamma={"mode": "fixed", "value": 1.0}, g={"mode": "free"}))
    assert free.constrained == free.free


def test_flatness_flags_absorbing_channel_only():
    d, p = small_prepared()
    absorbing = _noisy(d, 10.0, 0.05, 0.4, seed=6, name="absorbing")
    good = _noisy(d, 3.0, 0.9, 0.4, seed=7, name="good")
    res = fit_measurements(p, [absorbing, good], _fixed(0.4))
    for f in res.constrained:
        if f.material == "absorbing":
            assert f.flagged and f.flatness.mu_flat, f.flatness
            # the dictionary holds only the sample's 0.5 and 1 mm: no set of its thicknesses resolves it
            assert f.flatness.resolving_thicknesses_mm == () and f.flatness.suggested_thickness_mm is None
        else:
            assert not f.flagged, f.flatness
            assert f.flatness.resolving_thicknesses_mm == (0.5, 1.0)
            assert f.flatness.suggested_thickness_mm is None


def test_settings_from_section():
    cfg = _settings(
        **{
            "lambda": 10,
            "gamma": {"mode": "fixed", "value": 0.913},
            "g": {"mode": "fixed", "value": 0.4},
            "n_runner_up": 3,
            "flat": {"noise_factor": 2.0, "axes": ["mu", "coalbedo"]},
        }
    )
    assert (
        cfg.lambda_,
        cfg.gamma.mode,
        cfg.gamma.value,
        cfg.g.mode,
        cfg.g.value,
        cfg.n_runner_up,
        cfg.flat.noise_factor,
        cfg.flat.axes,
    ) == (10.0, "fixed", 0.913, "fixed", 0.4, 3, 2.0, ("mu", "coalbedo"))
    assert FitSettings.from_section(None) == FitSettings.from_section({})
    with pytest.raises(ConfigError, match="fit.g.value"):
        load_config({"samples": None, "calibration_sheet": None, "fit": {"g": {"mode": "fixed"}}})
    with pytest.raises(ConfigError, match="fit.gamma.mode"):
        _settings(gamma={"mode": "auto"})


def test_gamma_grid_matches_paper():
    g = gamma_grid(0.8, 1.0, 0.001)
    assert g.size == 201 and g[0] == 0.8 and abs(g[-1] - 1.0) < 1e-12


def test_errors_name_material_and_problem():
    d, p = small_prepared()
    m = _noisy(d, 3.0, 0.9, 0.4, seed=8, name="Cyan")
    bad = m.values.copy()
    bad[1, 2, 17] = np.nan
    with pytest.raises(ValueError, match=r"'Cyan', thickness 1.0 mm, channel B: .*NaN"):
        fit_measurements(p, [_measurement("Cyan", m.thickness_mm, bad, m.x_mm)], _settings())
    with pytest.raises(ValueError, match=r"'Cyan': thickness 0.3 mm not in the dictionary"):
        fit_measurements(p, [_measurement("Cyan", (0.5, 0.3), m.values, m.x_mm)], _settings())
    with pytest.raises(ValueError, match=r"'Cyan': pixel grid"):
        fit_measurements(p, [_measurement("Cyan", m.thickness_mm, m.values[..., :199], m.x_mm[:199])], _settings())
    with pytest.raises(ValueError, match=r"'Cyan': pixel grid does not match"):
        fit_measurements(p, [_measurement("Cyan", m.thickness_mm, m.values, m.x_mm + 0.025)], _settings())


def test_single_thickness_and_mixed_thickness_sets():
    d, p = small_prepared()
    full = _noisy(d, 3.0, 0.9, 0.4, seed=9, name="A")
    thin = _measurement("B", (1.0,), full.values[1:], full.x_mm)
    res = fit_measurements(p, [full, thin], _fixed(0.4))
    assert {f.material for f in res.constrained} == {"A", "B"}


def test_measurement_from_frame():
    d, _ = small_prepared()
    m = _noisy(d, 3.0, 0.9, 0.4, seed=11)
    rows = []
    for j, t in enumerate(m.thickness_mm):
        for i, x in enumerate(m.x_mm):
            rows.append(
                {
                    "thickness_mm": t,
                    "x_mm": x,
                    **{c: m.values[j, k, i] for k, c in enumerate("RGB")},
                    **{f"{c}_sd": m.stderr[j, k, i] for k, c in enumerate("RGB")},
                }
            )
    back = profiles_from_frame("M", pd.DataFrame(rows).sample(frac=1.0, random_state=0))
    assert back.thickness_mm == m.thickness_mm
    np.testing.assert_array_equal(back.values, m.values)
    np.testing.assert_array_equal(back.stderr, m.stderr)


#: Realisations of the chi-square test below (each: three channels, two thicknesses).
CHI2_REALISATIONS = 8
#: Standard errors the mean chi-square per degree of freedom may lie from 1.
CHI2_K = 3.0


def test_chi2_per_dof_is_one_on_data_that_follow_the_noise_model():
    """On-grid truths with Gaussian noise of the sd the profiles carry, through the whole measurement:
    the best fits' chi-square per degree of freedom averages 1 within CHI2_K standard errors (each
    sqrt(2 / dof)); the same data with an sd 20 % too large (what a maximum of noise estimates does)
    would fall outside, and poor_fit (p < 0.001) flags none of them."""
    from stepedge.fit.measurement import poor_fit_p_value

    d, p = small_prepared()
    truths = [(3.0, 0.9, 0.4), (6.0, 0.98, 0.4), (2.0, 0.5, 0.4), (10.0, 0.995, 0.4)]
    ratios, dofs, wide = [], [], []
    for k in range(CHI2_REALISATIONS):
        mu, alpha, g = truths[k % len(truths)]
        meas = _noisy(d, mu, alpha, g, seed=100 + k)
        for f in fit_measurements(p, [meas], _fixed(g)).constrained:
            u = f.uncertainty
            ratios.append(u.chi2_min / u.dof)
            dofs.append(u.dof)
            assert "poor_fit" not in f.status and poor_fit_p_value(u.chi2_min, u.dof) > 1e-3, f
        over = dataclasses.replace(meas, stderr=1.2 * meas.stderr)
        wide += [f.uncertainty.chi2_min / f.uncertainty.dof for f in fit_measurements(p, [over], _fixed(g)).constrained]
    se = np.sqrt(np.mean(2.0 / np.asarray(dofs)) / len(ratios))
    assert abs(np.mean(ratios) - 1.0) < CHI2_K * se, (np.mean(ratios), se)
    assert abs(np.mean(wide) - 1.0) > CHI2_K * se, (np.mean(wide), se)


def test_poor_fit_follows_the_chi2_distribution():
    from scipy import stats

    from stepedge.fit.measurement import poor_fit_p_value

    assert poor_fit_p_value(400.0, 400) == pytest.approx(stats.chi2.sf(400.0, 400))
    # at 400 degrees of freedom p = 0.001 lies near 1.23 times them, at 10 near 3
    assert poor_fit_p_value(1.2 * 400, 400) > 1e-3 > poor_fit_p_value(1.26 * 400, 400)
    assert poor_fit_p_value(2.9 * 10, 10) > 1e-3 > poor_fit_p_value(3.1 * 10, 10)
