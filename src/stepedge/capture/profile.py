"""Edge-profile extraction onto the dictionary grid (paper Sect. 4 and 5.5).

Pipeline of :func:`extract_profile` for one capture:

1. divide out the flat field (relative map from :mod:`stepedge.capture.calibration`,
   same pixel grid as the capture);
2. convert to the reflectance-factor scale with the neutral-patch fit:
   ``R = (value - offset) / gain`` per channel (a :class:`ReflectanceScale`), i.e. 0 = sensor black level
   (value 0 of the developed raw; the fitted offset is ~0 for a linear
   sensor) and 1 = an ideal white Lambertian reflector. This is explicitly
   **not** the paper's per-profile min-max normalisation: a darker capture
   stays darker, so brightness and contrast are kept as measured and the fit
   stage decides how to treat them;
3. locate the edge (:func:`stepedge.capture.edge.locate_edge`) and resample a crop of
   the record's width x height centred on it so that the edge is vertical, dark side left;
4. average along the edge *robustly*, so that a bubble, dust speck or scratch
   does not move the profile: per column, by default a clipped mean (rows
   farther than ``clip_sigmas`` robust sd, 1.4826 MAD, from the median
   dropped), else a trimmed mean (values outside the ``trim_fraction`` and
   ``1 - trim_fraction`` quantiles dropped) or the median. The clipped mean is
   the default because it is unbiased for skewed photon counts: a quantile
   trim is not (a 20 % trim lowers a 7-electron Poisson level by 1.2 %, the
   level of the darkest demo channels), nor is the median;
5. resample area-weighted onto the dictionary grid: ``setup.record.pixels`` (200)
   bins across ``setup.record.width_mm`` (10 mm), the record's pixel centres
   (:meth:`stepedge.config.RecordGeometry.x_mm`).

:func:`stepedge.capture.combine.check_capture_agreement` refuses captures of one sample that disagree
beyond their noise and :func:`stepedge.capture.combine.combine_captures` merges them;
:mod:`stepedge.formats.profiles_csv` writes and reads them.

A profile extracted elsewhere (``sample_input: profiles``) goes through :func:`user_profile_on_record`:
its positions must cover the record, it is put on the record's pixels (:func:`user_profile_to_grid`),
and :func:`check_profile_levels` and :func:`profile_edge_mm` check that it is a profile on the
reflectance-factor scale with the black reflector at x < 0 and the edge at x = 0.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from stepedge.capture.calibration import apply_flat_field, to_reflectance
from stepedge.capture.edge import EdgeLocation, RectifiedCrop, crop_size_px, locate_edge, rectify_crop
from stepedge.capture.raw import load_raw
from stepedge.capture.usable_step import check_position_units, check_sampling, check_uncertainty_scale, no_step_reason
from stepedge.config import DEFAULT_BANDS, ProfileSettings, RecordGeometry
from stepedge.scale import ReflectanceScale

__all__ = [
    "ExtractedProfile",
    "CombinedProfile",
    "robust_row_average",
    "area_resample",
    "user_profile_to_grid",
    "PlateauLevels",
    "plateau_levels",
    "check_profile_levels",
    "profile_edge_mm",
    "CheckedProfile",
    "user_profile_on_record",
    "extract_profile",
    "extract_profile_from_file",
    "stack_band_profiles",
    "common_grid",
    "roughness_sd",
]

log = logging.getLogger(__name__)

#: A profile file's positions may stop this many record pixels short of the record's ends: a profile
#: written on the record's own pixel centres stops half a pixel short (its end values are held there).
COVERAGE_TOLERANCE_PX = 0.5
#: The plateaus of a profile: this fraction of the record's width at each end.
PLATEAU_FRACTION = 0.2
#: A stretch of this fraction of the record that is exactly 0 in every channel is zero-filled data.
ZERO_RUN_FRACTION = 0.02
#: Largest plateau level accepted: a reflectance factor is about 1 for the white reflector itself.
MAX_PLATEAU = 1.5
#: A plateau this far below zero (reflectance factor), beyond three of its standard errors, is refused.
NEGATIVE_TOLERANCE = 1e-3
#: Largest fraction of saturated (masked) pixels in a raw capture.
MAX_SATURATED_FRACTION = 0.5
#: Largest distance of a profile's edge from x = 0 accepted (mm); see :func:`profile_edge_mm`. The
#: sample's blur is not symmetric about the edge (light is recycled over the white reflector), which
#: moves the estimate: over the demo dictionary's records (t 0.2-1 mm, every mu, alpha and g, contrast
#: over ten times the noise) by 0.009 mm in the median, 0.10 mm at the 90th percentile and 0.23 mm at
#: most (a dense, white 1 mm record); over the demo's measured profiles by at most 0.17 mm.
EDGE_TOLERANCE_MM = 0.35
#: A contrast between the plateaus (summed over the channels) below this is none (reflectance factor).
MIN_CONTRAST = 1e-6
#: Gaussian smoothing (record pixels) of the gradient whose peak places the edge.
EDGE_SMOOTHING_PX = 2.0
#: Noisy replicas of a profile that tell whether its edge can be placed at all.
EDGE_REPLICAS = 16


@dataclass(frozen=True)
class ExtractedProfile:
    """Profile of one capture on the dictionary grid: ``values`` (pixel, band) the reflectance factors,
    ``stderr`` their standard errors along the edge."""

    x_mm: np.ndarray = field(repr=False)
    values: np.ndarray = field(repr=False)
    stderr: np.ndarray = field(repr=False)
    edge: EdgeLocation | None
    pixel_pitch_um: float
    source: str = ""
    crop: RectifiedCrop | None = field(default=None, repr=False)


@dataclass(frozen=True)
class CombinedProfile:
    """Mean profile of the captures of one sample.

    ``values`` (pixel, band) are the reflectance factors, ``stderr`` their per-pixel noise
    (:func:`stepedge.capture.combine.combine_captures`); ``disagreement`` the rms between-capture standard deviation
    over pixels and channels (0 for one capture); ``disagreeing`` the channels whose captures disagree
    beyond their noise (:func:`check_capture_agreement`, combined anyway under ``mode: warn``).
    """

    thickness_mm: float
    x_mm: np.ndarray = field(repr=False)
    values: np.ndarray = field(repr=False)
    stderr: np.ndarray = field(repr=False)
    disagreement: float
    n_captures: int
    sd_kind: str
    disagreeing: tuple[str, ...] = ()


def robust_row_average(
    crop_rgb: np.ndarray, method: str, trim_fraction: float, clip_sigmas: float
) -> tuple[np.ndarray, np.ndarray]:
    """Average a rectified crop along the edge (over rows), robustly.

    Parameters
    ----------
    crop_rgb : ndarray (rows, cols, 3)
        NaN samples are ignored.
    method : {"clipped", "trimmed", "median"}
        Per column: mean of the rows within ``clip_sigmas`` robust sd (1.4826 MAD) of the median,
        quantile-trimmed mean, or median.
    trim_fraction : float
        Fraction cut at each end for the trimmed mean.
    clip_sigmas : float
        Clipping distance of the clipped mean, in robust sd.

    Returns
    -------
    mean : ndarray (cols, 3)
    se : ndarray (cols, 3)
        Standard error: the kept rows' sd over sqrt(kept) for the clipped mean, else from the robust
        spread (1.4826 MAD) of the rows.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(crop_rgb, axis=0)
        n = np.isfinite(crop_rgb).sum(axis=0)
        mad = 1.4826 * np.nanmedian(np.abs(crop_rgb - med), axis=0)
        if method == "clipped":
            kept = np.where(np.abs(crop_rgb - med) <= clip_sigmas * mad, crop_rgb, np.nan)
            mean = np.nanmean(kept, axis=0)
            n_kept = np.isfinite(kept).sum(axis=0)
            sd = np.nanstd(kept, axis=0, ddof=1) if kept.shape[0] > 1 else np.zeros_like(mean)
            return mean, np.nan_to_num(sd) / np.sqrt(np.maximum(n_kept, 1))
        if method == "median":
            mean = med
            n_eff = n * 2 / np.pi  # efficiency of the median
        elif method == "trimmed":
            lo, hi = np.nanquantile(crop_rgb, [trim_fraction, 1 - trim_fraction], axis=0)
            inside = (crop_rgb >= lo) & (crop_rgb <= hi)
            mean = np.nanmean(np.where(inside, crop_rgb, np.nan), axis=0)
            n_eff = inside.sum(axis=0)
        else:
            raise ValueError(f"unknown averaging method {method!r}")
    se = mad / np.sqrt(np.maximum(n_eff, 1))
    return mean, se


