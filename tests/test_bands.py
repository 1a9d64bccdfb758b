"""Any number of named spectral bands: the config, the profile files, the dictionary's channels and the
exports follow the configured ``bands``; with centre wavelengths the Mitsuba export holds spectra."""

from __future__ import annotations

import copy
import dataclasses
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import pandas as pd
import pytest

from stepedge.capture.combine import material_profiles
from stepedge.capture.profile import CombinedProfile
from stepedge.config import ConfigError, check_band_usage, load_config
from stepedge.formats import media as media_io
from stepedge.formats import pbrt_media, tables
from stepedge.formats.profiles_csv import read_profiles_csv, write_profiles_csv
from stepedge.formats.user_profiles import read_user_profile_csv

BANDS = [{"name": f"b{wl}", "wavelength_nm": float(wl)} for wl in (450, 500, 550, 600)]
FOUR = {
    "samples": None,
    "calibration_sheet": None,
    "grid": {"t_mm": [0.5, 1.0]},
    "bands": BANDS,
    "render": {"integrator": "fast"},
    "setup": {
        "reflector": {
            "albedo_source": "config",
            "white_albedo": [0.9, 0.92, 0.95, 0.97],
            "black_albedo": [0.02, 0.025, 0.03, 0.035],
        }
    },
}


def test_default_bands_are_the_cameras_rgb():
    cfg = load_config({"samples": None, "calibration_sheet": None})
    assert [b.name for b in cfg.bands] == ["R", "G", "B"] and all(b.wavelength_nm is None for b in cfg.bands)


def test_named_bands_with_wavelengths():
    cfg = load_config(FOUR)
    assert [b.name for b in cfg.bands] == ["b450", "b500", "b550", "b600"]
    assert [b.wavelength_nm for b in cfg.bands] == [450.0, 500.0, 550.0, 600.0]
    assert (
        load_config(
            {**FOUR, "bands": ["mono"], "setup": {"reflector": {"white_albedo": [0.9], "black_albedo": [0.02]}}}
        )
        .bands[0]
        .name
        == "mono"
    )


@pytest.mark.parametrize(
    "change, message",
    [
        ({"bands": ["a", "a", "b", "c"]}, "bands: band names must be unique"),
        ({"setup": {"white_albedo": [0.9, 0.9, 0.9]}}, r"setup.reflector.white_albedo: needs one albedo per band \(4"),
        ({"bands": [{"name": "x", "colour": 1}]}, "bands.0"),
        ({"bands": []}, "bands"),
    ],
)
def test_bad_bands_are_refused_naming_the_key(change, message):
    data = copy.deepcopy(FOUR)
    for k, v in change.items():
        if k == "setup":
            data["setup"]["reflector"].update(v)
        else:
            data[k] = v
    with pytest.raises(ConfigError, match=message):
        load_config(data)


@pytest.mark.parametrize(
    "change, message",
    [
        (
            {
                "setup": {"reflector": {"albedo_source": "calibration"}},
                "calibration_sheet": "SHEET",
                "bands": ["a", "b", "c", "d"],
            },
            r"bands.0.wavelength_nm: band 'a' has no wavelength",
        ),
        ({"samples": "SHEET", "sample_input": "raw", "bands": ["a", "b", "c", "d"]}, r"bands.0.wavelength_nm"),
    ],
)
def test_what_the_bands_allow_of_the_rest(tmp_path, change, message):
    """A calibrated band other than R, G, B needs its wavelength (with it, raw captures and calibrated
    albedos of any bands pass: the sheets give one raw per band, tests/test_raw_bands.py); volpath
    renders any number of bands, three at a time."""
    sheet = tmp_path / "sheet.tsv"
    sheet.write_text("material\tthickness_mm\tcapture\tpath\n")
    data = copy.deepcopy(FOUR)
    for k, v in change.items():
        if k == "setup":
            data["setup"]["reflector"].update(v["reflector"])
        elif k == "render":
            data["render"].update(v)
        else:
            data[k] = str(sheet) if v == "SHEET" else v
    cfg = load_config(data)
    with pytest.raises(ConfigError, match=message):
        check_band_usage(cfg)
    check_band_usage(load_config(FOUR))  # the fast renderer with profile input and configured albedos
    check_band_usage(load_config({**FOUR, "render": {"integrator": "volpath"}}))  # volpath, three bands at a time
    check_band_usage(load_config({**data, "bands": BANDS}))  # the same with the bands' wavelengths


