"""The calibration's files: ``results/calibration/calibration.json`` (schema ``stepedge.calibration/4``)
and ``flat_field.npz`` (the smooth relative map, block-averaged), with the values later stages read
from them: the reflectance scale of the profiles, the reflector's albedos and the camera's line spread."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import ndimage

from stepedge.scale import ReflectanceScale

if TYPE_CHECKING:
    from stepedge.capture.calibration import Calibration, FlatField
    from stepedge.config import ReflectorAlbedos

__all__ = [
    "calibration_to_dict",
    "write_calibration_json",
    "read_calibration_json",
    "reflectance_scale",
    "reflector_albedos",
    "calibration_channels",
    "line_spread_sigma_mm",
    "CALIBRATION_SCHEMA",
    "write_flat_field_npz",
    "read_flat_field_npz",
]


#: The schema a calibration JSON is written in.
CALIBRATION_SCHEMA = "stepedge.calibration/4"


def _r(v: Any, nd: int = 6) -> Any:
    arr = np.asarray(v, float)
    return np.round(arr, nd).tolist() if arr.ndim else round(float(arr), nd)


def calibration_to_dict(cal: Calibration, albedos: ReflectorAlbedos | None = None) -> dict[str, Any]:
    """JSON-serialisable layout of a calibration (schema ``stepedge.calibration/4``; /1 named the
    reflector's albedos ``white_rgb``, ``black_rgb``, ``white_se_rgb``, ``black_se_rgb``; /3 added
    ``reflector.albedo_meaning`` and the base albedos; /4 added ``line_spread``, the camera's Gaussian
    line spread measured on the reflector's edges, per channel ``sigma_px`` and ``sigma_mm`` with
    their standard errors, and their mean ``mean_sigma_mm``, the one the fit blurs the records with,
    :mod:`stepedge.capture.line_spread`): every per-channel value in the order of
    ``channels`` (the camera's R, G, B, or the configured bands, whose reference weights
    ``reference.bands`` gives instead of ``camera_sensitivities``). ``reflector.white_albedo`` and
    ``black_albedo`` are what the calibration measured, the bare print's reflectance factor in air;
    ``albedos`` (when the dictionary takes them) gives the base albedos solved from them
    (``base_white_albedo``, ``base_black_albedo``, ``max_reachable``: the model's largest measured value),
    else those are null."""
    wp = np.asarray(cal.white_point)
    ff = cal.flat_field
    channels = list(cal.channels)
    reference: dict[str, Any] = {"checker": cal.reference_checker}
    if cal.bands is None:
        reference["camera_sensitivities"] = cal.config.camera_sensitivities
    else:
        reference["bands"] = [
            {"name": b.name, "wavelength_nm": b.wavelength_nm, "fwhm_nm": b.fwhm_nm, "weight": "gaussian x illuminant"}
            for b in cal.bands
        ]
    reference["illuminant"] = cal.config.illuminant
    reference["neutral_patches"] = list(cal.neutral_patch_names)
    white_point: dict[str, Any] = {"rgb": _r(wp)}
    if cal.bands is None:
        white_point.update({"rgb_over_g": _r(wp / wp[1]), "chromaticity_rg": _r(wp[:2] / wp.sum())})
    return {
        "schema": CALIBRATION_SCHEMA,
        "channels": channels,
        "sources": dict(cal.sources),
        "reference": reference,
        "pixel_pitch_um": _r(cal.pitch.pixel_pitch_um),
        "pitch": {
            "square_mm": cal.square_mm,
            "period_px_x": _r(cal.pitch.period_px_x),
            "period_px_y": _r(cal.pitch.period_px_y),
            "angle_deg": _r(cal.pitch.angle_deg),
            "n_lines_x": cal.pitch.n_lines_x,
            "n_lines_y": cal.pitch.n_lines_y,
        },
        "reflector": _reflector_dict(cal, albedos),
        "line_spread": _line_spread_dict(cal),
        "linearity": {
            name: {
                "gain": _r(f.gain),
                "offset": _r(f.offset),
                "free_offset": _r(f.free_offset),
                "r_squared": _r(f.r_squared, 8),
                "worst_deviation": _r(f.worst_deviation),
            }
            for name, f in zip(channels, cal.linearity, strict=True)
        },
        "neutral_patches": {
            "reference_rgb": _r(cal.neutral_reference),
            "measured_rgb": _r(cal.neutral_measured),
        },
        "white_point": white_point,
        "flat_field": {
            "source": ff.source,
            "region_px": [ff.region.x0, ff.region.y0, ff.region.x1, ff.region.y1],
            "region_mm": cal.config.flat_region_mm,
            "sigma_px": ff.sigma_px,
            "mean_abs_deviation_rgb": _r(ff.mean_abs_deviation, 8),
            "max_allowed_deviation": cal.config.flat_max_deviation,
            "relative_min_rgb": _r(np.nanmin(ff.relative, axis=(0, 1))),
            "relative_max_rgb": _r(np.nanmax(ff.relative, axis=(0, 1))),
            "iso_levels_image": list(ff.iso_levels_image),
            "iso_levels_region": list(ff.iso_levels_region),
        },
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cal.config).items()},
    }


def _line_spread_dict(cal: Calibration) -> dict[str, Any]:
    """The camera's line spread of :func:`calibration_to_dict` (:mod:`stepedge.capture.line_spread`)."""
    ls = cal.line_spread
    return {
        "method": "Gaussian edge spread fitted to the reflector's column edges (slanted edge)",
        "sigma_px": _r(ls.sigma_px),
        "sigma_px_stderr": _r(ls.sigma_px_stderr),
        "sigma_mm": _r(ls.sigma_mm, 7),
        "sigma_mm_stderr": _r(ls.sigma_mm_stderr, 7),
        "mean_sigma_mm": _r(ls.mean_sigma_mm, 7),
        "mean_sigma_mm_stderr": _r(ls.mean_sigma_mm_stderr, 7),
        "n_segments": ls.n_segments,
    }


def _reflector_dict(cal: Calibration, albedos: ReflectorAlbedos | None) -> dict[str, Any]:
    """The reflector's part of :func:`calibration_to_dict`: the measured albedos, and the base ones."""
    return {
        "white_albedo": _r(cal.reflector.white_albedo),
        "black_albedo": _r(cal.reflector.black_albedo),
        "white_albedo_stderr": _r(cal.reflector.white_albedo_stderr, 8),
        "black_albedo_stderr": _r(cal.reflector.black_albedo_stderr, 8),
        "n_white_px": cal.reflector.n_white,
        "n_black_px": cal.reflector.n_black,
        "albedo_meaning": "measured" if albedos is None else albedos.meaning,
        "base_white_albedo": None if albedos is None or albedos.white_base is None else list(albedos.white_base),
        "base_black_albedo": None if albedos is None or albedos.black_base is None else list(albedos.black_base),
        "max_reachable": None if albedos is None else albedos.max_reachable,
    }


def write_calibration_json(path: str | Path, cal: Calibration, albedos: ReflectorAlbedos | None = None) -> None:
    """Write :func:`calibration_to_dict` as JSON."""
    Path(path).write_text(json.dumps(calibration_to_dict(cal, albedos), indent=2))


#: The reflector's keys in a calibration JSON of schema ``stepedge.calibration/1`` -> their names since /2.
LEGACY_REFLECTOR_KEYS = {
    "white_rgb": "white_albedo",
    "black_rgb": "black_albedo",
    "white_se_rgb": "white_albedo_stderr",
    "black_se_rgb": "black_albedo_stderr",
}


def read_calibration_json(path: str | Path) -> dict[str, Any]:
    """Read a calibration JSON and check the keys the profile stage needs; one of schema
    ``stepedge.calibration/1`` has its reflector's keys renamed as they are since /2."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from exc
    for key in ("pixel_pitch_um", "linearity", "reflector"):
        if key not in d:
            raise ValueError(f"{path}: calibration lacks key {key!r}")
    if d.get("schema") == "stepedge.calibration/1" and isinstance(d["reflector"], dict):
        d["reflector"] = {LEGACY_REFLECTOR_KEYS.get(k, k): v for k, v in d["reflector"].items()}
    return d


def line_spread_sigma_mm(
    calibration: Mapping[str, Any], source: str = "calibration.json"
) -> tuple[float, float, float]:
    """The camera's line spread a calibration measured: (``mean_sigma_mm``, its standard error, the
    pixel footprint ``pixel_pitch_um`` it was measured at).

    Raises
    ------
    ValueError
        A calibration of a schema before ``stepedge.calibration/4``, which measured none: naming
        ``source``, its schema and what to do.
    """
    ls = calibration.get("line_spread")
    if not isinstance(ls, Mapping) or "mean_sigma_mm" not in ls:
        raise ValueError(
            f"{source}: schema {calibration.get('schema', 'unknown')!r} holds no measured line spread "
            f"(since {CALIBRATION_SCHEMA}): rerun the calibration, or set fit.blur.mode to 'fixed' or 'none'"
        )
    return float(ls["mean_sigma_mm"]), float(ls["mean_sigma_mm_stderr"]), float(calibration["pixel_pitch_um"])


def write_flat_field_npz(path: str | Path, ff: FlatField, step_px: int = 4) -> None:
    """Store the (smooth) relative map block-averaged by ``step_px`` (float32)."""
    path = Path(path)
    h, w, nc = ff.relative.shape
    hh, ww = (h // step_px) * step_px, (w // step_px) * step_px
    small = ff.relative[:hh, :ww].reshape(hh // step_px, step_px, ww // step_px, step_px, nc).mean(axis=(1, 3))
    np.savez_compressed(
        path,
        relative_small=small.astype(np.float32),
        step_px=step_px,
        shape=np.array([h, w]),
        region=np.array([ff.region.x0, ff.region.y0, ff.region.x1, ff.region.y1]),
    )


def read_flat_field_npz(path: str | Path) -> np.ndarray:
    """Full-resolution relative map (H, W, channels) from :func:`write_flat_field_npz`."""
    with np.load(Path(path)) as z:
        small, step, (h, w) = z["relative_small"].astype(float), int(z["step_px"]), z["shape"]
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    coords = [(yy - (step - 1) / 2) / step, (xx - (step - 1) / 2) / step]
    return np.stack(
        [ndimage.map_coordinates(small[..., c], coords, order=1, mode="nearest") for c in range(small.shape[2])],
        axis=-1,
    )


def calibration_channels(calibration: Mapping[str, Any], bands: Sequence[str] | None = None) -> tuple[str, ...]:
    """The channels of a calibration JSON dict, checked to be ``bands`` when given."""
    channels = tuple(calibration.get("channels", ("R", "G", "B")))
    if bands is not None and channels != tuple(bands):
        raise ValueError(
            f"the calibration measured the channels {list(channels)}, but bands is {list(bands)}: "
            "rerun the calibration with these bands"
        )
    return channels


def reflectance_scale(calibration: Mapping[str, Any], bands: Sequence[str] | None = None) -> ReflectanceScale:
    """The pixel footprint and neutral-patch line of a calibration JSON dict (per channel, checked to be
    ``bands`` when given)."""
    lin = calibration["linearity"]
    channels = calibration_channels(calibration, bands)
    return ReflectanceScale(
        pixel_pitch_um=float(calibration["pixel_pitch_um"]),
        gains=tuple(float(lin[c]["gain"]) for c in channels),
        offsets=tuple(float(lin[c]["offset"]) for c in channels),
    )


def reflector_albedos(
    calibration: Mapping[str, Any], bands: Sequence[str] | None = None
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(white_albedo, black_albedo) of a calibration JSON dict, checked to be one albedo in [0, 1] per channel
    (and the channels ``bands`` when given)."""
    channels = calibration_channels(calibration, bands)
    refl = calibration["reflector"]
    white = tuple(float(v) for v in refl["white_albedo"])
    black = tuple(float(v) for v in refl["black_albedo"])
    for name, albedo in (("white_albedo", white), ("black_albedo", black)):
        if len(albedo) != len(channels) or not all(0.0 <= v <= 1.0 for v in albedo):
            raise ValueError(
                f"calibration reflector.{name} must be {len(channels)} albedos in [0, 1] (channels "
                f"{list(channels)}), got {albedo}"
            )
    return white, black
