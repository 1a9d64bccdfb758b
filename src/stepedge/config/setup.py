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
    "ReflectorAlbedos",
    "Illumination",
    "RecordGeometry",
    "SetupUncertainty",
    "GEOMETRIC_PARAMETERS",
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
    ``bands`` (config ``setup.reflector.white_albedo``, ``black_albedo``), and its coating.
    ``albedo_meaning`` says what the albedos are: ``measured``, the bare print's reflectance factor in
    air (the calibration's measurement), or ``base``, the Lambertian base under the coating, which is
    what the renderers take. For a Lambertian print (roughness 0) the two are one."""

    white_albedo: tuple[float, ...]
    black_albedo: tuple[float, ...]
    roughness: float
    coating_ior: float
    coating_thickness_mm: float
    albedo_meaning: str

    @property
    def glossy(self) -> bool:
        return self.roughness > 0

    def given_albedos(self) -> ReflectorAlbedos:
        """The albedos as given, in both meanings as far as they are known without the bare print's
        render: a Lambertian print's measured and base albedos are one; a glossy print's base is
        unknown (None) until solved from its measured value (:mod:`stepedge.render.bare_print`)."""
        white, black = tuple(self.white_albedo), tuple(self.black_albedo)
        if not self.glossy:
            return ReflectorAlbedos(
                meaning=self.albedo_meaning,
                white_measured=white,
                black_measured=black,
                white_base=white,
                black_base=black,
                max_reachable=1.0,
            )
        if self.albedo_meaning == "base":
            return ReflectorAlbedos(
                meaning="base",
                white_measured=None,
                black_measured=None,
                white_base=white,
                black_base=black,
                max_reachable=None,
            )
        return ReflectorAlbedos(
            meaning="measured",
            white_measured=white,
            black_measured=black,
            white_base=None,
            black_base=None,
            max_reachable=None,
        )


@dataclass(frozen=True, kw_only=True)
class ReflectorAlbedos:
    """The reflector's albedos per band in both meanings: ``*_measured`` the bare print's reflectance
    factor in air under the setup's light and camera, ``*_base`` the albedo of its Lambertian base, which
    the dictionary renders; ``meaning`` which of the two was given (config or calibration). A value not
    known is None: a glossy print's base before it is solved, its measured value when the base was
    given. ``max_reachable`` is the model's largest measured value R(1) where known."""

    meaning: str
    white_measured: tuple[float, ...] | None
    black_measured: tuple[float, ...] | None
    white_base: tuple[float, ...] | None
    black_base: tuple[float, ...] | None
    max_reachable: float | None

    @property
    def solved(self) -> bool:
        """Whether the base albedos (what is rendered) are known."""
        return self.white_base is not None and self.black_base is not None

    def as_dict(self) -> dict[str, Any]:
        """JSON-compatible: the meaning given, and per colour the measured and base albedos (lists)."""

        def values(v: tuple[float, ...] | None) -> list[float] | None:
            return None if v is None else [float(x) for x in v]

        return {
            "meaning": self.meaning,
            "white": {"measured": values(self.white_measured), "base": values(self.white_base)},
            "black": {"measured": values(self.black_measured), "base": values(self.black_base)},
            "max_reachable": self.max_reachable,
        }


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


#: The geometric setup parameters of the uncertainty budget (config ``setup.uncertainty``), each a
#: record derivative rendered by central differences on the records' own seeds; the reflector albedos'
#: come free from the same paths (:mod:`stepedge.render.fastpath`).
GEOMETRIC_PARAMETERS = ("thickness", "gel_thickness", "gel_ior", "sample_ior", "sample_roughness")


@dataclass(frozen=True, kw_only=True)
class SetupUncertainty:
    """Standard deviations of the setup parameters the fit takes as known (config
    ``setup.uncertainty``): the sample thickness (per sample; mm), the gel thickness (mm), the gel's and
    the sample's refractive index, the sample's roughness, and the reflector albedos (a number for
    every band, one per band, or None: the calibration's standard error)."""

    thickness_mm: float
    gel_thickness_mm: float
    gel_ior: float
    sample_ior: float
    sample_roughness: float
    reflector_white_albedo: object
    reflector_black_albedo: object
    derivative_passes: int | None = None

    def geometric_passes(self, passes: int) -> int:
        """How many of a path set's ``passes`` also trace the geometric derivatives' sides (the first ones):
        ``derivative_passes`` as given, by default an eighth of them and at least 2 (a derivative's
        standard error needs two), never more than ``passes``."""
        n = self.derivative_passes if self.derivative_passes is not None else max(2, passes // 8)
        return min(int(n), int(passes))

    def geometric_sd(self) -> dict[str, float]:
        """The sd of every geometric parameter (:data:`GEOMETRIC_PARAMETERS`), in that order."""
        return {
            "thickness": self.thickness_mm,
            "gel_thickness": self.gel_thickness_mm,
            "gel_ior": self.gel_ior,
            "sample_ior": self.sample_ior,
            "sample_roughness": self.sample_roughness,
        }

    def rendered_geometric(self) -> tuple[str, ...]:
        """The geometric parameters whose derivatives the dictionary renders (sd not 0)."""
        return tuple(k for k, v in self.geometric_sd().items() if v > 0)

    def albedo_sd(self, colour: str, n_bands: int, calibration_stderr: tuple[float, ...] | None) -> tuple[float, ...]:
        """The sd of the ``colour`` ("white" or "black") albedo per band: as given, else the
        calibration's standard error, else 0."""
        given = self.reflector_white_albedo if colour == "white" else self.reflector_black_albedo
        key = f"setup.uncertainty.reflector_{colour}_albedo"
        if given is None:
            if calibration_stderr is None:
                return (0.0,) * n_bands
            given = list(calibration_stderr)
        if isinstance(given, (int, float)):
            return (float(given),) * n_bands
        values = tuple(float(v) for v in given)
        if len(values) != n_bands:
            raise ValueError(f"{key}: {len(values)} values for {n_bands} bands ({list(values)})")
        return values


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
    uncertainty: SetupUncertainty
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