def test_rule_params_carry_the_bands_and_their_albedos():
    from stepedge.pipeline.workflow import make_plan

    plan = make_plan(FOUR)
    part = plan.params("setup.record", "profile")
    assert part["bands"] == BANDS and len(part["setup"]["reflector"]["white_albedo"]) == 4
    assert [b.name for b in load_config(part).bands] == ["b450", "b500", "b550", "b600"]
    rgb = make_plan({"samples": None, "calibration_sheet": None, "grid": {"t_mm": [0.5, 1.0]}}).params(
        "setup.record", "profile"
    )
    assert "bands" not in rgb and set(rgb["setup"]) == {"record"}


def test_user_profile_csv_has_one_column_per_band(tmp_path):
    x = np.linspace(-1, 1, 11)
    frame = pd.DataFrame(
        {"x_mm": x, **{f"b{wl}": 0.5 + 0.1 * np.tanh(x) for wl in (450, 500)}, "b450_sd": 0.01, "b500_sd": 0.02}
    )
    frame.to_csv(tmp_path / "p.csv", index=False)
    p = read_user_profile_csv(tmp_path / "p.csv", ("b450", "b500"))
    assert p.values.shape == (11, 2) and p.stderr is not None and np.allclose(p.stderr[:, 1], 0.02)
    with pytest.raises(
        ValueError, match=r"p.csv: row 1 \(header\): need columns .*b450, b500, b550.*missing \['b550'\]"
    ):
        read_user_profile_csv(tmp_path / "p.csv", ("b450", "b500", "b550"))
    frame.drop(columns=["b500_sd"]).to_csv(tmp_path / "q.csv", index=False)
    with pytest.raises(ValueError, match="the uncertainty columns come together"):
        read_user_profile_csv(tmp_path / "q.csv", ("b450", "b500"))


def test_profiles_csv_round_trip_with_named_bands(tmp_path):
    bands = ("b450", "b500", "b550", "b600", "b650")
    x = np.linspace(-1, 1, 20)
    rng = np.random.default_rng(3)
    combined = [
        CombinedProfile(
            thickness_mm=t,
            x_mm=x,
            values=rng.uniform(0, 1, (20, 5)),
            stderr=np.full((20, 5), 0.01),
            disagreement=0.0,
            n_captures=1,
            sd_kind="between_captures_std",
            disagreeing=("b500",) if t == 1.0 else (),
        )
        for t in (0.5, 1.0)
    ]
    write_profiles_csv(tmp_path / "p.csv", material_profiles("M", combined, bands))
    assert list(pd.read_csv(tmp_path / "p.csv").columns)[2:7] == list(bands)
    m = read_profiles_csv(tmp_path / "p.csv", "M")
    assert m.bands == bands and m.values.shape == (2, 5, 20) and m.captures_disagree == ("b500",)
    np.testing.assert_allclose(m.values[1], combined[1].values.T, rtol=1e-6)
    with pytest.raises(ValueError, match="has 5 channels, bands are"):
        write_profiles_csv(tmp_path / "r.csv", material_profiles("M", combined, ("R", "G", "B")))


@pytest.fixture(scope="module")
def four_band_result():
    """A measurement result of four named bands, made from the RGB fits of test_formats' fixture."""
    import test_formats

    rgb = test_formats.result.__wrapped__()
    names = ("b450", "b500", "b550", "b600")

    def four(fits):
        out = []
        for mat in dict.fromkeys(f.material for f in fits):
            mine = [f for f in fits if f.material == mat]
            extra = replace(mine[1], medium=replace(mine[1].medium, mu_per_mm=mine[1].medium.mu_per_mm * 1.5))
            out += [replace(f, channel=n) for f, n in zip(mine + [extra], names)]
        return tuple(out)

    return replace(rgb, constrained=four(rgb.constrained), free=four(rgb.free))


def test_exports_of_four_bands(four_band_result, tmp_path):
    res = four_band_result
    media = media_io.mitsuba_media(res)
    assert set(media) == {f"{m}_{b}" for m in ("Cyan", "PureWhite") for b in ("b450", "b500", "b550", "b600")}
    f = next(f for f in res.constrained if f.material == "Cyan" and f.channel == "b600")
    assert media["Cyan_b600"]["sigma_t"] == f.medium.mu_per_mm and media["Cyan_b600"]["albedo"] == f.medium.alpha
    md = tables.table1_markdown(res)
    assert md.startswith("| Material | mu [1/mm] b450 | mu [1/mm] b500 | mu [1/mm] b550 | mu [1/mm] b600 |")
    assert "4 band(s) b450, b500, b550, b600" in md and "camera's own colour bands" not in md
    pbrt_media.write_pbrt_media(res, tmp_path / "m.pbrt")
    back = pbrt_media.read_pbrt_media(tmp_path / "m.pbrt")
    assert set(back) == set(media)
    np.testing.assert_allclose(back["Cyan_b600"]["sigma_s"], [f.medium.mu_per_mm * f.medium.alpha] * 3)
    media_io.write_mitsuba_xml(res, tmp_path / "m.xml")
    assert 'id="Cyan_b450"' in (tmp_path / "m.xml").read_text()


