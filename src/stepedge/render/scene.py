"""Mitsuba 3 scene factory for the virtual measurement setup (paper Sect. 4.1, Fig. 3), in millimetres.

With :mod:`stepedge.render.volpath`, :mod:`stepedge.render.fastpath` and :mod:`stepedge.render.microfacet` (the rough
interfaces) the only modules that import Mitsuba, and
the one place where the variant is chosen (:func:`select_variant`). :func:`make_scene` returns a plain dict for
``mi.load_dict``; a scene is loaded once per job and then updated through ``mi.traverse`` with
:func:`update_scene` (loading scenes repeatedly leaks memory).

Stack, bottom to top (a rectangle's normal is +z, so ``int_ior``/``interior`` is the layer below):
two half-plane rectangles of the reflector's Lambertian base at z = 0 (black for x < 0, white for
x > 0), for a glossy reflector its clear coating under a rough dielectric (GGX) interface
(:data:`stepedge.render.setup.COATING`), the gel, the sample slab with its homogeneous Henyey-Greenstein
medium between ``gel_sample`` and ``sample_gel``, gel, glass slip, air (:func:`stepedge.render.setup.stack_interfaces`).
The coating is geometry, not a layered BSDF, so that the base's albedo enters a path only where the
path hits the base; Mitsuba's ``roughplastic`` stands in for it only as a comparison
(``reflector_model="roughplastic"``: the base itself at the coating's height with that BSDF). Light comes from
an environment at infinity: a ring of polar
angles around the camera axis (default 30-60 degrees, like the paper's toroidal emitter; no
specular reflection of it reaches the camera) or a constant environment. The sensor is an
orthographic camera looking straight down whose film row spans ``record.width_mm`` across the edge
and ``record.height_mm`` along it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stepedge.config import RING_RESOLUTION_DEG, Setup
from stepedge.medium import Medium
from stepedge.render import microfacet
from stepedge.render.setup import COATING, Interface, stack_interfaces, stack_top_mm

__all__ = [
    "DEFAULT_VARIANT",
    "FALLBACK_VARIANT",
    "REFLECTOR_MODELS",
    "select_variant",
    "make_scene",
    "update_scene",
    "ring_bitmap",
    "interface_bsdf",
    "reflector_bsdf",
    "light_dict",
    "medium_dict",
    "opaque_float",
    "KernelCensus",
    "MEDIUM_ID",
]

DEFAULT_VARIANT = "llvm_ad_rgb"
FALLBACK_VARIANT = "scalar_rgb"
MEDIUM_ID = "sample_medium"
#: How a glossy reflector is built: "coating" (geometry, the model both renderers use) or
#: "roughplastic" (Mitsuba's layered BSDF, kept for comparison with stock volpath only).
REFLECTOR_MODELS = ("coating", "roughplastic")


def select_variant(variant: str = DEFAULT_VARIANT) -> str:
    """Set the Mitsuba variant (the one place the project does so) and return the one in use.

    If the LLVM variant cannot start (Dr.Jit needs libLLVM, e.g. Debian's ``libllvm19``), fall back
    to ``scalar_rgb`` with a warning that says why.
    """
    import mitsuba as mi

    if mi.variant() == variant:
        return variant
    try:
        mi.set_variant(variant)
        if variant.startswith("llvm"):
            import drjit as dr

            dr.eval(mi.Float(1.0) + 1.0)  # fails here when libLLVM is missing
    except (ImportError, RuntimeError, AttributeError) as exc:
        if variant != DEFAULT_VARIANT:
            raise
        warnings.warn(
            f"Mitsuba variant {variant} unavailable ({exc}); falling back to {FALLBACK_VARIANT}. "
            "Install libLLVM (Debian: apt-get install libllvm19) for the fast CPU variant.",
            RuntimeWarning,
            stacklevel=2,
        )
        mi.set_variant(FALLBACK_VARIANT)
        return FALLBACK_VARIANT
    return variant


def opaque_float(value: float) -> Any:
    """A float as an opaque Dr.Jit value in the vectorised variants (a kernel parameter, not a constant
    compiled into the kernel), as a plain float in the scalar variant."""
    import mitsuba as mi

    if mi.variant().startswith("scalar"):
        return float(value)
    import drjit as dr

    return dr.opaque(mi.Float, float(value))


@dataclass
class KernelCensus:
    """The Dr.Jit kernels a job launches, from Dr.Jit's kernel history (vectorised variants only).

    ``distinct`` counts distinct kernel hashes; ``compiled`` those Dr.Jit compiled here, ``from_cache``
    those it loaded from its on-disk kernel cache (``~/.drjit``), ``compile_s`` the compile time.
    Call :meth:`start` before rendering and :meth:`take` as often as convenient (it drains the
    history, which holds each kernel's source)."""

    distinct: set = field(default_factory=set)
    compiled: int = 0
    from_cache: int = 0
    compile_s: float = 0.0
    active: bool = False

    def start(self, variant: str = DEFAULT_VARIANT) -> KernelCensus:
        """Set the variant (:func:`select_variant`) and start counting."""
        if not select_variant(variant).startswith("scalar"):
            import drjit as dr

            dr.set_flag(dr.JitFlag.KernelHistory, True)
            dr.kernel_history()
            self.active = True
        return self

    def take(self) -> KernelCensus:
        if not self.active:
            return self
        import drjit as dr

        for k in dr.kernel_history():
            if k.get("type") != dr.KernelType.JIT or k["hash"] in self.distinct:
                continue
            self.distinct.add(k["hash"])
            if k.get("cache_disk"):
                self.from_cache += 1
            elif not k.get("cache_hit"):
                self.compiled += 1
                self.compile_s += 1e-3 * float(k.get("backend_time", 0.0) + k.get("codegen_time", 0.0))
        return self

    def summary(self) -> str:
        if not self.active:
            return "kernels: not counted (scalar variant)"
        return (
            f"kernels: {len(self.distinct)} distinct ({self.compiled} compiled in {self.compile_s:.1f} s, "
            f"{self.from_cache} loaded from Dr.Jit's cache)"
        )


def ring_bitmap(theta_min_deg: float, theta_max_deg: float) -> np.ndarray:
    """Lat-long table of a unit-radiance ring: rows are polar angles from the pole, 0..180 deg.

    Mitsuba's ``envmap`` treats row i as a sample at theta = 180 deg * i / (rows - 1) and interpolates
    linearly between rows. With rows every RING_RESOLUTION_DEG, the ring's limits fall on rows, which
    get the value 1/2 (a limit on a pole, 0 or 180 deg, gets 1): the radiance then ramps linearly and
    symmetrically through 1/2 exactly at
    theta_min and theta_max, and the ring's irradiance equals that of the sharp ring to second order
    in the row spacing (so :func:`stepedge.render.setup.white_reference` holds).
    """
    rows = int(round(180.0 / RING_RESOLUTION_DEG)) + 1
    lo = int(round(theta_min_deg / RING_RESOLUTION_DEG))
    hi = int(round(theta_max_deg / RING_RESOLUTION_DEG))
    band = np.zeros(rows, np.float32)
    band[lo + 1 : hi] = 1.0
    # a limit on a pole is no boundary: the pole row belongs to the ring whole
    band[lo] = 1.0 if lo == 0 else 0.5
    band[hi] = 1.0 if hi == rows - 1 else 0.5
    return np.repeat(band[:, None, None], 3, axis=2).repeat(8, axis=1)


def interface_bsdf(itf: Interface) -> dict[str, Any]:
    """The BSDF dict of one dielectric interface: smooth, or GGX-rough with the interface's roughness,
    as the energy-conserving multiple-scattering microsurface (:mod:`stepedge.render.microfacet`,
    registered with Mitsuba here) or Mitsuba's single-scattering ``roughdielectric``."""
    if itf.rough:
        if itf.walk:
            microfacet.register()
            return {
                "type": microfacet.PLUGIN,
                "alpha": itf.roughness,
                "int_ior": itf.ior_below,
                "ext_ior": itf.ior_above,
            }
        return {
            "type": "roughdielectric",
            "distribution": "ggx",
            "alpha": itf.roughness,
            "int_ior": itf.ior_below,
            "ext_ior": itf.ior_above,
        }
    return {"type": "dielectric", "int_ior": itf.ior_below, "ext_ior": itf.ior_above}


def _plane(mi: Any, x0: float, x1: float, z: float, half_y: float) -> Any:
    return mi.ScalarTransform4f().translate([0.5 * (x0 + x1), 0.0, z]).scale([0.5 * (x1 - x0), half_y, 1.0])


def _camera(mi: Any, setup: Setup, top_mm: float) -> Any:
    """Orthographic camera 1 mm above the stack looking down -z; camera space spans x in [-1, 1] and
    y in [-1/aspect, 1/aspect], scaled here to the record's width and height."""
    rec = setup.record
    return (
        mi.ScalarTransform4f()
        .look_at(origin=[0.0, 0.0, top_mm + 1.0], target=[0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
        .scale([0.5 * rec.width_mm, 0.5 * rec.height_mm * rec.pixels, 1.0])
    )


def reflector_bsdf(setup: Setup, albedo: tuple[float, ...], model: str = "coating") -> dict[str, Any]:
    """The BSDF dict of one side of the reflector, of the given albedo per band (a Mitsuba ``rgb``
    value): Lambertian (its coating, if any, is an interface of its own), or Mitsuba's ``roughplastic``
    for the comparison model."""
    refl = {"type": "rgb", "value": list(albedo)}
    if model == "roughplastic" and setup.reflector.roughness > 0:
        return {
            "type": "roughplastic",
            "distribution": "ggx",
            "alpha": setup.reflector.roughness,
            "diffuse_reflectance": refl,
            "int_ior": setup.reflector.coating_ior,
            "ext_ior": setup.gel.ior,
            "nonlinear": False,
        }
    return {"type": "diffuse", "reflectance": refl}


def medium_dict(medium: Medium) -> dict[str, Any]:
    """The sample's homogeneous Henyey-Greenstein medium (sigma_t = mu: the scene is in mm)."""
    return {
        "type": "homogeneous",
        "sigma_t": float(medium.mu_per_mm),
        "albedo": float(medium.alpha),
        "phase": {"type": "hg", "g": float(medium.g)},
    }


def light_dict(setup: Setup) -> dict[str, Any]:
    """The environment at infinity: the ring of polar angles around the camera axis, or constant."""
    import mitsuba as mi

    ill = setup.illumination
    if ill.kind == "constant":
        return {"type": "constant", "radiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}
    return {
        "type": "envmap",
        "bitmap": mi.Bitmap(ring_bitmap(ill.theta_min_deg, ill.theta_max_deg)),
        # the envmap's pole is its local +y; turn it onto the camera axis +z
        "to_world": mi.ScalarTransform4f().rotate([1.0, 0.0, 0.0], 90.0),
    }


def _scene_interfaces(setup: Setup, t_mm: float, model: str) -> tuple[tuple[Interface, ...], float]:
    """The interfaces the scene builds and the height of the reflector's rectangles."""
    if model not in REFLECTOR_MODELS:
        raise ValueError(f"reflector_model {model!r}: expected one of {REFLECTOR_MODELS}")
    itfs = stack_interfaces(setup, t_mm)
    if model == "roughplastic" and itfs[0].name == COATING:
        return itfs[1:], itfs[0].z_mm
    return itfs, 0.0


def make_scene(
    setup: Setup,
    *,
    t_mm: float,
    medium: Medium,
    max_depth: int,
    integrator: dict[str, Any] | None = None,
    reflector_model: str = "coating",
) -> dict[str, Any]:
    """Build the Mitsuba scene dict of the virtual setup for one sample medium.

    Parameters
    ----------
    setup : Setup
        Stack geometry, indices, reflector, light and record geometry (mm).
    t_mm : float
        Sample thickness t in mm.
    medium : Medium
        The sample's extinction mu (sigma_t, 1/mm; the scene is in mm), single-scattering albedo and
        Henyey-Greenstein anisotropy.
    max_depth : int
        Path length limit; Russian roulette is switched off (``rr_depth`` > ``max_depth``) since
        it is very noisy at high albedo.
    integrator : dict, optional
        Integrator dict to use instead of stock ``volpath``.
    reflector_model : str
        A glossy reflector as a coating interface over the Lambertian base ("coating", what the
        dictionary renders), or as Mitsuba's ``roughplastic`` BSDF ("roughplastic", a comparison).
    """
    import mitsuba as mi

    ext = setup.lateral_extent_mm
    itfs, z_base = _scene_interfaces(setup, t_mm, reflector_model)
    top = stack_top_mm(setup, t_mm)
    scene: dict[str, Any] = {
        "type": "scene",
        "integrator": integrator
        or {"type": "volpath", "max_depth": int(max_depth), "rr_depth": int(max_depth) + 1, "hide_emitters": False},
        "sensor": {
            "type": "orthographic",
            "to_world": _camera(mi, setup, top),
            "near_clip": 0.01,
            "far_clip": 1000.0,
            "film": {
                "type": "hdrfilm",
                "width": setup.record.pixels,
                "height": 1,
                "rfilter": {"type": "box"},
                "pixel_format": "rgb",
                "sample_border": False,
            },
            "sampler": {"type": "independent", "sample_count": 1},
        },
        MEDIUM_ID: medium_dict(medium),
        "reflector_black": {
            "type": "rectangle",
            "to_world": _plane(mi, -ext, 0.0, z_base, ext),
            "bsdf": reflector_bsdf(setup, setup.reflector.black_albedo, reflector_model),
        },
        "reflector_white": {
            "type": "rectangle",
            "to_world": _plane(mi, 0.0, ext, z_base, ext),
            "bsdf": reflector_bsdf(setup, setup.reflector.white_albedo, reflector_model),
        },
    }
    for itf in itfs:
        shape: dict[str, Any] = {
            "type": "rectangle",
            "to_world": _plane(mi, -ext, ext, itf.z_mm, ext),
            "bsdf": interface_bsdf(itf),
        }
        if itf.medium_below:
            shape["interior"] = {"type": "ref", "id": MEDIUM_ID}
        if itf.medium_above:
            shape["exterior"] = {"type": "ref", "id": MEDIUM_ID}
        scene[itf.name] = shape
    scene["light"] = light_dict(setup)
    return scene


def update_scene(params: Any, setup: Setup, *, t_mm: float, medium: Medium, reflector_model: str = "coating") -> None:
    """Set the sample medium and thickness of a loaded scene through its ``mi.traverse`` parameters
    (the coating does not move: only the interfaces above the sample's lower gel do). The medium's
    values are opaque (:func:`opaque_float`), so that a new medium needs no new kernel."""
    import mitsuba as mi

    ext = setup.lateral_extent_mm
    params[f"{MEDIUM_ID}.sigma_t.value.value"] = opaque_float(medium.mu_per_mm)
    params[f"{MEDIUM_ID}.albedo.value.value"] = opaque_float(medium.alpha)
    params[f"{MEDIUM_ID}.phase_function.g"] = opaque_float(medium.g)
    for itf in _scene_interfaces(setup, t_mm, reflector_model)[0]:
        if itf.name != COATING:
            params[f"{itf.name}.to_world"] = mi.Transform4f(_plane(mi, -ext, ext, itf.z_mm, ext).matrix)
    params["sensor.to_world"] = mi.Transform4f(_camera(mi, setup, stack_top_mm(setup, t_mm)).matrix)
    params.update()
