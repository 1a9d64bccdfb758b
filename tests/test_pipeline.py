"""Stage entry points: bad inputs give a clear error and leave no output behind."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import render_all_shards, tiny_data

from stepedge.config import load_config
from stepedge.fit.measurement import GlobalFitValues
from stepedge.formats.results_json import read_global_fit_json, read_material_fit_json
from stepedge.formats.store import DictionaryError, open_dictionary
from stepedge.io import atomic_output
from stepedge.pipeline.dictionary import assemble_store
from stepedge.pipeline.fit import fit_global_stage, fit_material_stage
from stepedge.pipeline.profiles import extract_material_stage
from stepedge.pipeline.stage import Rule


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    base = tmp_path_factory.mktemp("store")
    data = tiny_data()
    cfg = load_config(data)
    store = base / "dictionary.zarr"
    assemble_store(cfg, render_all_shards(cfg, base), store)
    return data, store


def _profile_csv(path: Path, store: Path, scale: float = 1.0, thicknesses=None, nan=False) -> Path:
    d = open_dictionary(store)
    rows = []
    for it, t in enumerate(d.t_mm if thicknesses is None else thicknesses):
        rec = d.records[min(it, d.t_mm.size - 1), 0, 1, 1] * scale  # (channel, pixel)
        for i, x in enumerate(d.x_mm):
            rows.append({"thickness_mm": t, "x_mm": x, "R": rec[0, i], "G": rec[1, i], "B": rec[2, i]})
    frame = pd.DataFrame(rows)
    if nan:
        frame.loc[3, "G"] = np.nan
    frame.to_csv(path, index=False, float_format="%.9g")
    return path


def _run(data, store, csv, out: Path):
    fit_global_stage(
        Rule(
            input={"store": str(store), "calibration": [], "profiles": [str(csv)]},
            output={"measurement": str(out / "measurement.json"), "gamma": str(out / "fig8.png")},
            params={"config": data, "materials": ["Sample"]},
        )
    )


def test_fit_global_on_a_record_finds_it(tiny_store, tmp_path):
    data, store = tiny_store
    data = copy.deepcopy(data)
    data["fit"] = {"gamma": {"mode": "fixed", "value": 1.0}, "g": {"mode": "free"}}
    csv = _profile_csv(tmp_path / "p.csv", store)
    _run(data, store, csv, tmp_path)
    glob = read_global_fit_json(tmp_path / "measurement.json")
    assert glob.gamma == 1.0 and glob.g_mode == "free"
    assert (tmp_path / "fig8.png").stat().st_size > 0
    out = {"fit": "fit.json", "similarity": "similarity.json", "fig9": "fig9.png", "fig10": "fig10.png"}
    fit_material_stage(
        Rule(
            input={"store": str(store), "profiles": str(csv), "measurement": str(tmp_path / "measurement.json")},
            output={k: str(tmp_path / v) for k, v in out.items()},
            params={"config": data},
            wildcards={"material": "Sample"},
        )
    )
    res = read_material_fit_json(tmp_path / "fit.json")
    assert {(f.medium.mu_per_mm, f.medium.alpha) for f in res.free} == {(8.0, 0.95)}
    assert res.material == "Sample" and res.at == GlobalFitValues.of(glob)


@pytest.mark.parametrize(
    "problem, match",
    [
        ("nan", "NaN"),
        ("thickness", "0.7"),
        ("digest", "another setup"),
    ],
)
def test_bad_fit_inputs_fail_clearly_and_write_nothing(tiny_store, tmp_path, problem, match):
    data, store = tiny_store
    data = copy.deepcopy(data)
    kwargs = {}
    if problem == "nan":
        kwargs["nan"] = True
    if problem == "thickness":
        kwargs["thicknesses"] = [0.5, 0.7]
    if problem == "digest":
        data["setup"]["gel"] = {"ior": 1.40}  # the dictionary was rendered for gel IOR 1.33
    csv = _profile_csv(tmp_path / "p.csv", store, **kwargs)
    out = tmp_path / "out"
    with pytest.raises((ValueError, DictionaryError), match=match):
        _run(data, store, csv, out)
    assert not out.exists() or not any(out.iterdir())


def test_atomic_output_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "result.json"
    with pytest.raises(RuntimeError):
        with atomic_output(target) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []
    with atomic_output(target) as tmp:
        tmp.write_text("done")
    assert target.read_text() == "done" and list(tmp_path.iterdir()) == [target]


def test_atomic_output_replaces_a_directory_whole(tmp_path):
    out = tmp_path / "qa"
    out.mkdir()
    (out / "old.png").write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_output(out) as tmp:
            tmp.mkdir()
            (tmp / "new.png").write_text("new")
            raise RuntimeError("interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["qa"] and [p.name for p in out.iterdir()] == ["old.png"]
    with atomic_output(out) as tmp:
        tmp.mkdir()
        (tmp / "new.png").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["qa"] and [p.name for p in out.iterdir()] == ["new.png"]


def _profiles_rule(data, profiles_csv: Path, qa_dir: Path) -> Rule:
    return Rule(
        output={"profiles": str(profiles_csv), "qa": str(qa_dir)},
        params={"config": data},
        wildcards={"material": "PureWhite"},
    )


def test_user_given_profiles_go_through_the_same_stage(tmp_path):
    x = np.linspace(-6, 6, 481)
    rows = []
    for t in (0.5, 1.0):
        for k in (1, 2):
            p = tmp_path / f"white_{t}_{k}.csv"
            level = 0.2 + 0.6 / (1 + np.exp(-x / (0.3 * t)))
            pd.DataFrame({"x_mm": x, "R": level, "G": level * 0.9, "B": level * 0.8 + 0.001 * k}).to_csv(
                p, index=False, float_format="%.9g"
            )
            rows.append(f"PureWhite\t{t}\t{k}\t{p.name}")
    sheet = tmp_path / "samples.tsv"
    sheet.write_text("material\tthickness_mm\tcapture\tpath\n" + "\n".join(rows) + "\n")
    data = {"samples": str(sheet), "sample_input": "profiles", "calibration_sheet": None}
    out = tmp_path / "out" / "profiles.csv"
    extract_material_stage(_profiles_rule(data, out, tmp_path / "out" / "qa"))
    frame = pd.read_csv(out)
    assert sorted(frame["thickness_mm"].unique()) == [0.5, 1.0]
    assert len(frame) == 2 * 200
    # profile files without _sd columns carry no noise of their own: none is written (the fit estimates
    # it from the combined profile); the captures' spread is checked against the noise, not taken as it
    assert (frame[[f"{c}_sd" for c in "RGB"]].to_numpy() == 0).all()
    # a duplicate row in the sheet stops the stage, naming the row, and writes nothing
    sheet.write_text(sheet.read_text() + rows[0] + "\n")
    out2 = tmp_path / "out2" / "profiles.csv"
    with pytest.raises(ValueError, match="row 6"):
        extract_material_stage(_profiles_rule(data, out2, tmp_path / "out2" / "qa"))
    assert not out2.exists()


def test_result_provenance_names_the_software_digests_and_every_input(tiny_store, tmp_path, monkeypatch):
    import hashlib

    from stepedge.formats.store import verify_store
    from stepedge.pipeline.fit import result_provenance
    from stepedge.provenance import COMMAND_ENV, config_digest
    from stepedge.render.dictionary import setup_digest

    data, store = tiny_store
    monkeypatch.setenv(COMMAND_ENV, "snakemake --cores 2 results/table1.csv")
    csv = _profile_csv(tmp_path / "p.csv", store)
    sheet = tmp_path / "samples.tsv"
    sheet.write_text("material\tthickness_mm\tpath\nSample\t0.5\tp.csv\n")
    prov = result_provenance(data, store, {"sample_sheet": str(sheet), "profiles": [str(csv), str(csv)]})
    assert set(prov.software) == {"stepedge", "mitsuba", "drjit"}
    assert prov.command == "snakemake --cores 2 results/table1.csv"
    assert prov.config_digest == config_digest(load_config(data).raw)
    assert prov.dictionary_digest == setup_digest(load_config(data))
    assert prov.dictionary_content_sha256 == verify_store(store)["content_sha256"]
    assert [(f.role, f.path) for f in prov.inputs] == [("sample_sheet", str(sheet)), ("profiles", str(csv))]
    assert prov.inputs[1].sha256 == hashlib.sha256(csv.read_bytes()).hexdigest()
    other = copy.deepcopy(data)
    other["fit"] = {"gamma": {"mode": "fixed", "value": 1.0}}
    assert result_provenance(other, store, {}).config_digest != prov.config_digest
    with pytest.raises(OSError, match="missing.csv"):
        result_provenance(data, store, {"profiles": [str(tmp_path / "missing.csv")]})
