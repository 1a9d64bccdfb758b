"""The camera's line spread measured on the bare reflector's edges (stepedge.capture.line_spread), its
file, and the fit's use of it (fit.blur.mode: measured)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from stepedge.capture.edge import crop_size_px
from stepedge.capture.line_spread import RESAMPLING_VARIANCE_PX2, binning_variance_mm2, profile_line_spread_mm
from stepedge.capture.profile import area_resample
from stepedge.config import CalibrationSettings, FitSettings, RecordGeometry
from stepedge.fit.blur import choose_blur
from stepedge.formats import calibration_json as cj
from stepedge.formats.sheets import load_calibration_sheet
from stepedge.pipeline.calibration import calibrate_from_sheet
from stepedge.studies.demo_data import DemoSpec

REPO = Path(__file__).resolve().parents[1]
#: standard errors a measured line spread may lie from the camera's known one
K_SE = 3.0
#: the Bayer sites' offsets across a column edge in a 2x2-binned pixel: R and B one site each, G the
#: mean of two sites a half pixel apart (variance 0.25^2)
G_PAIR_VARIANCE_PX2 = 0.25**2


def known_sigma_px(defocus_photosites: float, supersample: int = 4) -> np.ndarray:
    """The line spread the synthetic camera gives each of R, G, B, in developed pixels: its Gaussian
    defocus (on the photosite grid, half a developed pixel each), the photosite's aperture (the scene's
    supersampled box of half a pixel) and, for G, its two sites' offsets."""
    offs = (np.arange(supersample) + 0.5) / supersample - 0.5
    var = (0.5 * defocus_photosites) ** 2 + np.var(0.5 * offs)
    return np.sqrt(np.array([var, var + G_PAIR_VARIANCE_PX2, var]))


def test_the_demo_reflector_gives_the_demo_cameras_defocus():
    """The demo's bare-reflector capture (resources/demo) through the whole calibration: the channels'
    mean line spread lies within K_SE standard errors of the demo camera's known defocus."""
    spec = DemoSpec()
    sheet = load_calibration_sheet(REPO / "config" / "calibration.yaml")
    cal = calibrate_from_sheet(sheet, CalibrationSettings.from_section())
    ls = cal.line_spread
    known = known_sigma_px(spec.camera.blur_sigma_px)
    assert ls.n_segments >= 12
    mean_px, mean_se_px = np.mean(ls.sigma_px), np.sqrt(np.sum(np.square(ls.sigma_px_stderr))) / 3
    assert abs(mean_px - known.mean()) < K_SE * mean_se_px, (ls.sigma_px, ls.sigma_px_stderr, known)
    assert ls.mean_sigma_mm == pytest.approx(mean_px * spec.pixel_pitch_um / 1000, rel=0.01)
    # a 10 % error in the defocus would be seen
    assert abs(mean_px - known_sigma_px(1.1 * spec.camera.blur_sigma_px).mean()) > K_SE * mean_se_px


def test_the_calibration_json_carries_it_and_an_older_one_is_refused(tmp_path):
    sheet = load_calibration_sheet(REPO / "config" / "calibration.yaml")
    cal = calibrate_from_sheet(sheet, CalibrationSettings.from_section())
    d = cj.calibration_to_dict(cal)
    assert d["schema"] == "stepedge.calibration/4"
    sigma, se, pitch = cj.line_spread_sigma_mm(d)
    assert sigma == pytest.approx(cal.line_spread.mean_sigma_mm, abs=1e-7) and se > 0
    assert pitch == pytest.approx(cal.pitch.pixel_pitch_um, abs=1e-6)
    old = {k: v for k, v in d.items() if k != "line_spread"} | {"schema": "stepedge.calibration/3"}
    with pytest.raises(ValueError, match=r"old\.json: schema 'stepedge.calibration/3' holds no measured line spread"):
        cj.line_spread_sigma_mm(old, "old.json")


@pytest.mark.parametrize("order", [0, 1, 3])
def test_the_resampling_variance_is_what_interpolation_adds(order):
    """A Gaussian line spread sampled on pixels and resampled (map_coordinates of that order) onto grids
    at phases spread over a pixel, each value placed at its own position: averaged over the phases, its
    variance about the true centre grows by RESAMPLING_VARIANCE_PX2."""
    x = np.arange(-40, 41, dtype=np.float64)
    sigma = 1.5
    lsf = np.exp(-0.5 * (x / sigma) ** 2)
    extra = []
    for f in (np.arange(64) + 0.5) / 64:
        v = ndimage.map_coordinates(lsf, [x + 40 + f], order=order, mode="nearest")
        extra.append(np.sum((x + f) ** 2 * v) / v.sum() - sigma**2)
    assert np.mean(extra) == pytest.approx(RESAMPLING_VARIANCE_PX2.get(order, 0.0), abs=0.003), (order, extra)
    s, se = profile_line_spread_mm(0.02, 0.001, 50.0, order)
    assert s == pytest.approx(np.hypot(0.02, 0.05 * np.sqrt(RESAMPLING_VARIANCE_PX2.get(order, 0.0))))
    assert se == pytest.approx(0.001 * 0.02 / s)


@pytest.mark.parametrize("pitch_um", [50.0, 40.0, 25.0])
def test_the_binning_variance_is_what_the_profile_stage_adds(pitch_um):
    """A Gaussian line spread at the edge, sampled where the profile stage's crop samples lie (whole
    pitches from the edge, crop_size_px) and binned by its area_resample into the record's pixels:
    its variance about the edge, over the record's pixel centres, grows by binning_variance_mm2
    (1/4 px^2 with the record's pixel as wide as the photograph's)."""
    record = RecordGeometry(pixels=200, width_mm=10.0, height_mm=10.0)
    p_mm = pitch_um / 1000.0
    n = crop_size_px((record.width_mm, record.height_mm), pitch_um)[0]
    u_mm = (np.arange(n) - (n - 1) / 2) * p_mm
    sigma_mm = 0.3  # several of the grids' common periods: the phases average out
    binned = area_resample(u_mm, np.exp(-0.5 * (u_mm / sigma_mm) ** 2), record.edges_mm())
    x = record.x_mm()
    extra = np.sum(x**2 * binned) / binned.sum() - sigma_mm**2
    assert extra == pytest.approx(binning_variance_mm2(pitch_um, record), rel=0.02, abs=1e-8)
    if pitch_um == 50.0:
        assert binning_variance_mm2(pitch_um, record) == pytest.approx(0.25 * p_mm**2)
    s, _ = profile_line_spread_mm(0.02, 0.001, pitch_um, 1, record)
    assert s == pytest.approx(np.sqrt(0.02**2 + p_mm**2 / 6 + binning_variance_mm2(pitch_um, record)))


def test_measured_mode_takes_the_measurement_or_is_off():
    settings = FitSettings.from_section({"blur": {"mode": "measured"}})
    got = choose_blur(None, [], settings, (0.03, 0.001))  # the measured mode needs no records
    assert (got.mode, got.sigma_mm, got.sigma_mm_stderr) == ("measured", 0.03, 0.001)
    off = choose_blur(None, [], settings, None)  # profile input: nothing measured, no blur
    assert (off.mode, off.sigma_mm) == ("none", 0.0)
    assert FitSettings.from_section().blur.mode == "measured"
