"""What every stage needing the virtual setup shares: the configuration with the calibrated albedos, and
the reflector's base albedos solved from them."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from stepedge.config import Config, band_names, load_config
from stepedge.formats.calibration_json import read_calibration_json, reflector_albedos
from stepedge.formats.reflector_response import read_reflector_response
from stepedge.render.bare_print import resolve_reflector

__all__ = ["given_config", "effective_config"]


def given_config(data: Mapping[str, Any], calibration_json: str | Path | None = None) -> Config:
    """The configuration with the calibrated reflector albedos when ``albedo_source`` is calibration, as
    given (measured in air, or the base: ``setup.reflector.albedo_meaning``), not yet solved."""
    config = load_config(data)
    if config.albedo_source != "calibration":
        return config
    if calibration_json is None:
        raise ValueError("setup.reflector.albedo_source is 'calibration' but no calibration JSON was given")
    white, black = reflector_albedos(read_calibration_json(calibration_json), band_names(config.bands))
    setup = config.setup.replace_reflector(white_albedo=white, black_albedo=black)
    return dataclasses.replace(config, setup=setup, reflector_albedos=setup.reflector.given_albedos())


def effective_config(
    data: Mapping[str, Any],
    calibration_json: str | Path | None = None,
    reflector_response_json: str | Path | None = None,
) -> Config:
    """The configuration the dictionary is rendered with: the calibrated reflector albedos when
    ``albedo_source`` is calibration, and ``setup.reflector`` holding the base albedos, solved for a
    glossy print's measured ones through the bare print's response in air (``reflector_response_json``,
    the ``reflector_response`` rule's file; rendered here when not given). A Lambertian print, or a base
    given, needs none."""
    config = given_config(data, calibration_json)
    if config.reflector_albedos.solved:
        return config
    response = None if reflector_response_json is None else read_reflector_response(reflector_response_json)
    where = f"{calibration_json}: reflector." if config.albedo_source == "calibration" else None
    return resolve_reflector(config, response, what=where)
