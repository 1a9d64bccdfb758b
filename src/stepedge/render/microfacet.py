"""A rough dielectric interface that conserves energy: the microfacet random walk of Heitz et al. 2016.

Mitsuba's ``roughdielectric`` is a single-scattering microfacet model: light that would scatter more
than once among the microfacets is dropped, and in the measurement stack, where light trapped by
total internal reflection meets the same rough interfaces many times, the loss compounds (a lossless
stack with the paper's roughnesses loses 19 % of its light). This module registers with Mitsuba a
BSDF of the same parameters (``alpha``, ``int_ior``, ``ext_ior``, GGX) that samples the *multiple*
scattering Smith microsurface exactly: E. Heitz, J. Hanika, E. d'Eon and C. Dachsbacher,
"Multiple-scattering microfacet BSDFs with the Smith model", ACM TOG 35(4), 2016, Sect. 4-5 (the
dielectric random walk of its supplemental code). A walk starts above the microsurface, and repeats:
sample the height of the next microfacet hit from the Smith height distribution (uniform heights,
GGX's Lambda), or leave the microsurface; at a hit, sample a visible normal (GGX, by spherical caps,
Dupuy and Benyoub 2023, valid for every incident direction, as the walk needs for rays travelling
upwards) and reflect or refract it with the Fresnel probability. Every walk ends in a reflection or a
transmission with weight 1 (times the radiance scaling of a net refraction): the interface conserves
energy by construction, and its first-order term is the single-scattering microfacet BSDF.

What it is not: it has no closed-form ``eval``/``pdf`` (the walk is a stochastic process), so it
declares itself a delta BSDF (``DeltaReflection | DeltaTransmission``): integrators use its samples
alone, never next-event estimation, and weigh an emitter hit after it with MIS weight 1. In the stack
every rough interface lies below the smooth glass slip, so no emitter is ever visible from it and a
pure BSDF-sampled estimator is what both renderers need. The walk draws its random numbers from a
PCG32 seeded by the three numbers the sampler gives the BSDF (``sample1``, ``sample2``): deterministic
per lane, whatever the thread count. A walk longer than :data:`MAX_ORDER` microfacet interactions
(never seen at roughness <= 1) ends with weight 0.
"""

from __future__ import annotations

from typing import Any

__all__ = ["PLUGIN", "MAX_ORDER", "register", "plane_table", "sample_walk", "lambda_ggx", "sample_vndf_ggx"]

#: Name under which the BSDF is registered with Mitsuba.
PLUGIN = "stepedge_walk_dielectric"
#: Longest random walk on the microsurface (microfacet interactions) before a path is dropped.
MAX_ORDER = 256

_REGISTERED: set[str] = set()


def lambda_ggx(dr: Any, w: Any, alpha: Any) -> Any:
    """Smith's Lambda of an isotropic GGX microsurface for a direction ``w`` (either hemisphere):
    (-1 + sign(w_z) sqrt(1 + alpha^2 tan^2 theta)) / 2 (Heitz 2014, Eq. 72; Heitz et al. 2016)."""
    z2 = dr.square(w.z)
    tan2 = dr.maximum(dr.square(w.x) + dr.square(w.y), 0.0) / dr.maximum(z2, 1e-30)
    root = dr.sqrt(1.0 + dr.square(alpha) * tan2)
    return 0.5 * (-1.0 + dr.mulsign(root, w.z))


def sample_vndf_ggx(mi: Any, dr: Any, wi: Any, u1: Any, u2: Any, alpha: Any) -> Any:
    """A GGX normal visible from ``wi`` (density proportional to max(0, wi . m) D(m), any ``wi``, also
    below the horizon), by the spherical caps of Dupuy and Benyoub 2023 (Listing 3)."""
    wi_std = dr.normalize(mi.Vector3f(wi.x * alpha, wi.y * alpha, wi.z))
    phi = 2.0 * dr.pi * u1
    z = dr.fma(1.0 - u2, 1.0 + wi_std.z, -wi_std.z)
    sin_theta = dr.sqrt(dr.clip(1.0 - z * z, 0.0, 1.0))
    s, c = dr.sincos(phi)
    h = mi.Vector3f(sin_theta * c, sin_theta * s, z) + wi_std
    return dr.normalize(mi.Vector3f(h.x * alpha, h.y * alpha, dr.maximum(h.z, 0.0)))


