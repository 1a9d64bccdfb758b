"""The camera's line spread (stepedge.fit.blur): a Gaussian applied to every record, chosen from the data
like gamma; recovered from blurred profiles, zero for profiles without blur."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import erf
from synthetic_dictionary import clean_measurement_profiles, make_dictionary, small_grid

from stepedge.capture.profiles import Profiles
from stepedge.config import FitSettings
from stepedge.fit.blur import blur_estimate, blur_records, choose_blur
from stepedge.fit.measurement import fit_measurements
from stepedge.fit.search import prepare_dictionary

SIGMA_MM = 0.04
MEAS_REL_SD = 0.002


def _settings(**section) -> FitSettings:
    return FitSettings.from_section(section)


def _prepare(d, sigma_mm=0.0):
    return prepare_dictionary(
        blur_records(d.records, sigma_mm, float(d.x_mm[1] - d.x_mm[0])),
        t_mm=d.t_mm,
        g=d.g,
        mu_per_mm=d.mu_per_mm,
        alpha=d.alpha,
        channel=d.channel,
        x_mm=d.x_mm,
        stderr=d.stderr,
        error_cov=d.error_cov,
        error_sharing="path_set",
        gradient=_settings().gradient,
        derivative_blur_mm=sigma_mm,
        unblurred=d.records,
    )


@pytest.fixture(scope="module")
def dictionary():
    return make_dictionary(**small_grid(), seed=7, lowrank=True, common="path_set", rel_stderr=0.0005)


def _measurements(d, sigma_mm, rng):
    """Three materials, one with sharp edges (little scattering), at grid media, seen through a camera
    whose line spread has sd ``sigma_mm``."""
    out = []
    for name, (mu, alpha) in {"sharp": (1.5, 0.5), "milky": (8.0, 0.99), "grey": (5.0, 0.35)}.items():
        clean = blur_records(clean_measurement_profiles(d, mu, alpha, 0.4), sigma_mm, float(d.x_mm[1] - d.x_mm[0]))
        sd = MEAS_REL_SD * np.sqrt(np.clip(clean, 1e-4, None)) + 1e-4
        out.append(
            Profiles(
                material=name,
                thickness_mm=tuple(float(t) for t in d.t_mm),
                values=clean + sd * rng.standard_normal(clean.shape),
                x_mm=d.x_mm,
                stderr=sd,
                bands=("R", "G", "B"),
            )
        )
    return out


def test_blur_records_is_a_gaussian_of_the_stated_sd():
    x = (np.arange(400) - 199.5) * 0.01
    step = (x > 0).astype(float)
    out = blur_records(step[None], 0.05, 0.01)[0]
    np.testing.assert_allclose(out, 0.5 * (1 + erf(x / (np.sqrt(2) * 0.05))), atol=2e-3)
    assert blur_records(step, 0.0, 0.01) is step
    with pytest.raises(ValueError, match="fit.blur"):
        blur_records(step, -0.01, 0.01)


def test_the_line_spread_is_recovered_from_blurred_profiles(dictionary):
    d = dictionary
    p = _prepare(d)
    settings = _settings(
        gamma={"mode": "fixed", "value": 1.0}, blur={"mode": "search", "max_mm": 0.08, "step_mm": 0.005}
    )
    rng = np.random.default_rng(1)
    blurred = choose_blur(p, _measurements(d, SIGMA_MM, rng), settings)
    assert blurred.mode == "search" and abs(blurred.sigma_mm - SIGMA_MM) <= 0.005, blurred
    sharp = choose_blur(p, _measurements(d, 0.0, rng), settings)
    assert sharp.sigma_mm <= 0.005, sharp
    assert choose_blur(p, [], _settings(blur={"mode": "fixed", "sigma_mm": 0.02})).sigma_mm == 0.02
    assert choose_blur(p, [], _settings(blur={"mode": "none"})).sigma_mm == 0.0


def test_blurred_records_explain_blurred_profiles(dictionary):
    """Without the line spread the sharp material's best fit is well above its noise; with the records
    blurred by the recovered sd it is explained by the noise and its intervals hold the truth."""
    d = dictionary
    rng = np.random.default_rng(2)
    meas = _measurements(d, SIGMA_MM, rng)[:1]
    settings = _settings(gamma={"mode": "fixed", "value": 1.0}, g={"mode": "fixed", "value": 0.4})
    plain = fit_measurements(_prepare(d), meas, settings)
    assert max(f.uncertainty.birge for f in plain.constrained) > 2
    fitted = fit_measurements(_prepare(d, SIGMA_MM), meas, settings)
    for f in fitted.constrained:
        assert f.uncertainty.birge < 1.5, f
        iv = f.uncertainty.intervals
        assert iv["mu_per_mm"].lo <= 1.5 * (1 + 1e-9) and iv["mu_per_mm"].hi >= 1.5 * (1 - 1e-9), f
        assert iv["alpha"].lo <= 0.5 + 1e-9 and iv["alpha"].hi >= 0.5 - 1e-9, f


def test_the_line_spreads_interval_is_the_statistics_profile_interval():
    grid = np.arange(0.0, 0.0801, 0.0005)
    curve = ((grid - 0.021) / 0.002) ** 2 + 7.0  # a chi-square with sd 0.002 about 0.021
    sd, lo, hi = blur_estimate("search", 0.021, grid, curve)
    assert sd == pytest.approx(0.002, rel=0.01) and lo == pytest.approx(0.021 - 1.96 * 0.002, rel=0.01)
    assert hi == pytest.approx(0.021 + 1.96 * 0.002, rel=0.01)
    flat = np.array([0.22, 0.22, 0.22, 0.0, 12.7, 92.5, 233.5])  # no blur is as good as a third of a pixel
    sd, lo, hi = blur_estimate("search", 0.015, np.arange(7) * 0.005, flat)
    assert lo == 0.0 and 0.015 < hi < 0.02 and sd == pytest.approx(hi / (2 * 1.959964), rel=1e-5)
    assert blur_estimate("measured", 0.02, stderr_mm=0.0004) == pytest.approx((0.0004, 0.02 - 1.959964 * 0.0004,
                                                                               0.02 + 1.959964 * 0.0004))  # fmt: skip
    assert blur_estimate("measured", 0.001, stderr_mm=0.01)[1] == 0.0  # an sd is never negative
    assert blur_estimate("fixed", 0.02) is None and blur_estimate("none", 0.0) is None


def test_the_searched_line_spread_lies_within_its_sd_of_the_truth(dictionary):
    """Five draws of the three materials' noise: the camera's line spread lies in the searched one's interval."""
    d = dictionary
    p = _prepare(d)
    settings = _settings(
        gamma={"mode": "fixed", "value": 1.0}, blur={"mode": "search", "max_mm": 0.08, "step_mm": 0.005}
    )
    for seed in range(5):
        blur = choose_blur(p, _measurements(d, SIGMA_MM, np.random.default_rng(100 + seed)), settings)
        sd, lo, hi = blur_estimate(blur.mode, blur.sigma_mm, blur.grid_mm, blur.objective)
        assert lo <= SIGMA_MM <= hi and sd > 0, (seed, blur.sigma_mm, lo, hi)