def area_resample(x_mm: np.ndarray, values: np.ndarray, edges_mm: np.ndarray) -> np.ndarray:
    """Area-weighted resampling of a uniformly sampled profile into bins.

    Each source sample i covers [x_i - dx/2, x_i + dx/2]; the value of a bin
    is the overlap-weighted mean of the samples.

    Parameters
    ----------
    x_mm : ndarray (N,)
        Uniformly spaced sample centres.
    values : ndarray (N,) or (N, C)
    edges_mm : ndarray (M+1,)
        Bin edges; must lie within the samples' coverage.
    """
    x = np.asarray(x_mm, float)
    v = np.asarray(values, float)
    dx = float(np.mean(np.diff(x)))
    lo, hi = x[0] - dx / 2, x[-1] + dx / 2
    if edges_mm[0] < lo - 1e-9 or edges_mm[-1] > hi + 1e-9:
        raise ValueError(f"bins [{edges_mm[0]:.3f}, {edges_mm[-1]:.3f}] mm exceed the data [{lo:.3f}, {hi:.3f}] mm")
    if not np.isfinite(v).all():
        raise ValueError("profile has columns without valid samples (all masked)")
    v2 = v.reshape(v.shape[0], -1)
    bounds = np.concatenate([[lo], x[:-1] + dx / 2, [hi]])
    cum = np.vstack([np.zeros((1, v2.shape[1])), np.cumsum(v2 * dx, axis=0)])
    at = np.stack([np.interp(edges_mm, bounds, cum[:, c]) for c in range(v2.shape[1])], axis=1)
    out = np.diff(at, axis=0) / np.diff(edges_mm)[:, None]
    return out.reshape((len(edges_mm) - 1,) + v.shape[1:])


