"""Rule calibrate (paper Sect. 5.2): colour checker, flat field and bare reflector from the sheet."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from stepedge.capture.calibration import Calibration, calibrate, detect_checker_corners
from stepedge.capture.raw import load_raw
from stepedge.config import (
    DEFAULT_BANDS,
    Band,
    CalibrationSettings,
    ReflectorAlbedos,
    Setup,
    band_names,
    load_config,
)
from stepedge.formats.calibration_json import calibration_to_dict, write_calibration_json, write_flat_field_npz
from stepedge.formats.reflector_response import read_reflector_response
from stepedge.formats.sheets import CalibrationSheet, load_calibration_sheet
from stepedge.io import atomic_output
from stepedge.plots.calibration import figure_flat_field, figure_linearity
from stepedge.plots.common import save_figure
from stepedge.render.bare_print import solve_reflector

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["calibrate_from_sheet", "calibrated_albedos", "calibrate_stage"]


def calibrate_from_sheet(
    sheet: CalibrationSheet, settings: CalibrationSettings, bands: Sequence[Band] | None = None
) -> Calibration:
    """Load the raw files a calibration sheet names and calibrate, in the camera's R, G, B or in
    ``bands``: one raw giving every band (a colour raw for R, G, B, a monochrome raw for one band), or
    one monochrome raw per band, stacked into one image of a channel per band.

    Corner points come from the sheet (``checker_corners_px``) or, when it gives none, from
    :func:`stepedge.capture.calibration.detect_checker_corners` (an axis-aligned chart with dark gaps between
    the patches). A ``patch_grid`` in the sheet overrides the settings' grid.
    """
    names = DEFAULT_BANDS if bands is None else band_names(bands)
    cc = _image(sheet, "colour_checker", names)
    if sheet.patch_grid is not None:
        settings = dataclasses.replace(settings, grid_rows=sheet.patch_grid[0], grid_cols=sheet.patch_grid[1])
    grid = (settings.grid_rows, settings.grid_cols)
    corners = (
        np.asarray(sheet.checker_corners_px, float)
        if sheet.checker_corners_px is not None
        else detect_checker_corners(cc, grid, source=str(sheet.files("colour_checker")[0]))
    )
    ff = _image(sheet, "flat_field", names, saturation="error")
    rf, offsets = _image_and_offsets(sheet, "reflector", names, saturation="error")
    sources = {k: ", ".join(map(str, sheet.files(k))) for k in ("colour_checker", "flat_field", "reflector")}
    return calibrate(
        cc, ff, rf, corners, sheet.square_mm, settings, sources=sources, bands=bands, channel_offsets_px=offsets
    )


def _image(sheet: CalibrationSheet, key: str, bands: Sequence[str], **kw: Any) -> np.ndarray:
    """One calibration image with a channel per band: the one raw, or the bands' monochrome raws stacked
    (the same size each)."""
    return _image_and_offsets(sheet, key, bands, **kw)[0]


def _image_and_offsets(
    sheet: CalibrationSheet, key: str, bands: Sequence[str], **kw: Any
) -> tuple[np.ndarray, tuple[tuple[float, float], ...]]:
    """:func:`_image` and each channel's sampling offset in its binned pixel (a colour raw's Bayer sites;
    none for monochrome raws, whose pixels bin all four photosites)."""
    files = sheet.files(key)
    if len(files) == 1:
        raw = load_raw(files[0], bands=bands, **kw)
        offsets = tuple(raw.channel_offsets_px)
        return raw.image, offsets if len(offsets) == raw.image.shape[2] else ((0.0, 0.0),) * raw.image.shape[2]
    images = [load_raw(f, bands=[b], **kw).image for f, b in zip(files, bands, strict=True)]
    for f, img in zip(files[1:], images[1:]):
        if img.shape != images[0].shape:
            raise ValueError(
                f"{sheet.path}: {key}: {f} is {img.shape[1]}x{img.shape[0]} px, {files[0]} "
                f"{images[0].shape[1]}x{images[0].shape[0]} px: the bands' images must be of one size"
            )
    return np.concatenate(images, axis=2), ((0.0, 0.0),) * len(images)


def calibrated_albedos(
    cal: Calibration, reflector: dict[str, Any] | None, response_json: str | None, *, source: str
) -> ReflectorAlbedos | None:
    """The calibrated albedos in both meanings when the dictionary takes them (``reflector``: the config's
    ``setup.reflector`` section, else None): a glossy print's base solved through the bare print's
    response in air (``response_json``), which refuses a value beyond the model's reach naming
    ``source``."""
    if reflector is None:
        return None
    refl = Setup.from_section({"reflector": {**reflector, "albedo_source": "config"}}).reflector
    # the values as the JSON records them (6 decimals), which the dictionary's stages solve again
    refl = dataclasses.replace(
        refl,
        white_albedo=tuple(np.round(np.asarray(cal.reflector.white_albedo, float), 6).tolist()),
        black_albedo=tuple(np.round(np.asarray(cal.reflector.black_albedo, float), 6).tolist()),
    )
    given = refl.given_albedos()
    if given.solved:
        return given
    if response_json is None:
        raise ValueError("calibrate: a glossy reflector's base albedos need the bare print's response (input)")
    return solve_reflector(given, read_reflector_response(response_json), cal.channels, what=f"{source}: reflector.")


def calibrate_stage(rule: Rule) -> None:
    """Rule calibrate: the calibration JSON (``output["calibration"]``), the flat field (``flat_field``) and
    the linearity and Fig. 6 figures (``linearity``, ``flat_field_figure``), together or not at all. When
    the dictionary takes the reflector's albedos from it (``params["reflector"]``), the JSON records the
    base albedos solved from them (through ``input["response"]`` for a glossy print), and a value the
    model cannot reach stops the job, before any render job."""
    config = load_config(rule.params["config"])
    if config.calibration_sheet_path is None:
        raise ValueError("calibration_sheet: no calibration sheet configured")
    sheet = load_calibration_sheet(config.calibration_sheet_path, bands=band_names(config.bands))
    cal = calibrate_from_sheet(sheet, config.calibration, config.bands)
    albedos = calibrated_albedos(
        cal,
        rule.params.get("reflector"),
        rule.path("response"),
        source=f"the calibration of {sheet.path}",
    )
    cal_dict = calibration_to_dict(cal, albedos)
    out = rule.output
    with atomic_output(out["flat_field"]) as tmp_npz, atomic_output(out["calibration"]) as tmp_json:
        # np.savez appends .npz to names without it; the temporary name keeps the suffix
        write_flat_field_npz(tmp_npz, cal.flat_field)
        write_calibration_json(tmp_json, cal, albedos)
        save_figure(figure_linearity(cal_dict), out["linearity"])
        save_figure(figure_flat_field(cal.flat_field.relative, cal_dict), out["flat_field_figure"])