def _walk(mi: Any, dr: Any, wi: Any, eta: Any, alpha: Any, rng: Any, active: Any) -> tuple[Any, Any, Any]:
    """Heitz et al. 2016's dielectric random walk for ``wi`` above the microsurface (``wi.z > 0``),
    relative IOR ``eta`` (below over above). Returns the exit direction, whether it left on the upper
    side, and whether the walk ended within :data:`MAX_ORDER` interactions."""

    def c1(h: Any) -> Any:  # the height CDF: uniform heights in [-1, 1]
        return dr.clip(0.5 * (h + 1.0), 0.0, 1.0)

    def inv_c1(u: Any) -> Any:
        return dr.clip(2.0 * u - 1.0, -1.0, 1.0)

    def terms(w: Any, h: Any, u: Any) -> tuple[Any, ...]:
        # in logarithms: G1 = C1(h)^Lambda (0 downwards), leave when u > 1 - G1, else the hit's height
        # from C1(h_hit) = C1(h) / (1 - u)^(1 / Lambda)
        lam = lambda_ggx(dr, w, alpha)
        down, flat = w.z < -0.9999, dr.abs(w.z) < 1e-4
        log_c1 = dr.log(dr.maximum(c1(h), 1e-30))
        log_u = dr.log(dr.maximum(1.0 - u, 1e-30))
        return lam, down, flat, log_c1, log_u

    def leaves(w: Any, h: Any, u: Any) -> Any:
        """Whether a ray of direction ``w`` from height ``h``, seen from the upper side, leaves the
        microsurface before its next hit (Heitz et al. 2016, supplemental, ``sampleHeight``)."""
        lam, down, flat, log_c1, log_u = terms(w, h, u)
        return (w.z > 0.9999) | (~down & ~flat & (w.z > 0.0) & (log_u < lam * log_c1))

    def next_height(w: Any, h: Any, u: Any) -> Any:
        """The height of the next microfacet hit of that ray, where it does not leave (the same ``u``)."""
        lam, down, flat, log_c1, log_u = terms(w, h, u)
        h_hit = inv_c1(dr.exp(log_c1 - log_u / lam))
        return dr.select(down, inv_c1(u * c1(h)), dr.select(flat, h, h_hit))

    def scatter(wr: Any, outside: Any, go: Any, rng: Any) -> tuple[Any, Any]:
        """A microfacet hit of the ray ``wr`` on the side ``outside``: a visible normal, then reflect or
        refract with Fresnel's probability (Heitz et al. 2016, supplemental, ``samplePhaseFunction``)."""
        sign = dr.select(outside, 1.0, -1.0)  # the inside of the microsurface is the upper side of the mirrored one
        wi_ = -wr
        eta_ = dr.select(outside, eta, dr.rcp(eta))
        u1, u2 = rng.next_float32(go), rng.next_float32(go)
        wm = sample_vndf_ggx(mi, dr, wi_ * sign, u1, u2, alpha) * sign
        f, cos_t, _, eta_ti = mi.fresnel(dr.abs(dr.dot(wi_, wm)), eta_)
        reflect = rng.next_float32(go) < f
        wo = dr.select(reflect, mi.reflect(wi_, wm), dr.normalize(mi.refract(wi_, wm, cos_t, eta_ti)))
        return wo, dr.select(reflect, outside, ~outside)

    def interact(wr: Any, hr: Any, outside: Any, go: Any, order: Any, ok: Any, rng: Any) -> tuple[Any, ...]:
        # the hit at height hr, then whether the new direction leaves; its next hit's height waits for
        # resolve (in the loop, which most walks never enter): the draw u_h is kept for it
        wo, out_new = scatter(wr, outside, go, rng)
        wr = dr.select(go, wo, wr)
        outside = dr.select(go, out_new, outside)
        order = dr.select(go, order + 1, order)
        sign = dr.select(outside, 1.0, -1.0)
        u_h = rng.next_float32(go)
        go &= ~leaves(wr * sign, hr * sign, u_h)
        bad = go & ((order >= MAX_ORDER) | ~dr.isfinite(wr.z))
        ok &= ~bad
        go &= ~bad
        return wr, hr, outside, go, order, ok, rng, u_h

    def resolve(wr: Any, hr: Any, outside: Any, go: Any, order: Any, ok: Any, rng: Any, u_h: Any) -> tuple[Any, ...]:
        # the next hit's height of a walk that goes on
        sign = dr.select(outside, 1.0, -1.0)
        hr = dr.select(go, next_height(wr * sign, hr * sign, u_h) * sign, hr)
        bad = go & ~dr.isfinite(hr)
        ok &= ~bad
        go &= ~bad
        return wr, hr, outside, go, order, ok, rng

    wr0 = -wi
    # the first hit: a ray from above the microsurface (Heitz: height 1 + invC1(0.999)) always hits it
    hr0 = next_height(wr0, mi.Float(1.0 + 0.998), rng.next_float32(active))
    # the first interaction outside the loop: most walks end after it (a packet of lanes that all did
    # never enters the loop)
    state = interact(wr0, hr0, mi.Bool(True), mi.Bool(active), mi.UInt32(0), mi.Bool(True), rng)
    wr, _, outside, _, _, ok, _, _ = dr.while_loop(
        state,
        lambda wr, hr, outside, go, order, ok, rng, u_h: go,
        lambda *state: interact(*resolve(*state)),
        labels=("wr", "hr", "outside", "go", "order", "ok", "rng", "u_h"),
        label="stepedge_microfacet_walk",
    )
    return wr, outside, ok


