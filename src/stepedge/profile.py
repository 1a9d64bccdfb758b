"""Edge-profile extraction onto the dictionary grid (paper Sect. 4 and 5.5).

Pipeline of :func:`extract_profile` for one capture:

1. divide out the flat field (relative map from :mod:`stepedge.calibration`,
   same pixel grid as the capture);
2. convert to the reflectance-factor scale with the neutral-patch fit:
   ``R = (value - offset) / gain`` per channel, i.e. 0 = sensor black level
   (value 0 of the developed raw; the fitted offset is ~0 for a linear
   sensor) and 1 = an ideal white Lambertian reflector. This is explicitly
   **not** the paper's per-profile min-max normalisation: a darker capture
   stays darker, so brightness and contrast are kept as measured and the fit
   stage decides how to treat them;
3. locate the edge (:func:`stepedge.edge.locate_edge`) and resample a crop of
   ``crop_mm`` centred on it so that the edge is vertical, dark side left;
4. average along the edge *robustly*, so that a bubble, dust speck or scratch
   does not move the profile: per column, by default a clipped mean (rows
   farther than ``clip_sigmas`` robust sd, 1.4826 MAD, from the median
   dropped), else a trimmed mean (values outside the ``trim_fraction`` and
   ``1 - trim_fraction`` quantiles dropped) or the median. The clipped mean is
   the default because it is unbiased for skewed photon counts: a quantile
   trim is not (a 20 % trim lowers a 7-electron Poisson level by 1.2 %, the
   level of the darkest demo channels), nor is the median;
5. resample area-weighted onto the dictionary grid: ``record_pixels`` (200)
   bins across ``crop_mm[0]`` (10 mm), centres x_mm = -5 + (i + 0.5) * 0.05.

:func:`combine_captures` merges the captures of one sample; :func:`save_profile_csv`
writes the long-format CSV ``thickness_mm,x_mm,R,G,B,R_sd,G_sd,B_sd``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from stepedge.calibration import apply_flat_field, to_reflectance
from stepedge.edge import EdgeLocation, RectifiedCrop, crop_size_px, locate_edge, rectify_crop

__all__ = [
    "ProfileConfig",
    "ExtractedProfile",
    "CombinedProfile",
    "PROFILE_COLUMNS",
    "grid_x_mm",
    "grid_edges_mm",
    "robust_row_average",
    "area_resample",
    "user_profile_to_grid",
    "extract_profile",
    "extract_profile_from_file",
    "calibration_scales",
    "combine_captures",
    "profiles_to_frame",
    "save_profile_csv",
    "load_profile_csv",
    "plot_profile_qa",
]

PROFILE_COLUMNS = ("thickness_mm", "x_mm", "R", "G", "B", "R_sd", "G_sd", "B_sd")


@dataclass(frozen=True)
class ProfileConfig:
    """Extraction settings (config section ``profile``)."""

    crop_mm: tuple[float, float] = (10.0, 10.0)
    record_pixels: int = 200
    average: Literal["clipped", "trimmed", "median"] = "clipped"
    trim_fraction: float = 0.2
    clip_sigmas: float = 4.0
    crop_centre_y_px: float | None = None
    max_angle_deg: float = 10.0
    edge_window_px: int = 8
    interpolation_order: int = 1
    sd: Literal["std", "sem"] = "std"

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any] | None) -> ProfileConfig:
        """Build from a config mapping; unknown keys are an error."""
        m = dict(m or {})
        unknown = set(m) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown profile config keys: {sorted(unknown)}")
        if "crop_mm" in m:
            m["crop_mm"] = tuple(float(v) for v in m["crop_mm"])
        return cls(**m)


@dataclass(frozen=True)
class ExtractedProfile:
    """Profile of one capture on the dictionary grid (reflectance factors)."""

    x_mm: np.ndarray = field(repr=False)
    rgb: np.ndarray = field(repr=False)
    se_rgb: np.ndarray = field(repr=False)
    edge: EdgeLocation
    pixel_pitch_um: float
    source: str = ""
    crop: RectifiedCrop | None = field(default=None, repr=False)


@dataclass(frozen=True)
class CombinedProfile:
    """Mean profile of the captures of one sample.

    ``sd_rgb`` is the per-pixel standard deviation between captures (ddof=1;
    ``sd="sem"``: divided by sqrt(n)); with a single capture it is that
    capture's along-edge standard error. ``disagreement`` is the rms of
    ``sd_rgb`` over pixels and channels.
    """

    thickness_mm: float
    x_mm: np.ndarray = field(repr=False)
    rgb: np.ndarray = field(repr=False)
    sd_rgb: np.ndarray = field(repr=False)
    disagreement: float
    n_captures: int
    sd_kind: str


def grid_edges_mm(record_pixels: int = 200, width_mm: float = 10.0) -> np.ndarray:
    """Bin edges of the dictionary grid, from -width/2 to +width/2."""
    return np.linspace(-width_mm / 2, width_mm / 2, record_pixels + 1)


def grid_x_mm(record_pixels: int = 200, width_mm: float = 10.0) -> np.ndarray:
    """Bin centres: -width/2 + (i + 0.5) * width / n."""
    return -width_mm / 2 + (np.arange(record_pixels) + 0.5) * width_mm / record_pixels


def robust_row_average(
    crop_rgb: np.ndarray, method: Literal["clipped", "trimmed", "median"] = "clipped",
    trim_fraction: float = 0.2, clip_sigmas: float = 4.0,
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


def user_profile_to_grid(
    x_mm: np.ndarray, rgb: np.ndarray, record_pixels: int = 200, width_mm: float = 10.0
) -> np.ndarray:
    """Put a user-given profile (any increasing positions) on the dictionary grid.

    Linear interpolation onto a 10x finer uniform grid, then area-weighted
    binning. The positions must cover +-width/2.
    """
    x = np.asarray(x_mm, float)
    if x[0] > -width_mm / 2 + 1e-9 or x[-1] < width_mm / 2 - 1e-9:
        raise ValueError(f"profile positions [{x[0]:g}, {x[-1]:g}] mm do not cover +-{width_mm / 2:g} mm")
    fine = grid_x_mm(record_pixels * 10, width_mm)
    vals = np.stack([np.interp(fine, x, np.asarray(rgb, float)[:, c]) for c in range(rgb.shape[1])], axis=1)
    return area_resample(fine, vals, grid_edges_mm(record_pixels, width_mm))


def extract_profile(
    rgb: np.ndarray,
    *,
    pixel_pitch_um: float,
    gains_rgb: Sequence[float],
    offsets_rgb: Sequence[float] = (0.0, 0.0, 0.0),
    flat_relative: np.ndarray | None = None,
    channel_offsets_px: Sequence[tuple[float, float]] | None = None,
    config: ProfileConfig = ProfileConfig(),
    source: str = "",
) -> ExtractedProfile:
    """Extract the calibrated edge profile of one capture (see module docstring).

    Parameters
    ----------
    rgb : ndarray (H, W, 3)
        Developed linear image (:func:`stepedge.raw.load_raw`).
    pixel_pitch_um : float
        Pixel footprint on the reflector plane.
    gains_rgb, offsets_rgb : sequence of 3 floats
        Neutral-patch fit of the calibration (value = gain * reflectance + offset).
    flat_relative : ndarray (H, W, 3), optional
        Relative flat-field map; omitted = no correction.
    channel_offsets_px : optional
        Bayer sampling offsets (:attr:`stepedge.raw.RawImage.channel_offsets_px`).
    config : ProfileConfig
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
    refl = to_reflectance(img, gains_rgb, offsets_rgb)
    edge = locate_edge(refl, max_angle_deg=config.max_angle_deg, window_px=config.edge_window_px, source=source)
    size = crop_size_px(config.crop_mm, pixel_pitch_um)
    crop = rectify_crop(
        refl,
        edge,
        size,
        centre_y_px=config.crop_centre_y_px,
        channel_offsets_px=channel_offsets_px,
        order=config.interpolation_order,
        source=source,
    )
    mean, se = robust_row_average(crop.rgb, config.average, config.trim_fraction, config.clip_sigmas)
    u_mm = crop.u_px * pixel_pitch_um / 1000.0
    edges = grid_edges_mm(config.record_pixels, config.crop_mm[0])
    try:
        prof = area_resample(u_mm, mean, edges)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from exc
    # standard errors of bin means: samples per bin ~ bin width / pitch
    per_bin = max(1.0, (edges[1] - edges[0]) * 1000.0 / pixel_pitch_um)
    se_bin = np.sqrt(area_resample(u_mm, se**2, edges) / per_bin)
    return ExtractedProfile(
        x_mm=grid_x_mm(config.record_pixels, config.crop_mm[0]),
        rgb=prof,
        se_rgb=se_bin,
        edge=edge,
        pixel_pitch_um=float(pixel_pitch_um),
        source=source,
        crop=crop,
    )


