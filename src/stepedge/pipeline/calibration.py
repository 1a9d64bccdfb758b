"""Rule calibrate (paper Sect. 5.2): colour checker, flat field and bare reflector from the sheet."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from stepedge.calibration import Calibration, calibrate, detect_checker_corners
from stepedge.config import DEFAULT_BANDS, Band, CalibrationSettings, band_names, load_config
from stepedge.formats.calibration_json import calibration_to_dict, write_calibration_json, write_flat_field_npz
from stepedge.io import atomic_output
from stepedge.plots.calibration import figure_flat_field, figure_linearity
from stepedge.plots.common import save_figure
from stepedge.raw import load_raw
from stepedge.samples import CalibrationSheet, load_calibration_sheet

__all__ = ["calibrate_from_sheet", "calibrate_stage"]


def calibrate_from_sheet(sheet: CalibrationSheet, settings: CalibrationSettings,
                         bands: Sequence[Band] | None = None) -> Calibration:
    """Load the raw files a calibration sheet names and calibrate, in the camera's R, G, B or in
    ``bands`` (each raw must give as many channels: a monochrome raw for one band).

    Corner points come from the sheet (``checker_corners_px``) or, when it gives none, from
    :func:`stepedge.calibration.detect_checker_corners` (an axis-aligned chart with dark gaps between
    the patches). A ``patch_grid`` in the sheet overrides the settings' grid.
    """
    names = DEFAULT_BANDS if bands is None else band_names(bands)
    cc = load_raw(sheet.colour_checker, bands=names)
    if sheet.patch_grid is not None:
        settings = dataclasses.replace(settings, grid_rows=sheet.patch_grid[0], grid_cols=sheet.patch_grid[1])
    grid = (settings.grid_rows, settings.grid_cols)
    corners = (np.asarray(sheet.checker_corners_px, float) if sheet.checker_corners_px is not None
               else detect_checker_corners(cc.rgb, grid, source=str(sheet.colour_checker)))
    ff = load_raw(sheet.flat_field, saturation="error", bands=names)
    rf = load_raw(sheet.reflector, saturation="error", bands=names)
    return calibrate(cc.rgb, ff.rgb, rf.rgb, corners, sheet.square_mm, settings,
                     sources={"colour_checker": str(sheet.colour_checker), "flat_field": str(sheet.flat_field),
                              "reflector": str(sheet.reflector)}, bands=bands)


def calibrate_stage(config_data: Mapping[str, Any], calibration_json: str | Path, flat_field_npz: str | Path,
                    linearity_png: str | Path, flat_field_png: str | Path) -> None:
    """Rule calibrate: the calibration JSON, the flat field and the linearity and Fig. 6 figures."""
    config = load_config(config_data)
    if config.calibration_sheet_path is None:
        raise ValueError("calibration_sheet: no calibration sheet configured")
    cal = calibrate_from_sheet(load_calibration_sheet(config.calibration_sheet_path), config.calibration, config.bands)
    cal_dict = calibration_to_dict(cal)
    with atomic_output(flat_field_npz) as tmp_npz, atomic_output(calibration_json) as tmp_json:
        # np.savez appends .npz to names without it; the temporary name keeps the suffix
        write_flat_field_npz(tmp_npz, cal.flat_field)
        write_calibration_json(tmp_json, cal)
        save_figure(figure_linearity(cal_dict), linearity_png)
        save_figure(figure_flat_field(cal.flat_field.relative, cal_dict), flat_field_png)