def sample_walk(
    mi: Any, dr: Any, wi: Any, eta: Any, alpha: Any, sample1: Any, sample2: Any, active: Any, *, radiance: bool = True
) -> tuple[Any, Any, Any, Any]:
    """Sample the interface for the direction ``wi`` (local frame, normal +z; either side): the exit
    direction, its weight (1, times the radiance scaling of a net refraction when ``radiance``; 0 for a
    walk that failed), the relative IOR crossed (1 for a reflection, as Mitsuba's ``BSDFSample3f.eta``)
    and whether it was reflected. ``eta`` is the IOR below over the IOR above, ``alpha`` the GGX
    roughness; both may differ per lane (:func:`plane_table`). The registered BSDF's ``sample``."""
    front = wi.z > 0.0
    eta_i = dr.select(front, eta, dr.rcp(eta))  # the IOR across the side the light comes from
    wi_up = mi.Vector3f(wi.x, wi.y, dr.abs(wi.z))
    # the walk's own random numbers, from the sampler's three
    b1 = dr.reinterpret_array(mi.UInt32, mi.Float(sample1))
    b2 = dr.reinterpret_array(mi.UInt32, mi.Float(sample2.x))
    b3 = dr.reinterpret_array(mi.UInt32, mi.Float(sample2.y))
    rng = mi.PCG32()
    rng.seed(mi.UInt64(b1) << 32 | mi.UInt64(b2), mi.UInt64(b3))
    wo_up, outside, ok = _walk(mi, dr, wi_up, eta_i, alpha, rng, active)
    wo = mi.Vector3f(wo_up.x, wo_up.y, dr.select(front, wo_up.z, -wo_up.z))
    weight = mi.Float(1.0)
    if radiance:
        # radiance is scaled by the solid angle's compression across a net refraction
        weight = dr.select(outside, 1.0, dr.square(dr.rcp(eta_i)))
    ok &= active & (wo.z * wi.z != 0.0) & ((wo.z * wi.z > 0.0) == outside)
    return wo, dr.select(ok, weight, 0.0), dr.select(outside, 1.0, eta_i), outside


