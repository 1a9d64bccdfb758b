"""The measurement stack as data: the interfaces of the virtual setup (paper Sect. 4.1, 5.1, Fig. 3).

From the bottom up: the step-edge reflector's Lambertian base (black/white) at z = 0, for a glossy
reflector (``setup.reflector.roughness > 0``) a clear coating of ``coating_thickness_mm`` under a
rough (GGX) dielectric interface, a gel layer, the sample slab of thickness t, a second gel layer and
the glass slip, under air. Each interface is a plane with the refractive index below it
(``ior_below``) and above it (``ior_above``) and the GGX roughness of its surface (0: smooth);
``medium_below``/``medium_above`` say whether the sample's scattering medium fills that side. The
base's albedo enters a path only where it hits the base: every interface is albedo-free. Pure data,
no renderer.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from stepedge.config import RenderSettings, Setup

__all__ = [
    "Interface",
    "trace_model",
    "COATING",
    "coating_interface",
    "stack_interfaces",
    "stack_top_mm",
    "reflector_base_clearance_mm",
    "white_reference",
]

#: Name of the reflector's coating interface (present when the reflector is glossy).
COATING = "reflector_coating"


@dataclass(frozen=True, kw_only=True)
class Interface:
    name: str
    z_mm: float
    ior_below: float
    ior_above: float
    medium_below: bool
    medium_above: bool
    roughness: float
    #: a rough interface's microfacet model: "multiple_scattering" (energy-conserving) or "single_scattering"
    microfacet: str = "multiple_scattering"

    @property
    def rough(self) -> bool:
        return self.roughness > 0

    @property
    def walk(self) -> bool:
        """A rough interface of the energy-conserving model (:mod:`stepedge.render.microfacet`)."""
        return self.rough and self.microfacet == "multiple_scattering"


def coating_interface(setup: Setup, ior_above: float) -> Interface:
    """The glossy reflector's coating interface (coating IOR below, ``ior_above`` above: the gel in the
    stack, air for the bare print)."""
    refl = setup.reflector
    return Interface(
        name=COATING,
        z_mm=refl.coating_thickness_mm,
        ior_below=refl.coating_ior,
        ior_above=ior_above,
        medium_below=False,
        medium_above=False,
        roughness=refl.roughness,
        microfacet=setup.interfaces,
    )


def stack_interfaces(setup: Setup, thickness_mm: float) -> tuple[Interface, ...]:
    """The dielectric interfaces above the reflector's base, bottom to top, for a sample of
    ``thickness_mm``: the reflector's coating (glossy reflector only), then gel/sample, sample/gel,
    gel/glass and glass/air."""
    gel, glass, sample, refl = setup.gel, setup.glass_slip, setup.sample, setup.reflector
    coating: tuple[Interface, ...] = ()
    zc = 0.0
    if refl.roughness > 0:
        zc = refl.coating_thickness_mm
        coating = (coating_interface(setup, gel.ior),)
    z0 = zc + gel.thickness_mm
    z1 = z0 + thickness_mm
    z2 = z1 + gel.thickness_mm
    z3 = z2 + glass.thickness_mm
    r = sample.roughness
    return coating + (
        Interface(
            name="gel_sample",
            z_mm=z0,
            ior_below=gel.ior,
            ior_above=sample.ior,
            medium_below=False,
            medium_above=True,
            roughness=r,
            microfacet=setup.interfaces,
        ),
        Interface(
            name="sample_gel",
            z_mm=z1,
            ior_below=sample.ior,
            ior_above=gel.ior,
            medium_below=True,
            medium_above=False,
            roughness=r,
            microfacet=setup.interfaces,
        ),
        Interface(
            name="gel_glass",
            z_mm=z2,
            ior_below=gel.ior,
            ior_above=glass.ior,
            medium_below=False,
            medium_above=False,
            roughness=0.0,
        ),
        Interface(
            name="glass_air",
            z_mm=z3,
            ior_below=glass.ior,
            ior_above=1.0,
            medium_below=False,
            medium_above=False,
            roughness=0.0,
        ),
    )


def stack_top_mm(setup: Setup, thickness_mm: float) -> float:
    return stack_interfaces(setup, thickness_mm)[-1].z_mm


def reflector_base_clearance_mm(setup: Setup) -> float:
    """Height of the lowest interface above the reflector's base (the coating, or the gel/sample
    interface): a surface hit below half of it is a hit of the base."""
    return stack_interfaces(setup, 1.0)[0].z_mm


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


def trace_model(setup: Setup, settings: RenderSettings) -> dict[str, Any]:
    """What, besides a stack's geometry and the path counts, determines a fast-renderer trace, as
    JSON-compatible data: the interfaces' model, the light and the render settings the tracer takes
    (variant, max_depth, rr_depth, seed). The cached renders' keys (the bare print's response, the
    chart's patch table) start from it."""
    return {
        "interfaces": setup.interfaces,
        "illumination": dataclasses.asdict(setup.illumination),
        "variant": settings.variant,
        "max_depth": settings.max_depth,
        "rr_depth": settings.rr_depth,
        "seed": settings.seed,
    }
