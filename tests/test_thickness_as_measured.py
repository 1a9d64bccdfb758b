"""The dictionary renders the thicknesses the sample sheet measured (``grid.t_mm`` null), and the
sheet's thickness sd (``thickness_sd_mm``) travels with the profiles."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import TINY, render_all_shards, write_profile_csv

from stepedge.capture.profiles import Profiles
from stepedge.config import ConfigError, load_config
from stepedge.formats.profiles_csv import profiles_frame, profiles_from_frame
from stepedge.formats.sheets import load_profile_sheet, load_sample_sheet
from stepedge.pipeline.workflow import make_plan

#: the tiny grid without thicknesses: the sheet gives them
GRID = {"mu_per_mm": [2.0, 4.0, 8.0], "alpha": [0.5, 0.8, 0.95], "g": [0.4]}
#: the measured sample's thickness, between the usual grid values
T_MEASURED_MM = 0.49
#: the truth, a grid record
TRUTH_MU, TRUTH_ALPHA = 4.0, 0.8
#: per-pixel sd of the noise added to the measured profile
NOISE_SD = 0.002


def _sheet(tmp_path, rows, header="material\tthickness_mm\tcapture\tpath"):
    sheet = tmp_path / "samples.tsv"
    sheet.write_text(header + "\n" + "\n".join(rows) + "\n")
    return sheet


def _data(sheet, grid=GRID, **extra):
    data = copy.deepcopy(TINY)
    data.update({"samples": str(sheet), "sample_input": "profiles", "materials": ["M"], "grid": dict(grid)})
    data["render"].update({"integrator": "fast", "paths_per_set": 8192, "passes": 4, "shard_size": 2})
    data.update(extra)
    return data


def test_grid_thicknesses_default_to_the_sheets(tmp_path):
    (tmp_path / "a.csv").write_text("x\n")
    sheet = _sheet(tmp_path, ["M\t1\t1\ta.csv", "M\t0.49\t1\ta.csv", "M\t0.49\t2\ta.csv", "N\tbad\t1\ta.csv"])
    cfg = load_config(_data(sheet, materials=["M", "N"]))
    assert cfg.grid.t_mm == (0.49, 1.0)
    assert cfg.raw["grid"]["t_mm"] == [0.49, 1.0]  # the rules' params carry the resolved thicknesses
    # given, the grid is the user's
    assert load_config(_data(sheet, grid={**GRID, "t_mm": [0.2, 0.49, 1.0]})).grid.t_mm == (0.2, 0.49, 1.0)


def test_grid_thicknesses_need_a_sheet_or_a_value(tmp_path):
    data = copy.deepcopy(TINY)
    data["grid"].pop("t_mm")
    assert load_config(data).grid.t_mm == ()  # a rule's own sections need no thickness
    with pytest.raises(ConfigError, match=r"grid\.t_mm: not given, and there is no sample sheet"):
        make_plan(data)  # but the workflow renders none
    sheet = _sheet(tmp_path, ["M\t1\t1\ta.csv"], header="material\tthick\tcapture\tpath")
    with pytest.raises(ConfigError, match=r"grid\.t_mm: .*has no thickness_mm column"):
        load_config(_data(sheet))


def test_an_explicit_grid_that_misses_a_sheet_thickness_names_the_row(tmp_path):
    (tmp_path / "a.csv").write_text("x\n")
    sheet = _sheet(tmp_path, ["M\t0.5\t1\ta.csv", "M\t0.49\t1\ta.csv"])
    with pytest.raises(
        ValueError, match=r"row 3: thickness_mm 0\.49 is not a thickness of the dictionary.*grid\.t_mm out"
    ):
        load_sample_sheet(sheet, ["M"], check_files=False, thicknesses_mm=[0.5, 1.0])


def test_thickness_sd_column_is_parsed_and_checked(tmp_path):
    header = "material\tthickness_mm\tcapture\tpath\tthickness_sd_mm"
    sheet = _sheet(tmp_path, ["M\t0.49\t1\ta\t0.01", "M\t0.49\t2\ta\t0.01", "M\t1\t1\ta\t"], header=header)
    s = load_sample_sheet(sheet, check_files=False)
    assert s.thickness_sd_mm("M", 0.49) == 0.01 and s.thickness_sd_mm("M", 1.0) is None
    bad = _sheet(tmp_path, ["M\t0.49\t1\ta\t-0.01", "M\t1\t1\ta\tabc"], header=header)
    with pytest.raises(
        ValueError, match=r"row 2: thickness_sd_mm '-0.01' is not a number >= 0(.|\n)*row 3: thickness_sd_mm 'abc'"
    ):
        load_sample_sheet(bad, check_files=False)
    conflict = _sheet(tmp_path, ["M\t0.49\t1\ta\t0.01", "M\t0.49\t2\ta\t0.02"], header=header)
    with pytest.raises(ValueError, match=r"rows 2, 3: thickness_sd_mm of \(M, 0\.49\) differs"):
        load_sample_sheet(conflict, check_files=False)


def test_thickness_sd_travels_through_the_profile_table():
    x = np.linspace(-1, 1, 5)
    values = np.random.default_rng(0).uniform(0.1, 0.9, (2, 3, 5))
    base = Profiles("M", (0.49, 1.0), x, values, np.full(values.shape, 0.01), ("R", "G", "B"))
    assert "thickness_sd_mm" not in profiles_frame(base).columns  # no sd given: the table as before
    prof = Profiles("M", (0.49, 1.0), x, values, np.full(values.shape, 0.01), ("R", "G", "B"), (), (0.01, np.nan))
    back = profiles_from_frame("M", profiles_frame(prof), ("R", "G", "B"))
    assert back.thickness_sd_mm[0] == 0.01 and np.isnan(back.thickness_sd_mm[1])
    assert profiles_from_frame("M", profiles_frame(base), ("R", "G", "B")).thickness_sd_mm == ()


def test_a_049_mm_sample_is_fitted_without_grid_thicknesses(tmp_path):
    """A 0.49 mm sample, rendered at a grid (mu, alpha) with another seed and given noise, fitted with no
    ``grid.t_mm``: the dictionary is rendered at 0.49 mm and the fit finds the truth's record."""
    pytest.importorskip("mitsuba")
    from stepedge.fit.measurement import fit_measurements
    from stepedge.formats.store import open_dictionary
    from stepedge.pipeline.dictionary import assemble_store
    from stepedge.pipeline.fit import prepare
    from stepedge.render.fastpath import FastRenderer
    from stepedge.seeds import set_seed

    probe = load_config(_data(_sheet(tmp_path, ["M\t0.49\t1\tm.csv"]), grid={**GRID, "t_mm": [0.49]}))
    x = probe.setup.record.x_mm()
    truth = FastRenderer(probe.setup, probe.render, [TRUTH_ALPHA]).render_set(
        t_mm=T_MEASURED_MM, g=0.4, mu_per_mm=TRUTH_MU, seed=set_seed(999, t_mm=T_MEASURED_MM, g=0.4, mu_per_mm=TRUTH_MU)
    )
    rng = np.random.default_rng(3)
    noisy = truth.mean[0].T + NOISE_SD * rng.standard_normal((x.size, 3))
    write_profile_csv(tmp_path / "m.csv", x, noisy)
    sheet = _sheet(tmp_path, [f"M\t{T_MEASURED_MM}\t1\tm.csv"])
    cfg = load_config(_data(sheet, fit={"gamma": {"mode": "fixed", "value": 1.0}, "blur": {"mode": "none"}}))
    assert cfg.grid.t_mm == (T_MEASURED_MM,)
    _, (user,) = load_profile_sheet(
        cfg.samples_path, cfg.materials, record=cfg.setup.record, thicknesses_mm=cfg.grid.t_mm
    )
    assemble_store(cfg, render_all_shards(cfg, tmp_path), tmp_path / "d.zarr")
    d = open_dictionary(tmp_path / "d.zarr")
    assert tuple(d.t_mm) == (T_MEASURED_MM,)
    meas = Profiles(
        "M", (T_MEASURED_MM,), d.x_mm, user.values.T[None], np.full((1, 3, x.size), NOISE_SD), ("R", "G", "B")
    )
    result = fit_measurements(prepare(cfg, d), [meas], cfg.fit)
    for f in result.constrained:
        assert (f.medium.mu_per_mm, f.medium.alpha) == (TRUTH_MU, TRUTH_ALPHA), f
