"""The schema is the one definition of defaults: the library's settings records agree with it."""

from __future__ import annotations

import dataclasses

from stepedge.calibration import CalibrationConfig
from stepedge.config import load_config
from stepedge.fit import FitConfig
from stepedge.profile import ProfileConfig


def _raw():
    return load_config({"samples": None, "calibration_sheet": None}).raw


def test_fit_defaults_match_schema():
    assert FitConfig.from_mapping(_raw()["fit"]) == FitConfig()


def test_calibration_defaults_match_schema():
    assert CalibrationConfig.from_mapping(_raw()["calibration"]) == CalibrationConfig()


def test_profile_defaults_match_schema():
    raw = _raw()
    rec = raw["setup"]["record"]
    got = ProfileConfig.from_mapping({**raw["profile"], "crop_mm": [rec["width_mm"], rec["height_mm"]],
                                      "record_pixels": rec["pixels"]})
    assert got == ProfileConfig()
    # every ProfileConfig field is either in the schema's profile section or taken from setup.record
    fields = {f.name for f in dataclasses.fields(ProfileConfig)}
    assert fields == set(raw["profile"]) | {"crop_mm", "record_pixels"}
