"""The energy-conserving rough interfaces (stepedge.render.microfacet) and the stack's white furnace.

A lossless stack (every albedo 1, alpha 1) under a uniform environment reflects all the light it
gets, whatever its interfaces' roughness: both renderers must give 1 at every pixel. Mitsuba's
single-scattering ``roughdielectric`` fails that test (15 to 55 % of the light disappears), so it
shows what the test detects. The interface itself is checked against references the project did not
make: Fresnel's equations in the smooth limit, and the reciprocity any physical BSDF obeys (the
symmetric transport of Veach's thesis, Sect. 5.2: T(A -> B) n_A^2 = T(B -> A) n_B^2 between two cones
of directions, for light carried as importance, since n^2 cos(theta) d(omega) is conserved across a
refraction), which a wrong height, masking or phase-function
step in a random walk breaks.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import tiny_data

from stepedge.config import load_config
from stepedge.medium import Medium
from stepedge.render.fastpath import FastRenderer
from stepedge.render.scene import select_variant

ROUGHNESS = (0.05, 0.15, 0.3)


def _furnace(coating: float, faces: float, interfaces: str, integrator: str):
    data = tiny_data(
        integrator=integrator, paths_per_set=1 << 15, passes=8, max_depth=4096, spp=64, spp_per_pass=32, threads=2
    )
    data["setup"]["reflector"].update(
        roughness=coating, white_albedo=[1.0, 1.0, 1.0], black_albedo=[1.0, 1.0, 1.0], albedo_source="config"
    )
    data["setup"]["sample"] = {"roughness": faces}
    data["setup"]["illumination"] = {"kind": "constant"}
    data["setup"]["gel"] = {"thickness_mm": 0.02}
    data["setup"]["interfaces"] = interfaces
    return load_config(data)


def _furnace_records(cfg):
    """Mean and standard error (channel, pixel) of the lossless stack: mu 2/mm, t 0.5 mm, g 0.4, alpha 1."""
    if cfg.render.integrator == "fast":
        res = FastRenderer(cfg.setup, cfg.render, (1.0,)).render_set(t_mm=0.5, g=0.4, mu_per_mm=2.0, seed=7)
        return res.mean[0], res.stderr[0]
    from stepedge.render.volpath import RecordRenderer

    res = RecordRenderer(cfg.setup, cfg.render).render(t_mm=0.5, medium=Medium(mu_per_mm=2.0, alpha=1.0, g=0.4), seed=7)
    return res.mean, res.stderr


#: float32 paths: a weight of exactly 1 is summed with rounding of this order
ROUNDING = 1e-5


@pytest.mark.parametrize("integrator", ["fast", "volpath"])
@pytest.mark.parametrize(
    ("coating", "faces"), [(r, 0.0) for r in ROUGHNESS] + [(0.0, r) for r in ROUGHNESS] + [(0.15, 0.05), (0.3, 0.3)]
)
def test_a_lossless_rough_stack_reflects_all_its_light(integrator, coating, faces):
    mean, stderr = _furnace_records(_furnace(coating, faces, "multiple_scattering", integrator))
    assert np.isfinite(mean).all()
    assert np.abs(mean - 1.0).max() < 0.005, mean
    assert (np.abs(mean - 1.0) <= 3.0 * stderr + ROUNDING).all(), (mean, stderr)


@pytest.mark.parametrize("integrator", ["fast", "volpath"])
def test_single_scattering_interfaces_lose_light_in_the_papers_stack(integrator):
    """What the furnace detects: the paper's stack (coating 0.15, faces 0.05) with Mitsuba's
    single-scattering roughdielectric loses 19 % of its light."""
    mean, stderr = _furnace_records(_furnace(0.15, 0.05, "single_scattering", integrator))
    assert 0.75 < mean.mean() < 0.87, mean.mean()


def test_smooth_stacks_are_the_same_whatever_the_interface_model():
    a = _furnace(0.0, 0.0, "multiple_scattering", "fast")
    b = _furnace(0.0, 0.0, "single_scattering", "fast")
    ra = FastRenderer(a.setup, dataclasses.replace(a.render, paths_per_set=4096, passes=4), (0.5, 0.9))
    rb = FastRenderer(b.setup, dataclasses.replace(b.render, paths_per_set=4096, passes=4), (0.5, 0.9))
    sa = ra.render_set(t_mm=0.5, g=0.4, mu_per_mm=2.0, seed=3)
    sb = rb.render_set(t_mm=0.5, g=0.4, mu_per_mm=2.0, seed=3)
    assert sa.mean.tobytes() == sb.mean.tobytes() and sa.stderr.tobytes() == sb.stderr.tobytes()


def test_rough_records_do_not_depend_on_the_thread_count():
    data = tiny_data(integrator="fast", paths_per_set=1 << 13, passes=4, threads=1)
    data["setup"]["reflector"].update(roughness=0.15)
    data["setup"]["sample"] = {"roughness": 0.05}
    cfg = load_config(data)
    one = FastRenderer(cfg.setup, cfg.render, (0.5, 0.99)).render_set(t_mm=0.5, g=0.4, mu_per_mm=4.0, seed=5)
    two = FastRenderer(cfg.setup, dataclasses.replace(cfg.render, threads=2), (0.5, 0.99)).render_set(
        t_mm=0.5, g=0.4, mu_per_mm=4.0, seed=5
    )
    assert one.mean.tobytes() == two.mean.tobytes() and one.error_cov.tobytes() == two.error_cov.tobytes()


# ---------------------------------------------------------------- the interface against references

N = 1 << 21


def _bsdf(alpha: float, int_ior: float, ext_ior: float):
    import mitsuba as mi

    from stepedge.render import microfacet

    select_variant()
    microfacet.register()
    return mi.load_dict({"type": microfacet.PLUGIN, "alpha": alpha, "int_ior": int_ior, "ext_ior": ext_ior})


def _sample(bsdf, wi, seed: int, mode: str = "radiance"):
    """Sampled exit directions (n, 3) and weights for incident directions ``wi`` (n, 3) in the local frame."""
    import drjit as dr
    import mitsuba as mi

    n = wi.shape[0]
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, n)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*(mi.Float(np.ascontiguousarray(wi[:, i], np.float32)) for i in range(3)))
    si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
    ctx = mi.BSDFContext(mi.TransportMode.Importance if mode == "importance" else mi.TransportMode.Radiance)
    bs, weight = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d())
    dr.eval(bs.wo, weight)
    wo = np.stack([np.asarray(bs.wo.x), np.asarray(bs.wo.y), np.asarray(bs.wo.z)], axis=1)
    return wo, np.asarray(weight.x).astype(np.float64)


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 60.0, 80.0])
@pytest.mark.parametrize("front", [True, False])
def test_a_nearly_smooth_walk_reflects_as_fresnel_says(theta_deg, front):
    eta = 1.5  # below over above
    bsdf = _bsdf(1e-3, eta, 1.0)
    th = math.radians(theta_deg)
    wi = np.tile([math.sin(th), 0.0, math.cos(th) if front else -math.cos(th)], (N, 1))
    wo, weight = _sample(bsdf, wi, seed=1)
    reflected = np.sign(wo[:, 2]) == np.sign(wi[:, 2])
    cos_i = math.cos(th)
    rel = eta if front else 1.0 / eta
    sin_t2 = (1.0 - cos_i**2) / rel**2
    if sin_t2 >= 1.0:
        fresnel = 1.0
    else:
        cos_t = math.sqrt(1.0 - sin_t2)
        rs = (cos_i - rel * cos_t) / (cos_i + rel * cos_t)
        rp = (rel * cos_i - cos_t) / (rel * cos_i + cos_t)
        fresnel = 0.5 * (rs * rs + rp * rp)
    r = reflected.mean()
    se = math.sqrt(max(fresnel * (1 - fresnel), 1e-12) / N)
    assert abs(r - fresnel) < 4 * se + 2e-4, (r, fresnel)  # 2e-4: the residual roughness of 0.001
    # float32 corner cases of a nearly flat microsurface drop about one walk in a million (weight 0)
    assert (weight == 0).mean() < 1e-5 and np.all(weight[weight != 0] > 0)


def _cone_directions(cone, n: int, lower: bool, rng) -> np.ndarray:
    """Directions with density proportional to |cos theta| within a cone (theta0, theta1, phi0, phi1) in
    degrees, in the upper or lower hemisphere."""
    t0, t1, p0, p1 = (math.radians(v) for v in cone)
    s2 = rng.uniform(math.sin(t0) ** 2, math.sin(t1) ** 2, n)
    phi = rng.uniform(p0, p1, n)
    sin_t = np.sqrt(s2)
    z = np.sqrt(1.0 - s2) * (-1.0 if lower else 1.0)
    return np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), z], axis=1)


def _in_cone(w: np.ndarray, cone, lower: bool) -> np.ndarray:
    t0, t1, p0, p1 = cone
    theta = np.degrees(np.arccos(np.clip(np.abs(w[:, 2]), 0.0, 1.0)))
    phi = np.degrees(np.arctan2(w[:, 1], w[:, 0])) % 360.0
    side = (w[:, 2] < 0) if lower else (w[:, 2] > 0)
    return side & (theta >= t0) & (theta < t1) & (phi >= p0) & (phi < p1)


def _projected_solid_angle(cone) -> float:
    t0, t1, p0, p1 = (math.radians(v) for v in cone)
    return 0.5 * (p1 - p0) * (math.sin(t1) ** 2 - math.sin(t0) ** 2)


def _transport(bsdf, a, a_lower, b, b_lower, seed):
    """T(A -> B) = P_A * P(wo in B | wi cosine-distributed in A) with its standard error (importance
    transport: the walk's weights are 1)."""
    rng = np.random.default_rng(seed)
    wi = _cone_directions(a, N, a_lower, rng)
    wo, weight = _sample(bsdf, wi, seed=seed, mode="importance")
    hit = _in_cone(wo, b, b_lower) * weight
    p = hit.mean()
    return _projected_solid_angle(a) * p, _projected_solid_angle(a) * hit.std() / math.sqrt(N)


#: (A, A below, B, B below): reflection above, reflection below (total internal reflection in part),
#: transmission; B off A's mirror and refraction directions, where multiple scattering matters
CONE_PAIRS = [
    ((10, 30, 0, 60), False, (30, 60, 170, 250), False),
    ((20, 40, 0, 60), True, (40, 70, 160, 240), True),
    ((10, 40, 0, 60), False, (15, 35, 170, 250), True),
    ((50, 70, 0, 60), False, (20, 40, 160, 260), True),
]


@pytest.mark.parametrize("pair", CONE_PAIRS, ids=["reflect-above", "reflect-below", "refract", "refract-grazing"])
def test_the_walk_is_reciprocal(pair):
    a, a_lower, b, b_lower = pair
    n_above, n_below = 1.0, 1.5
    bsdf = _bsdf(0.3, n_below, n_above)
    t_ab, se_ab = _transport(bsdf, a, a_lower, b, b_lower, seed=11)
    t_ba, se_ba = _transport(bsdf, b, b_lower, a, a_lower, seed=12)
    n_a = n_below if a_lower else n_above
    n_b = n_below if b_lower else n_above
    lhs, rhs = t_ab * n_a**2, t_ba * n_b**2
    sigma = math.hypot(se_ab * n_a**2, se_ba * n_b**2)
    assert lhs > 20 * sigma, (lhs, sigma)  # the cones exchange enough light to test
    assert abs(lhs - rhs) < 4 * sigma, (lhs, rhs, sigma)


def _eager_walk(wi, eta, alpha, seed: int):
    """Heitz et al. 2016's dielectric walk as written down, every step's next height drawn and computed at
    once (the microfacet module defers it to the walks that go on): exit directions (n, 3), whether each
    walk left on the side it came from and its microfacet interactions, for ``wi`` (n, 3) above the
    microsurface."""
    import drjit as dr
    import mitsuba as mi

    from stepedge.render.microfacet import MAX_ORDER, lambda_ggx, sample_vndf_ggx

    n = wi.shape[0]
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, n)
    u1, u2 = sampler.next_1d(), sampler.next_2d()
    bits = [dr.reinterpret_array(mi.UInt32, mi.Float(v)) for v in (u1, u2.x, u2.y)]
    rng = mi.PCG32()
    rng.seed(mi.UInt64(bits[0]) << 32 | mi.UInt64(bits[1]), mi.UInt64(bits[2]))
    alpha, eta = mi.Float(alpha), mi.Float(eta)

    def c1(h):
        return dr.clip(0.5 * (h + 1.0), 0.0, 1.0)

    def inv_c1(u):
        return dr.clip(2.0 * u - 1.0, -1.0, 1.0)

    def height(w, h, u):
        lam = lambda_ggx(dr, w, alpha)
        down, flat = w.z < -0.9999, dr.abs(w.z) < 1e-4
        log_c1 = dr.log(dr.maximum(c1(h), 1e-30))
        log_u = dr.log(dr.maximum(1.0 - u, 1e-30))
        leave = (w.z > 0.9999) | (~down & ~flat & (w.z > 0.0) & (log_u < lam * log_c1))
        h_hit = inv_c1(dr.exp(log_c1 - log_u / lam))
        return dr.select(down, inv_c1(u * c1(h)), dr.select(flat, h, h_hit)), leave

    def body(wr, hr, outside, go, order, ok, rng):
        sign = dr.select(outside, 1.0, -1.0)
        eta_ = dr.select(outside, eta, dr.rcp(eta))
        v1, v2 = rng.next_float32(go), rng.next_float32(go)
        wm = sample_vndf_ggx(mi, dr, -wr * sign, v1, v2, alpha) * sign
        f, cos_t, _, eta_ti = mi.fresnel(dr.abs(dr.dot(-wr, wm)), eta_)
        reflect = rng.next_float32(go) < f
        wo = dr.select(reflect, mi.reflect(-wr, wm), dr.normalize(mi.refract(-wr, wm, cos_t, eta_ti)))
        wr = dr.select(go, wo, wr)
        outside = dr.select(go, dr.select(reflect, outside, ~outside), outside)
        order = dr.select(go, order + 1, order)
        sign = dr.select(outside, 1.0, -1.0)
        h_new, leave = height(wr * sign, hr * sign, rng.next_float32(go))
        hr = dr.select(go & ~leave, h_new * sign, hr)
        go &= ~leave
        bad = go & ((order >= MAX_ORDER) | ~dr.isfinite(hr) | ~dr.isfinite(wr.z))
        return wr, hr, outside, go & ~bad, order, ok & ~bad, rng

    wr0 = -mi.Vector3f(*(mi.Float(np.ascontiguousarray(wi[:, i], np.float32)) for i in range(3)))
    h0, _ = height(wr0, mi.Float(1.998), rng.next_float32())
    state = (wr0, h0, mi.Bool(True), mi.Bool(True), mi.UInt32(0), mi.Bool(True), rng)
    while dr.any(state[3]):
        state = body(*state)
        dr.eval(state)
    wr, _, outside, _, order, ok, _ = state
    wo = np.stack([np.asarray(wr.x), np.asarray(wr.y), np.asarray(wr.z)], axis=1)
    return wo, np.asarray(outside & ok), np.asarray(order)


