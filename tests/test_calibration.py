"""Calibration round trips on synthetic captures."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stepedge.capture import calibration as ca
from stepedge.capture import raw
from stepedge.capture import synthetic as sy
from stepedge.config import CalibrationSettings, ConfigError
from stepedge.formats import calibration_json as cj
from stepedge.formats.sheets import load_calibration_sheet
from stepedge.pipeline.calibration import calibrate_from_sheet

SHAPE = (300, 400)
PITCH_UM = 57.0
SQUARE_MM = 2.0
WHITE = (0.985, 0.972, 0.971)
BLACK = (0.024, 0.023, 0.026)


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    cam = sy.CameraModel(vignetting=0.1, blur_sigma_px=1.0)
    rng = np.random.default_rng(11)
    corners = sy.default_checker_corners(SHAPE)
    scenes = {
        "checker": sy.colour_checker_scene(SHAPE, corners),
        "paper": sy.flat_field_scene(SHAPE),
        "board": sy.checkerboard_scene(SHAPE, PITCH_UM, SQUARE_MM, BLACK, WHITE, 0.8, (13.3, 7.1)),
    }
    paths = {k: sy.capture_to_dng(d / f"{k}.dng", s, cam, rng) for k, s in scenes.items()}
    sheet = d / "calibration.yaml"
    sheet.write_text(
        "colour_checker: checker.dng\nflat_field: paper.dng\nreflector: board.dng\n"
        f"square_mm: {SQUARE_MM}\n"
        f"checker_corners_px: {json.dumps(corners.tolist())}\n"
    )
    return d, cam, corners, paths, sheet


@pytest.fixture(scope="module")
def calibration(captures):
    _, _, _, _, sheet = captures
    return calibrate_from_sheet(load_calibration_sheet(sheet), CalibrationSettings.from_section())


def test_reflector_albedo_and_pitch(calibration):
    np.testing.assert_allclose(calibration.reflector.white_albedo, WHITE, atol=0.002)
    np.testing.assert_allclose(calibration.reflector.black_albedo, BLACK, atol=0.002)
    assert abs(calibration.pitch.pixel_pitch_um / PITCH_UM - 1) < 0.005
    assert abs(calibration.pitch.angle_deg - 0.8) < 0.3


def test_gains_are_the_sensor_gains(calibration, captures):
    cam = captures[1]
    # the flat field references the gain to the measurement region's mean vignetting
    box = calibration.flat_field.region
    yy, xx = np.mgrid[box.y0 : box.y1, box.x0 : box.x1]
    cy, cx = (SHAPE[0] - 1) / 2, (SHAPE[1] - 1) / 2
    vig = np.mean(1 - cam.vignetting * ((xx - cx) ** 2 + (yy - cy) ** 2) / (cx**2 + cy**2))
    expect = vig * np.array(cam.channel_gain_rgb) * cam.exposure_dn / (cam.white_level - cam.black_level)
    np.testing.assert_allclose(calibration.gains, expect, rtol=0.002)
    assert all(f.r_squared > 0.9999 for f in calibration.linearity)
    np.testing.assert_allclose(calibration.white_point, expect * ca.reference_patch_rgb()[18], rtol=0.01)


def test_calibration_json_layout(calibration, tmp_path):
    p = tmp_path / "cal.json"
    cj.write_calibration_json(p, calibration)
    d = cj.read_calibration_json(p)
    scale = cj.reflectance_scale(d)  # the JSON keeps 6 decimals
    assert scale.pixel_pitch_um == pytest.approx(calibration.scale.pixel_pitch_um, abs=1e-6)
    assert scale.gains == pytest.approx(calibration.scale.gains, abs=1e-6)
    white, black = cj.reflector_albedos(d)
    assert white == pytest.approx(calibration.reflector.white_albedo, abs=1e-6)
    assert black == pytest.approx(calibration.reflector.black_albedo, abs=1e-6)
    assert d["schema"] == "stepedge.calibration/4"
    assert set(d["linearity"]) == {"R", "G", "B"}
    assert set(d["linearity"]["G"]) == {"gain", "offset", "free_offset", "r_squared", "worst_deviation"}
    assert d["config"]["linearity_offset"] == "zero" and d["linearity"]["G"]["offset"] == 0.0
    assert len(d["reflector"]["white_albedo"]) == 3 and len(d["reflector"]["black_albedo"]) == 3
    assert d["flat_field"]["mean_abs_deviation_rgb"][0] < 0.01
    levels = d["flat_field"]["iso_levels_region"]
    assert np.allclose(np.diff(levels), 0.001)
    assert np.allclose(np.diff(d["flat_field"]["iso_levels_image"]), 0.01)
    assert d["pixel_pitch_um"] == pytest.approx(PITCH_UM, rel=0.005)


def test_a_schema_1_calibration_json_is_read_under_the_reflector_keys_new_names(calibration, tmp_path):
    import json

    d = cj.calibration_to_dict(calibration)
    old = dict(
        d,
        schema="stepedge.calibration/1",
        reflector={{v: k for k, v in cj.LEGACY_REFLECTOR_KEYS.items()}.get(k, k): v for k, v in d["reflector"].items()},
    )
    assert "white_rgb" in old["reflector"] and "white_albedo" not in old["reflector"]
    p = tmp_path / "old.json"
    p.write_text(json.dumps(old))
    assert cj.read_calibration_json(p)["reflector"] == d["reflector"]
    assert cj.reflector_albedos(cj.read_calibration_json(p)) == cj.reflector_albedos(d)


def test_flat_field_npz_round_trip(calibration, tmp_path):
    p = tmp_path / "ff.npz"
    cj.write_flat_field_npz(p, calibration.flat_field)
    rel = cj.read_flat_field_npz(p)
    assert rel.shape == calibration.flat_field.relative.shape
    inner = (slice(8, -8), slice(8, -8))
    np.testing.assert_allclose(rel[inner], calibration.flat_field.relative[inner], atol=5e-4)


def test_gamma_encoded_checker_is_caught(captures):
    _, _, corners, paths, _ = captures
    rgb = raw.load_raw(paths["checker"]).image
    centres = ca.patch_grid_centres(corners)
    meas = ca.measure_patches(np.clip(rgb, 0, None) ** (1 / 2.2), centres, 8)
    idx = list(ca.NEUTRAL_INDICES)
    fits = ca.fit_linearity(meas.mean[idx], ca.reference_patch_rgb()[idx])
    with pytest.raises(ValueError, match=r"checker\.png: camera response is not linear"):
        ca.check_linearity(fits, source="checker.png")
    lin = ca.fit_linearity(ca.measure_patches(rgb, centres, 8).mean[idx], ca.reference_patch_rgb()[idx])
    ca.check_linearity(lin)  # linear: no error, no warning


def test_linearity_offset_modes():
    """'zero' puts the line through the origin and reports a pedestal as free_offset; 'fit' subtracts it."""
    ref = ca.reference_patch_rgb()[list(ca.NEUTRAL_INDICES)]
    pedestal = np.array([0.002, -0.001, 0.0])
    meas = 0.5 * ref + pedestal
    zero = ca.fit_linearity(meas, ref)
    fitted = ca.fit_linearity(meas, ref, "fit")
    for c in range(3):
        assert zero[c].offset == 0.0
        assert zero[c].free_offset == pytest.approx(pedestal[c] / 0.5, abs=1e-12)
        assert fitted[c].gain == pytest.approx(0.5, rel=1e-12)
        assert fitted[c].offset == pytest.approx(pedestal[c], abs=1e-12)
    # a clean linear response gives the exact gain through the origin
    exact = ca.fit_linearity(0.5 * ref, ref)
    assert [f.gain for f in exact] == pytest.approx([0.5] * 3, rel=1e-12)
    assert all(abs(f.free_offset) < 1e-12 for f in exact)
    # the pedestal shows in the through-origin fit's worst deviation (its residuals)
    assert zero[0].worst_deviation > 0.5 * abs(pedestal[0]) / 0.5
    with pytest.raises(ValueError, match="offset_mode 'none'"):
        ca.fit_linearity(meas, ref, "none")
    with pytest.raises(ConfigError, match="calibration.linearity_offset: 'none' is not one of"):
        CalibrationSettings.from_section({"linearity_offset": "none"})


def test_mildly_nonlinear_warns():
    ref = ca.reference_patch_rgb()[list(ca.NEUTRAL_INDICES)]
    meas = 0.5 * ref**0.97
    fits = ca.fit_linearity(meas, ref)
    with pytest.warns(UserWarning, match="deviates from linear"):
        ca.check_linearity(fits, warn_deviation=0.002, max_deviation=0.5, min_r_squared=0.9)


def test_saturated_checker_is_caught(tmp_path):
    cam = sy.CameraModel(exposure_dn=30000)
    corners = sy.default_checker_corners(SHAPE)
    rng = np.random.default_rng(5)
    cc = sy.capture_to_dng(tmp_path / "hot.dng", sy.colour_checker_scene(SHAPE, corners), cam, rng)
    ff = raw.load_raw(sy.capture_to_dng(tmp_path / "f.dng", sy.flat_field_scene(SHAPE, 0.4), cam, rng)).image
    board = sy.checkerboard_scene(SHAPE, PITCH_UM, SQUARE_MM, BLACK, (0.45,) * 3)
    rf = raw.load_raw(sy.capture_to_dng(tmp_path / "b.dng", board, cam, rng)).image
    with pytest.raises(ValueError, match=r"hot\.dng: saturated.*white 9\.5"):
        ca.calibrate(
            raw.load_raw(cc).image,
            ff,
            rf,
            corners,
            SQUARE_MM,
            CalibrationSettings.from_section(),
            sources={"colour_checker": str(cc)},
        )


def test_flat_field_failing_uniformity(tmp_path):
    cam = sy.CameraModel(vignetting=0.6)
    p = sy.capture_to_dng(tmp_path / "uneven.dng", sy.flat_field_scene(SHAPE), cam, np.random.default_rng(6))
    rgb = raw.load_raw(p).image
    ff = ca.flat_field_map(rgb, ca.centred_box(rgb.shape, 250), 8.0, source=str(p))
    assert max(ff.mean_abs_deviation) > 0.01
    with pytest.raises(ValueError, match=r"uneven\.dng: illumination not uniform"):
        ca.check_flat_field(ff, 0.01)


@pytest.mark.parametrize("angle_deg", [-2.0, 0.0, 1.5])
def test_pitch_over_rotation(angle_deg):
    pitch, square = 40.0, 1.5
    scene = sy.checkerboard_scene((150, 200), pitch, square, angle_deg=angle_deg, origin_px=(5.5, 3.2), supersample=3)
    m = sy.render_mosaic(scene, sy.CameraModel(blur_sigma_px=1.0), np.random.default_rng(7))
    rgb, _ = raw.bin_bayer(raw.normalise_mosaic(m, 512, 16383), "RGGB")
    est = ca.estimate_pixel_pitch(rgb, square)
    assert abs(est.pixel_pitch_um / pitch - 1) < 0.005


def test_patch_centres_from_corners():
    corners = np.array([[10, 20], [110, 20], [110, 80], [10, 80]], float)
    c = ca.patch_grid_centres(corners)
    assert c.shape == (24, 2)
    np.testing.assert_allclose(c[1], [30, 20])
    np.testing.assert_allclose(c[6], [10, 40])


def test_checker_corners_are_detected_automatically():
    from stepedge.capture import synthetic as sy
    from stepedge.capture.calibration import detect_checker_corners

    for shape in [(300, 280), (240, 400)]:
        corners = sy.default_checker_corners(shape, margin=0.17)
        scene = sy.colour_checker_scene(shape, corners)
        rgb = scene.reshape(shape[0], 2, shape[1], 2, 3).mean(axis=(1, 3))  # developed resolution
        found = detect_checker_corners(rgb)
        assert np.abs(found - corners).max() <= 1.0, (found, corners)
    with pytest.raises(ValueError, match=r"flat\.dng: colour checker not found automatically"):
        detect_checker_corners(np.full((100, 120, 3), 0.5), source="flat.dng")
