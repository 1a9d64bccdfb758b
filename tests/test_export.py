"""Tests of the result writers and the Mitsuba 3 media export."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from stepedge import export
from stepedge.fit import FitConfig, Measurement, fit_measurements
from synthetic_dictionary import clean_measurement_profiles, small_prepared


@pytest.fixture(scope="module")
def result():
    d, p = small_prepared()
    rng = np.random.default_rng(0)
    ms = []
    for name, (mu, a) in {"Cyan": (10.0, 0.05), "PureWhite": (6.0, 0.998)}.items():
        prof = clean_measurement_profiles(d, mu, a, 0.4) + 0.005 * rng.standard_normal((2, 3, 200))
        ms.append(Measurement(name, tuple(d.t_mm), prof, d.x_mm, np.full(prof.shape, 0.005)))
    return fit_measurements(p, ms, FitConfig(gamma_min=0.9, gamma_max=1.0, gamma_step=0.01))


def test_json_round_trip(result, tmp_path):
    path = tmp_path / "fit.json"
    export.write_results_json(result, path)
    back = export.read_results_json(path)
    assert back == result
    assert json.loads(path.read_text()) == json.loads(json.dumps(export.result_to_dict(result)))


def test_csv_and_markdown(result, tmp_path):
    export.write_results_csv(result, tmp_path / "t.csv", codes={"Cyan": "C", "PureWhite": "W"})
    df = pd.read_csv(tmp_path / "t.csv")
    assert list(df.columns[:8]) == ["material", "code", "channel", "mu_per_mm", "alpha", "g", "fit_error", "flagged"]
    assert len(df) == 6 and set(df["code"]) == {"C", "W"}
    md = export.table1_markdown(result)
    assert md.startswith("| Material | mu [1/mm] R")
    cyan = next(line for line in md.splitlines() if line.startswith("| Cyan"))
    if any(f.flagged for f in result.constrained if f.material == "Cyan"):
        assert "**" in cyan and "N/A" in cyan
    ru = export.runner_up_frame(result)
    assert len(ru) == 6 * 5 and ru["rank"].min() == 1


def test_mitsuba_dict_and_xml(result, tmp_path):
    media = export.mitsuba_media(result, scene_unit_mm=1000.0)
    fits = {f.channel: f for f in result.constrained if f.material == "Cyan"}
    m = media["Cyan"]
    assert m["type"] == "homogeneous" and m["phase"] == {"type": "hg", "g": result.g_selected}
    assert m["sigma_t"] == {"type": "rgb", "value": [fits[c].mu_per_mm * 1000.0 for c in "RGB"]}
    assert m["albedo"] == {"type": "rgb", "value": [fits[c].alpha for c in "RGB"]}
    doc_path = tmp_path / "media.json"
    export.write_mitsuba_json(result, doc_path, scene_unit_mm=1.0)
    doc = json.loads(doc_path.read_text())
    assert doc["scene_unit_mm"] == 1.0 and doc["media"] == export.mitsuba_media(result)
    export.write_mitsuba_xml(result, tmp_path / "media.xml")
    root = ET.parse(tmp_path / "media.xml").getroot()
    assert root.tag == "scene"
    med = {e.get("id"): e for e in root.findall("medium")}
    assert set(med) == {"Cyan", "PureWhite"}
    st = [float(v) for v in med["Cyan"].find("rgb[@name='sigma_t']").get("value").split(",")]
    assert st == [fits[c].mu_per_mm for c in "RGB"]
    assert float(med["Cyan"].find("phase/float").get("value")) == result.g_selected


def test_mitsuba_rejects_mixed_g(result):
    fits = list(result.free)
    fits[0] = replace(fits[0], g=0.0)
    fits[1] = replace(fits[1], g=0.6)
    with pytest.raises(ValueError, match="different g"):
        export.mitsuba_media(replace(result, free=tuple(fits)), which="free")
    with pytest.raises(ValueError, match="scene_unit_mm"):
        export.mitsuba_media(result, scene_unit_mm=0.0)


def test_read_measurement_csv(tmp_path):
    d, _ = small_prepared()
    prof = clean_measurement_profiles(d, 3.0, 0.9, 0.4)
    rows = [{"thickness_mm": t, "x_mm": x, "R": prof[j, 0, i], "G": prof[j, 1, i], "B": prof[j, 2, i]}
            for j, t in enumerate(d.t_mm) for i, x in enumerate(d.x_mm)]
    pd.DataFrame(rows).to_csv(tmp_path / "m.csv", index=False, float_format="%.17g")
    m = export.read_measurement_csv(tmp_path / "m.csv", "Cyan")
    assert m.material == "Cyan" and m.thickness_mm == (0.5, 1.0) and m.sd is None
    np.testing.assert_allclose(m.profiles, prof, rtol=1e-15)
