"""The colour chart's patch table (stepedge.render.chart): its file's checks, the mixture rule, and the
table against stock Mitsuba volpath on a very thick slab under a smooth surface, at points off the
table's grid."""

from __future__ import annotations

import dataclasses
import json
import math
import time

import numpy as np
import pytest
import volpath_reference
from conftest import tiny_data

from stepedge.config import load_config
from stepedge.formats.chart_table import ChartTableError, read_chart_table, write_chart_table
from stepedge.medium import Medium
from stepedge.render.chart import mix_media, patch_interfaces, render_chart_table, table_g, table_key

#: max_depth of both renderers: paths of a white semi-infinite medium are cut at it the same way
MAX_DEPTH = 256
#: the demo's grid.g, and the table's g axis from it
GRID_G = (0.2, 0.4, 0.6)
TABLE_G = table_g(GRID_G)
#: (alpha, g) of the checked patches: off the table's alpha and g axes
POINTS = [(0.62, 0.35), (0.83, 0.45), (0.955, 0.35), (0.987, 0.55), (0.996, 0.45)]
TABLE_PATHS = 1 << 20
TABLE_PASSES = 16
VOLPATH_PATHS = 1 << 19  # per patch, in VOLPATH_PASSES passes
VOLPATH_PASSES = 4
#: the volpath slab's depth in mean free paths, at VOLPATH_MU_PER_MM (12 mm): deep enough that no light
#: comes back from its base at these albedos (the diffusion length is under 8 mean free paths). Stock
#: volpath reads a deep slab darker the more mean free paths its coordinates span (at alpha 0.955,
#: g 0.3: 0.2901, 0.2895, 0.2865 +- 0.0011 at mu 5, 30, 120 /mm over 60 mean free paths, and 6 % under
#: the fast renderer at mu 50 over 40 mm), so the slab is made of few, long mean free paths
VOLPATH_DEPTH_MFP = 60.0
VOLPATH_MU_PER_MM = 5.0


def _config(**render):
    data = tiny_data(integrator="fast", max_depth=MAX_DEPTH, threads=2, **render)
    data["grid"]["g"] = list(GRID_G)
    return load_config(data)


@pytest.fixture(scope="module")
def small_table():
    cfg = _config()
    return cfg, render_chart_table(cfg.setup, cfg.render, TABLE_G, paths=1 << 14, passes=4)


def test_table_file_round_trip_and_refusals(small_table, tmp_path):
    cfg, table = small_table
    path = tmp_path / "chart_table.json"
    write_chart_table(path, table)
    back = read_chart_table(path, key=table.key)
    np.testing.assert_array_equal(back.per_pass, table.per_pass)
    np.testing.assert_array_equal(back.alphas, table.alphas)
    assert back.reflectance(0.9, 0.3) == table.reflectance(0.9, 0.3)
    # another setup's table is refused, naming the file
    other = dataclasses.replace(cfg.setup, sample=dataclasses.replace(cfg.setup.sample, ior=1.4))
    with pytest.raises(ChartTableError, match=r"chart_table\.json: rendered for another setup"):
        read_chart_table(path, key=table_key(other, cfg.render, TABLE_G))
    doc = json.loads(path.read_text())
    for change, message in [
        (lambda d: d.update(schema="x"), "not a stepedge.chart_table/1 file"),
        (lambda d: d["per_pass"][0][0].__setitem__(3, float("nan")), "finite and in"),
        (lambda d: d["per_pass"][1][2].__setitem__(5, 1.5), "finite and in"),
        (lambda d: [block.pop() for block in d["per_pass"]], "per_pass has shape"),
        (lambda d: d["alphas"].reverse(), "increasing"),
        (lambda d: d.pop("model"), "incomplete table"),
    ]:
        bad = json.loads(json.dumps(doc))
        change(bad)
        path.write_text(json.dumps(bad))
        with pytest.raises(ChartTableError, match=message) as err:
            read_chart_table(path)
        assert str(path) in str(err.value)
    path.write_text("{")
    with pytest.raises(ChartTableError, match="not a readable JSON file"):
        read_chart_table(path)


def test_table_is_a_reflectance_increasing_with_alpha(small_table):
    _, table = small_table
    v = table.values
    assert v.shape == (len(TABLE_G), table.alphas.size)
    assert np.all(np.diff(v, axis=1) >= -4 * table.stderr[:, 1:])
    assert v[:, 0].max() == 0.0  # alpha 0: the smooth surface sends nothing of the ring into the camera
    assert 0.5 < v[:, -1].min() < 1.0
    # more forward scattering goes deeper: less comes back (g 0.2 above g 0.6 at a high albedo)
    assert v[0, -10] > v[-1, -10]


def test_table_g_axis():
    assert TABLE_G == (0.2, 0.3, 0.4, 0.5, 0.6)
    assert table_g([0.0, 0.4, 0.45, 0.8]) == (0.0, 0.1, 0.2, 0.3, 0.4, 0.45, 0.5375, 0.625, 0.7125, 0.8)
    assert table_g([0.4]) == (0.4,)


