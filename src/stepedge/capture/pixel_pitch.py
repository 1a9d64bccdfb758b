"""The pixel footprint from a checkerboard of known square size (paper Sect. 5.2)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["PitchEstimate", "luminance", "estimate_pixel_pitch"]


@dataclass(frozen=True)
class PitchEstimate:
    """Pixel footprint from the checkerboard."""

    pixel_pitch_um: float
    period_px_x: float
    period_px_y: float
    angle_deg: float
    n_lines_x: int
    n_lines_y: int


def luminance(image: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lum = np.nanmean(image, axis=2)
    return np.where(np.isfinite(lum), lum, np.nanmedian(lum))


def _line_positions(profile: np.ndarray) -> np.ndarray:
    """Sub-pixel positions of the peaks of a 1D |gradient| profile (index units)."""
    from scipy import signal  # imported where used: see stepedge.capture.line_spread

    prof = ndimage.gaussian_filter1d(profile, 1.0)
    peaks, _ = signal.find_peaks(prof, prominence=0.3 * prof.max(), distance=4)
    out = []
    for p in peaks:
        lo, hi = max(0, p - 3), min(prof.size, p + 4)
        seg = profile[lo:hi] - np.median(profile)
        seg = np.clip(seg, 0, None)
        if seg.sum() > 0:
            out.append(float((np.arange(lo, hi) * seg).sum() / seg.sum()))
    return np.array(out)


def _regular_fit(pos: np.ndarray) -> tuple[float, float]:
    """Fit pos_k = x0 + k * period; return (period, x0)."""
    pos = np.sort(pos)
    p0 = float(np.median(np.diff(pos)))
    k = np.rint((pos - pos[0]) / p0)
    period, x0 = np.polyfit(k, pos, 1)
    return float(period), float(x0)


def estimate_pixel_pitch(image: np.ndarray, square_mm: float) -> PitchEstimate:
    """Pixel footprint (um) from a checkerboard image of known square size.

    The checker lines are located as peaks of the mean |d/dx| (and |d/dy|)
    profile; their spacing is fitted as a regular grid. A small board rotation
    is measured from the shift of the lines between the top and bottom (left
    and right) halves and corrected (spacing * cos(angle)).
    """
    lum = luminance(image)
    gx = np.abs(np.diff(lum, axis=1))
    gy = np.abs(np.diff(lum, axis=0))
    h, w = lum.shape

    def lines(g: np.ndarray) -> np.ndarray:
        return _line_positions(g.mean(axis=0))

    px, py = lines(gx), lines(gy.T)
    if px.size < 2 and py.size < 2:
        raise ValueError("checkerboard: fewer than two lines found in either direction")
    angles, periods = [], []
    for pos, g, _extent in ((px, gx, h), (py, gy.T, w)):
        if pos.size < 2:
            continue
        period, _ = _regular_fit(pos)
        half = g.shape[0] // 2
        a_pos, b_pos = lines(g[:half]), lines(g[half:])
        if a_pos.size and b_pos.size:
            x0a = _regular_fit(a_pos)[1] if a_pos.size > 1 else a_pos[0]
            x0b = _regular_fit(b_pos)[1] if b_pos.size > 1 else b_pos[0]
            d = (x0b - x0a + period / 2) % period - period / 2
            angles.append(np.arctan2(d, half))
        periods.append(period)
    # the two directions give opposite signs of the same rotation
    ang = float(np.mean(np.abs(angles))) if angles else 0.0
    sign = np.sign(angles[0]) if angles else 1.0
    corrected = [p * np.cos(ang) for p in periods]
    pitch_um = square_mm * 1000.0 / float(np.mean(corrected))
    pxp = corrected[0] if px.size >= 2 else float("nan")
    pyp = corrected[-1] if py.size >= 2 else float("nan")
    return PitchEstimate(
        pixel_pitch_um=float(pitch_um),
        period_px_x=float(pxp),
        period_px_y=float(pyp),
        angle_deg=float(np.rad2deg(ang) * sign),
        n_lines_x=int(px.size),
        n_lines_y=int(py.size),
    )
