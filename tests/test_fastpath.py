"""The fast renderer (stepedge.render.fastpath): exact accumulation, refusal of what it cannot do, and
statistical equivalence with stock Mitsuba volpath on records at the corners of the grid."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import volpath_reference
from conftest import tiny_data

from stepedge.config import load_config
from stepedge.medium import Medium
from stepedge.render import fastpath
from stepedge.render.fastpath import FastRenderer, FastTracer, PathSet, accumulate
from stepedge.seeds import pass_seed


def _brute_force(ps: PathSet, alphas, black, white, pixels, width, fine=4000):
    """Each pixel integrated over its width by a fine midpoint rule, path by path."""
    h = width / pixels
    out = np.zeros((len(alphas), 3, pixels))
    for j in range(ps.weight.size):
        if ps.weight[j] == 0:
            continue
        d = ps.hit_x[ps.hit_path == j]
        for p in range(pixels):
            s = -0.5 * width + p * h + (np.arange(fine) + 0.5) * h / fine
            m = (s[:, None] + d[None, :] < 0).sum(axis=1)
            for c in range(3):
                val = np.mean(black[c] ** m * white[c] ** (d.size - m))
                out[:, c, p] += ps.weight[j] * np.asarray(alphas) ** ps.k[j] * val
    return out / ps.n_paths


def test_accumulation_is_the_exact_pixel_integral_of_the_step_function():
    rng = np.random.default_rng(3)
    n = 12
    hits = rng.integers(0, 5, n)
    hit_path = np.repeat(np.arange(n), hits)
    hit_x = np.concatenate([np.sort(rng.normal(0, 1.5, m)) for m in hits])
    weight = rng.uniform(0, 2, n)
    weight[3] = 0.0
    ps = PathSet(weight=weight, k=rng.integers(0, 30, n), hit_path=hit_path, hit_x=hit_x, n_paths=n, nan_paths=0)
    alphas, black, white = (0.3, 0.9, 1.0), (0.02, 0.03, 0.5), (0.98, 0.97, 0.6)
    got = accumulate(ps, alphas, black, white, 8, 4.0)
    want = _brute_force(ps, alphas, black, white, 8, 4.0)
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-4)


def _exact(ps: PathSet, alphas, black, white, pixels, width):
    """Each pixel's exact integral, path by path: the step function's pieces between breakpoints."""
    h = width / pixels
    out = np.zeros((len(alphas), len(black), pixels))
    for j in np.flatnonzero(ps.weight):
        d = np.sort(ps.hit_x[ps.hit_path == j])
        for p in range(pixels):
            lo, hi = -0.5 * width + p * h, -0.5 * width + (p + 1) * h
            cuts = np.concatenate([[lo], np.clip(-d[::-1], lo, hi), [hi]])  # breakpoints in s, ascending
            for a, b_ in zip(cuts[:-1], cuts[1:]):
                if b_ > a:
                    m = int((0.5 * (a + b_) + d < 0).sum())
                    for c in range(len(black)):
                        val = black[c] ** m * white[c] ** (d.size - m) * (b_ - a) / h
                        out[:, c, p] += ps.weight[j] * np.asarray(alphas) ** ps.k[j] * val
    return out / ps.n_paths


def test_accumulation_of_many_bands_equals_the_exact_integral_to_rounding():
    """Grouping terms by column and exponents changes nothing but rounding: paths with up to 9 hits,
    some left of or beyond the record, five bands, against the piecewise-exact integral."""
    rng = np.random.default_rng(8)
    n = 60
    hits = rng.integers(0, 10, n)
    hit_path = np.repeat(np.arange(n), hits)
    hit_x = np.concatenate([np.sort(rng.normal(0, 2.5, m)) for m in hits])
    weight = rng.uniform(0, 2, n) * (rng.uniform(size=n) < 0.9)
    ps = PathSet(weight=weight, k=rng.integers(0, 40, n), hit_path=hit_path, hit_x=hit_x, n_paths=n + 3, nan_paths=3)
    alphas = (0.2, 0.7, 0.95, 1.0)
    black, white = (0.02, 0.05, 0.3, 0.0, 0.6), (0.97, 0.9, 0.8, 1.0, 0.6)
    got = accumulate(ps, alphas, black, white, 10, 6.0)
    assert got.shape == (4, 5, 10) and got.flags.c_contiguous
    np.testing.assert_allclose(got, _exact(ps, alphas, black, white, 10, 6.0), rtol=1e-12, atol=1e-15)


def test_glossy_reflector_and_rough_sample_are_accepted():
    data = tiny_data(integrator="fast", paths_per_set=1024, passes=4)
    data["setup"]["reflector"].update(roughness=0.15)
    data["setup"]["sample"] = {"roughness": 0.05}
    cfg = load_config(data)
    res = FastRenderer(cfg.setup, cfg.render, (0.5, 0.99)).render_set(t_mm=0.5, g=0.4, mu_per_mm=2.0, seed=3)
    assert np.isfinite(res.mean).all() and (res.mean[:, :, -1] > res.mean[:, :, 0]).all()


@pytest.mark.parametrize("rough", [False, True])
def test_a_path_does_not_depend_on_the_lane_that_traces_it(monkeypatch, rough):
    """A lane whose path ends starts the next path of the pass; each path's random numbers come from its own
    index, so one path per lane (every path from the first step in its own lane, as Mitsuba's sampler seeds a
    wavefront) and many paths per lane trace the same paths, byte for byte."""
    data = tiny_data(integrator="fast", paths_per_set=4096, passes=4, max_depth=512)
    if rough:
        data["setup"]["reflector"].update(roughness=0.15)
        data["setup"]["sample"] = {"roughness": 0.05}
    cfg = load_config(data)
    tracer = FastTracer(cfg.setup, cfg.render)
    tracer.update(t_mm=1.0, g=0.4, mu_per_mm=20.0)
    sets = {}
    for per_lane in (1, 7, 1 << 20):
        monkeypatch.setattr(fastpath, "PATHS_PER_LANE", per_lane)
        sets[per_lane] = tracer.trace(9, 3000, 0.99)
    assert tracer._lanes(3000) == 256 and (sets[1].weight > 0).sum() > 300 and sets[1].hit_x.size > 300
    for per_lane in (7, 1 << 20):
        for field in ("weight", "k", "hit_path", "hit_x"):
            assert getattr(sets[1], field).tobytes() == getattr(sets[per_lane], field).tobytes(), (per_lane, field)
        assert sets[1].n_paths == sets[per_lane].n_paths and sets[1].nan_paths == sets[per_lane].nan_paths


def test_one_path_set_gives_every_alpha_and_sane_records():
    cfg = load_config(tiny_data(integrator="fast", paths_per_set=4096, passes=4, threads=2))
    res = FastRenderer(cfg.setup, cfg.render, (0.0, 0.5, 0.95)).render_set(t_mm=0.5, g=0.4, mu_per_mm=2.0, seed=11)
    assert res.mean.shape == res.stderr.shape == (3, 3, 20) and res.paths == 4096
    assert np.isfinite(res.mean).all() and (res.stderr > 0).all()
    # more albedo, more light; the white side is brighter than the black side
    assert (np.diff(res.mean[:, 1, :].mean(axis=1)) > 0).all()
    assert (res.mean[:, :, -1] > res.mean[:, :, 0]).all()


# ---------------------------------------------------------------- equivalence with stock volpath

#: (t_mm, mu_per_mm, g, (alpha, alpha), glossy): thin and dense, low and high albedo, g 0 and 0.8, t 0.5
#: and 1; ``glossy``: the paper's coated reflector (GGX 0.15 under a 0.01 mm coating) and rough sample
#: surfaces (GGX 0.05) instead of a Lambertian reflector under smooth interfaces
SETS = [
    (0.5, 1.0, 0.0, (0.5, 0.999), False),
    (1.0, 1.0, 0.8, (0.3, 0.99), False),
    (0.5, 30.0, 0.8, (0.5, 0.999), False),
    (1.0, 30.0, 0.0, (0.5, 0.99), False),
    (0.5, 1.0, 0.4, (0.5, 0.999), True),
    (0.5, 4.0, 0.8, (0.3, 0.99), True),
    (1.0, 20.0, 0.4, (0.5, 0.999), True),
]
GLOSSY = {"reflector": {"roughness": 0.15, "coating_thickness_mm": 0.01}, "sample": {"roughness": 0.05}}
#: max_depth of both renderers: small enough that dense, white slabs are truncated, which checks
#: that both count depth the same way
MAX_DEPTH = 256
VOLPATH_SPP = 1024  # x 200 pixels = 204,800 volpath paths per record
#: the glossy records alone must resolve a 1 % bias too (4096 did with single-scattering interfaces; the
#: energy-conserving ones keep the trapped light, whose long paths are noisier: pooled sigma 0.0017)
VOLPATH_SPP_GLOSSY = 6144
FAST_PATHS = 1 << 18  # per path set, in 32 passes
FAST_PASSES = 32
BIN = 10  # the 200 pixels are compared in 20 groups of 10


def _setup_and_settings(glossy: bool):
    data = tiny_data(
        integrator="fast",
        paths_per_set=FAST_PATHS,
        passes=FAST_PASSES,
        max_depth=MAX_DEPTH,
        threads=2,
        spp=VOLPATH_SPP_GLOSSY if glossy else VOLPATH_SPP,
        spp_per_pass=512,
    )
    data["setup"]["record"] = {"pixels": 200}
    if glossy:
        data["setup"]["reflector"].update(GLOSSY["reflector"])
        data["setup"]["sample"] = dict(GLOSSY["sample"])
    cfg = load_config(data)
    return cfg.setup, cfg.render


def _groups(x):
    """(..., pixel) -> (..., pixel // BIN): the mean of each group of BIN pixels."""
    return x.reshape(*x.shape[:-1], x.shape[-1] // BIN, BIN).mean(axis=-1)


def _volpath_records():
    """Every volpath record of the comparison, in order: (set index, alpha index, setup, volpath
    settings, t_mm, medium, seed)."""
    out = []
    for i, (t, mu, g, alphas, glossy) in enumerate(SETS):
        setup, settings = _setup_and_settings(glossy)
        settings = dataclasses.replace(settings, integrator="volpath")
        for ia, alpha in enumerate(alphas):
            out.append((i, ia, setup, settings, t, Medium(mu_per_mm=mu, alpha=alpha, g=g), 200 + 10 * i + ia))
    return out


def render_volpath_record(setup, settings, t_mm, medium, seed):
    """Stock volpath's record (mean, stderr), as the comparison uses it."""
    from stepedge.render.volpath import RecordRenderer

    ref = RecordRenderer(setup, settings).render(t_mm=t_mm, medium=medium, seed=seed)
    return ref.mean, ref.stderr


def volpath_key():
    """The key of the stored volpath records (tests/volpath_reference.py): each record's scene (RGB: the
    renderer's one band group is the setup itself), seed and sample counts."""
    from stepedge.render.scene import make_scene, select_variant

    records = []
    for _i, _ia, setup, settings, t, medium, seed in _volpath_records():
        select_variant(settings.variant)
        scene = make_scene(setup, t_mm=t, medium=medium, max_depth=settings.max_depth)
        records.append(
            {
                "t_mm": t,
                "medium": dataclasses.asdict(medium),
                "seed": seed,
                "spp": settings.spp,
                "spp_per_pass": settings.spp_per_pass,
                "variant": settings.variant,
                "scene": volpath_reference.scene_digest(scene),
            }
        )
    return volpath_reference.reference_key(records, volpath_reference.source_digest(render_volpath_record))


def render_volpath_reference():
    """Every volpath record of the comparison: ``mean`` and ``stderr`` (record, channel, pixel)."""
    rendered = [render_volpath_record(s, st, t, m, seed) for _i, _ia, s, st, t, m, seed in _volpath_records()]
    return {"mean": np.stack([m for m, _ in rendered]), "stderr": np.stack([s for _, s in rendered])}


@pytest.fixture(scope="module")
def stored_volpath():
    """The stored volpath records (tests/data/volpath/fastpath_equivalence.*), refused unless rendered
    for :func:`volpath_key`."""
    try:
        return volpath_reference.load("fastpath_equivalence", volpath_key())
    except volpath_reference.StaleReference as exc:
        pytest.fail(str(exc), pytrace=False)


@pytest.fixture(scope="module")
def comparison(stored_volpath):
    """Per record: fast group means of every pass (passes, channel, group), volpath group means and
    their standard errors (volpath's pixels are independent; the fast renderer's errors are common to
    its pixels, so its uncertainty comes from the spread of its passes). The volpath records are the
    stored ones (:func:`stored_volpath`); the fast renderer renders at test time."""
    rows = []
    records = _volpath_records()
    for i, (t, mu, g, alphas, glossy) in enumerate(SETS):
        setup, settings = _setup_and_settings(glossy)
        tracer = FastTracer(setup, settings)
        tracer.update(t_mm=t, g=g, mu_per_mm=mu)
        refl, rec = setup.reflector, setup.record
        passes = np.stack(
            [
                accumulate(
                    tracer.trace(pass_seed(100 + i, p), FAST_PATHS // FAST_PASSES, max(alphas)),
                    alphas,
                    refl.black_albedo,
                    refl.white_albedo,
                    rec.pixels,
                    rec.width_mm,
                )
                for p in range(FAST_PASSES)
            ]
        )  # (pass, alpha, channel, pixel)
        for ia, alpha in enumerate(alphas):
            k = len(rows)  # the stored records are in this order
            assert records[k][:2] == (i, ia)
            ref_mean, ref_stderr = stored_volpath["mean"][k], stored_volpath["stderr"][k]
            vm = _groups(ref_mean)
            vs = np.sqrt((ref_stderr.reshape(3, -1, BIN) ** 2).sum(axis=-1)) / BIN
            fp = _groups(passes[:, ia])
            fm = fp.mean(axis=0)
            fs = fp.std(axis=0, ddof=1) / math.sqrt(FAST_PASSES)
            sigma = np.sqrt(fs**2 + vs**2)
            rows.append(
                {
                    "record": (t, mu, g, alpha, "glossy" if glossy else "lambertian"),
                    "z": (fm - vm) / sigma,
                    "fast_passes": fp,
                    "vm": vm,
                    "vs": vs,
                    "sigma": sigma,
                }
            )
    return rows


def test_the_stored_volpath_records_are_the_comparisons(stored_volpath):
    """The stored records' key is :func:`volpath_key` (checked by the fixture: scenes, seeds, sample
    counts, software; about a second)."""
    assert stored_volpath["mean"].shape == stored_volpath["stderr"].shape == (len(_volpath_records()), 3, 200)


@pytest.mark.slow
def test_the_stored_volpath_records_are_what_volpath_renders_now(stored_volpath):
    """The cheapest stored record (the first: 1024 spp on 200 pixels, 2 CPU-s), rendered again with its
    seed: every pixel within a tenth of its standard error of the stored one (the same bytes on this
    machine; another CPU's code may round a path differently, while an independent render would miss by
    about one standard error). Its key says the records are the test's; this says the arrays are their render."""
    _i, _ia, setup, settings, t, medium, seed = _volpath_records()[0]
    mean, stderr = render_volpath_record(setup, settings, t, medium, seed)
    close = np.abs(mean - stored_volpath["mean"][0]) <= 0.1 * stored_volpath["stderr"][0]
    assert close.all() and np.allclose(stderr, stored_volpath["stderr"][0], rtol=0.01), (
        f"the stored record differs from volpath's render now: render the references again with "
        f"`{volpath_reference.REGENERATE}`"
    )


def _pooled(rows):
    """Inverse-variance weighted relative difference fast - volpath (green channel) and its standard
    error: volpath's part from its independent groups, the fast renderer's from the spread of the
    same weighted sum over its passes (which carries the correlation between its pixels)."""
    w = np.concatenate([(r["vm"][1] / r["sigma"][1]) ** 2 for r in rows])  # 1 / (relative sigma)^2
    w = w / w.sum()
    vm = np.concatenate([r["vm"][1] for r in rows])
    vs = np.concatenate([r["vs"][1] for r in rows])
    fast = np.concatenate([r["fast_passes"][:, 1] for r in rows], axis=1)  # (pass, groups)
    per_pass = (fast / vm) @ w - 1.0
    rel = float(per_pass.mean())
    var_fast = per_pass.var(ddof=1) / per_pass.size
    var_vol = float(((w * fast.mean(axis=0) / vm) ** 2 * (vs / vm) ** 2).sum())
    return rel, math.sqrt(var_fast + var_vol)


@pytest.mark.slow
def test_fast_agrees_with_volpath_at_every_pixel_group(comparison):
    report = []
    for r in comparison:
        z = r["z"]
        report.append(
            f"{r['record']}: max|z| {np.abs(z).max():.2f} mean z^2 {np.mean(z**2):.2f} "
            f"median rel. sigma {np.median(r['sigma'] / r['vm']):.4f}"
        )
    text = "\n".join(report)
    print(text)
    # 20 groups x 3 channels per record, 840 in all: |z| < 4.5 is a 1-in-90 chance per run for all of
    # them together under the null hypothesis (two-sided p = 6.8e-6 per value)
    for r in comparison:
        assert np.abs(r["z"]).max() < 4.5, text
        assert np.mean(r["z"] ** 2) < 2.5, text  # channels are strongly correlated: ~20 independent values
    z2 = np.mean([np.mean(r["z"][1] ** 2) for r in comparison])  # 280 values, one channel
    assert 0.55 < z2 < 1.6, text


@pytest.mark.slow
def test_a_one_percent_bias_would_fail(comparison):
    for name, rows in (("all", comparison), ("glossy", [r for r in comparison if r["record"][4] == "glossy"])):
        rel, sigma = _pooled(rows)
        print(f"{name}: pooled relative difference fast - volpath: {rel:+.5f} +- {sigma:.5f}")
        # the pooled statistic must pass, and would fail (|Z| > 4.5 by a margin) for a uniform 1 % bias
        assert abs(rel) < 4.5 * sigma, (name, rel, sigma)
        assert 0.01 / sigma > 6.0, f"{name}: not enough samples to detect a 1 % bias (pooled sigma {sigma:.4f})"
    for r in comparison:
        rel, sigma = _pooled([r])
        assert abs(rel) < 4.5 * sigma, (r["record"], rel, sigma)
