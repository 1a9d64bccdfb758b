"""Rule render_back (pipeline.validation): the fitted parameters rendered back with the dictionary's
own renderer, for every setup the dictionary supports (fast with a glossy reflector and rough
sample surfaces, stock volpath)."""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest
from conftest import render_all_shards, tiny_data

from stepedge.config import load_config
from stepedge.formats.results_json import read_material_fit_json
from stepedge.formats.store import open_dictionary
from stepedge.pipeline.dictionary import assemble_store
from stepedge.pipeline.fit import fit_global_stage, fit_material_stage
from stepedge.pipeline.stage import Rule
from stepedge.pipeline.validation import render_back_stage

GLOSSY = {
    # the base albedos given: the records render the config's values as they are
    "reflector": {"albedo_source": "config", "roughness": 0.15, "albedo_meaning": "base"},
    "sample": {"roughness": 0.05},
    "record": {"pixels": 20},
}


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A fit (fit.json) of one record of a tiny glossy dictionary, and that record as a profile."""
    base = tmp_path_factory.mktemp("fit")
    data = tiny_data(integrator="fast", paths_per_set=4096, passes=4)
    data["setup"] = copy.deepcopy(GLOSSY)
    cfg = load_config(data)
    store = base / "dictionary.zarr"
    assemble_store(cfg, render_all_shards(cfg, base), store)
    d = open_dictionary(store)
    rows = [
        {
            "thickness_mm": t,
            "x_mm": x,
            "R": d.records[it, 0, 1, 1, 0, i],
            "G": d.records[it, 0, 1, 1, 1, i],
            "B": d.records[it, 0, 1, 1, 2, i],
            "R_sd": d.stderr[it, 0, 1, 1, 0, i],
            "G_sd": d.stderr[it, 0, 1, 1, 1, i],
            "B_sd": d.stderr[it, 0, 1, 1, 2, i],
        }
        for it, t in enumerate(d.t_mm)
        for i, x in enumerate(d.x_mm)
    ]
    csv = base / "profiles.csv"
    pd.DataFrame(rows).to_csv(csv, index=False, float_format="%.9g")
    fit_data = copy.deepcopy(data)
    fit_data["fit"] = {"gamma": {"mode": "fixed", "value": 1.0}, "g": {"mode": "free"}}
    fit_global_stage(
        Rule(
            input={"store": str(store), "profiles": [str(csv)]},
            output={"measurement": str(base / "measurement.json"), "gamma": str(base / "fig8.png")},
            params={"config": fit_data, "materials": ["Sample"]},
        )
    )
    out = {"fit": "fit.json", "similarity": "similarity.json", "fig9": "fig9.png", "fig10": "fig10.png"}
    fit_material_stage(
        Rule(
            input={"store": str(store), "profiles": str(csv), "measurement": str(base / "measurement.json")},
            output={k: str(base / v) for k, v in out.items()},
            params={"config": fit_data},
            wildcards={"material": "Sample"},
        )
    )
    return data, base / "fit.json", csv


@pytest.mark.parametrize("integrator", ["fast", "volpath"])
def test_render_back_with_a_glossy_reflector(fitted, tmp_path, integrator):
    data, fit_json, csv = fitted
    data = copy.deepcopy(data)
    data["render"].update(integrator=integrator, spp=256, spp_per_pass=128)
    fit = read_material_fit_json(fit_json).constrained[0].medium
    assert (fit.mu_per_mm, fit.alpha) == (8.0, 0.95)
    out, fig, agreement = tmp_path / "rendered_back.csv", tmp_path / "fig4.png", tmp_path / "agreement.csv"
    render_back_stage(
        Rule(
            input={"fit": str(fit_json), "profiles": str(csv)},
            output={"rendered": str(out), "figure": str(fig), "agreement": str(agreement)},
            params={"config": data},
            wildcards={"material": "Sample"},
        )
    )
    frame = pd.read_csv(out)
    assert fig.stat().st_size > 10_000 and len(frame) == 2 * 20
    assert np.isfinite(frame.select_dtypes("number").to_numpy()).all()
    # the record rendered back lies on the record it was fitted to (gamma 1), within their noise: per
    # thickness and channel, the pixel means (errors taken as fully correlated across pixels)
    meas = pd.read_csv(csv)
    for ch in "RGB":
        for t in (0.5, 1.0):
            rows, mrows = frame[frame.thickness_mm == t], meas[meas.thickness_mm == t]
            diff = rows[ch].mean() - rows[f"{ch}_measured_x_gamma"].mean()
            sigma = rows[f"{ch}_stderr"].mean() + mrows[f"{ch}_sd"].mean()
            assert abs(diff) < 5 * sigma, (integrator, ch, t, diff, sigma)
    assert (frame[[f"{ch}_stderr" for ch in "RGB"]].to_numpy() > 0).all()
    # the agreement per channel: chi-square per degree of freedom of the same differences, recomputed
    # from the CSV's values (7 significant digits: residuals of a part in 1e4 of the values keep ~3)
    agree = pd.read_csv(agreement)
    assert list(agree.channel) == list("RGB") and (agree.dof == 2 * 20 - 2).all()
    for row in agree.itertuples():
        var = frame[f"{row.channel}_stderr"] ** 2 + meas[f"{row.channel}_sd"].to_numpy() ** 2
        chi2 = float(((frame[row.channel] - frame[f"{row.channel}_measured_x_gamma"]) ** 2 / var).sum())
        assert row.chi2 == pytest.approx(chi2, rel=1e-3) and row.chi2_per_dof == pytest.approx(row.chi2 / row.dof)
