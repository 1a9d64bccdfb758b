"""Setup calibration (paper Sect. 5.2): linearity, flat field, reflector, pixel footprint.

Each measurement has its module (:mod:`~stepedge.capture.checker`, :mod:`~stepedge.capture.linearity`,
:mod:`~stepedge.capture.flat_field`, :mod:`~stepedge.capture.pixel_pitch`, :mod:`~stepedge.capture.reflector`);
this one runs them in order (:func:`calibrate`) and holds the result (:class:`Calibration`). Their
public names are importable from here, too.

Inputs are developed linear images (:func:`stepedge.capture.raw.load_raw`, 0 = black
level, 1 = white level):

* a colour checker (24 patches, 4 x 6): the six neutral patches are fitted
  per channel against reference reflectances, ``measured = gain * reference +
  offset``; gain/offset define the reflectance-factor scale used everywhere
  downstream (reflectance = (value - offset) / gain). By default
  (``linearity_offset: zero``) the offset is 0: the developed raw's zero is the
  black level read from the file, and an intercept fitted to six patches is
  mostly their noise, which (value - offset) / gain would add to every dark
  profile (on the demo, 2.5e-4 of the reflectance scale: a quarter of the
  level of the darkest channels). The free intercept is still fitted and
  reported (``free_offset``, in reflectance units) as a diagnostic;
  ``linearity_offset: fit`` uses it (e.g. for veiling glare). A gamma-encoded
  or otherwise non-linear image shows as a large worst deviation / low R^2.
* a flat field (white paper in the sample plane): smoothed relative-intensity
  map normalised to 1 over the measurement region; the region's mean absolute
  deviation must stay within ``flat_max_deviation`` (paper: 1 %).
* the bare checkerboard reflector: white and black reflectance factors and the
  pixel footprint from the known square size.

Reference reflectances: per-channel band averages of the "ColorChecker N Ohta"
spectra (``colour.SDS_COLOURCHECKERS``) weighted by camera sensitivity x
illuminant, default ``colour.MSDS_CAMERA_SENSITIVITIES["Nikon 5100 (NPL)"]``
and CIE D55 (the paper's lamps are 5500 K). For the near-flat neutral patches
the choice of camera barely matters (< 0.5 %). Bands other than the camera's
R, G, B (``bands``, e.g. a monochrome camera behind a filter) are weighted by a
Gaussian of the band's ``fwhm_nm`` about its ``wavelength_nm`` times the
illuminant (:func:`reference_patch_bands`); the images then have one channel
per band.

Patch locations are given as the centres of the four corner patches (top-left
= patch 1 "dark skin", top-right = patch 6 "bluish green", bottom-right =
patch 24 "black", bottom-left = patch 19 "white"), in developed pixel
coordinates (x = column, y = row); the other centres follow by homography.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stepedge.capture.checker import (
    BAND_SHAPE_NM,
    CHECKER_NAME,
    NEUTRAL_INDICES,
    PATCH_NAMES,
    PatchMeasurement,
    detect_checker_corners,
    homography,
    measure_patches,
    patch_grid_centres,
    reference_patch_bands,
    reference_patch_rgb,
)
from stepedge.capture.flat_field import Box, FlatField, apply_flat_field, centred_box, check_flat_field, flat_field_map
from stepedge.capture.line_spread import LineSpread, measure_line_spread
from stepedge.capture.linearity import (
    LINEARITY_OFFSET_MODES,
    ChannelLinearity,
    check_linearity,
    fit_linearity,
    to_reflectance,
)
from stepedge.capture.pixel_pitch import PitchEstimate, estimate_pixel_pitch
from stepedge.capture.reflector import ReflectorAlbedo, measure_reflector_albedo
from stepedge.config import DEFAULT_BANDS, Band, CalibrationSettings, band_names
from stepedge.scale import ReflectanceScale

__all__ = [
    "Box",
    "PatchMeasurement",
    "ChannelLinearity",
    "FlatField",
    "PitchEstimate",
    "ReflectorAlbedo",
    "Calibration",
    "CHECKER_NAME",
    "PATCH_NAMES",
    "NEUTRAL_INDICES",
    "reference_patch_rgb",
    "reference_patch_bands",
    "homography",
    "patch_grid_centres",
    "measure_patches",
    "fit_linearity",
    "check_linearity",
    "centred_box",
    "flat_field_map",
    "check_flat_field",
    "apply_flat_field",
    "to_reflectance",
    "estimate_pixel_pitch",
    "measure_reflector_albedo",
    "LineSpread",
    "measure_line_spread",
    "calibrate",
    "detect_checker_corners",
    "BAND_SHAPE_NM",
    "LINEARITY_OFFSET_MODES",
    "ReflectanceScale",
]


@dataclass(frozen=True)
class Calibration:
    """All calibration results, per channel (``bands``: the camera's R, G, B, or the configured bands
    with their reference weights); see :func:`calibration_to_dict` for the JSON layout."""

    linearity: tuple[ChannelLinearity, ...]
    neutral_reference: np.ndarray
    neutral_measured: np.ndarray
    white_point: tuple[float, ...]
    flat_field: FlatField
    pitch: PitchEstimate
    reflector: ReflectorAlbedo
    line_spread: LineSpread
    square_mm: float
    config: CalibrationSettings
    sources: Mapping[str, str]
    reference_checker: str
    neutral_patch_names: tuple[str, ...]
    bands: tuple[Band, ...] | None

    @property
    def channels(self) -> tuple[str, ...]:
        """The channel names: the camera's R, G, B, or the bands'."""
        return DEFAULT_BANDS if self.bands is None else band_names(self.bands)

    @property
    def gains(self) -> np.ndarray:
        """The neutral-patch line's gain per band."""
        return np.array([c.gain for c in self.linearity])

    @property
    def offsets(self) -> np.ndarray:
        """The neutral-patch line's offset per band."""
        return np.array([c.offset for c in self.linearity])

    @property
    def scale(self) -> ReflectanceScale:
        return ReflectanceScale(
            pixel_pitch_um=self.pitch.pixel_pitch_um,
            gains=tuple(self.gains.tolist()),
            offsets=tuple(self.offsets.tolist()),
        )


