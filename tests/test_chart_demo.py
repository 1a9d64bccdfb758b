"""The embedded demo's colour chart (scripts/make_demo_chart.py, stepedge.studies.demo_chart): its sheet
passes the plan, its recipes are the paper's equal combinations, and its patches measured in the raw
capture with the demo's calibration read their true reflectance factors within their noise."""

from __future__ import annotations

import json

import numpy as np
import yaml
from conftest import REPO

from stepedge.capture.chart import measure_patch
from stepedge.capture.raw import load_raw
from stepedge.config import band_names, load_config
from stepedge.formats.calibration_json import calibration_to_dict, reflectance_scale
from stepedge.formats.chart_sheet import load_chart_sheet
from stepedge.formats.sheets import load_calibration_sheet
from stepedge.pipeline.calibration import calibrate_from_sheet
from stepedge.pipeline.workflow import make_plan
from stepedge.studies.demo_chart import equal_recipes

SHEET = REPO / "config" / "chart.tsv"
TRUTH = REPO / "resources" / "demo" / "chart" / "truth.json"


def _demo_data() -> dict:
    data = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    data["chart_sheet"] = "config/chart.tsv"
    return data


def test_equal_recipes_are_every_subset():
    recipes = equal_recipes(["C", "M", "Y", "K", "W"])
    assert len(recipes) == 31
    assert recipes[0] == {"C": 1.0} and recipes[-1] == dict.fromkeys("CMYKW", 0.2)


def test_the_demo_chart_passes_the_plan(monkeypatch):
    monkeypatch.chdir(REPO)
    plan = make_plan(_demo_data())
    assert plan.chart_files[0].endswith("config/chart.tsv")
    assert plan.chart_files[1].endswith("resources/demo/chart/chart.dng")
    assert plan.chart_tables_input == {"chart_fit": "results/fit/chart.json"}
    assert plan.provenance_inputs["chart"] == list(plan.chart_files)


def test_the_demo_chart_reads_its_truth_through_the_calibration(monkeypatch):
    monkeypatch.chdir(REPO)
    cfg = load_config(_demo_data())
    bands = band_names(cfg.bands)
    cal = calibrate_from_sheet(load_calibration_sheet(cfg.calibration_sheet_path, bands=bands), cfg.calibration)
    scale = reflectance_scale(calibration_to_dict(cal, None), bands)
    sheet = load_chart_sheet(SHEET, materials=cfg.materials, bands=bands, sample_input="raw")
    image = load_raw(sheet.captures[0], bands=bands).image
    truth = np.array(json.loads(TRUTH.read_text())["reflectance"])
    z = []
    for i, r in enumerate(sheet.rows):
        p = measure_patch(
            image,
            patch=r.patch,
            fractions=dict(r.fractions),
            x_px=r.x_px,
            y_px=r.y_px,
            size_px=r.size_px,
            scale=scale,
            bands=bands,
            flat_relative=cal.flat_field.relative,
        )
        z.append([(p.reflectance[b] - truth[i, c]) / p.sd[b] for c, b in enumerate(bands)])
    z = np.array(z)
    print(f"patches: max |z| {np.abs(z).max():.2f}, rms {np.sqrt((z**2).mean()):.2f}")
    # 96 values: the calibration's own error (its neutral line) adds a little to the patches' noise
    assert np.abs(z).max() < 4.5
    assert np.sqrt((z**2).mean()) < 2.0