def test_spectral_export_without_every_wavelength_is_left_out(four_band_result):
    doc = media_io.mitsuba_document(four_band_result, wavelengths_nm={"b450": 450.0, "b500": None})
    assert "spectral_media" not in doc
    with pytest.raises(ValueError, match=r"bands: \['b550', 'b600'\] have no wavelength_nm"):
        media_io.mitsuba_spectral_media(four_band_result, {"b450": 450.0, "b500": 500.0})


def test_spectral_export_loads_in_scalar_spectral(four_band_result, tmp_path):
    """The JSON's spectral media load in Mitsuba 3's scalar_spectral variant (``mi.load_dict``), as does
    their XML (``mi.load_string``), with sigma_t * scale and the albedo at each band's wavelength the
    fitted values, held constant beyond the first and last band."""
    mi = pytest.importorskip("mitsuba")
    from stepedge.render.scene import select_variant

    if select_variant("scalar_spectral") != "scalar_spectral":
        pytest.skip("Mitsuba's scalar_spectral variant is not available")
    wl = {"b450": 450.0, "b500": 500.0, "b550": 550.0, "b600": 600.0}
    media_io.write_mitsuba_json(four_band_result, tmp_path / "media.json", scene_unit_mm=10.0, wavelengths_nm=wl)
    doc = media_io.read_mitsuba_json(tmp_path / "media.json")
    assert doc["wavelength_nm"] == wl and set(doc["spectral_media"]) == {"Cyan", "PureWhite"}
    xml = media_io.mitsuba_xml(doc["spectral_media"], 10.0)
    assert '<spectrum name="sigma_t" value="360.0:' in xml
    root = ET.fromstring(xml)
    from_xml = {}
    for element in root.findall("medium"):
        element.set("version", "3.0.0")
        from_xml[element.get("id")] = mi.load_string(ET.tostring(element, encoding="unicode"))
    assert set(from_xml) == {"Cyan", "PureWhite"}
    for mat, spec in doc["spectral_media"].items():
        fits = {f.channel: f.medium for f in four_band_result.constrained if f.material == mat}
        for medium in (mi.load_dict(spec), from_xml[mat]):
            params = mi.traverse(medium)
            keys = list(params.keys())
            st_key = next(k for k in keys if k.startswith("sigma_t") and k.endswith("values"))
            st_wl = next(k for k in keys if k.startswith("sigma_t") and k.endswith("wavelengths"))
            al_key = next(k for k in keys if k.startswith("albedo") and k.endswith("values"))
            lam = np.ravel(np.array(params[st_wl], dtype=float))
            st = float(params["scale"]) * np.ravel(np.array(params[st_key], dtype=float))
            al = np.ravel(np.array(params[al_key], dtype=float))
            assert lam[0] == 360.0 and lam[-1] == 830.0
            for band, w in wl.items():
                i = int(np.flatnonzero(lam == w)[0])
                np.testing.assert_allclose(st[i], 10.0 * fits[band].mu_per_mm, rtol=1e-6)
                np.testing.assert_allclose(al[i], fits[band].alpha, rtol=1e-6)
            np.testing.assert_allclose(
                [st[0], st[-1]], [10.0 * fits["b450"].mu_per_mm, 10.0 * fits["b600"].mu_per_mm], rtol=1e-6
            )