def test_the_line_spreads_column_is_the_records_derivative_and_widens_the_intervals(dictionary):
    """The budget's ``blur`` column is d(record)/d(sigma) times the sd, as a finer central difference
    of the blurred records gives it; with it no interval narrows, and profiles seen through a wider line
    spread than the records were blurred with are explained better (a smaller Birge ratio)."""
    from stepedge.fit.budget import global_columns

    d = dictionary
    dx = float(d.x_mm[1] - d.x_mm[0])
    p = _prepare(d, SIGMA_MM)
    (meas,) = _measurements(d, SIGMA_MM, np.random.default_rng(3))[:1]
    ref = int(np.ravel_multi_index((1, 1, 2), p.grid_shape))  # (g, mu, alpha)
    t_idx = np.arange(len(d.t_mm))
    names, cols = global_columns(p, meas, 1, t_idx, ref, None, (SIGMA_MM, 0.004))
    assert names == ("blur",) and cols.shape == (len(t_idx), 1, p.profiles.shape[-1])
    h = 5e-4
    up, down = (blur_records(d.records.astype(np.float64), SIGMA_MM + s, dx) for s in (h, -h))
    numeric = ((up - down) / (2 * h)).reshape(len(d.t_mm), -1, *d.records.shape[-2:])[:, ref, 1] * 0.004
    scale = np.abs(numeric).max()
    assert scale > 0 and np.abs(cols[:, 0] - numeric).max() < 0.01 * scale, (np.abs(cols[:, 0] - numeric).max(), scale)
    with pytest.raises(ValueError, match="records are blurred by 0.04 mm"):
        global_columns(p, meas, 1, t_idx, ref, None, (0.03, 0.004))
    settings = _settings(gamma={"mode": "fixed", "value": 1.0}, g={"mode": "fixed", "value": 0.4})
    plain = fit_measurements(p, [meas], settings)
    blurred = fit_measurements(p, [meas], settings, line_spread_mm=(SIGMA_MM, 0.004))
    for a, b in zip(plain.constrained, blurred.constrained):
        ia, ib = a.uncertainty.intervals["mu_per_mm"], b.uncertainty.intervals["mu_per_mm"]
        assert ib.lo <= ia.lo * (1 + 1e-9) and ib.hi >= ia.hi * (1 - 1e-9), (a.channel, ia, ib)
        assert "blur" in b.uncertainty.shares and "blur" not in a.uncertainty.shares
    (wide,) = _measurements(d, 1.25 * SIGMA_MM, np.random.default_rng(3))[:1]
    plain = fit_measurements(p, [wide], settings)
    blurred = fit_measurements(p, [wide], settings, line_spread_mm=(SIGMA_MM, 0.25 * SIGMA_MM))
    birge = [(a.uncertainty.birge, b.uncertainty.birge) for a, b in zip(plain.constrained, blurred.constrained)]
    assert all(b <= a * (1 + 1e-9) for a, b in birge) and any(b < a - 0.02 for a, b in birge), birge