def user_profile_to_grid(x_mm: np.ndarray, rgb: np.ndarray, record: RecordGeometry, source: str = "") -> np.ndarray:
    """Put a user-given profile (any increasing positions) on the record's pixel grid.

    A profile given on the record's own pixel centres is taken as it is. Any other one is interpolated
    linearly onto a 10x finer uniform grid, then binned area-weighted. The positions must cover the
    record, ``+-width/2``, up to :data:`COVERAGE_TOLERANCE_PX` of a pixel at each end (the end values
    are held there).
    """
    x = np.asarray(x_mm, float)
    v = np.asarray(rgb, float)
    where = f"{source}: " if source else ""
    half = record.width_mm / 2
    slack = COVERAGE_TOLERANCE_PX * record.pixel_mm + 1e-9
    if x[0] > -half + slack or x[-1] < half - slack:
        raise ValueError(
            f"{where}positions x_mm [{x[0]:g}, {x[-1]:g}] mm do not cover the record, "
            f"[{-half:g}, {half:g}] mm (setup.record.width_mm {record.width_mm:g}), up to half a "
            f"pixel ({record.pixel_mm / 2:g} mm) at each end"
        )
    centres = record.x_mm()
    if x.shape == centres.shape and np.allclose(x, centres, rtol=0, atol=1e-6 * record.pixel_mm + 1e-9):
        return v.copy()
    fine = RecordGeometry(pixels=record.pixels * 10, width_mm=record.width_mm, height_mm=record.height_mm).x_mm()
    vals = np.stack([np.interp(fine, x, v[:, c]) for c in range(v.shape[1])], axis=1)
    return area_resample(fine, vals, record.edges_mm())