def test_spectral_xml_file_loads_and_evaluates_in_scalar_spectral(four_band_result, tmp_path):
    """``media_spectral.xml`` (:func:`write_mitsuba_spectral_xml`) loads whole in Mitsuba 3's
    scalar_spectral variant (``mi.load_file``, and ``<include>``d by a scene whose shapes reference its
    media by id), and each of its media, evaluated by Mitsuba at the bands'
    wavelengths (``get_scattering_coefficients`` of a MediumInteraction with those ``wavelengths``), has
    the extinction per scene unit (10 mm) and the albedo measured in each band, linear in between."""
    mi = pytest.importorskip("mitsuba")
    import drjit as dr

    from stepedge.render.scene import select_variant

    if select_variant("scalar_spectral") != "scalar_spectral":
        pytest.skip("Mitsuba's scalar_spectral variant is not available")
    wl = {"b450": 450.0, "b500": 500.0, "b550": 550.0, "b600": 600.0}
    alphas = dict(zip(wl, (0.3, 0.5, 0.8, 0.95)))  # the fixture's albedos are equal across bands
    result = replace(
        four_band_result,
        constrained=tuple(
            replace(f, medium=replace(f.medium, alpha=alphas[f.channel])) for f in four_band_result.constrained
        ),
    )
    path = tmp_path / "media_spectral.xml"
    media_io.write_mitsuba_spectral_xml(result, path, wl, scene_unit_mm=10.0)
    text = path.read_text()
    assert "scene unit = 10 mm" in text and "spectral variant" in text and "b550 550 nm" in text
    assert mi.load_file(str(path)) is not None
    root = ET.fromstring(text)
    assert [e.get("id") for e in root.findall("medium")] == ["Cyan", "PureWhite"]

    def coefficients(medium, wavelengths_nm):
        mei = dr.zeros(mi.MediumInteraction3f)
        mei.wavelengths = mi.Spectrum(wavelengths_nm)
        sigma_s, _, sigma_t = medium.get_scattering_coefficients(mei, True)
        return np.array(sigma_t, dtype=float), np.array(sigma_s, dtype=float) / np.array(sigma_t, dtype=float)

    scene = mi.load_string(
        '<scene version="3.0.0"><include filename='
        + quoteattr(str(path))
        + "/>"
        + "".join(
            f'<shape type="cube" id="in_{m}"><bsdf type="null"/><ref id="{m}" name="interior"/></shape>'
            for m in ("Cyan", "PureWhite")
        )
        + "</scene>"
    )  # a scene that includes the file and references its media by id
    shapes = {shape.id(): shape for shape in scene.shapes()}  # (Mitsuba does not keep their order)
    for material in ("Cyan", "PureWhite"):
        medium = shapes[f"in_{material}"].interior_medium()
        fits = {f.channel: f.medium for f in result.constrained if f.material == material}
        sigma_t, albedo = coefficients(medium, list(wl.values()))
        np.testing.assert_allclose(sigma_t, [10.0 * fits[b].mu_per_mm for b in wl], rtol=1e-6)
        np.testing.assert_allclose(albedo, [fits[b].alpha for b in wl], rtol=1e-6)
        mid_t, mid_a = coefficients(medium, [475.0, 525.0, 400.0, 700.0])  # halfway; beyond the first and last band
        np.testing.assert_allclose(
            mid_t,
            [
                5.0 * (fits["b450"].mu_per_mm + fits["b500"].mu_per_mm),
                5.0 * (fits["b500"].mu_per_mm + fits["b550"].mu_per_mm),
                10.0 * fits["b450"].mu_per_mm,
                10.0 * fits["b600"].mu_per_mm,
            ],
            rtol=1e-6,
        )
        # the albedo is interpolated on its own (not sigma_s): halfway between the bands' albedos
        np.testing.assert_allclose(mid_a, [0.4, 0.65, 0.3, 0.95], rtol=1e-6)
    with pytest.raises(ValueError, match=r"bands: \['b600'\] have no wavelength_nm"):
        media_io.write_mitsuba_spectral_xml(result, tmp_path / "x.xml", {**wl, "b600": None})


def test_pbrt_spectra_round_trip(four_band_result, tmp_path):
    """With every band's wavelength the pbrt-v4 file gives each material one medium with inline
    ``"spectrum"`` sigma_a and sigma_s, wavelength-value pairs at the bands' centres (per scene unit),
    held out to 360 and 830 nm; the grey per-band media stay; the reader reads the pairs back."""
    wl = {"b450": 450.0, "b500": 500.0, "b550": 550.0, "b600": 600.0}
    alphas = dict(zip(wl, (0.3, 0.5, 0.8, 0.95)))
    result = replace(
        four_band_result,
        constrained=tuple(
            replace(f, medium=replace(f.medium, alpha=alphas[f.channel])) for f in four_band_result.constrained
        ),
    )
    path = tmp_path / "media.pbrt"
    pbrt_media.write_pbrt_media(result, path, scene_unit_mm=10.0, wavelengths_nm=wl)
    text = path.read_text()
    assert '"spectrum sigma_a" [ 360.0 ' in text and "held out to 360 and 830 nm" in text and "b600 600 nm" in text
    back = pbrt_media.read_pbrt_media(path)
    assert set(back) == {"Cyan", "PureWhite"} | {f"{m}_{b}" for m in ("Cyan", "PureWhite") for b in wl}
    for mat in ("Cyan", "PureWhite"):
        fits = {f.channel: f.medium for f in result.constrained if f.material == mat}
        m = back[mat]
        assert m["type"] == "homogeneous" and m["scale"] == 1.0 and m["g"] == fits["b450"].g
        assert "rgb" not in text.split(f'MakeNamedMedium "{mat}"')[1].split("MakeNamedMedium")[0]
        for key, per_mm in (
            ("sigma_a", lambda f: f.mu_per_mm * (1 - f.alpha)),
            ("sigma_s", lambda f: f.mu_per_mm * f.alpha),
        ):
            pairs = np.reshape(m[key], (-1, 2))
            want = [10.0 * per_mm(fits[b]) for b in wl]
            np.testing.assert_array_equal(pairs[:, 0], [360.0, 450.0, 500.0, 550.0, 600.0, 830.0])
            np.testing.assert_allclose(pairs[:, 1], [want[0], *want, want[-1]], rtol=1e-12)
        np.testing.assert_allclose(
            back[f"{mat}_b550"]["sigma_s"], [10.0 * fits["b550"].mu_per_mm * 0.8] * 3, rtol=1e-12
        )
    # without every wavelength: grey media only, as before
    pbrt_media.write_pbrt_media(result, path, wavelengths_nm={**wl, "b600": None})
    assert set(pbrt_media.read_pbrt_media(path)) == {f"{m}_{b}" for m in ("Cyan", "PureWhite") for b in wl}
    with pytest.raises(ValueError, match=r"bands: two bands share a wavelength_nm"):
        pbrt_media.write_pbrt_media(result, path, wavelengths_nm={**wl, "b600": 550.0})


