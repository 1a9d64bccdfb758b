"""The camera's line spread, measured from the edges of the bare checkerboard reflector (the slanted-edge
method of ISO 12233, with a Gaussian line spread).

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021, Sect. 3, assumes "a near-perfect, blur-free
step function"; a real camera's step is blurred by its focus, its photosites and the raw's 2x2
binning. The calibration's bare reflector is a board of sharp printed edges photographed by the same
camera in the same focus (Sect. 5.2), so its edges show the camera's edge spread function directly.

Each edge of the board's columns (normal along x, the direction across a sample's edge in the
profiles) is cut into segments, one per row of squares, clear of the corners; each segment's pixels
in every channel are fitted by least squares with a straight, slightly rotated edge blurred by a
Gaussian line spread of sd sigma::

    v(x, y) = lo + (hi - lo) * Phi((x + dx_c - x0 - s (y + dy_c - y_mid)) / sigma_x),
    sigma = sigma_x cos(atan s)

(``dx_c, dy_c``: the channel's sampling offset in the binned pixel,
:attr:`stepedge.capture.raw.RawImage.channel_offsets_px`). The line spread of a channel is the mean of
its segments' sigma, and its standard error their standard deviation over the root of their number:
the scatter of independent edges, not a model's curvature. Printed edges are far sharper than a pixel
(the board's ink edge), so what is measured is the camera's: defocus, photosite aperture and binning.

A profile carries one spread more than the camera's: the profile stage resamples the photograph onto
the rectified edge's grid (:func:`stepedge.capture.edge.rectify_crop`, spline order
``profile.interpolation_order``), at sample phases spread evenly over a pixel by the edge's tilt and
averaged over the crop's rows. Interpolation at phase f with a kernel that reproduces polynomials up to
degree n adds the kernel's second moment: f (1 - f) for linear interpolation (1/6 px^2 averaged over
f), the phase's shift squared for nearest-neighbour (1/12 px^2), none for splines of order 2 and
above (they reproduce quadratics). The profile stage then bins the resampled samples, which lie at
whole pixels from the edge (:func:`stepedge.capture.edge.crop_size_px` is odd), area-weighted into the
record's pixels (:func:`stepedge.capture.profile.area_resample`), whose centres lie half a record pixel
from the edge: with the record's pixel as wide as the photograph's, each record pixel is the mean of
the two samples half a pixel either side of its centre, which adds 1/4 px^2 (:func:`binning_variance_mm2`:
the binning kernel's second moment about each record pixel's centre, averaged over the record).
:func:`profile_line_spread_mm` adds both in quadrature. The records' own pixel average is not taken
off: the fit blurs a record by a Gaussian sampled at its pixel centres (:mod:`stepedge.fit.blur`),
which for a record that steps at a pixel boundary (the sharp edges the line spread matters for)
leaves out about the same.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from stepedge.capture.pixel_pitch import PitchEstimate, luminance
from stepedge.config import RecordGeometry

# scipy.signal, .stats, .optimize and .special are imported where used: this module is imported when
# the workflow plans a run (every Snakemake invocation), and those four cost most of that import's time

__all__ = [
    "LineSpread",
    "measure_line_spread",
    "profile_line_spread_mm",
    "binning_variance_mm2",
    "RESAMPLING_VARIANCE_PX2",
]

#: Fewest edge segments a line spread is measured from (its standard error needs a scatter).
MIN_SEGMENTS = 3

#: The variance (pixels squared) the profile's resampling adds, by spline order, averaged over the
#: sample's phase within a pixel (module docstring); orders from 2 up add none.
RESAMPLING_VARIANCE_PX2 = {0: 1.0 / 12.0, 1: 1.0 / 6.0}


@dataclass(frozen=True)
class LineSpread:
    """The camera's Gaussian line spread per channel, in pixels of the developed image and in mm.

    ``sigma_px`` and ``sigma_px_stderr`` per channel; ``n_segments`` edge segments measured;
    ``pixel_pitch_um`` the footprint that converts them to mm on the reflector plane."""

    sigma_px: tuple[float, ...]
    sigma_px_stderr: tuple[float, ...]
    n_segments: int
    pixel_pitch_um: float

    @property
    def sigma_mm(self) -> tuple[float, ...]:
        return tuple(s * self.pixel_pitch_um / 1000.0 for s in self.sigma_px)

    @property
    def sigma_mm_stderr(self) -> tuple[float, ...]:
        return tuple(s * self.pixel_pitch_um / 1000.0 for s in self.sigma_px_stderr)

    @property
    def mean_sigma_mm(self) -> float:
        """The channels' mean line spread in mm: the one the fit blurs every channel's records with."""
        return float(np.mean(self.sigma_mm))

    @property
    def mean_sigma_mm_stderr(self) -> float:
        """Standard error of :attr:`mean_sigma_mm` (the channels' errors taken as independent)."""
        return float(np.sqrt(np.sum(np.square(self.sigma_mm_stderr))) / len(self.sigma_mm_stderr))


def _lines(gradient_profile: np.ndarray) -> np.ndarray:
    """Positions (pixel coordinates) of the board's lines from the mean |difference| along one axis: the
    difference of pixels i and i + 1 lies at i + 0.5."""
    from scipy import signal

    prof = ndimage.gaussian_filter1d(gradient_profile, 1.0)
    peaks, _ = signal.find_peaks(prof, prominence=0.3 * prof.max(), distance=4)
    return peaks.astype(np.float64) + 0.5


def _local_line(lum_rows: np.ndarray, x_mean: float, reach: int) -> float:
    """The column edge's position within a band of rows, near its position over the whole image (a
    rotated board's edge drifts along it)."""
    lo, hi = max(0, int(round(x_mean)) - reach), min(lum_rows.shape[1] - 1, int(round(x_mean)) + reach)
    g = np.abs(np.diff(lum_rows[:, lo : hi + 1], axis=1)).mean(axis=0)
    return float(lo + np.argmax(g) + 0.5) if g.size else x_mean


def _edge_model(coords: np.ndarray, lo: float, hi: float, x0: float, slope: float, sigma_x: float) -> np.ndarray:
    from scipy import special

    x, y = coords
    return lo + (hi - lo) * 0.5 * (1.0 + special.erf((x - x0 - slope * y) / (np.sqrt(2.0) * sigma_x)))


def _fit_segment(x: np.ndarray, y: np.ndarray, v: np.ndarray, x_line: float) -> float | None:
    """The line spread's sd (normal to the edge, pixels) of one edge segment; None when the fit fails."""
    from scipy import optimize

    left, right = float(np.median(v[x < x_line - 2])), float(np.median(v[x > x_line + 2]))
    try:
        p, _ = optimize.curve_fit(
            _edge_model,
            np.vstack([x, y]),
            v,
            p0=(left, right, x_line, 0.0, 0.7),
            bounds=([-np.inf, -np.inf, x_line - 3, -0.1, 0.05], [np.inf, np.inf, x_line + 3, 0.1, 5.0]),
            maxfev=4000,
        )
    except (RuntimeError, ValueError):
        return None
    return float(p[4] * np.cos(np.arctan(p[3])))


def measure_line_spread(
    reflectance: np.ndarray,
    pitch: PitchEstimate,
    square_px: float,
    channel_offsets_px: Sequence[tuple[float, float]] | None = None,
) -> LineSpread:
    """The camera's line spread from a bare checkerboard image (module docstring).

    Parameters
    ----------
    reflectance : ndarray, shape (H, W, C)
        The board in reflectance factors (flat-fielded), developed pixels.
    pitch : PitchEstimate
        The board's pixel footprint (:func:`stepedge.capture.pixel_pitch.estimate_pixel_pitch`).
    square_px : float
        The board's square size in pixels.
    channel_offsets_px : sequence of (dx, dy), optional
        Each channel's sampling offset in its pixel (0 for all when not given).

    Raises
    ------
    ValueError
        Fewer than :data:`MIN_SEGMENTS` edge segments could be fitted.
    """
    img = np.asarray(reflectance, dtype=np.float64)
    h, w, n_ch = img.shape
    offsets = np.zeros((n_ch, 2)) if channel_offsets_px is None else np.asarray(channel_offsets_px, float)
    lum = luminance(img)
    x_lines = _lines(np.abs(np.diff(lum, axis=1)).mean(axis=0))
    y_lines = _lines(np.abs(np.diff(lum, axis=0)).mean(axis=1))
    half = int(min(8, max(3, 0.25 * square_px)))
    margin = max(3.0, 0.2 * square_px)
    bounds = np.concatenate([[-0.5], y_lines, [h - 0.5]])
    sigmas: list[list[float]] = [[] for _ in range(n_ch)]
    n_segments = 0
    for x_mean in x_lines:
        for y_lo, y_hi in zip(bounds[:-1], bounds[1:]):
            r0, r1 = int(np.ceil(y_lo + margin)), int(np.floor(y_hi - margin))
            if r1 - r0 < 6:
                continue
            x_line = _local_line(lum[r0 : r1 + 1], x_mean, 2 * half)
            c0, c1 = int(round(x_line)) - half, int(round(x_line)) + half
            if c0 < 0 or c1 >= w:
                continue
            yy, xx = np.mgrid[r0 : r1 + 1, c0 : c1 + 1].astype(np.float64)
            y_mid = 0.5 * (r0 + r1)
            found = []
            for c in range(n_ch):
                v = img[r0 : r1 + 1, c0 : c1 + 1, c].ravel()
                ok = np.isfinite(v)
                xs, ys = (xx.ravel() + offsets[c, 0])[ok], (yy.ravel() + offsets[c, 1] - y_mid)[ok]
                found.append(_fit_segment(xs, ys, v[ok], x_line) if ok.sum() > 20 else None)
            if all(s is not None for s in found):
                n_segments += 1
                for c, s in enumerate(found):
                    sigmas[c].append(float(s))
    if n_segments < MIN_SEGMENTS:
        raise ValueError(
            f"reflector: line spread from {n_segments} edge segment(s), need {MIN_SEGMENTS}: the board shows "
            "too few sharp column edges clear of its corners"
        )
    arr = np.asarray(sigmas)
    return LineSpread(
        sigma_px=tuple(float(v) for v in arr.mean(axis=1)),
        sigma_px_stderr=tuple(float(v) for v in arr.std(axis=1, ddof=1) / np.sqrt(n_segments)),
        n_segments=n_segments,
        pixel_pitch_um=float(pitch.pixel_pitch_um),
    )


def binning_variance_mm2(pixel_pitch_um: float, record: RecordGeometry) -> float:
    """The variance (mm^2) the profile stage's binning adds: the resampled samples, at whole multiples
    of ``pixel_pitch_um`` from the edge, each covering one pitch, averaged area-weighted into the
    record's pixels (:func:`stepedge.capture.profile.area_resample`); the second moment of each record
    pixel's weights about its centre, averaged over the record's pixels (module docstring)."""
    p_mm = pixel_pitch_um / 1000.0
    edges = record.edges_mm()
    centres = record.x_mm()
    k = np.arange(np.floor(edges[0] / p_mm) - 1, np.ceil(edges[-1] / p_mm) + 2)
    u = k * p_mm
    overlap = np.clip(
        np.minimum(edges[1:, None], u[None, :] + p_mm / 2) - np.maximum(edges[:-1, None], u[None, :] - p_mm / 2),
        0.0,
        None,
    )
    weights = overlap / overlap.sum(axis=1, keepdims=True)
    return float(np.mean((weights * (u[None, :] - centres[:, None]) ** 2).sum(axis=1)))


def profile_line_spread_mm(
    camera_sigma_mm: float,
    camera_sigma_mm_stderr: float,
    pixel_pitch_um: float,
    interpolation_order: int,
    record: RecordGeometry | None = None,
) -> tuple[float, float]:
    """The line spread of a profile, (sd in mm, its standard error): the camera's, measured on the
    reflector, with the profile's resampling of spline order ``interpolation_order``
    (:data:`RESAMPLING_VARIANCE_PX2`) and, given the ``record`` it is binned into, the binning
    (:func:`binning_variance_mm2`) in quadrature."""
    extra_mm2 = RESAMPLING_VARIANCE_PX2.get(int(interpolation_order), 0.0) * (pixel_pitch_um / 1000.0) ** 2
    if record is not None:
        extra_mm2 += binning_variance_mm2(pixel_pitch_um, record)
    sigma = float(np.sqrt(camera_sigma_mm**2 + extra_mm2))
    return sigma, float(camera_sigma_mm_stderr * camera_sigma_mm / sigma) if sigma > 0 else 0.0