@dataclass(frozen=True)
class PlateauLevels:
    """Mean and standard error of each end of a profile on the record grid (per channel): ``dark`` the
    outer :data:`PLATEAU_FRACTION` at x < 0, ``bright`` at x > 0."""

    dark: np.ndarray
    dark_se: np.ndarray
    bright: np.ndarray
    bright_se: np.ndarray

    @property
    def contrast(self) -> np.ndarray:
        """bright - dark per channel (>= 0 for any sample on the step edge, up to noise)."""
        return self.bright - self.dark

    @property
    def contrast_se(self) -> np.ndarray:
        return np.hypot(self.bright_se, self.dark_se)


def plateau_levels(rgb: np.ndarray, record: RecordGeometry) -> PlateauLevels:
    """The levels of a profile's two ends (:class:`PlateauLevels`)."""
    v = np.asarray(rgb, float)
    x = record.x_mm()
    lo = x < -record.width_mm * (0.5 - PLATEAU_FRACTION)
    hi = x > record.width_mm * (0.5 - PLATEAU_FRACTION)

    def stats(mask):
        part = v[mask]
        n = max(part.shape[0], 1)
        sd = part.std(axis=0, ddof=1) if part.shape[0] > 1 else np.zeros(v.shape[1])
        return part.mean(axis=0), sd / np.sqrt(n)

    d, dse = stats(lo)
    b, bse = stats(hi)
    return PlateauLevels(dark=d, dark_se=dse, bright=b, bright_se=bse)


def _longest_zero_run(rgb: np.ndarray) -> tuple[int, int]:
    """(start, stop) of the longest run of pixels that are exactly 0 in every channel."""
    zero = np.all(np.asarray(rgb) == 0, axis=1)
    best, start = (0, 0), None
    for i, z in enumerate(np.append(zero, False)):
        if z and start is None:
            start = i
        elif not z and start is not None:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    return best


def _likely_scale(top: float) -> str:
    if top > 100.5:
        return "8-bit (0-255) or raw sensor values"
    return "percent (0-100) or 8-bit (0-255) values"


def check_profile_levels(
    rgb: np.ndarray, record: RecordGeometry, source: str = "", channels: Sequence[str] = DEFAULT_BANDS
) -> PlateauLevels:
    """Refuse a profile that is not on the reflectance-factor scale: a stretch of :data:`ZERO_RUN_FRACTION`
    of the record or more that is exactly 0 in every channel (zero-filled or truncated data: a measured
    reflectance factor is never exactly 0), a plateau above :data:`MAX_PLATEAU` (0-255 or percent data),
    or a plateau below zero by more than three standard errors and :data:`NEGATIVE_TOLERANCE`. Returns
    the plateau levels.

    Raises
    ------
    ValueError
        Naming ``source``, the channel and side, the level and the likely cause.
    """
    where = f"{source}: " if source else ""
    if not np.isfinite(np.asarray(rgb, float)).all():
        raise ValueError(f"{where}the profile holds NaN or infinite values")
    lv = plateau_levels(rgb, record)
    start, stop = _longest_zero_run(rgb)
    if stop - start >= max(3, ZERO_RUN_FRACTION * record.pixels):
        x = record.x_mm()
        raise ValueError(
            f"{where}every channel is exactly 0 from x = {x[start]:g} to {x[stop - 1]:g} mm: a zero-filled "
            "or truncated profile (a measured reflectance factor is never exactly 0)"
        )
    sides = {"x > 0": lv.bright, "x < 0": lv.dark}
    side, c = max(((s, c) for s, arr in sides.items() for c in range(arr.size)), key=lambda sc: sides[sc[0]][sc[1]])
    top = float(sides[side][c])
    if top > MAX_PLATEAU:
        vmax = float(np.max(rgb))
        raise ValueError(
            f"{where}channel {channels[c]} reads {top:.4g} on its plateau at {side} (values up to {vmax:.4g}), far "
            f"above the white reflector's ~1: not reflectance factors (0 = black level, 1 = ideal white "
            f"reflector); these look like {_likely_scale(vmax)}"
        )
    for name, level, se in (("x < 0", lv.dark, lv.dark_se), ("x > 0", lv.bright, lv.bright_se)):
        for c in range(level.size):
            if level[c] < -(3 * se[c] + NEGATIVE_TOLERANCE):
                raise ValueError(
                    f"{where}channel {channels[c]} reads {level[c]:.4g} (standard error {se[c]:.2g}) on its plateau "
                    f"at {name}: a reflectance factor is not negative beyond its noise (black level subtracted "
                    "twice, or an offset?)"
                )
    return lv


