"""The measurement stack as data: the interfaces of the virtual setup (paper Sect. 4.1, 5.1, Fig. 3).

From the bottom up: the step-edge reflector at z = 0, a gel layer, the sample slab of thickness t,
a second gel layer and the glass slip, under air. Each interface is a plane with the refractive
index below it (``ior_below``) and above it (``ior_above``); ``medium_below``/``medium_above`` say
whether the sample's scattering medium fills that side. Pure data, no renderer.
"""

from __future__ import annotations

from dataclasses import dataclass

from stepedge.config import Setup

__all__ = ["Interface", "stack_interfaces", "stack_top_mm", "white_reference"]


@dataclass(frozen=True)
class Interface:
    name: str
    z_mm: float
    ior_below: float
    ior_above: float
    medium_below: bool
    medium_above: bool
    rough: bool


def stack_interfaces(setup: Setup, thickness_mm: float) -> tuple[Interface, ...]:
    """The four dielectric interfaces above the reflector, bottom to top, for a sample of ``thickness_mm``."""
    gel, glass, sample = setup.gel, setup.glass_slip, setup.sample
    z0 = gel.thickness_mm
    z1 = z0 + thickness_mm
    z2 = z1 + gel.thickness_mm
    z3 = z2 + glass.thickness_mm
    rough = sample.roughness > 0
    return (
        Interface("gel_sample", z0, gel.ior, sample.ior, False, True, rough),
        Interface("sample_gel", z1, sample.ior, gel.ior, True, False, rough),
        Interface("gel_glass", z2, gel.ior, glass.ior, False, False, False),
        Interface("glass_air", z3, glass.ior, 1.0, False, False, False),
    )


def stack_top_mm(setup: Setup, thickness_mm: float) -> float:
    return stack_interfaces(setup, thickness_mm)[-1].z_mm


def white_reference(setup: Setup) -> float:
    """Radiance of an ideal white Lambertian reflector under the setup's light, for unit emitter radiance.

    L_white = (1/pi) * integral of L_e(w) cos(theta) dw. For the ring (unit radiance for polar angles
    theta_min..theta_max from the camera axis) this is sin^2(theta_max) - sin^2(theta_min); for the
    constant environment it is 1. Records are rendered radiance divided by this value, i.e.
    reflectance factors.
    """
    ill = setup.illumination
    if ill.kind == "constant":
        return 1.0
    import math

    a, b = math.radians(ill.theta_min_deg), math.radians(ill.theta_max_deg)
    return math.sin(b) ** 2 - math.sin(a) ** 2
