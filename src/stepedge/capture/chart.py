"""A colour chart's patches measured in a raw capture, with the edges' calibration (paper Sect. 5.2, 6).

Each patch's square window (the chart sheet's ``x_px``, ``y_px``, ``size_px`` in the developed image of
:func:`stepedge.capture.raw.load_raw`) is flat-field corrected when a flat field is given, turned into
reflectance factors by the calibration's neutral-patch line per band
(:func:`stepedge.capture.linearity.to_reflectance`), and averaged robustly: the mean of the window's
values within the trimmed central part (``trim`` at each end), and its standard deviation as the
spread of the values over the square root of their number, so that the chart's statistic weighs a
patch by its noise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from stepedge.capture.flat_field import apply_flat_field
from stepedge.capture.linearity import to_reflectance
from stepedge.render.chart import ChartPatch
from stepedge.scale import ReflectanceScale

__all__ = ["PATCH_TRIM", "patch_window", "measure_patch"]

#: Fraction of a window's values trimmed at each end before averaging
PATCH_TRIM = 0.1


def patch_window(image: np.ndarray, x_px: float, y_px: float, size_px: int) -> np.ndarray:
    """The square window of ``size_px`` centred on (x_px, y_px) of an (H, W, band) image (ValueError when it
    is not inside)."""
    h, w = image.shape[:2]
    x0, y0 = int(round(x_px - size_px / 2.0)), int(round(y_px - size_px / 2.0))
    if x0 < 0 or y0 < 0 or x0 + size_px > w or y0 + size_px > h:
        raise ValueError(f"window of {size_px} px at ({x_px:g}, {y_px:g}) is not inside the {w} x {h} image")
    return image[y0 : y0 + size_px, x0 : x0 + size_px]


def measure_patch(
    image: np.ndarray,
    *,
    patch: str,
    fractions: dict[str, float],
    x_px: float,
    y_px: float,
    size_px: int,
    scale: ReflectanceScale,
    bands: Sequence[str],
    flat_relative: np.ndarray | None = None,
    trim: float = PATCH_TRIM,
) -> ChartPatch:
    """One patch's reflectance factor and standard deviation per band from a developed linear image."""
    img = np.asarray(image, float)
    if flat_relative is not None:
        img = apply_flat_field(img, flat_relative)
    window = to_reflectance(patch_window(img, x_px, y_px, size_px), scale.gains, scale.offsets)
    refl, sd = {}, {}
    for c, band in enumerate(bands):
        v = np.sort(window[..., c].ravel())
        v = v[np.isfinite(v)]
        if v.size < 4:
            raise ValueError(f"patch {patch}: band {band} has fewer than 4 unsaturated pixels in its window")
        k = int(math.floor(trim * v.size))
        core = v[k : v.size - k]
        refl[band] = float(core.mean())
        sd[band] = float(max(core.std(ddof=1), 1e-6) / math.sqrt(core.size))
    return ChartPatch(patch_id=patch, fractions=dict(fractions), reflectance=refl, sd=sd)
