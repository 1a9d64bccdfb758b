"""The chart fit (stepedge.fit.chart): an absorbing channel the step edge leaves flat in mu, fitted with
a printed chart's patches (their reflectance factors from the real patch table at the true mixtures,
with noise), holds the truth in its intervals and is narrower than the step edge alone."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import tiny_data
from synthetic_dictionary import clean_measurement_profiles, small_prepared

from stepedge.config import load_config
from stepedge.fit.chart import FROM_CHART, ChartChannel, ChartPatch, chart_chi2, fit_band_from_chart, predict_patches
from stepedge.fit.chi2 import channel_data, grid_chi2
from stepedge.medium import Medium
from stepedge.render.chart import render_chart_table

G = 0.4
#: an absorbing material (flat in mu through 0.5 and 1 mm) and a white one the step edge resolves
TRUTH = Medium(mu_per_mm=12.0, alpha=0.25, g=G)
WHITE = Medium(mu_per_mm=5.0, alpha=0.998, g=G)
FRACTIONS = (0.0, 0.125, 0.25, 0.5, 0.75, 1.0)  # of the absorbing material, the rest white
PATCH_SD = 0.002
NOISE_SD = 0.01


@pytest.fixture(scope="module")
def table():
    cfg = load_config(tiny_data(integrator="fast", max_depth=256, threads=2))
    return render_chart_table(cfg.setup, cfg.render, (0.2, 0.4, 0.6), paths=1 << 16, passes=4)


def _measured(table, rng):
    patches = []
    for i, f in enumerate(FRACTIONS):
        fractions = {"Cyan": f, "White": 1.0 - f} if f > 0 else {"White": 1.0}
        clean = ChartPatch(f"P{i}", fractions, {"R": 0.0}, {"R": PATCH_SD})
        (value,), _ = predict_patches(table, [clean], {"Cyan": TRUTH, "White": WHITE})
        noisy = float(value[0] + PATCH_SD * rng.standard_normal())
        patches.append(ChartPatch(f"P{i}", fractions, {"R": noisy}, {"R": PATCH_SD}))
    return patches


def _edge_channel(prepared, d, rng):
    a = clean_measurement_profiles(d, TRUTH.mu_per_mm, TRUTH.alpha, TRUTH.g)[:, 0]
    a = a + NOISE_SD * rng.standard_normal(a.shape)
    sigma = np.full_like(a, NOISE_SD)
    data = channel_data(prepared, 0, np.arange(d.t_mm.size), a, sigma, 1.0, 0)
    return ChartChannel(material="Cyan", data=data)


def test_chart_resolves_a_flat_channel_and_holds_the_truth(table):
    d, prepared = small_prepared()
    rng = np.random.default_rng(5)
    channel = _edge_channel(prepared, d, rng)
    patches = _measured(table, rng)
    (fit,) = fit_band_from_chart(prepared, table, patches, "R", {"White": WHITE}, [channel], g=G, confidence=0.95)
    assert fit.status[0] == FROM_CHART
    iv = fit.uncertainty.intervals
    for q, v in (("mu_per_mm", TRUTH.mu_per_mm), ("alpha", TRUTH.alpha), ("mu_a_per_mm", TRUTH.mu_a_per_mm)):
        assert iv[q].lo <= v <= iv[q].hi, (q, v, iv[q])
    assert fit.patches == tuple(p.patch_id for p in patches[1:])  # the pure white patch has no Cyan
    # the step edge alone cannot tell: its best record at g lies far along mu, outside the chart's interval
    gi = int(np.argmin(np.abs(prepared.g - G)))
    n = prepared.mu_per_mm.size * prepared.alpha.size
    edge = grid_chi2(prepared, channel.data, gi * n + np.arange(n))
    edge_mu = float(np.repeat(prepared.mu_per_mm, prepared.alpha.size)[int(np.argmin(edge))])
    print(f"mu: the step edge's best record {edge_mu}, with the chart {iv['mu_per_mm']}")
    assert not iv["mu_per_mm"].lo <= edge_mu <= iv["mu_per_mm"].hi
    assert np.log(iv["mu_per_mm"].hi / iv["mu_per_mm"].lo) < np.log(1.25)


def test_chart_statistic_is_smallest_at_the_truth(table):
    rng = np.random.default_rng(7)
    patches = _measured(table, rng)
    media = [TRUTH, Medium(mu_per_mm=12.0, alpha=0.3, g=G), Medium(mu_per_mm=12.0, alpha=0.2, g=G)]
    chi = chart_chi2(table, patches, "R", {"Cyan": media, "White": WHITE})
    assert chi[0] < 3 * len(patches)
    assert chi[0] < chi[1] and chi[0] < chi[2]


def test_unknown_material_in_a_patch_is_refused(table):
    d, prepared = small_prepared()
    rng = np.random.default_rng(1)
    channel = _edge_channel(prepared, d, rng)
    patches = [ChartPatch("P9", {"Cyan": 0.5, "Magenta": 0.5}, {"R": 0.1}, {"R": 0.01})]
    with pytest.raises(ValueError, match=r"chart patch P9: \['Magenta'\] have no medium in band R"):
        fit_band_from_chart(prepared, table, patches, "R", {"White": WHITE}, [channel], g=G, confidence=0.95)


def test_a_patch_is_measured_in_its_window_with_the_calibration():
    from stepedge.capture.chart import measure_patch
    from stepedge.scale import ReflectanceScale

    rng = np.random.default_rng(3)
    scale = ReflectanceScale(pixel_pitch_um=50.0, gains=(0.8, 0.9, 0.7), offsets=(0.01, 0.02, 0.015))
    truth = np.array([0.12, 0.4, 0.05])
    image = np.full((60, 80, 3), 0.9)  # bright surround: a window off the patch would read it
    image[20:40, 30:50] = np.array(scale.gains) * truth + np.array(scale.offsets)
    image = image + 0.002 * rng.standard_normal(image.shape)
    p = measure_patch(
        image, patch="P1", fractions={"Cyan": 1.0}, x_px=40, y_px=30, size_px=16, scale=scale, bands=("R", "G", "B")
    )
    for c, band in enumerate("RGB"):
        assert abs(p.reflectance[band] - truth[c]) < 4 * p.sd[band]
        assert 0.5 * 0.002 / scale.gains[c] / 16 < p.sd[band] < 2 * 0.002 / scale.gains[c] / 16 * 1.5
    with pytest.raises(ValueError, match="not inside"):
        measure_patch(image, patch="P2", fractions={}, x_px=78, y_px=30, size_px=16, scale=scale, bands="RGB")


def test_the_known_media_uncertainty_is_marginalised(table):
    """Patches of a white 15 % denser in mu than the step edge's value: with that uncertainty as the
    known medium's sd, the statistic at the truth is about what the noise gives; without, far above."""
    from stepedge.fit.chart import known_jacobian

    rng = np.random.default_rng(11)
    dense = Medium(mu_per_mm=WHITE.mu_per_mm * 1.15, alpha=WHITE.alpha, g=G)
    patches = []
    for i, f in enumerate(FRACTIONS[1:]):
        fr = {"Cyan": f, "White": 1.0 - f} if f < 1 else {"Cyan": 1.0}
        (v,), _ = predict_patches(
            table, [ChartPatch(f"P{i}", fr, {"R": 0.0}, {"R": PATCH_SD})], {"Cyan": TRUTH, "White": dense}
        )
        patches.append(ChartPatch(f"P{i}", fr, {"R": float(v[0] + PATCH_SD * rng.standard_normal())}, {"R": PATCH_SD}))
    media = {"Cyan": TRUTH, "White": WHITE}
    plain = float(chart_chi2(table, patches, "R", media)[0])
    jac = known_jacobian(table, patches, {"White": WHITE}, {"White": (np.log(1.15), 0.05)}, {"Cyan": TRUTH})
    marginal = float(chart_chi2(table, patches, "R", media, jac)[0])
    print(f"chi2 at the truth: {plain:.1f} without the known medium's uncertainty, {marginal:.1f} with it")
    assert plain > 5 * len(patches)
    assert marginal < 4 * len(patches)  # 5 values: the 99.9 % point of chi-square