def calibration_scales(calibration: Mapping[str, Any]) -> tuple[float, np.ndarray, np.ndarray]:
    """(pixel_pitch_um, gains_rgb, offsets_rgb) from a calibration JSON dict."""
    lin = calibration["linearity"]
    gains = np.array([lin[c]["gain"] for c in "RGB"], float)
    offsets = np.array([lin[c]["offset"] for c in "RGB"], float)
    return float(calibration["pixel_pitch_um"]), gains, offsets


def extract_profile_from_file(
    path: str | Path,
    calibration: Mapping[str, Any],
    flat_relative: np.ndarray | None = None,
    config: ProfileConfig = ProfileConfig(),
) -> ExtractedProfile:
    """Load a raw capture and run :func:`extract_profile` with a calibration dict."""
    from stepedge.raw import load_raw

    img = load_raw(path)
    pitch, gains, offsets = calibration_scales(calibration)
    return extract_profile(
        img.rgb,
        pixel_pitch_um=pitch,
        gains_rgb=gains,
        offsets_rgb=offsets,
        flat_relative=flat_relative,
        channel_offsets_px=img.channel_offsets_px,
        config=config,
        source=str(path),
    )


def combine_captures(
    profiles: Sequence[ExtractedProfile], thickness_mm: float, sd: Literal["std", "sem"] = "std"
) -> CombinedProfile:
    """Mean of the captures of one sample, with their disagreement.

    Parameters
    ----------
    profiles : sequence of ExtractedProfile
        Captures on the same grid.
    thickness_mm : float
    sd : {"std", "sem"}
        Between-capture standard deviation, or standard error of the mean.
    """
    if not profiles:
        raise ValueError("no captures to combine")
    x = profiles[0].x_mm
    for p in profiles[1:]:
        if p.x_mm.shape != x.shape or not np.allclose(p.x_mm, x):
            raise ValueError(f"{p.source}: profile grid differs from {profiles[0].source}")
    stack = np.stack([p.rgb for p in profiles])
    mean = stack.mean(axis=0)
    n = len(profiles)
    if n > 1:
        s = stack.std(axis=0, ddof=1)
        if sd == "sem":
            s = s / np.sqrt(n)
        kind = "between_captures_" + sd
    else:
        s = profiles[0].se_rgb
        kind = "standard_error_single_capture"
    return CombinedProfile(
        thickness_mm=float(thickness_mm),
        x_mm=x,
        rgb=mean,
        sd_rgb=s,
        disagreement=float(np.sqrt(np.mean(s**2))),
        n_captures=n,
        sd_kind=kind,
    )