def test_mixture_is_linear_in_the_volume_fractions():
    a = Medium(mu_per_mm=10.0, alpha=0.5, g=0.2)
    b = Medium(mu_per_mm=2.0, alpha=0.9, g=0.6)
    m = mix_media([a, b], [0.25, 0.75])
    assert math.isclose(m.mu_s_per_mm, 0.25 * 5.0 + 0.75 * 1.8)
    assert math.isclose(m.mu_a_per_mm, 0.25 * 5.0 + 0.75 * 0.2)
    assert math.isclose(m.g, (0.25 * 5.0 * 0.2 + 0.75 * 1.8 * 0.6) / (0.25 * 5.0 + 0.75 * 1.8))
    same = mix_media([a, a], [0.5, 0.5])
    assert math.isclose(same.alpha, a.alpha) and math.isclose(same.mu_per_mm, a.mu_per_mm)


def _patch_scene(setup, medium):
    """The Mitsuba scene dict of a volpath patch: a slab of VOLPATH_DEPTH_MFP mean free paths under the
    sample's smooth surface in air, over a black base."""
    from stepedge.render.scene import make_scene

    thick_mm = VOLPATH_DEPTH_MFP / medium.mu_per_mm
    scene = make_scene(setup, t_mm=thick_mm, medium=medium, max_depth=MAX_DEPTH)
    top = patch_interfaces(setup, thick_mm)[0]
    for name in ("gel_glass", "glass_air"):
        del scene[name]
    # the slab's top plane (its medium below) becomes the sample's surface in air
    scene["sample_gel"]["bsdf"] = {"type": "dielectric", "int_ior": top.ior_below, "ext_ior": top.ior_above}
    for name in ("reflector_black", "reflector_white"):
        scene[name]["bsdf"] = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}}
    return scene


def _volpath_patch_passes(setup, variant, medium, seed, passes=range(VOLPATH_PASSES)):
    """Stock volpath's reflectance factors of the patch's camera rays (each pixel sees the same patch),
    one array of the finite ones per pass of ``passes``, and the non-finite samples dropped (as
    RecordRenderer drops them)."""
    import drjit as dr
    import mitsuba as mi

    from stepedge.render.scene import select_variant
    from stepedge.render.setup import white_reference

    select_variant(variant)
    loaded = mi.load_dict(_patch_scene(setup, medium))
    sensor = loaded.sensors()[0]
    values, bad = [], 0
    for p in passes:
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed + p, VOLPATH_PATHS // VOLPATH_PASSES)
        ray, weight = sensor.sample_ray(0.0, 0.5, sampler.next_2d(), mi.Point2f(0.5, 0.5))
        radiance, _, _ = loaded.integrator().sample(loaded, sampler, ray, None, True)
        radiance = weight * radiance
        dr.eval(radiance)
        v = np.asarray(radiance.y, dtype=np.float64)  # grey: one channel
        bad += int((~np.isfinite(v)).sum())
        values.append(v[np.isfinite(v)] / white_reference(setup))
    return values, bad


def _volpath_records():
    """(medium, seed) of every volpath patch, in the order of POINTS."""
    return [(Medium(mu_per_mm=VOLPATH_MU_PER_MM, alpha=a, g=g), 1000 + 17 * i) for i, (a, g) in enumerate(POINTS)]


def volpath_key():
    """The key of the stored volpath patches (tests/volpath_reference.py)."""
    from stepedge.render.scene import select_variant

    cfg = _config()
    select_variant(cfg.render.variant)
    records = [
        {
            "medium": dataclasses.asdict(medium),
            "seed": seed,
            "paths": VOLPATH_PATHS,
            "passes": VOLPATH_PASSES,
            "variant": cfg.render.variant,
            "scene": volpath_reference.scene_digest(_patch_scene(cfg.setup, medium)),
        }
        for medium, seed in _volpath_records()
    ]
    return volpath_reference.reference_key(
        records, volpath_reference.source_digest(_patch_scene, _volpath_patch_passes)
    )