@pytest.mark.parametrize("alpha", [0.05, 0.15, 0.6])
def test_the_walk_draws_the_exit_of_the_walk_as_written_down(alpha):
    """The walk defers each step's next height to the walks that go on (most end at their first
    microfacet); every exit is the one of the walk computed step by step, bit for bit, at every
    incident angle, from either side of the microsurface."""
    rng = np.random.default_rng(3)
    n = 1 << 16
    cos_t = rng.uniform(0.02, 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    s = np.sqrt(1 - cos_t**2)
    wi = np.stack([s * np.cos(phi), s * np.sin(phi), cos_t], axis=1)
    for int_ior, ext_ior in ((1.5, 1.0), (1.0, 1.5)):
        wo, weight = _sample(_bsdf(alpha, int_ior, ext_ior), wi, seed=11)
        ref, same_side, order = _eager_walk(wi, int_ior / ext_ior, alpha, seed=11)
        assert wo.tobytes() == ref.tobytes()
        np.testing.assert_array_equal(weight > 0, np.ones(n, bool))
        np.testing.assert_array_equal(wo[:, 2] > 0, same_side)
        # walks that meet the microsurface more than once are part of the comparison
        assert np.mean(order >= 2) > {0.05: 1e-4, 0.15: 2e-3, 0.6: 0.05}[alpha], np.mean(order >= 2)