def profiles_to_frame(profiles: Sequence[CombinedProfile]) -> pd.DataFrame:
    """Long-format table with :data:`PROFILE_COLUMNS`, one row per thickness and pixel."""
    frames = []
    for p in sorted(profiles, key=lambda q: q.thickness_mm):
        d = {"thickness_mm": np.full(p.x_mm.size, p.thickness_mm), "x_mm": p.x_mm}
        for c, name in enumerate("RGB"):
            d[name] = p.rgb[:, c]
        for c, name in enumerate("RGB"):
            d[f"{name}_sd"] = p.sd_rgb[:, c]
        frames.append(pd.DataFrame(d))
    return pd.concat(frames, ignore_index=True)[list(PROFILE_COLUMNS)]


def save_profile_csv(path: str | Path, profiles: Sequence[CombinedProfile]) -> Path:
    """Write the combined profiles of one material as CSV."""
    path = Path(path)
    profiles_to_frame(profiles).to_csv(path, index=False, float_format="%.7g")
    return path


def load_profile_csv(path: str | Path) -> pd.DataFrame:
    """Read a combined-profile CSV and check its columns."""
    path = Path(path)
    df = pd.read_csv(path)
    missing = [c for c in PROFILE_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing columns {missing}")
    return df


def plot_profile_qa(path: str | Path, profile: ExtractedProfile, title: str | None = None) -> Path:
    """QA figure: rectified crop with the edge line, and the profile per channel.

    The crop is shown with a display gamma (1/2.2) only for visibility.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax0, ax1 = fig.subplots(1, 2)
    if profile.crop is not None:
        c = profile.crop
        scale = profile.pixel_pitch_um / 1000.0
        extent = (c.u_px[0] * scale, c.u_px[-1] * scale, c.v_px[-1] * scale, c.v_px[0] * scale)
        disp = np.clip(np.nan_to_num(c.rgb), 0, 1) ** (1 / 2.2)
        ax0.imshow(disp, extent=extent, interpolation="nearest")
        ax0.axvline(0.0, color="cyan", lw=1)
        ax0.set_xlabel("across edge [mm]")
        ax0.set_ylabel("along edge [mm]")
        ax0.set_title(f"edge {profile.edge.angle_deg:+.2f} deg")
    for k, col in enumerate(("tab:red", "tab:green", "tab:blue")):
        ax1.plot(profile.x_mm, profile.rgb[:, k], color=col, label="RGB"[k])
        ax1.fill_between(
            profile.x_mm,
            profile.rgb[:, k] - 2 * profile.se_rgb[:, k],
            profile.rgb[:, k] + 2 * profile.se_rgb[:, k],
            color=col,
            alpha=0.2,
        )
    ax1.axvline(0.0, color="k", lw=0.5)
    ax1.set_xlabel("x [mm]")
    ax1.set_ylabel("reflectance factor")
    ax1.legend()
    fig.suptitle(title or profile.source)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    return path