def plane_table(bsdf: Any, roughness: list[float], eta: list[float]) -> Any:
    """Make one loaded walk BSDF serve several planes: the plane ``i`` of a lane (its interaction's
    ``prim_index``) has GGX roughness ``roughness[i]`` and relative IOR ``eta[i]`` (below over above).
    The fast renderer calls one instance for all its rough planes, so that a packet of lanes at
    different rough planes runs the walk once, not once per plane. The arrays are opaque (data, not
    constants of the kernel)."""
    import drjit as dr
    import mitsuba as mi

    table = (mi.Float(roughness), mi.Float(eta))
    dr.make_opaque(*table)
    bsdf.planes = table
    return bsdf


def register() -> None:
    """Register the BSDF with Mitsuba for the variant in use (once per variant)."""
    import drjit as dr
    import mitsuba as mi

    variant = mi.variant()
    if variant in _REGISTERED:
        return

    class WalkDielectric(mi.BSDF):
        """Energy-conserving GGX rough dielectric: Heitz et al. 2016's microfacet random walk."""

        def __init__(self, props: Any) -> None:
            super().__init__(props)
            self.alpha = float(props.get("alpha", 0.1))
            int_ior = float(props.get("int_ior", 1.5))
            ext_ior = float(props.get("ext_ior", 1.0))
            if not 0.0 < self.alpha <= 1.0:
                raise ValueError(f"{PLUGIN}: alpha must be in (0, 1], got {self.alpha}")
            self.eta = int_ior / ext_ior
            flags = (
                mi.BSDFFlags.DeltaReflection
                | mi.BSDFFlags.DeltaTransmission
                | mi.BSDFFlags.FrontSide
                | mi.BSDFFlags.BackSide
                | mi.BSDFFlags.NonSymmetric
            )
            self.m_components = [
                mi.BSDFFlags.DeltaReflection | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide,
                mi.BSDFFlags.DeltaTransmission
                | mi.BSDFFlags.FrontSide
                | mi.BSDFFlags.BackSide
                | mi.BSDFFlags.NonSymmetric,
            ]
            self.m_flags = flags
            #: per-plane (roughness, relative IOR) arrays indexed by the interaction's ``prim_index``:
            #: one instance then serves every rough plane of a stack (see :func:`plane_table`)
            self.planes = None

        def sample(self, ctx: Any, si: Any, sample1: Any, sample2: Any, active: Any = True) -> tuple[Any, Any]:
            if self.planes is None:
                eta, alpha = mi.Float(self.eta), mi.Float(self.alpha)
            else:
                eta = dr.gather(mi.Float, self.planes[1], si.prim_index, active)
                alpha = dr.gather(mi.Float, self.planes[0], si.prim_index, active)
            wo, weight, eta, reflected = sample_walk(
                mi,
                dr,
                si.wi,
                eta,
                alpha,
                sample1,
                sample2,
                active,
                radiance=ctx.mode == mi.TransportMode.Radiance,
            )
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = wo
            bs.pdf = mi.Float(1.0)
            bs.eta = eta
            bs.sampled_type = dr.select(
                reflected, mi.UInt32(+mi.BSDFFlags.DeltaReflection), mi.UInt32(+mi.BSDFFlags.DeltaTransmission)
            )
            bs.sampled_component = dr.select(reflected, mi.UInt32(0), mi.UInt32(1))
            return bs, mi.Color3f(weight)

        def eval(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return mi.Color3f(0.0)

        def pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return mi.Float(0.0)

        def eval_pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> tuple[Any, Any]:
            return mi.Color3f(0.0), mi.Float(0.0)

        def to_string(self) -> str:
            return f"WalkDielectric[alpha={self.alpha}, eta={self.eta}]"

    mi.register_bsdf(PLUGIN, lambda props: WalkDielectric(props))
    _REGISTERED.add(variant)
