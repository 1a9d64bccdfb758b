"""The camera's line spread (stepedge.fit.blur): a Gaussian applied to every record, chosen from the data
like gamma; recovered from blurred profiles, zero for profiles without blur."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import erf
from synthetic_dictionary import clean_measurement_profiles, make_dictionary, small_grid

from stepedge.capture.profiles import Profiles
from stepedge.config import FitSettings
from stepedge.fit.blur import blur_records, choose_blur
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
