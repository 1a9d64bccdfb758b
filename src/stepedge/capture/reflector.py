"""The reflector's white and black reflectance factors, from a bare checkerboard image in reflectance units
(paper Sect. 5.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from stepedge.capture.flat_field import Box
from stepedge.capture.pixel_pitch import luminance

__all__ = ["ReflectorAlbedo", "measure_reflector_albedo"]


@dataclass(frozen=True)
class ReflectorAlbedo:
    """White and black reflectance factors of the reflector (per channel)."""

    white_albedo: tuple[float, ...]
    black_albedo: tuple[float, ...]
    white_albedo_stderr: tuple[float, ...]
    black_albedo_stderr: tuple[float, ...]
    n_white: int
    n_black: int


def measure_reflector_albedo(
    reflectance: np.ndarray, margin_px: float, trim: float = 0.1, region: Box | None = None
) -> ReflectorAlbedo:
    """White/black reflectance factors of a bare checkerboard image.

    Pixels are split at the midpoint of the 5th and 95th luminance
    percentiles; each class is eroded by ``margin_px`` (away from the blurred
    square borders) and averaged with a ``trim``-trimmed mean per channel.
    """
    from scipy import stats  # imported where used: see stepedge.capture.line_spread

    img = reflectance if region is None else reflectance[region.slices]
    lum = luminance(img)
    thr = 0.5 * (np.percentile(lum, 5) + np.percentile(lum, 95))
    it = max(1, int(round(margin_px)))
    border = np.zeros(lum.shape, bool)
    border[it:-it, it:-it] = True
    finite = np.isfinite(img).all(axis=2)
    res = {}
    for name, mask in (("white", lum > thr), ("black", lum < thr)):
        m = ndimage.binary_erosion(mask, iterations=it) & border & finite
        if m.sum() < 10:
            raise ValueError(f"reflector: too few {name} pixels left after a {it}-px margin")
        vals = img[m]
        res[name] = (
            tuple(float(stats.trim_mean(vals[:, c], trim)) for c in range(img.shape[2])),
            tuple(float(vals[:, c].std() / np.sqrt(vals.shape[0])) for c in range(img.shape[2])),
            int(m.sum()),
        )
    return ReflectorAlbedo(
        white_albedo=res["white"][0],
        black_albedo=res["black"][0],
        white_albedo_stderr=res["white"][1],
        black_albedo_stderr=res["black"][1],
        n_white=res["white"][2],
        n_black=res["black"][2],
    )