def _check_channels(images: Mapping[str, np.ndarray], sources: Mapping[str, str], channels: Sequence[str]) -> None:
    """Every image has one channel per band."""
    for key, img in images.items():
        if img.ndim != 3 or img.shape[2] != len(channels):
            raise ValueError(
                f"{sources.get(key, key)}: image has {img.shape[2] if img.ndim == 3 else 1} channel(s), "
                f"but the bands are {len(channels)}: {list(channels)}"
            )


def _neutral_linearity(
    checker: np.ndarray,
    corner_centres_px: np.ndarray,
    config: CalibrationSettings,
    own: tuple[Band, ...] | None,
    channels: Sequence[str],
    source: str,
):
    """The flat-fielded checker's patches, the neutral patches' reference and measured values, and the
    checked line of each channel through them."""
    grid = (config.grid_rows, config.grid_cols)
    centres = patch_grid_centres(corner_centres_px, grid)
    spacing = float(np.median(np.linalg.norm(np.diff(centres[: config.grid_cols], axis=0), axis=1)))
    patches = measure_patches(checker, centres, config.patch_window_fraction * spacing / 2)
    idx = list(NEUTRAL_INDICES)
    bad = [PATCH_NAMES[i] for i in idx if patches.saturated[i]]
    if bad:
        raise ValueError(f"{source}: saturated (or masked) pixels in neutral patches {bad}; reduce exposure")
    reference = (
        reference_patch_rgb(config.camera_sensitivities, config.illuminant)
        if own is None
        else reference_patch_bands(own, config.illuminant)
    )[idx]
    measured = patches.mean[idx]
    fits = fit_linearity(measured, reference, config.linearity_offset)
    check_linearity(
        fits,
        warn_deviation=config.linearity_warn_deviation,
        max_deviation=config.linearity_max_deviation,
        min_r_squared=config.linearity_min_r_squared,
        source=source,
        channels=channels,
    )
    return patches, reference, measured, fits