def render_volpath_reference():
    """Every volpath patch: ``mean`` reflectance factor, its ``stderr``, the non-finite samples dropped
    (``bad``) and each pass's mean (``pass_mean``, patch x pass)."""
    cfg = _config()
    out = {"mean": [], "stderr": [], "bad": [], "pass_mean": []}
    for medium, seed in _volpath_records():
        values, bad = _volpath_patch_passes(cfg.setup, cfg.render.variant, medium, seed)
        v = np.concatenate(values)
        out["mean"].append(float(v.mean()))
        out["stderr"].append(float(v.std(ddof=1) / math.sqrt(v.size)))
        out["bad"].append(bad)
        out["pass_mean"].append([float(p.mean()) for p in values])
    return {k: np.asarray(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def stored_volpath():
    """The stored volpath patches (tests/data/volpath/chart_patches.*), refused unless rendered for
    :func:`volpath_key`."""
    try:
        return volpath_reference.load("chart_patches", volpath_key())
    except volpath_reference.StaleReference as exc:
        pytest.fail(str(exc), pytrace=False)


def test_the_stored_volpath_patches_are_the_comparisons(stored_volpath):
    """The stored patches' key is :func:`volpath_key` (checked by the fixture; about a second)."""
    assert stored_volpath["pass_mean"].shape == (len(POINTS), VOLPATH_PASSES)


@pytest.mark.slow
def test_the_stored_volpath_patches_are_what_volpath_renders_now(stored_volpath):
    """The first pass of the first patch (2^17 paths, 2 CPU-s), rendered again with its seed: the stored
    pass mean, to within a tenth of the pass's standard error (the same bytes on this machine; another
    CPU's code may round a path differently, while an independent render would miss by about one)."""
    cfg = _config()
    medium, seed = _volpath_records()[0]
    values, _ = _volpath_patch_passes(cfg.setup, cfg.render.variant, medium, seed, passes=range(1))
    se = float(values[0].std(ddof=1) / np.sqrt(values[0].size))
    assert abs(float(values[0].mean()) - stored_volpath["pass_mean"][0, 0]) <= 0.1 * se, (
        f"the stored patch differs from volpath's render now: render the references again with "
        f"`{volpath_reference.REGENERATE}`"
    )


@pytest.fixture(scope="module")
def comparison(stored_volpath):
    """Per patch of POINTS: (alpha, g, table, its stderr, volpath, its stderr); the table is rendered at
    test time, the volpath patches are the stored ones (:func:`stored_volpath`)."""
    from stepedge.render.fastpath import FastRenderer

    cfg = _config()
    setup = cfg.setup
    start = time.perf_counter()
    table = render_chart_table(setup, cfg.render, TABLE_G, paths=TABLE_PATHS, passes=TABLE_PASSES)
    table_s = time.perf_counter() - start
    # the cost of a dictionary path set of as many paths (the paper's densest slab, 1 mm at mu 30)
    renderer = FastRenderer(
        setup, dataclasses.replace(cfg.render, paths_per_set=TABLE_PATHS, passes=TABLE_PASSES), cfg.grid.alpha
    )
    start = time.perf_counter()
    renderer.render_set(t_mm=1.0, g=0.4, mu_per_mm=30.0, seed=7)
    set_s = time.perf_counter() - start
    rows = []
    for i, (alpha, g) in enumerate(POINTS):
        vm, vs, bad = (stored_volpath[k][i].item() for k in ("mean", "stderr", "bad"))
        assert bad < 1e-4 * VOLPATH_PATHS
        rows.append((alpha, g, float(table.reflectance(alpha, g)), float(table.reflectance_stderr(alpha, g)), vm, vs))
    print(
        f"\nchart table: {len(TABLE_G)} g x {table.alphas.size} alphas, {TABLE_PATHS} paths per g: {table_s:.1f} s "
        f"({table_s / len(TABLE_G):.1f} s per g); a dictionary path set of {TABLE_PATHS} paths (t 1 mm, mu 30/mm, "
        f"{len(cfg.grid.alpha)} alphas, 200 pixels): {set_s:.1f} s"
    )
    print(f"volpath (stored): {len(POINTS)} patches x {VOLPATH_PATHS} paths")
    return rows


@pytest.mark.slow
def test_table_agrees_with_volpath_off_its_grid(comparison):
    report = []
    for alpha, g, tm, ts, vm, vs in comparison:
        z = (tm - vm) / math.hypot(ts, vs)
        report.append(f"alpha {alpha} g {g}: table {tm:.5f} +- {ts:.5f}, volpath {vm:.5f} +- {vs:.5f}, z {z:+.2f}")
    text = "\n".join(report)
    print(text)
    for _alpha, _g, tm, ts, vm, vs in comparison:
        assert abs(tm - vm) < 4.0 * math.hypot(ts, vs), text
    # pooled relative difference: it must pass, and a uniform 1 % error would fail it by a margin
    rel = np.array([tm / vm - 1.0 for _, _, tm, _, vm, _ in comparison])
    sig = np.array([math.hypot(ts / vm, tm * vs / vm**2) for _, _, tm, ts, vm, vs in comparison])
    w = 1.0 / sig**2
    pooled, pooled_sigma = float((w * rel).sum() / w.sum()), float(1.0 / math.sqrt(w.sum()))
    print(f"pooled relative difference table - volpath: {pooled:+.5f} +- {pooled_sigma:.5f}")
    assert abs(pooled) < 4.0 * pooled_sigma, text
    assert 0.01 / pooled_sigma > 6.0, f"not enough samples to detect a 1 % error (pooled sigma {pooled_sigma:.4f})"
