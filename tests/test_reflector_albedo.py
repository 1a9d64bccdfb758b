"""What a reflector albedo means (stepedge.render.bare_print): the bare print's reflectance factor in air,
measured, and the base albedo under its coating that the dictionary renders, solved from it per band."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stepedge.capture import synthetic as sy
from stepedge.config import CalibrationSettings, load_config
from stepedge.formats import calibration_json as cj
from stepedge.formats.reflector_response import read_reflector_response, write_reflector_response
from stepedge.formats.sheets import load_calibration_sheet
from stepedge.pipeline import workflow as wf
from stepedge.pipeline.calibration import calibrate_from_sheet, calibrated_albedos
from stepedge.render import bare_print as bp
from stepedge.render.dictionary import provenance, setup_digest, store_attributes

PAPER_WHITE = (0.985, 0.972, 0.971)
PAPER_BLACK = (0.024, 0.023, 0.026)


def _data(roughness: float = 0.15, interfaces: str = "multiple_scattering", **reflector) -> dict:
    return {
        "samples": None,
        "calibration_sheet": None,
        "grid": {"t_mm": [0.5, 1.0]},
        "setup": {"interfaces": interfaces, "reflector": {"roughness": roughness, **reflector}},
        "render": {"integrator": "fast"},
    }


@pytest.fixture(scope="module")
def glossy():
    """The paper's print (roughness 0.15, default interfaces) and its response in air."""
    config = load_config(_data())
    return config, bp.in_air_response(config.setup, config.render)


def test_the_solved_base_renders_the_measured_value_in_air(glossy):
    config, response = glossy
    resolved = bp.resolve_reflector(config, response)
    base = resolved.setup.reflector.white_albedo
    assert all(0.98 < b <= 1.0 for b in base) and base[0] > PAPER_WHITE[0]
    # an independent render of the bare print, at the solved base
    check = bp.in_air_response(config.setup, config.render, seed=987654321)
    assert check.stderr(1.0) < 0.002 / 3  # small enough to see a 0.2 % miss
    for b, m in zip(base, PAPER_WHITE):
        r = check.reflectance(b)
        se = np.hypot(check.stderr(b), response.stderr(b))
        assert abs(r / m - 1) < 0.002, (b, r, m)
        assert abs(r - m) < 3 * se, (b, r, m, se)


def test_the_response_increases_with_the_base_albedo(glossy):
    _, response = glossy
    rho = np.linspace(0, 1, 101)
    r = np.array([response.reflectance(x) for x in rho])
    assert np.all(np.diff(r) > 0) and np.all(response.coefficients >= 0)
    for x in (0.02, 0.5, 0.97):
        assert response.base_albedo(response.reflectance(x)) == pytest.approx(x, abs=1e-9)


def test_a_lambertian_print_renders_the_value_given(monkeypatch):
    def no_render(*a, **k):
        raise AssertionError("a Lambertian print needs no render")

    monkeypatch.setattr(bp, "in_air_response", no_render)
    config = load_config({})
    resolved = bp.resolve_reflector(config)
    assert resolved.setup == config.setup and resolved.reflector_albedos == config.reflector_albedos
    albedos = config.reflector_albedos
    assert albedos.white_base == albedos.white_measured == PAPER_WHITE
    assert setup_digest(resolved) == setup_digest(config)
    assert wf.make_plan(_data(roughness=0.0)).digest == setup_digest(load_config(_data(roughness=0.0)))


def test_a_base_given_is_rendered_as_it_is(monkeypatch):
    monkeypatch.setattr(bp, "in_air_response", lambda *a, **k: pytest.fail("no render for a base given"))
    config = load_config(_data(albedo_meaning="base"))
    resolved = bp.resolve_reflector(config)
    assert resolved.setup.reflector.white_albedo == PAPER_WHITE
    assert resolved.reflector_albedos.white_measured is None and resolved.reflector_albedos.meaning == "base"
    assert wf.make_plan(_data(albedo_meaning="base")).dictionary_reflector == []