def test_pbrt_spectra_of_three_bands_replace_the_rgb(tmp_path):
    """R, G, B with wavelengths: each material's pbrt medium is spectral (pbrt would read rgb as sRGB)."""
    import test_formats

    rgb = test_formats.result.__wrapped__()
    wl = {"R": 600.0, "G": 540.0, "B": 460.0}
    pbrt_media.write_pbrt_media(rgb, tmp_path / "m.pbrt", wavelengths_nm=wl)
    back = pbrt_media.read_pbrt_media(tmp_path / "m.pbrt")
    assert set(back) == {"Cyan", "PureWhite"}
    fits = {f.channel: f.medium for f in rgb.constrained if f.material == "Cyan"}
    pairs = np.reshape(back["Cyan"]["sigma_s"], (-1, 2))
    np.testing.assert_array_equal(pairs[:, 0], [360.0, 460.0, 540.0, 600.0, 830.0])  # in increasing wavelength
    np.testing.assert_allclose(pairs[1:4, 1], [fits[c].mu_per_mm * fits[c].alpha for c in "BGR"], rtol=1e-12)


def test_the_tables_rule_writes_the_spectral_xml_only_with_every_wavelength():
    from stepedge.pipeline.workflow import make_plan

    assert make_plan(FOUR).spectral_outputs == {"media_spectral_xml": "results/mitsuba/media_spectral.xml"}
    no_wl = {**FOUR, "bands": ["b450", *BANDS[1:]]}
    assert make_plan(no_wl).spectral_outputs == {}
    assert make_plan({"samples": None, "calibration_sheet": None, "grid": {"t_mm": [0.5, 1.0]}}).spectral_outputs == {}


