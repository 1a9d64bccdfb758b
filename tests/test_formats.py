"""Round trips of the file formats (one writer, one reader each) and the Mitsuba 3 media export."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from synthetic_dictionary import clean_measurement_profiles, small_prepared

from stepedge.capture.combine import material_profiles
from stepedge.capture.profile import CombinedProfile
from stepedge.capture.profiles import Profiles
from stepedge.config import FitSettings
from stepedge.fit.measurement import GlobalFitValues, MaterialFit, fit_global, fit_measurements, measurement_result
from stepedge.formats import media as media_io
from stepedge.formats import results_json, tables
from stepedge.formats.profiles_csv import profiles_frame, read_profiles_csv, write_profiles_csv
from stepedge.medium import Medium


@pytest.fixture(scope="module")
def result():
    return fit_measurements(*_fit_inputs())


def _fit_inputs():
    d, p = small_prepared()
    rng = np.random.default_rng(0)
    ms = []
    for name, (mu, a) in {"Cyan": (10.0, 0.05), "PureWhite": (6.0, 0.998)}.items():
        prof = clean_measurement_profiles(d, mu, a, 0.4) + 0.005 * rng.standard_normal((2, 3, 200))
        ms.append(
            Profiles(
                material=name,
                thickness_mm=tuple(d.t_mm),
                values=prof,
                x_mm=d.x_mm,
                stderr=np.full(prof.shape, 0.005),
                bands=("R", "G", "B"),
            )
        )
    return p, ms, FitSettings.from_section({"gamma": {"min": 0.9, "max": 1.0, "step": 0.01}})


def test_the_global_fit_is_the_measurement_s_global_part_and_round_trips(result, tmp_path):
    glob = fit_global(*_fit_inputs())
    assert measurement_result(glob, result.constrained, result.free) == result
    path = tmp_path / "measurement.json"
    results_json.write_global_fit_json(glob, path)
    assert results_json.read_global_fit_json(path) == glob
    assert "constrained" not in json.loads(path.read_text())
    with pytest.raises(ValueError, match=f"{path}: not a stepedge.measurement/3 document"):
        results_json.read_results_json(path)
    results_json.write_results_json(result, path)
    with pytest.raises(ValueError, match=f"{path}: not a stepedge.global_fit/1 document"):
        results_json.read_global_fit_json(path)


def test_json_round_trip(result, tmp_path):
    path = tmp_path / "fit.json"
    results_json.write_results_json(result, path)
    back = results_json.read_results_json(path)
    assert back == result
    assert json.loads(path.read_text()) == json.loads(json.dumps(results_json.result_to_dict(result)))


def test_a_material_fit_round_trips_with_the_global_fit_s_values_alone(result, tmp_path):
    glob = fit_global(*_fit_inputs())
    fit = MaterialFit(
        material="Cyan",
        at=GlobalFitValues.of(glob),
        constrained=tuple(f for f in result.constrained if f.material == "Cyan"),
        free=tuple(f for f in result.free if f.material == "Cyan"),
    )
    path = tmp_path / "fit.json"
    results_json.write_material_fit_json(fit, path)
    assert results_json.read_material_fit_json(path) == fit
    doc = json.loads(path.read_text())
    assert doc["at"] == {"gamma": glob.gamma, "g_selected": glob.g_selected, "blur_sigma_mm": glob.blur_sigma_mm}
    assert not {"gamma_grid", "g_objective", "blur"} & set(doc)
    with pytest.raises(ValueError, match=f"{path}: not a stepedge.measurement/3 document"):
        results_json.read_results_json(path)
    results_json.write_results_json(result, path)
    with pytest.raises(ValueError, match=f"{path}: not a stepedge.material_fit/2 document"):
        results_json.read_material_fit_json(path)


def test_results_json_refuses_another_layout(tmp_path):
    path = tmp_path / "other.json"
    path.write_text(json.dumps({"gamma": 1.0}))
    with pytest.raises(ValueError, match=f"{path}: not a stepedge.measurement/3 document"):
        results_json.read_results_json(path)


def test_csv_and_markdown(result, tmp_path):
    tables.write_results_csv(result, tmp_path / "t.csv", codes={"Cyan": "C", "PureWhite": "W"})
    df = tables.read_results_csv(tmp_path / "t.csv")
    assert list(df.columns[:8]) == ["material", "code", "channel", "mu_per_mm", "alpha", "g", "fit_error", "flagged"]
    assert len(df) == 6 and set(df["code"]) == {"C", "W"}
    md = tables.table1_markdown(result)
    assert md.startswith("| Material | mu [1/mm] R")
    cyan = next(line for line in md.splitlines() if line.startswith("| Cyan"))
    if any(f.flagged for f in result.constrained if f.material == "Cyan"):
        assert "**" in cyan and "N/A" in cyan
    ru = tables.runner_up_frame(result)
    assert len(ru) == 6 * 5 and ru["rank"].min() == 1


def test_mitsuba_dict_and_xml(result, tmp_path):
    media = media_io.mitsuba_media(result, scene_unit_mm=1000.0)
    fits = {f.channel: f for f in result.constrained if f.material == "Cyan"}
    m = media["Cyan"]
    assert m["type"] == "homogeneous" and m["phase"] == {"type": "hg", "g": result.g_selected}
    assert m["sigma_t"]["type"] == "rgb" and max(m["sigma_t"]["value"]) == 1.0
    np.testing.assert_allclose(
        m["scale"] * np.array(m["sigma_t"]["value"]), [fits[c].medium.mu_per_mm * 1000.0 for c in "RGB"]
    )
    assert m["albedo"] == {"type": "rgb", "value": [fits[c].medium.alpha for c in "RGB"]}
    doc_path = tmp_path / "media.json"
    media_io.write_mitsuba_json(result, doc_path, scene_unit_mm=1.0)
    doc = media_io.read_mitsuba_json(doc_path)
    assert doc["scene_unit_mm"] == 1.0 and doc["media"] == media_io.mitsuba_media(result)
    media_io.write_mitsuba_xml(result, tmp_path / "media.xml")
    root = ET.parse(tmp_path / "media.xml").getroot()
    assert root.tag == "scene"
    med = {e.get("id"): e for e in root.findall("medium")}
    assert set(med) == {"Cyan", "PureWhite"}
    st = [float(v) for v in med["Cyan"].find("rgb[@name='sigma_t']").get("value").split(",")]
    scale = float(med["Cyan"].find("float[@name='scale']").get("value"))
    np.testing.assert_allclose(scale * np.array(st), [fits[c].medium.mu_per_mm for c in "RGB"])
    assert float(med["Cyan"].find("phase/float").get("value")) == result.g_selected


def test_mitsuba_rejects_mixed_g(result):
    fits = list(result.free)
    fits[0] = replace(fits[0], medium=replace(fits[0].medium, g=0.0))
    fits[1] = replace(fits[1], medium=replace(fits[1].medium, g=0.6))
    with pytest.raises(ValueError, match="different g"):
        media_io.mitsuba_media(replace(result, free=tuple(fits)), which="free")
    with pytest.raises(ValueError, match="scene_unit_mm"):
        media_io.mitsuba_media(result, scene_unit_mm=0.0)


def test_profiles_csv_round_trip(tmp_path):
    d, _ = small_prepared()
    prof = clean_measurement_profiles(d, 3.0, 0.9, 0.4)  # (t, c, px)
    combined = [
        CombinedProfile(
            thickness_mm=float(t),
            x_mm=d.x_mm,
            values=prof[j].T,
            stderr=np.full((200, 3), 0.002),
            disagreement=0.002,
            n_captures=2,
            sd_kind="between_captures_std",
        )
        for j, t in enumerate(d.t_mm)
    ]
    path = tmp_path / "profiles.csv"
    write_profiles_csv(path, material_profiles("Cyan", combined[::-1]))  # written sorted by thickness
    assert list(pd.read_csv(path).columns) == list(profiles_frame(material_profiles("Cyan", combined)).columns)
    m = read_profiles_csv(path, "Cyan")
    assert m.material == "Cyan" and m.thickness_mm == (0.5, 1.0)
    np.testing.assert_allclose(m.values, prof, rtol=1e-6)  # 7 significant digits
    np.testing.assert_allclose(m.stderr, 0.002)


def test_read_profiles_csv_without_sd_and_refusing_nan(tmp_path):
    d, _ = small_prepared()
    prof = clean_measurement_profiles(d, 3.0, 0.9, 0.4)
    rows = [
        {"thickness_mm": t, "x_mm": x, "R": prof[j, 0, i], "G": prof[j, 1, i], "B": prof[j, 2, i]}
        for j, t in enumerate(d.t_mm)
        for i, x in enumerate(d.x_mm)
    ]
    pd.DataFrame(rows).to_csv(tmp_path / "m.csv", index=False, float_format="%.17g")
    m = read_profiles_csv(tmp_path / "m.csv", "Cyan")
    assert m.material == "Cyan" and m.thickness_mm == (0.5, 1.0) and m.stderr is None
    np.testing.assert_allclose(m.values, prof, rtol=1e-15)
    rows[3]["G"] = float("nan")
    pd.DataFrame(rows).to_csv(tmp_path / "nan.csv", index=False)
    with pytest.raises(ValueError, match="nan.csv: profile of Cyan holds NaN"):
        read_profiles_csv(tmp_path / "nan.csv", "Cyan")


def test_medium_derived_coefficients():
    m = Medium(mu_per_mm=10.0, alpha=0.9, g=0.4)
    assert (m.mu_a_per_mm, m.mu_s_per_mm, m.mu_s_reduced_per_mm) == pytest.approx((1.0, 9.0, 5.4))
    with pytest.raises(TypeError):
        Medium(10.0, 0.9, 0.4)  # keyword-only: floats that travel together cannot be swapped


def _provenance(tmp_path):
    from stepedge.provenance import InputFile, Provenance, file_sha256

    capture = tmp_path / "capture.dng"
    capture.write_bytes(b"raw bytes")
    return Provenance(
        software={"stepedge": "0.1.0", "mitsuba": "3.9.1", "drjit": "1.5.0"},
        command="snakemake --cores 2",
        config_digest="c" * 64,
        dictionary_digest="d" * 64,
        dictionary_content_sha256="e" * 64,
        inputs=(InputFile(role="captures", path=str(capture), sha256=file_sha256(capture)),),
    )


def test_provenance_travels_with_table1_json_and_markdown(result, tmp_path):
    import hashlib

    prov = _provenance(tmp_path)
    assert prov.inputs[0].sha256 == hashlib.sha256(b"raw bytes").hexdigest()
    path = tmp_path / "table1.json"
    results_json.write_results_json(result, path, provenance=prov)
    assert results_json.read_results_json(path) == result
    assert results_json.read_provenance(path) == prov
    results_json.write_results_json(result, tmp_path / "bare.json")
    assert results_json.read_provenance(tmp_path / "bare.json") is None
    md = tables.table1_markdown(result, provenance=prov)
    for text in (
        "## Provenance",
        "mitsuba | 3.9.1",
        "drjit | 1.5.0",
        "`snakemake --cores 2`",
        "c" * 64,
        "d" * 64,
        prov.inputs[0].sha256,
        "camera's own colour bands",
    ):
        assert text in md, text


def test_table1_csv_stays_plain(result, tmp_path):
    """One header line and rows: what pandas and a spreadsheet read without options."""
    import csv

    tables.write_results_csv(result, tmp_path / "t.csv")
    text = (tmp_path / "t.csv").read_text()
    assert not any(line.startswith("#") for line in text.splitlines())
    rows = list(csv.reader(text.splitlines()))
    assert len(rows) == 1 + len(result.constrained) and len({len(r) for r in rows}) == 1
    assert len(pd.read_csv(tmp_path / "t.csv")) == len(result.constrained)


def test_config_digest_is_canonical():
    from stepedge.provenance import config_digest

    assert config_digest({"a": 1, "b": [1, 2]}) == config_digest({"b": [1, 2], "a": 1})
    assert config_digest({"a": 1}) != config_digest({"a": 2})


def test_pbrt_media_round_trip_with_units_and_bands(result, tmp_path):
    from stepedge.formats import pbrt_media

    path = tmp_path / "media.pbrt"
    pbrt_media.write_pbrt_media(result, path, scene_unit_mm=10.0)
    text = path.read_text()
    assert "scene unit = 10 mm" in text and "camera's own colour bands" in text and "sRGB" in text
    media = pbrt_media.read_pbrt_media(path)
    assert set(media) == {"Cyan", "PureWhite"}
    for mat, m in media.items():
        fits = {f.channel: f.medium for f in result.constrained if f.material == mat}
        assert m["type"] == "homogeneous" and m["scale"] == 1.0 and m["g"] == result.g_selected
        np.testing.assert_allclose(m["sigma_a"], [10.0 * fits[c].mu_per_mm * (1 - fits[c].alpha) for c in "RGB"])
        np.testing.assert_allclose(m["sigma_s"], [10.0 * fits[c].mu_per_mm * fits[c].alpha for c in "RGB"])
    untrusted = {f.material for f in result.constrained if f.status != ("ok",)}
    assert all(f"# NOT TRUSTED: {m} channel" in text for m in untrusted)


@pytest.mark.parametrize(
    "bad, message",
    [
        ('MakeNamedMedium "a" "string type" [ "homogeneous" ] "rgb sigma_a" [ 1 2 ]', "multiple of 3"),
        ('MakeNamedMedium "a" "colour sigma_a" [ 1 2 3 ]', "pbrt-v4 type"),
        ('MakeNamedMedium "a" "rgb sigma_a" [ 1 2 3 ]', 'no "string type"'),
        ('Shape "sphere"', "expected MakeNamedMedium"),
        ('MakeNamedMedium "a" "string type" [ "homogeneous" ] "float g" [ "x" ]', "takes numbers"),
        (
            'MakeNamedMedium "a" "string type" [ "homogeneous" ]\nMakeNamedMedium "a" "string type" "homogeneous"',
            "defined twice",
        ),
        ('MakeNamedMedium "a" "string type" [ "homogeneous" ] "float g" [ 0.4', "unclosed"),
        ('MakeNamedMedium "a" "string type" [ "homogeneous" ] "spectrum sigma_a" [ 400 1 500 ]', "odd number"),
        (
            'MakeNamedMedium "a" "string type" [ "homogeneous" ] "spectrum sigma_a" [ 500 1 400 2 ]',
            "wavelengths must increase, got 500 then 400 nm",
        ),
        ('MakeNamedMedium "a" "string type" [ "homogeneous" ] "spectrum sigma_a" [ 400 1 "x" 2 ]', "got both"),
    ],
)
def test_pbrt_reader_keeps_pbrts_syntax_rules(tmp_path, bad, message):
    from stepedge.formats import pbrt_media

    path = tmp_path / "bad.pbrt"
    path.write_text("# a comment\n" + bad + "\n")
    with pytest.raises(ValueError, match=message):
        pbrt_media.read_pbrt_media(path)


def test_mitsuba_media_load_in_mitsuba(result, tmp_path):
    """The exported media are what Mitsuba 3 loads (scalar_rgb): the JSON's dicts through ``mi.load_dict``
    and every ``<medium>`` of the XML through ``mi.load_string``, each with the extinction and albedo
    written (scale * sigma_t = mu per scene unit)."""
    mi = pytest.importorskip("mitsuba")
    from stepedge.render.scene import select_variant

    if select_variant("scalar_rgb") != "scalar_rgb":
        pytest.skip("Mitsuba's scalar_rgb variant is not available")
    media_io.write_mitsuba_json(result, tmp_path / "media.json", scene_unit_mm=1.0)
    media_io.write_mitsuba_xml(result, tmp_path / "media.xml", scene_unit_mm=1.0)
    doc = media_io.read_mitsuba_json(tmp_path / "media.json")
    assert "camera's own colour bands" in doc["bands"] and "mm" in doc["sigma_t_unit"]

    def loaded(medium):
        params = mi.traverse(medium)
        sigma_t = next(k for k in params.keys() if k.endswith("sigma_t.value.value"))
        albedo = next(k for k in params.keys() if k.endswith("albedo.value.value"))
        return (
            float(params["scale"]) * np.ravel(np.array(params[sigma_t], dtype=float)),
            np.ravel(np.array(params[albedo], dtype=float)),
        )

    for name, spec in doc["media"].items():
        fits = {f.channel: f.medium for f in result.constrained if f.material == name}
        mu = [fits[c].mu_per_mm for c in "RGB"]
        alpha = [fits[c].alpha for c in "RGB"]
        extinction, albedo = loaded(mi.load_dict(spec))
        np.testing.assert_allclose(extinction, mu, rtol=1e-6)
        np.testing.assert_allclose(albedo, alpha, rtol=1e-6)
    xml_text = (tmp_path / "media.xml").read_text()
    assert "camera's own colour bands" in xml_text and "scene unit = 1 mm" in xml_text
    root = ET.fromstring(xml_text)
    assert mi.load_file(str(tmp_path / "media.xml")) is not None
    for element in root.findall("medium"):
        element.set("version", "3.0.0")
        extinction, albedo = loaded(mi.load_string(ET.tostring(element, encoding="unicode")))
        fits = {f.channel: f.medium for f in result.constrained if f.material == element.get("id")}
        np.testing.assert_allclose(extinction, [fits[c].mu_per_mm for c in "RGB"], rtol=1e-6)
        np.testing.assert_allclose(albedo, [fits[c].alpha for c in "RGB"], rtol=1e-6)


def test_the_first_recorded_command_is_kept(monkeypatch):
    from stepedge.provenance import COMMAND_ENV, record_command, workflow_command

    monkeypatch.delenv(COMMAND_ENV, raising=False)
    assert "not recorded" in workflow_command()
    assert record_command(["/venv/bin/snakemake", "--cores", "2", "results/table 1.csv"]) == (
        "snakemake --cores 2 'results/table 1.csv'"
    )
    assert record_command(["/venv/bin/python", "-m", "snakemake", "job"]) == "snakemake --cores 2 'results/table 1.csv'"
    assert workflow_command() == "snakemake --cores 2 'results/table 1.csv'"


def test_a_constrained_g_is_reported_once_and_no_channel_estimates_it(result, tmp_path):
    """With g constrained (Eq. 4, fit.g.mode: select) the tables and exports give that g and its
    selection interval once; each channel's own refined g stays in the free-g table only."""
    from stepedge.formats.media import mitsuba_document

    assert result.g_mode == "select"
    con, free = tables.results_frame(result), tables.results_frame(result, "free")
    assert "g_refined" not in con.columns and "g_refined" in free.columns
    assert (con["g"] == result.g_selected).all()
    assert (con["g_lo"] == result.g_lo).all() and (con["g_hi"] == result.g_hi).all()
    md = tables.table1_markdown(result)
    assert md.count("selection interval") == 1 and f"[{tables._fmt(result.g_lo)}, {tables._fmt(result.g_hi)}]" in md
    assert "| mu_a [1/mm] |" in md and "| g |" not in md  # the refined table has no g column
    assert "| g |" in tables.table1_markdown(result, "free")
    results_json.write_results_json(result, tmp_path / "t.json")
    doc = json.loads((tmp_path / "t.json").read_text())
    assert doc["g_constrained"] == {"mode": "select", "value": result.g_selected, "lo": result.g_lo, "hi": result.g_hi}
    media = mitsuba_document(result)
    assert media["g_constrained"]["value"] == result.g_selected
    assert all("g" not in ch["refined"] for chs in media["channels"].values() for ch in chs)
    from stepedge.formats.media import channel_trust

    assert all("g" in ch["refined"] for chs in channel_trust(result, "free").values() for ch in chs)