def test_an_unreachable_albedo_stops_the_plan(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    real, rendered = wf.cached_reflector_response, {}

    def once(config):  # the plan, then plan_or_exit: the bare print rendered once
        if "response" not in rendered:
            rendered["response"] = real(config)
        return rendered["response"]

    monkeypatch.setattr(wf, "cached_reflector_response", once)
    data = _data(roughness=0.3, interfaces="single_scattering")
    with pytest.raises(bp.ReflectorAlbedoError) as info:
        wf.make_plan(data)
    first = str(info.value).splitlines()[0]
    assert first.startswith("setup.reflector.white_albedo band R: 0.985 measured in air, but a print of this model")
    assert "reaches at most 0.70" in first and "roughness 0.3" in first and "single_scattering" in first
    assert "coating_ior" in str(info.value) and "albedo_meaning: base" in str(info.value)
    with pytest.raises(SystemExit) as exit_info:
        wf.plan_or_exit(data, main=False)
    assert exit_info.value.code == 1
    assert "band R: 0.985" in capsys.readouterr().err
    assert not (tmp_path / "results").exists()  # nothing written


def test_the_response_is_cached_per_setup(glossy, tmp_path, monkeypatch):
    config, response = glossy
    path = tmp_path / "reflector_response.json"
    write_reflector_response(path, response)
    back = read_reflector_response(path)
    assert back.key == response.key == bp.response_key(config.setup, config.render)
    np.testing.assert_array_equal(back.per_pass, response.per_pass)
    assert bp.resolve_reflector(config, back) == bp.resolve_reflector(config, response)
    monkeypatch.setattr(wf, "in_air_response", lambda *a, **k: pytest.fail("the cache is this setup's"))
    assert wf.cached_reflector_response(config, path).key == response.key
    other = load_config(_data(roughness=0.15, coating_ior=1.4))
    assert bp.response_key(other.setup, other.render) != response.key
    with pytest.raises(ValueError, match="another reflector"):
        bp.resolve_reflector(other, back)


def test_both_values_in_the_store_attributes_and_provenance(glossy):
    config, response = glossy
    resolved = bp.resolve_reflector(config, response)
    attrs = store_attributes(resolved)
    assert attrs["reflector_albedo_meaning"] == "measured"
    assert attrs["reflector_albedos"]["white"]["measured"] == list(PAPER_WHITE)
    assert attrs["reflector_albedos"]["white"]["base"] == list(resolved.setup.reflector.white_albedo)
    assert attrs["reflector_white_albedo"] == list(resolved.setup.reflector.white_albedo)
    assert provenance(resolved)["reflector_albedos"] == attrs["reflector_albedos"]
    assert setup_digest(resolved) != setup_digest(config)


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    shape = (300, 400)
    cam = sy.CameraModel(vignetting=0.1, blur_sigma_px=1.0)
    rng = np.random.default_rng(11)
    corners = sy.default_checker_corners(shape)
    scenes = {
        "checker": sy.colour_checker_scene(shape, corners),
        "paper": sy.flat_field_scene(shape),
        "board": sy.checkerboard_scene(shape, 57.0, 2.0, PAPER_BLACK, PAPER_WHITE, 0.8, (13.3, 7.1)),
    }
    for k, s in scenes.items():
        sy.capture_to_dng(d / f"{k}.dng", s, cam, rng)
    sheet = d / "calibration.yaml"
    sheet.write_text(
        "colour_checker: checker.dng\nflat_field: paper.dng\nreflector: board.dng\nsquare_mm: 2.0\n"
        f"checker_corners_px: {json.dumps(corners.tolist())}\n"
    )
    return calibrate_from_sheet(load_calibration_sheet(sheet), CalibrationSettings.from_section())


def test_both_values_in_calibration_json(calibration, glossy, tmp_path):
    config, response = glossy
    path = tmp_path / "response.json"
    write_reflector_response(path, response)
    reflector = dict(config.raw["setup"]["reflector"])
    albedos = calibrated_albedos(calibration, reflector, str(path), source="the calibration of sheet.yaml")
    out = tmp_path / "calibration.json"
    cj.write_calibration_json(out, calibration, albedos)
    d = cj.read_calibration_json(out)
    assert d["schema"] == "stepedge.calibration/4" and d["reflector"]["albedo_meaning"] == "measured"
    white, _ = cj.reflector_albedos(d)
    assert d["reflector"]["base_white_albedo"] == list(bp.solve_base_albedo(response, white, "RGB", what="w"))
    assert d["reflector"]["max_reachable"] == pytest.approx(response.max_reachable)
    # no albedos for the dictionary: the base is not recorded; an old (schema 2) file still reads
    plain = cj.calibration_to_dict(calibration)
    assert plain["reflector"]["base_white_albedo"] is None
    old = dict(plain, schema="stepedge.calibration/2")
    old["reflector"] = {k: v for k, v in plain["reflector"].items() if "base" not in k and "max" not in k}
    old["reflector"].pop("albedo_meaning")
    (tmp_path / "old.json").write_text(json.dumps(old))
    assert cj.reflector_albedos(cj.read_calibration_json(tmp_path / "old.json")) == cj.reflector_albedos(d)
    # a calibrated value the model cannot reach stops the calibration job, naming the file
    with pytest.raises(bp.ReflectorAlbedoError, match="the calibration of sheet.yaml: reflector.white_albedo band R"):
        cheap = bp.InAirResponse(
            coefficients=np.array([0.0, 0.9]), per_pass=None, paths=0, model=response.model, key=response.key
        )
        bp.solve_reflector(config.reflector_albedos, cheap, "RGB", what="the calibration of sheet.yaml: reflector.")


def test_unsolved_measured_albedos_are_not_rendered_and_the_plan_wires_the_response():
    from stepedge.render.dictionary import render_shard

    with pytest.raises(ValueError, match="base albedos, which are rendered, are not solved"):
        render_shard(load_config(_data()), 0)
    data = _data()
    data["calibration_sheet"] = "config/calibration.yaml"
    data["setup"]["reflector"]["albedo_source"] = "calibration"
    plan = wf.make_plan(data)  # calibrated values are solved by the calibration job, not here
    assert not plan.config.reflector_albedos.solved
    assert plan.dictionary_reflector == plan.calibration_response == [wf.REFLECTOR_RESPONSE]
    assert plan.calibration_reflector["roughness"] == 0.15
    lambertian = wf.make_plan({**data, "setup": {"reflector": {"albedo_source": "calibration"}}})
    assert lambertian.dictionary_reflector == lambertian.calibration_response == []


def test_a_black_below_what_the_coating_alone_reflects_is_refused(tmp_path, monkeypatch):
    # at roughness 0.3 the coating alone sends about 0.03 of the ring's light into the camera
    monkeypatch.chdir(tmp_path)
    with pytest.raises(bp.ReflectorAlbedoError, match=r"black_albedo band R: 0\.024 measured in air.* reads at least"):
        wf.make_plan(_data(roughness=0.3))


def test_the_stages_render_the_base_and_the_fit_takes_their_store(tmp_path):
    """reflector_response, render_shard and assemble_dictionary on a tiny glossy dictionary: the records
    are those of the solved base, and the fit accepts the store's digest."""
    import zarr
    from conftest import render_shard_file, tiny_data

    from stepedge.pipeline.common import effective_config
    from stepedge.pipeline.dictionary import assemble_dictionary_stage
    from stepedge.pipeline.fit import checked_dictionary
    from stepedge.pipeline.reflector import reflector_response_stage
    from stepedge.pipeline.render_shard import render_shard_stage
    from stepedge.pipeline.stage import Rule
    from stepedge.render.dictionary import n_shards

    data = tiny_data(integrator="fast", paths_per_set=1024, passes=4, shard_size=1)
    data["setup"]["reflector"].update(roughness=0.15)
    response = tmp_path / "reflector_response.json"
    reflector_response_stage(Rule(output={"response": str(response)}, params={"config": data}))
    config = effective_config(data, None, response)
    assert config.reflector_albedos.solved and config.setup.reflector.white_albedo[0] > PAPER_WHITE[0]
    shards = [str(tmp_path / f"shard-{i:05d}.npz") for i in range(n_shards(config))]
    for i, shard in enumerate(shards):
        inputs, outputs = {"reflector": str(response)}, {"shard": shard}
        render_shard_stage(Rule(input=inputs, output=outputs, params={"config": data}, wildcards={"shard": f"{i:05d}"}))
    # the same bytes as the base albedos given as they are, rendered directly
    direct = render_shard_file(config, 0, tmp_path / "direct.npz")
    assert direct.read_bytes() == Path(shards[0]).read_bytes()
    store = tmp_path / "dictionary.zarr"
    assemble_dictionary_stage(
        Rule(
            input={"shards": shards, "reflector": str(response)}, output={"store": str(store)}, params={"config": data}
        )
    )
    attrs = dict(zarr.open(str(store), mode="r").attrs)
    assert attrs["reflector_albedos"]["white"]["measured"] == list(PAPER_WHITE)
    assert attrs["reflector_white_albedo"] == list(config.setup.reflector.white_albedo)
    checked, _ = checked_dictionary(data, store, None, response)
    assert checked.setup == config.setup


def _with(data: dict, setup: dict) -> dict:
    return {**data, "setup": {**data["setup"], **setup}}


def test_a_measured_albedos_sd_becomes_its_bases_through_the_prints_slope(glossy, tmp_path):
    """The records' albedo derivatives are with respect to the base albedo they render: the budget takes a
    glossy print's measured albedo's sd divided by dR/d(rho) at the solved base (the slope a central
    difference of the response gives), and a Lambertian print's or a given base's as it is."""
    from stepedge.pipeline.fit import setup_sd

    config, response = glossy
    path = tmp_path / "reflector_response.json"
    write_reflector_response(path, response)
    sds = {"uncertainty": {"reflector_white_albedo": 0.004, "reflector_black_albedo": [0.001, 0.002, 0.003]}}
    glossy_config = bp.resolve_reflector(load_config(_with(_data(), sds)), response)
    got = setup_sd(glossy_config, None, path)
    for colour, given in (("white", (0.004,) * 3), ("black", (0.001, 0.002, 0.003))):
        base = getattr(glossy_config.reflector_albedos, f"{colour}_base")
        for s, b, sd in zip(given, base, got[f"reflector_{colour}"]):
            h = 1e-4
            slope = (response.reflectance(b + h) - response.reflectance(b - h)) / (2 * h)
            assert response.slope(b) == pytest.approx(slope, rel=1e-6)
            assert 0 < slope != pytest.approx(1.0, abs=0.01)  # the coating changes the scale
            assert sd == pytest.approx(s / response.slope(b), rel=1e-12), (colour, b, sd, s, slope)
    lambertian = load_config(_with(_data(roughness=0.0), sds))
    assert setup_sd(lambertian, None)["reflector_white"] == (0.004,) * 3
    base_given = load_config(_data(albedo_meaning="base") | {"setup": {**_data(albedo_meaning="base")["setup"], **sds}})
    assert setup_sd(bp.resolve_reflector(base_given), None, path)["reflector_black"] == (0.001, 0.002, 0.003)
