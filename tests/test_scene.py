"""The virtual setup's geometry: interface order and indices, the edge position, no specular glint."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stepedge.config import load_config
from stepedge.medium import Medium
from stepedge.render.microfacet import PLUGIN
from stepedge.render.scene import make_scene, ring_bitmap, select_variant
from stepedge.render.setup import COATING, reflector_base_clearance_mm, stack_interfaces, white_reference
from stepedge.render.volpath import RecordRenderer

K_SIGMA = 5.0  # agreement in standard errors for the Monte Carlo checks here


def test_interfaces_bottom_to_top_with_index_below_and_above():
    cfg = load_config({"setup": {"gel": {"thickness_mm": 0.03}}})
    itf = stack_interfaces(cfg.setup, 0.5)
    assert [i.name for i in itf] == ["gel_sample", "sample_gel", "gel_glass", "glass_air"]
    assert np.allclose([i.z_mm for i in itf], [0.03, 0.53, 0.56, 0.73])
    assert [(i.ior_below, i.ior_above) for i in itf] == [(1.33, 1.5), (1.5, 1.33), (1.33, 1.52), (1.52, 1.0)]
    assert [(i.medium_below, i.medium_above) for i in itf] == [
        (False, True),
        (True, False),
        (False, False),
        (False, False),
    ]


def test_a_glossy_reflector_adds_its_coating_under_the_gel():
    cfg = load_config(
        {
            "setup": {
                "gel": {"thickness_mm": 0.03},
                "reflector": {"roughness": 0.15, "coating_ior": 1.55, "coating_thickness_mm": 0.01},
            }
        }
    )
    itf = stack_interfaces(cfg.setup, 0.5)
    assert [i.name for i in itf] == [COATING, "gel_sample", "sample_gel", "gel_glass", "glass_air"]
    assert np.allclose([i.z_mm for i in itf], [0.01, 0.04, 0.54, 0.57, 0.74])
    assert (itf[0].ior_below, itf[0].ior_above, itf[0].roughness) == (1.55, 1.33, 0.15)
    assert not itf[0].medium_below and not itf[0].medium_above
    assert reflector_base_clearance_mm(cfg.setup) == 0.01
    select_variant()
    d = make_scene(cfg.setup, t_mm=0.5, medium=Medium(mu_per_mm=1.0, alpha=0.5, g=0.0), max_depth=8)
    assert d[COATING]["bsdf"]["type"] == PLUGIN and d["reflector_white"]["bsdf"]["type"] == "diffuse"
    assert d[COATING]["bsdf"]["alpha"] == 0.15 and d["gel_sample"]["bsdf"]["type"] == "dielectric"
    single = make_scene(
        dataclasses.replace(cfg.setup, interfaces="single_scattering"),
        t_mm=0.5,
        medium=Medium(mu_per_mm=1.0, alpha=0.5, g=0.0),
        max_depth=8,
    )
    assert single[COATING]["bsdf"]["type"] == "roughdielectric"
    plastic = make_scene(
        cfg.setup, t_mm=0.5, medium=Medium(mu_per_mm=1.0, alpha=0.5, g=0.0), max_depth=8, reflector_model="roughplastic"
    )
    assert COATING not in plastic and plastic["reflector_white"]["bsdf"]["type"] == "roughplastic"


def test_ring_table_puts_limits_on_row_boundaries():
    table = ring_bitmap(30.0, 60.0)[:, 0, 0]
    theta = np.arange(table.size) * 180.0 / (table.size - 1)  # Mitsuba's row positions
    assert np.interp(30.0, theta, table) == 0.5 and np.interp(60.0, theta, table) == 0.5
    assert table[theta < 29.95].max() == 0 and table[(theta > 30.05) & (theta < 59.95)].min() == 1
    assert table[theta > 60.05].max() == 0
    assert white_reference(load_config({}).setup) == pytest.approx(np.sin(np.pi / 3) ** 2 - np.sin(np.pi / 6) ** 2)


def _renderer(**setup):
    data = {
        "setup": {"record": {"pixels": 40}, **setup},
        "render": {"spp": 256, "spp_per_pass": 256, "max_depth": 64, "threads": 2},
    }
    cfg = load_config(data)
    return cfg, RecordRenderer(cfg.setup, cfg.render)


def test_edge_sits_between_the_middle_pixels_and_black_is_left():
    cfg, r = _renderer()
    res = r.render(
        t_mm=0.5, medium=Medium(mu_per_mm=1e-4, alpha=0.5, g=0.0), seed=3
    )  # a clear slab: the bare reflector seen through the stack
    left, right = res.mean[:, :20], res.mean[:, 20:]
    assert (left < 0.1).all() and (right > 0.5).all()
    assert left.mean() < 0.05 and right.mean() > 0.75
    # a clear stack transmits the reflector's albedo attenuated only by the interfaces' Fresnel losses
    assert np.all(right.mean(axis=1) < np.array(cfg.setup.reflector.white_albedo))


def test_ring_light_sends_no_specular_reflection_into_the_camera():
    _, r = _renderer(reflector={"white_albedo": [0, 0, 0], "black_albedo": [0, 0, 0]})
    res = r.render(t_mm=0.5, medium=Medium(mu_per_mm=1e-4, alpha=0.0, g=0.0), seed=5)
    assert np.all(res.mean == 0.0)
    _, r = _renderer(
        reflector={"white_albedo": [0, 0, 0], "black_albedo": [0, 0, 0]}, illumination={"kind": "constant"}
    )
    res = r.render(t_mm=0.5, medium=Medium(mu_per_mm=1e-4, alpha=0.0, g=0.0), seed=5)
    # under a constant environment the glass slip's normal-incidence Fresnel glint is seen: R = ((n-1)/(n+1))^2
    # plus the weaker glass/gel and gel/sample reflections; at least the air/glass term must be there
    r_air_glass = ((1.52 - 1) / (1.52 + 1)) ** 2
    assert res.mean.mean() > r_air_glass


def test_ring_limit_on_a_pole_keeps_the_pole_row_whole():
    up = ring_bitmap(0.0, 90.0)[:, 0, 0]
    down = ring_bitmap(90.0, 180.0)[:, 0, 0]
    assert up[0] == 1.0 and down[-1] == 1.0  # the camera's own direction and its reverse
    assert up[up.size // 2] == 0.5 and down[down.size // 2] == 0.5