def _half_max_centroid(lum: np.ndarray, x_mm: np.ndarray) -> float:
    """Centroid of the part above half its maximum of the peak of a profile's smoothed gradient."""
    g = np.gradient(ndimage.gaussian_filter1d(lum, EDGE_SMOOTHING_PX, mode="nearest"))
    k = int(np.argmax(g))
    half = 0.5 * g[k]
    lo, hi = k, k
    while lo > 0 and g[lo - 1] > half:
        lo -= 1
    while hi < g.size - 1 and g[hi + 1] > half:
        hi += 1
    top = g[lo : hi + 1] - half
    return float((x_mm[lo : hi + 1] * top).sum() / top.sum()) if top.sum() > 0 else float(x_mm[k])


def roughness_sd(rgb: np.ndarray) -> np.ndarray:
    """Per-channel white-noise sd of a profile from its second differences (robust: 1.4826 MAD; a
    second difference of white noise has variance 6 sigma^2), for a profile that carries no standard
    errors of its own."""
    d2 = np.diff(np.asarray(rgb, float), n=2, axis=0)
    return 1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) / np.sqrt(6.0)


def profile_edge_mm(rgb: np.ndarray, record: RecordGeometry, levels: PlateauLevels | None = None) -> float | None:
    """Where the edge of a profile on the record grid lies (mm): the centroid of the upper half of the
    peak of the gradient (smoothed over :data:`EDGE_SMOOTHING_PX` pixels) of the channels' sum weighted by
    their contrast. None when the profile has no contrast, or when its noise (each channel's
    pixel-to-pixel roughness, added to the profile in :data:`EDGE_REPLICAS` seeded replicas) moves the
    estimate by more than a fifth of :data:`EDGE_TOLERANCE_MM` (rms): there is no edge to place."""
    lv = plateau_levels(rgb, record) if levels is None else levels
    w = np.clip(lv.contrast, 0, None)
    if not w.sum() > 3 * np.sqrt((lv.contrast_se**2).sum()) + MIN_CONTRAST:
        return None
    v = np.asarray(rgb, float)
    x = record.x_mm()
    edge = _half_max_centroid(v @ w, x)
    sd = roughness_sd(v)
    if np.any(sd > 0):
        rng = np.random.default_rng(EDGE_REPLICAS)
        replicas = [_half_max_centroid((v + rng.normal(0.0, 1.0, v.shape) * sd) @ w, x) for _ in range(EDGE_REPLICAS)]
        if np.sqrt(np.mean((np.asarray(replicas) - edge) ** 2)) > EDGE_TOLERANCE_MM / 5:
            return None
    return edge


@dataclass(frozen=True)
class CheckedProfile:
    """A user-given profile on the record grid, checked: ``values`` (pixel, band), their standard errors
    ``stderr`` when the file has them; ``warnings`` says what was done to it."""

    values: np.ndarray = field(repr=False)
    edge_mm: float | None
    mirrored: bool
    warnings: tuple[str, ...]
    stderr: np.ndarray | None = field(default=None, repr=False)
    #: why the profile shows no usable step (:func:`stepedge.capture.usable_step.no_step_reason`), or None
    no_step: str | None = None


