"""A material's measured profiles (:class:`Profiles`): per thickness and band, the reflectance factors and their
standard errors on the record's pixel grid, shape ``(t, band, pixel)``.

Extraction builds it (:func:`stepedge.capture.combine.material_profiles`, from raw captures and from user-given
profile files alike), ``stepedge.formats.profiles_csv`` writes and reads it as ``profiles.csv``, and the fit takes
it as it is. It is defined here, in the capture layer, because that is the lowest layer that builds it (layers
import downwards only); the file format alone belongs to ``stepedge.formats.profiles_csv``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Profiles"]


@dataclass(frozen=True)
class Profiles:
    """Measured profiles of one material.

    Attributes
    ----------
    material : str
    thickness_mm : tuple of float
        Sample thicknesses, one per row of ``values``, ascending.
    x_mm : ndarray, shape (n_pixel,)
        Pixel centres (the edge at 0).
    values : ndarray, shape (n_thickness, n_band, n_pixel)
        Reflectance factors on the ``x_mm`` grid.
    stderr : ndarray or None
        Per-pixel standard error of ``values`` (same shape), if known.
    bands : tuple of str
        The band names, one per row of the band axis.
    disagreeing : tuple of tuple of str
        Per thickness, the bands whose captures disagreed beyond their noise (combined anyway); empty
        tuples when none did (default: none at any thickness).
    thickness_sd_mm : tuple of float
        Per thickness, the sd of the sample's thickness in mm as the sample sheet gives it (column
        ``thickness_sd_mm``), NaN where it gives none; empty when none is given at any thickness.
    """

    material: str
    thickness_mm: tuple[float, ...]
    x_mm: np.ndarray = field(repr=False)
    values: np.ndarray = field(repr=False)
    stderr: np.ndarray | None = field(repr=False)
    bands: tuple[str, ...]
    disagreeing: tuple[tuple[str, ...], ...] = ()
    thickness_sd_mm: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.thickness_sd_mm and len(self.thickness_sd_mm) != len(self.thickness_mm):
            raise ValueError(
                f"material {self.material!r}: {len(self.thickness_sd_mm)} thickness sds for "
                f"{len(self.thickness_mm)} thicknesses"
            )

    @property
    def captures_disagree(self) -> tuple[str, ...]:
        """The bands whose captures disagreed at any thickness, in band order."""
        named = {b for per_t in self.disagreeing for b in per_t}
        return tuple(b for b in self.bands if b in named)
