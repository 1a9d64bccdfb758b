"""The virtual measurement stack (config section ``setup``): glass slip, gel, sample surface, reflector,
illumination and the camera's record geometry."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from stepedge.config.deprecated import translate_renamed_keys
from stepedge.config.schema import Section

__all__ = [
    "GlassSlip",
    "Gel",
    "SampleSurface",
    "Reflector",
    "Illumination",
    "RecordGeometry",
    "Setup",
    "RING_RESOLUTION_DEG",
]

#: Angular resolution (degrees) of the ring emitter's polar-angle table; ring limits must be multiples.
RING_RESOLUTION_DEG = 0.1


@dataclass(frozen=True, kw_only=True)
class GlassSlip:
    thickness_mm: float
    ior: float


@dataclass(frozen=True, kw_only=True)
class Gel:
    thickness_mm: float
    ior: float


@dataclass(frozen=True, kw_only=True)
class SampleSurface:
    ior: float
    roughness: float


@dataclass(frozen=True, kw_only=True)
class Reflector:
    """The checkerboard reflector under the sample: its white and black albedos, one per band of
    ``bands`` (config ``setup.reflector.white_albedo``, ``black_albedo``), and its coating."""

    white_albedo: tuple[float, ...]
    black_albedo: tuple[float, ...]
    roughness: float
    coating_ior: float
    coating_thickness_mm: float


@dataclass(frozen=True, kw_only=True)
class Illumination:
    kind: str
    theta_min_deg: float
    theta_max_deg: float


@dataclass(frozen=True, kw_only=True)
class RecordGeometry:
    """The orthographic camera's footprint: ``pixels`` across the edge over ``width_mm``, each
    integrated over ``height_mm`` along it; the edge is at x = 0, the black reflector at x < 0."""

    pixels: int
    width_mm: float
    height_mm: float

    @property
    def pixel_mm(self) -> float:
        return self.width_mm / self.pixels

    def x_mm(self) -> np.ndarray:
        """Pixel centres across the edge: ``-w/2 + (i + 1/2) w/N``."""
        return -0.5 * self.width_mm + (np.arange(self.pixels) + 0.5) * self.pixel_mm

    def edges_mm(self) -> np.ndarray:
        """Pixel edges across the edge, ``-w/2`` to ``w/2`` (``pixels + 1`` values)."""
        return np.linspace(-self.width_mm / 2, self.width_mm / 2, self.pixels + 1)


@dataclass(frozen=True, kw_only=True)
class Setup(Section):
    """The virtual measurement stack (paper Sect. 4.1 and 5.1), lengths in mm."""

    SECTION: ClassVar[str] = "setup"
    glass_slip: GlassSlip
    gel: Gel
    sample: SampleSurface
    reflector: Reflector
    illumination: Illumination
    record: RecordGeometry
    lateral_extent_mm: float
    #: how a rough interface scatters: "multiple_scattering" (energy-conserving) or "single_scattering"
    interfaces: str

    @classmethod
    def from_section(cls, section: Mapping[str, Any] | None = None) -> Setup:
        """The setup of a (partial) section; a renamed key (``reflector.white_rgb``) is read under its new
        name, with a warning (:mod:`stepedge.config.deprecated`)."""
        return super().from_section(translate_renamed_keys(section, within="setup"))

    def replace_reflector(self, *, white_albedo: tuple[float, ...], black_albedo: tuple[float, ...]) -> Setup:
        """The same stack with the reflector's albedos (one per band) replaced."""
        return dataclasses.replace(
            self,
            reflector=dataclasses.replace(
                self.reflector, white_albedo=tuple(white_albedo), black_albedo=tuple(black_albedo)
            ),
        )

    def unit_reflector(self) -> Setup:
        """The same stack with a reflector of albedo 1 on both sides (the fast renderer's paths)."""
        n = len(self.reflector.white_albedo)
        return self.replace_reflector(white_albedo=(1.0,) * n, black_albedo=(1.0,) * n)