def _samples_per_pixel(x_mm: np.ndarray, record: RecordGeometry) -> float:
    """How many of a user profile's samples fall in one record pixel (at least one)."""
    return max(1.0, record.pixel_mm / float(np.median(np.diff(x_mm))))


def user_profile_on_record(
    x_mm: np.ndarray,
    values: np.ndarray,
    record: RecordGeometry,
    source: str = "",
    stderr: np.ndarray | None = None,
    channels: Sequence[str] = DEFAULT_BANDS,
) -> CheckedProfile:
    """A profile extracted elsewhere, checked and put on the record grid, with its own per-sample
    uncertainty ``stderr`` when it has one (binned like the values: variances averaged over a pixel's
    samples, over their number).

    The positions must cover the record (:func:`user_profile_to_grid`), the values must be reflectance
    factors (:func:`check_profile_levels`). A mirrored profile (the white reflector's side at x < 0) is
    flipped, with a warning, as a raw capture whose dark side lies on the right is. A profile whose edge
    lies more than :data:`EDGE_TOLERANCE_MM` from x = 0 is refused, with the offset to correct.

    Raises
    ------
    ValueError
        Naming ``source`` and the problem.
    """
    where = f"{source}: " if source else ""
    check_position_units(x_mm, record, source)
    check_sampling(x_mm, record, source)
    grid = user_profile_to_grid(x_mm, values, record, source)
    se = (
        None
        if stderr is None
        else np.sqrt(
            user_profile_to_grid(x_mm, np.asarray(stderr, float) ** 2, record, source)
            / _samples_per_pixel(x_mm, record)
        )
    )
    levels = check_profile_levels(grid, record, source, channels)
    check_uncertainty_scale(values, stderr, source, channels)  # as the file gives them
    notes: list[str] = []
    mirrored = bool(levels.contrast.sum() < -3 * np.sqrt((levels.contrast_se**2).sum()) - MIN_CONTRAST)
    if mirrored:
        grid = grid[::-1].copy()
        se = None if se is None else se[::-1].copy()
        levels = plateau_levels(grid, record)
        notes.append(
            f"{where}the profile is mirrored (brighter at x < 0, where the black reflector lies): flipped "
            "(x -> -x), as for a raw capture whose dark side is on the right"
        )
    edge = profile_edge_mm(grid, record, levels)
    if edge is not None and abs(edge) > EDGE_TOLERANCE_MM:
        raise ValueError(
            f"{where}the edge lies at x = {edge:+.3f} mm{' (after flipping)' if mirrored else ''}, not at "
            f"0 (tolerance {EDGE_TOLERANCE_MM:g} mm): shift x_mm by {-edge:+.3f} mm, so that the edge is at "
            "0 with the black reflector at x < 0"
        )
    no_step = None if edge is not None else no_step_reason(levels.contrast, levels.contrast_se, channels)
    return CheckedProfile(
        values=grid, edge_mm=edge, mirrored=mirrored, warnings=tuple(notes), stderr=se, no_step=no_step
    )