@pytest.mark.slow
def test_the_workflow_writes_the_spectral_exports(tmp_path):
    """The tiny profile workflow with the camera's R, G, B given centre wavelengths (scene unit 10 mm):
    the tables rule writes ``media_spectral.xml``, which loads in scalar_spectral with Table 1's
    extinction and albedo at each band's wavelength, ``spectral_media`` in media.json and pbrt-v4 spectra."""
    mi = pytest.importorskip("mitsuba")
    import subprocess
    import sys

    import drjit as dr
    from conftest import profile_workflow

    from stepedge.formats.results_json import read_results_json
    from stepedge.render.scene import select_variant

    wl = {"R": 600.0, "G": 540.0, "B": 460.0}
    work = profile_workflow(
        tmp_path / "w",
        {"bands": [{"name": b, "wavelength_nm": w} for b, w in wl.items()], "export": {"scene_unit_mm": 10.0}},
    )
    res = subprocess.run(
        [
            str(Path(sys.executable).with_name("snakemake")),
            "results/table1.csv",
            "--cores",
            "2",
            "--configfile",
            "run.yaml",
        ],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    result = read_results_json(work / "results" / "table1.json")
    doc = media_io.read_mitsuba_json(work / "results" / "mitsuba" / "media.json")
    assert doc["wavelength_nm"] == wl and set(doc["spectral_media"]) == {"Cyan", "Magenta"}
    pbrt = pbrt_media.read_pbrt_media(work / "results" / "pbrt" / "media.pbrt")
    if select_variant("scalar_spectral") != "scalar_spectral":
        pytest.skip("Mitsuba's scalar_spectral variant is not available")
    xml = work / "results" / "mitsuba" / "media_spectral.xml"
    assert mi.load_file(str(xml)) is not None
    for element in ET.parse(xml).getroot().findall("medium"):
        element.set("version", "3.0.0")
        medium = mi.load_string(ET.tostring(element, encoding="unicode"))
        fits = {f.channel: f.medium for f in result.constrained if f.material == element.get("id")}
        assert set(fits) == set(wl)
        mei = dr.zeros(mi.MediumInteraction3f)
        mei.wavelengths = mi.Spectrum([wl["R"], wl["G"], wl["B"], wl["B"]])
        sigma_s, _, sigma_t = medium.get_scattering_coefficients(mei, True)
        np.testing.assert_allclose(
            np.array(sigma_t, dtype=float), [10.0 * fits[c].mu_per_mm for c in "RGBB"], rtol=1e-6
        )
        np.testing.assert_allclose(
            np.array(sigma_s, dtype=float), [10.0 * fits[c].mu_per_mm * fits[c].alpha for c in "RGBB"], rtol=1e-6
        )
        pairs = dict(np.reshape(pbrt[element.get("id")]["sigma_a"], (-1, 2)))
        np.testing.assert_allclose(
            [pairs[wl[c]] for c in "RGB"], [10.0 * fits[c].mu_per_mm * (1 - fits[c].alpha) for c in "RGB"], rtol=1e-12
        )


def test_band_groups_pad_the_last_group_with_its_last_band():
    from stepedge.render.volpath import band_groups

    assert band_groups(3) == [(0, 1, 2)]
    assert band_groups(1) == [(0, 0, 0)]
    assert band_groups(5) == [(0, 1, 2), (3, 4, 4)]
    assert band_groups(7) == [(0, 1, 2), (3, 4, 5), (6, 6, 6)]
    with pytest.raises(ValueError, match="at least one band"):
        band_groups(0)


@pytest.mark.parametrize("variant", ["llvm_ad_rgb", "scalar_rgb"])
def test_volpath_renders_any_number_of_bands_three_at_a_time(variant):
    """A 5-band volpath shard (two groups of three, the last padded) whose first three bands have the RGB
    config's reflector albedos: those bands' records and standard errors are the RGB shard's byte for
    byte; a fourth band with the first band's albedos gives the first band's bytes (the groups share
    their path samples); a fifth with other albedos another record; one kernel per group, none per record."""
    pytest.importorskip("mitsuba")
    from conftest import tiny_data

    from stepedge.medium import Medium
    from stepedge.render.dictionary import render_shard
    from stepedge.render.scene import KernelCensus, select_variant
    from stepedge.render.volpath import RecordRenderer

    if select_variant(variant) != variant:
        pytest.skip(f"Mitsuba's {variant} variant is not available")
    rgb = load_config(tiny_data(integrator="volpath", variant=variant))
    w, b = rgb.setup.reflector.white_albedo, rgb.setup.reflector.black_albedo
    data = tiny_data(integrator="volpath", variant=variant)
    data["bands"] = ["R", "G", "B", "R_again", "grey"]
    data["setup"]["reflector"].update(white_albedo=[*w, w[0], 0.5], black_albedo=[*b, b[0], 0.1])
    five = load_config(data)
    check_band_usage(five)
    from stepedge.render.dictionary import n_shards

    assert n_shards(five) == n_shards(rgb) == 3
    shards3 = [render_shard(rgb, i) for i in range(3)]
    shards5 = [render_shard(five, i) for i in range(3)]
    s3 = dataclasses.replace(
        shards3[0],
        mean=np.concatenate([x.mean for x in shards3]),
        stderr=np.concatenate([x.stderr for x in shards3]),
        nan_samples=np.concatenate([x.nan_samples for x in shards3]),
    )
    s5 = dataclasses.replace(
        shards5[0],
        mean=np.concatenate([x.mean for x in shards5]),
        stderr=np.concatenate([x.stderr for x in shards5]),
        nan_samples=np.concatenate([x.nan_samples for x in shards5]),
    )
    assert s3.mean.shape[:2] == (8, 3) and s5.mean.shape[1] == 5 and s5.mean.dtype == s3.mean.dtype
    assert s5.mean[:, :3].tobytes() == s3.mean.tobytes() and s5.stderr[:, :3].tobytes() == s3.stderr.tobytes()
    assert s5.mean[:, 3].tobytes() == s5.mean[:, 0].tobytes() and s5.stderr[:, 3].tobytes() == s5.stderr[:, 0].tobytes()
    diff = np.abs(s5.mean[:, 4] - s5.mean[:, 0]).max(axis=1)  # albedo 0.5 against 0.985 on the white side
    assert diff.max() > 0.1, diff  # (a thick absorbing slab can hide the reflector entirely)
    np.testing.assert_array_equal(s5.nan_samples, s3.nan_samples)
    if variant.startswith("scalar"):
        return
    # kernels: one render kernel per band group, none per record (a scene loaded again has kernels of
    # other hashes, so counts are compared across renderers, hashes within one)
    counts = []
    for cfg in (rgb, five):
        census = KernelCensus().start(variant)
        renderer = RecordRenderer(cfg.setup, cfg.render)
        renderer.render(t_mm=0.5, medium=Medium(mu_per_mm=2.0, alpha=0.9, g=0.4), seed=3)
        first = set(census.take().distinct)
        renderer.render(t_mm=1.0, medium=Medium(mu_per_mm=8.0, alpha=0.5, g=0.4), seed=4)
        assert census.take().distinct == first, "a new record launched a new kernel"
        counts.append(len(first))
    assert counts[1] == counts[0] + 1, counts  # two groups: one more render kernel


def test_a_volpath_plan_of_four_bands_sizes_its_render_jobs_for_two_groups():
    from stepedge.pipeline.workflow import make_plan

    rgb = {
        "samples": None,
        "calibration_sheet": None,
        "grid": {"t_mm": [0.5, 1.0]},
        "render": {"integrator": "volpath", "spp": 262144},
        "setup": {"reflector": {"albedo_source": "config"}},
    }
    four = copy.deepcopy(FOUR)
    four["render"] = {"integrator": "volpath", "spp": 262144}
    t3, t4 = make_plan(rgb).render_runtime_min, make_plan(four).render_runtime_min
    assert t3 > 50 and t4 in (2 * t3 - 1, 2 * t3, 2 * t3 + 1), (t3, t4)  # ceil of twice the paths


#: eight bands, their reflector albedos and the band-dependent truth, off the grid below in mu and alpha
EIGHT = [f"b{wl}" for wl in range(400, 720, 40)]
EIGHT_WHITE = [0.90, 0.93, 0.95, 0.96, 0.97, 0.975, 0.98, 0.985]
EIGHT_BLACK = [0.030, 0.028, 0.026, 0.025, 0.024, 0.023, 0.022, 0.021]
TRUTH_MU = [2.3, 2.8, 3.6, 4.5, 5.6, 7.1, 3.1, 8.9]
TRUTH_ALPHA = [0.40, 0.66, 0.79, 0.905, 0.95, 0.979, 0.70, 0.52]
TRUTH_G = 0.4
NOISE_SD = 0.003


@pytest.mark.slow
def test_an_eight_band_measurement_is_recovered_within_its_intervals(tmp_path):
    """Profiles rendered by the fast renderer at known off-grid, band-dependent (mu, alpha) (seeds other
    than the dictionary's, four times its paths), with Gaussian noise, fitted against an 8-band fast
    dictionary rendered from one path set per (t, g, mu): every band's truth lies in its intervals."""
    pytest.importorskip("mitsuba")
    from stepedge.capture.profiles import Profiles
    from stepedge.fit.measurement import fit_measurements
    from stepedge.formats.store import open_dictionary, write_shard
    from stepedge.pipeline.dictionary import assemble_store
    from stepedge.pipeline.fit import prepare
    from stepedge.render.dictionary import n_shards, render_shard, setup_digest
    from stepedge.render.fastpath import FastRenderer
    from stepedge.seeds import set_seed

    data = {
        "samples": None,
        "calibration_sheet": None,
        "bands": EIGHT,
        "grid": {
            "t_mm": [0.5, 1.0],
            "g": [0.3, 0.4, 0.5],
            "mu_per_mm": [2.0, 2.5, 3.2, 4.0, 5.0, 6.3, 8.0, 10.0],
            "alpha": [0.3, 0.45, 0.6, 0.72, 0.82, 0.89, 0.935, 0.96, 0.975, 0.985, 0.991, 0.995],
        },
        "render": {
            "integrator": "fast",
            "paths_per_set": 16384,
            "passes": 8,
            "shard_size": 8,
            "seed": 11,
            "max_depth": 256,
            "threads": 2,
        },
        "setup": {
            "record": {"pixels": 100},
            "reflector": {"albedo_source": "config", "white_albedo": EIGHT_WHITE, "black_albedo": EIGHT_BLACK},
        },
        "fit": {
            "gamma": {"mode": "fixed", "value": 1.0},
            "g": {"mode": "fixed", "value": TRUTH_G},
            "blur": {"mode": "none"},
        },
    }
    cfg = load_config(data)
    shards = []
    for i in range(n_shards(cfg)):
        shards.append(tmp_path / f"shard-{i}.npz")
        write_shard(shards[-1], render_shard(cfg, i), digest=setup_digest(cfg))
    assemble_store(cfg, shards, tmp_path / "d.zarr")
    d = open_dictionary(tmp_path / "d.zarr")
    assert d.channels == tuple(EIGHT) and d.records.shape[4] == 8
    # the measurement: per band one set at its own (mu, alpha), four times the paths, another seed
    truth_render = dataclasses.replace(cfg.render, paths_per_set=65536, passes=8)
    ts = cfg.grid.t_mm
    profiles = np.empty((len(ts), 8, cfg.setup.record.pixels))
    for c, (mu, alpha) in enumerate(zip(TRUTH_MU, TRUTH_ALPHA)):
        renderer = FastRenderer(cfg.setup, truth_render, [alpha])
        for k, t in enumerate(ts):
            res = renderer.render_set(
                t_mm=t, g=TRUTH_G, mu_per_mm=mu, seed=set_seed(cfg.render.seed + 1000, t_mm=t, g=TRUTH_G, mu_per_mm=mu)
            )
            profiles[k, c] = res.mean[0, c]
    rng = np.random.default_rng(16)
    noisy = profiles + NOISE_SD * rng.standard_normal(profiles.shape)
    meas = Profiles(
        material="M",
        thickness_mm=tuple(ts),
        values=noisy,
        x_mm=d.x_mm,
        stderr=np.full(noisy.shape, NOISE_SD),
        bands=tuple(EIGHT),
    )
    result = fit_measurements(prepare(cfg, d), [meas], cfg.fit)
    assert [f.channel for f in result.constrained] == EIGHT
    missed = []
    for f, mu, alpha in zip(result.constrained, TRUTH_MU, TRUTH_ALPHA):
        iv = f.uncertainty.intervals
        assert iv["mu_per_mm"].hi > iv["mu_per_mm"].lo and iv["alpha"].hi > iv["alpha"].lo, f
        if not (iv["mu_per_mm"].lo <= mu <= iv["mu_per_mm"].hi and iv["alpha"].lo <= alpha <= iv["alpha"].hi):
            missed.append(
                f"{f.channel}: truth mu {mu}, alpha {alpha}; intervals mu [{iv['mu_per_mm'].lo:.4g}, "
                f"{iv['mu_per_mm'].hi:.4g}], alpha [{iv['alpha'].lo:.5g}, {iv['alpha'].hi:.5g}]"
            )
    assert not missed, "\n".join(missed)
    # the intervals are narrow enough to mean something: a 1.5-fold error in mu lies outside them
    assert (
        sum(
            not (f.uncertainty.intervals["mu_per_mm"].lo <= 1.5 * mu <= f.uncertainty.intervals["mu_per_mm"].hi)
            for f, mu in zip(result.constrained, TRUTH_MU)
        )
        >= 6
    )


def test_one_path_set_gives_every_band_its_own_albedos():
    """Band c of an 8-band accumulation is what the same paths give with band c's albedos alone, and
    the albedos matter (a band with another albedo gives another record)."""
    from stepedge.render.fastpath import PathSet, accumulate

    rng = np.random.default_rng(5)
    n = 400
    n_hits = rng.integers(0, 4, n)
    hit_path = np.repeat(np.arange(n), n_hits)
    hit_x = rng.normal(0.0, 1.5, hit_path.size)
    order = np.lexsort((hit_x, hit_path))
    ps = PathSet(
        weight=rng.uniform(0, 1, n) * (rng.uniform(size=n) < 0.8),
        k=rng.integers(0, 30, n),
        hit_path=hit_path[order],
        hit_x=hit_x[order],
        n_paths=n,
        nan_paths=0,
    )
    alphas = (0.5, 0.9, 0.99)
    out = accumulate(ps, alphas, EIGHT_BLACK, EIGHT_WHITE, 40, 10.0)
    assert out.shape == (3, 8, 40)
    for c in range(8):
        alone = accumulate(ps, alphas, [EIGHT_BLACK[c]], [EIGHT_WHITE[c]], 40, 10.0)
        np.testing.assert_allclose(out[:, c], alone[:, 0], rtol=1e-12, atol=1e-15)
    assert not np.allclose(out[:, 0], out[:, 7], rtol=1e-3)
    with pytest.raises(ValueError, match="one black and one white albedo per band"):
        accumulate(ps, alphas, EIGHT_BLACK, EIGHT_WHITE[:3], 40, 10.0)