def calibrate(
    checker_image: np.ndarray,
    flat_image: np.ndarray,
    reflector_image: np.ndarray,
    corner_centres_px: np.ndarray,
    square_mm: float,
    config: CalibrationSettings,
    sources: Mapping[str, str] | None = None,
    bands: Sequence[Band] | None = None,
    channel_offsets_px: Sequence[tuple[float, float]] | None = None,
) -> Calibration:
    """Run the whole calibration on developed linear images (no I/O).

    ``bands`` other than the camera's R, G, B (by name) are calibrated against the narrow-band
    reference (:func:`reference_patch_bands`); the images must then have one channel per band.

    Order: pixel pitch (reflector) -> flat field (region = ``flat_region_mm``
    square) -> neutral-patch linearity on the flat-fielded checker ->
    reflector albedos and the camera's line spread (:func:`measure_line_spread`, from the board's
    edges, each channel at its sampling offset ``channel_offsets_px`` in the binned pixel) on the
    flat-fielded, reflectance-scaled reflector image.

    Raises
    ------
    ValueError
        Non-uniform flat field, non-linear response, saturated neutral patch,
        geometry mismatch; messages name the offending file.
    """
    sources = dict(sources or {})
    own = None if bands is None or band_names(bands) == DEFAULT_BANDS else tuple(bands)
    channels = DEFAULT_BANDS if own is None else band_names(own)
    _check_channels(
        {"colour_checker": checker_image, "flat_field": flat_image, "reflector": reflector_image}, sources, channels
    )
    pitch = estimate_pixel_pitch(reflector_image, square_mm)
    region = centred_box(
        flat_image.shape, config.flat_region_mm * 1000.0 / pitch.pixel_pitch_um, config.flat_region_centre_px
    )
    ff = flat_field_map(flat_image, region, config.flat_sigma_px, source=sources.get("flat_field", ""))
    check_flat_field(ff, config.flat_max_deviation)

    src_cc = sources.get("colour_checker", "colour checker")
    if checker_image.shape != flat_image.shape:
        raise ValueError(f"{src_cc}: image shape {checker_image.shape} differs from the flat field's")
    checker = apply_flat_field(checker_image, ff.relative)
    patches, reference, measured, fits = _neutral_linearity(checker, corner_centres_px, config, own, channels, src_cc)
    gains = np.array([f.gain for f in fits])
    offsets = np.array([f.offset for f in fits])

    src_ref = sources.get("reflector", "reflector")
    if reflector_image.shape != flat_image.shape:
        raise ValueError(f"{src_ref}: image shape {reflector_image.shape} differs from the flat field's")
    refl = to_reflectance(apply_flat_field(reflector_image, ff.relative), gains, offsets)
    square_px = square_mm * 1000.0 / pitch.pixel_pitch_um
    albedo = measure_reflector_albedo(
        refl, max(3.0, config.reflector_margin_fraction * square_px), config.reflector_trim
    )
    line_spread = measure_line_spread(refl, pitch, square_px, channel_offsets_px)
    return Calibration(
        linearity=fits,  # type: ignore[arg-type]
        neutral_reference=reference,
        neutral_measured=measured,
        white_point=tuple(float(v) for v in patches.mean[NEUTRAL_INDICES[0]]),  # type: ignore[arg-type]
        flat_field=ff,
        pitch=pitch,
        reflector=albedo,
        line_spread=line_spread,
        square_mm=float(square_mm),
        config=config,
        sources=sources,
        reference_checker=CHECKER_NAME,
        neutral_patch_names=tuple(PATCH_NAMES[i] for i in NEUTRAL_INDICES),
        bands=own,
    )