def extract_profile(
    rgb: np.ndarray,
    *,
    scale: ReflectanceScale,
    record: RecordGeometry,
    settings: ProfileSettings,
    flat_relative: np.ndarray | None = None,
    channel_offsets_px: Sequence[tuple[float, float]] | None = None,
    source: str = "",
) -> ExtractedProfile:
    """Extract the calibrated edge profile of one capture (see module docstring).

    Parameters
    ----------
    rgb : ndarray (H, W, 3)
        Developed linear image (:func:`stepedge.capture.raw.load_raw`).
    scale : ReflectanceScale
        Pixel footprint on the reflector plane and the neutral-patch fit of the calibration
        (value = gain * reflectance + offset).
    record : RecordGeometry
        The crop (width x height) and the pixel grid the profile is resampled onto.
    settings : ProfileSettings
    flat_relative : ndarray (H, W, 3), optional
        Relative flat-field map; omitted = no correction.
    channel_offsets_px : optional
        Bayer sampling offsets (:attr:`stepedge.capture.raw.RawImage.channel_offsets_px`).
    source : str
        Name for error messages.

    Raises
    ------
    ValueError
        No edge, crop outside the image, shape mismatch with the flat field.
    """
    img = np.asarray(rgb, float)
    if flat_relative is not None:
        if flat_relative.shape != img.shape:
            raise ValueError(f"{source}: image shape {img.shape} differs from the flat field {flat_relative.shape}")
        img = apply_flat_field(img, flat_relative)
    refl = to_reflectance(img, scale.gains, scale.offsets)
    edge = locate_edge(refl, max_angle_deg=settings.max_angle_deg, window_px=settings.edge_window_px, source=source)
    size = crop_size_px((record.width_mm, record.height_mm), scale.pixel_pitch_um)
    crop = rectify_crop(
        refl,
        edge,
        size,
        centre_y_px=settings.crop_centre_y_px,
        channel_offsets_px=channel_offsets_px,
        order=settings.interpolation_order,
        source=source,
    )
    mean, se = robust_row_average(crop.image, settings.average, settings.trim_fraction, settings.clip_sigmas)
    u_mm = crop.u_px * scale.pixel_pitch_um / 1000.0
    edges = record.edges_mm()
    try:
        prof = area_resample(u_mm, mean, edges)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from exc
    # standard errors of bin means: samples per bin ~ bin width / pitch
    per_bin = max(1.0, (edges[1] - edges[0]) * 1000.0 / scale.pixel_pitch_um)
    se_bin = np.sqrt(area_resample(u_mm, se**2, edges) / per_bin)
    return ExtractedProfile(
        x_mm=record.x_mm(),
        values=prof,
        stderr=se_bin,
        edge=edge,
        pixel_pitch_um=float(scale.pixel_pitch_um),
        source=source,
        crop=crop,
    )


def extract_profile_from_file(
    path: str | Path,
    *,
    scale: ReflectanceScale,
    record: RecordGeometry,
    settings: ProfileSettings,
    flat_relative: np.ndarray | None = None,
    bands: Sequence[str] | None = None,
) -> ExtractedProfile:
    """Load a raw capture and run :func:`extract_profile` on it; refuse a capture whose pixels are
    mostly saturated (more than :data:`MAX_SATURATED_FRACTION`), or that does not give ``bands`` (when
    given: a colour raw gives R, G, B, a monochrome raw one band)."""
    img = load_raw(path, bands=bands)
    if img.saturated_fraction > MAX_SATURATED_FRACTION:
        raise ValueError(
            f"{path}: {img.saturated_fraction:.0%} of the pixels are saturated (at most "
            f"{MAX_SATURATED_FRACTION:.0%} are masked and averaged around): reduce the exposure"
        )
    return extract_profile(
        img.image,
        scale=scale,
        record=record,
        settings=settings,
        flat_relative=flat_relative,
        channel_offsets_px=img.channel_offsets_px,
        source=str(path),
    )


def common_grid(profiles: Sequence[ExtractedProfile]) -> np.ndarray:
    """The profiles' one pixel grid; refuse profiles on different grids, naming them."""
    x = profiles[0].x_mm
    for p in profiles[1:]:
        if p.x_mm.shape != x.shape or not np.allclose(p.x_mm, x):
            raise ValueError(f"{p.source}: profile grid differs from {profiles[0].source}")
    return x


def stack_band_profiles(profiles: Sequence[ExtractedProfile]) -> ExtractedProfile:
    """One capture of several bands from the profiles of its bands' own raws (each extracted with its
    own edge), their channels in the given order. The edge and crop are the bands' own, so the result
    has none."""
    if not profiles:
        raise ValueError("no band profiles to stack")
    x = common_grid(profiles)
    return ExtractedProfile(
        x_mm=x,
        values=np.concatenate([p.values for p in profiles], axis=1),
        stderr=np.concatenate([p.stderr for p in profiles], axis=1),
        edge=None,
        pixel_pitch_um=profiles[0].pixel_pitch_um,
        source=" + ".join(p.source for p in profiles),
    )
