"""Configurations that cannot describe a real setup stop at loading, naming the key and the value: swapped
reflector albedos, wavelengths in micrometres or shared by two bands, material names that differ only in
case; the command line reports its version; a plan is built from the workflow's own dictionary store. The
checks tests/test_bad_runs.py drives through the workflow are called directly here too (fast tier): the
expected cost, profiles without a usable step, the setup stamp, another configuration's results."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import merged, render_all_shards, tiny_data

import stepedge
from stepedge.config import ConfigError, load_config

BANDS_NM = [
    {"name": "R", "wavelength_nm": 600.0},
    {"name": "G", "wavelength_nm": 530.0},
    {"name": "B", "wavelength_nm": 450.0},
]


def _refused(data: dict, *needles: str) -> str:
    with pytest.raises(ConfigError) as err:
        load_config(data)
    message = str(err.value)
    for needle in needles:
        assert needle in message, message
    return message


def test_swapped_reflector_albedos_are_refused_naming_each_band():
    data = merged(
        tiny_data(), {"setup": {"reflector": {"white_albedo": [0.02, 0.02, 0.02], "black_albedo": [0.97, 0.97, 0.97]}}}
    )
    _refused(data, "setup.reflector.white_albedo", "R: white 0.02 < black 0.97", "B:", "swapped")


def test_one_swapped_band_is_named_alone():
    data = merged(
        tiny_data(), {"setup": {"reflector": {"white_albedo": [0.97, 0.02, 0.97], "black_albedo": [0.02, 0.97, 0.02]}}}
    )
    message = _refused(data, "G: white 0.02 < black 0.97")
    assert "R:" not in message and "B:" not in message


def test_equal_albedos_are_a_uniform_reflector_and_load():
    config = load_config(
        merged(
            tiny_data(), {"setup": {"reflector": {"white_albedo": [1.0, 1.0, 1.0], "black_albedo": [1.0, 1.0, 1.0]}}}
        )
    )
    assert config.setup.reflector.white_albedo == config.setup.reflector.black_albedo


def test_calibrated_albedos_are_not_judged_by_the_config_defaults():
    data = merged(
        tiny_data(),
        {
            "setup": {
                "reflector": {
                    "white_albedo": [0.02, 0.02, 0.02],
                    "black_albedo": [0.97, 0.97, 0.97],
                    "albedo_source": "calibration",
                }
            }
        },
    )
    with pytest.raises(ConfigError) as err:  # refused for its missing calibration sheet, not the albedos
        load_config(data)
    assert "calibration_sheet" in str(err.value)


def test_wavelengths_in_micrometres_are_refused_with_the_nanometre_value():
    bands = [dict(b, wavelength_nm=b["wavelength_nm"] / 1000) for b in BANDS_NM]
    _refused(merged(tiny_data(), {"bands": bands}), "bands.0.wavelength_nm", "0.6 nm", "micrometres", "600 nm")


def test_a_wavelength_beyond_any_camera_is_refused():
    bands = [dict(BANDS_NM[0], wavelength_nm=6000.0), *BANDS_NM[1:]]
    message = _refused(merged(tiny_data(), {"bands": bands}), "bands.0.wavelength_nm", "200-2500 nm")
    assert "micrometres" not in message


def test_two_bands_at_one_wavelength_are_refused_before_any_job():
    bands = [BANDS_NM[0], dict(BANDS_NM[1], wavelength_nm=600.0), BANDS_NM[2]]
    _refused(merged(tiny_data(), {"bands": bands}), "bands.1.wavelength_nm", "'G'", "'R'", "600.0 nm")


def test_nanometre_wavelengths_load():
    config = load_config(merged(tiny_data(), {"bands": BANDS_NM}))
    assert [b.wavelength_nm for b in config.bands] == [600.0, 530.0, 450.0]


def test_material_names_differing_only_in_case_are_refused():
    _refused(merged(tiny_data(), {"materials": ["Cyan", "Magenta", "cyan"]}), "materials", "'Cyan'", "'cyan'", "case")


def test_the_command_line_reports_the_package_version():
    out = subprocess.run(
        [sys.executable, "-m", "stepedge.pipeline.cli", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == f"stepedge {stepedge.__version__}"


@pytest.mark.slow
def test_a_plan_is_built_from_the_workflows_dictionary_store(tmp_path):
    """``planning.records: dictionary`` reads the Zarr store (a directory) the workflow assembled."""
    from stepedge.pipeline.dictionary import assemble_store
    from stepedge.pipeline.planning import make_plan

    planning = {
        "records": "dictionary",
        "thicknesses_mm": [0.5, 1.0],
        "noise": {"sd_reflectance": 0.001},
        "ranges": [{"channel": "R", "mu_per_mm": [2.0, 8.0], "alpha": [0.5, 0.95]}],
        "robustness": False,
    }
    data = merged(tiny_data(), {"planning": planning})
    config = load_config(data)
    store = tmp_path / "dictionary.zarr"
    assemble_store(config, render_all_shards(config, tmp_path), store)
    plan = make_plan(data, store=store)
    assert {t for s in plan.sets for t in s.thicknesses_mm} <= {0.5, 1.0}
    assert set(plan.recommended.thicknesses_mm) <= {0.5, 1.0} and plan.recommended.n_points > 0
    with pytest.raises(FileNotFoundError, match="does not exist"):
        make_plan(data, store=tmp_path / "missing.zarr")
    with pytest.raises(ValueError, match="is a file, expected a directory"):
        make_plan(data, store=render_all_shards(config, tmp_path)[0])


@pytest.mark.slow
def test_an_input_replaced_by_other_content_with_its_old_time_reruns_its_profiles(tmp_path):
    """``cp -p``, ``rsync -a`` or ``tar -x`` put new content under an old file time: the rule that reads the
    file runs again (its params carry the inputs' SHA-256), while an untouched workflow has nothing to do."""
    import os
    from pathlib import Path

    from conftest import PROFILE_MATERIALS, profile_workflow

    snakemake = str(Path(sys.executable).with_name("snakemake"))
    work = profile_workflow(tmp_path / "w")
    material = next(iter(PROFILE_MATERIALS))
    target = f"results/materials/{material}/profiles.csv"

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [snakemake, "--configfile", "run.yaml", "--cores", "1", *args, target],
            cwd=work,
            capture_output=True,
            text=True,
            timeout=600,
        )

    first = run()
    assert first.returncode == 0, first.stderr[-3000:]
    assert "Nothing to be done" in run("-n").stdout + run("-n").stderr
    captures = sorted((work / "user_profiles").glob(f"{material}_t0.5mm_*.csv"))
    replaced, other = captures[0], captures[1]
    stat = replaced.stat()
    replaced.write_bytes(other.read_bytes())
    os.utime(replaced, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    dry = run("-n")
    assert dry.returncode == 0, dry.stderr[-3000:]
    assert "extract_profiles" in dry.stdout and "Nothing to be done" not in dry.stdout + dry.stderr, dry.stdout


def _dry_run(work, *args: str) -> subprocess.CompletedProcess:
    from pathlib import Path

    snakemake = str(Path(sys.executable).with_name("snakemake"))
    return subprocess.run(
        [snakemake, "--configfile", "run.yaml", "--cores", "1", "-n", *args],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.slow
def test_a_material_without_rows_in_the_sheet_stops_before_any_job(tmp_path):
    from conftest import PROFILE_MATERIALS, PROFILE_SHEET, profile_workflow

    work = profile_workflow(tmp_path / "w", {"materials": [*PROFILE_MATERIALS, "Yellow"]})
    res = _dry_run(work)
    assert res.returncode == 1, res.stdout[-2000:]
    assert f"{PROFILE_SHEET}: no rows for ['Yellow']" in res.stderr, res.stderr[-2000:]
    assert not (work / "results").exists()


@pytest.mark.slow
def test_one_file_given_as_two_captures_stops_naming_both_rows(tmp_path):
    from conftest import PROFILE_SHEET, profile_workflow

    work = profile_workflow(tmp_path / "w")
    sheet = work / PROFILE_SHEET
    lines = sheet.read_text().splitlines()
    lines[2] = lines[2].replace("_2.csv", "_1.csv")  # the second capture of the first sample names the first's file
    sheet.write_text("\n".join(lines) + "\n")
    res = _dry_run(work)
    assert res.returncode == 1, res.stdout[-2000:]
    assert "row 3:" in res.stderr and "(row 2)" in res.stderr and "its own file" in res.stderr, res.stderr[-2000:]


def test_the_expected_cost_is_the_measured_one_and_warns_above_the_threshold():
    """The paper's dictionary (config/paper.yaml over config/config.yaml): docs/speed.md measured 0.45
    core-hours in CPU time for its 105 render jobs with the default record derivatives (the thickness's
    sides on 2 of 16 passes), 0.33-0.36 without them (0.26-0.29 with single-scattering interfaces); a grid
    ten times larger in g and t warns."""
    from conftest import REPO

    from stepedge.config import check_config_file
    from stepedge.pipeline.preflight import cost_report, run_cost
    from stepedge.pipeline.workflow import make_plan

    data = merged(check_config_file(REPO / "config" / "config.yaml"), check_config_file(REPO / "config" / "paper.yaml"))
    paper = make_plan(data)
    cost = run_cost(paper)
    assert cost.render_jobs == 105 and cost.jobs > cost.render_jobs
    assert 0.40 < cost.core_hours < 0.50, cost
    exact = {"uncertainty": {"thickness_mm": 0.0}}  # no geometric derivative: the records' traces alone
    bare = run_cost(make_plan(merged(data, {"setup": exact})))
    assert 0.29 < bare.core_hours < 0.37, bare
    single_setup = {"interfaces": "single_scattering", "reflector": {"albedo_meaning": "base"}, **exact}
    single = run_cost(make_plan(merged(data, {"setup": single_setup})))
    assert 0.24 < single.core_hours < 0.30, single
    assert cost_report(paper)[1] == []
    big = merged(data, {"grid": {"t_mm": [0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0], "g": [i / 20 for i in range(18)]}})
    line, (warning,) = cost_report(make_plan(big))
    assert "core-hours of rendering" in line and "above cost.warn_core_hours 2:" in warning
    assert cost_report(make_plan(merged(big, {"cost": {"warn_core_hours": 1000}})))[1] == []
    _, (many,) = cost_report(make_plan(merged(data, {"render": {"shard_size": 1}, "cost": {"warn_jobs": 500}})))
    assert "the run has 844 jobs (836 render jobs of render.shard_size 1), above cost.warn_jobs 500" in many


def test_another_configurations_materials_in_results_are_refused(tmp_path, monkeypatch):
    from conftest import PROFILE_MATERIALS, profile_workflow

    from stepedge.pipeline.preflight import check_results_belong
    from stepedge.pipeline.workflow import make_plan

    work = profile_workflow(tmp_path / "w")
    monkeypatch.chdir(work)
    plan = make_plan(merged(tiny_data(), {"samples": "config/profiles.tsv", "sample_input": "profiles",
                                          "materials": list(PROFILE_MATERIALS)}))  # fmt: skip
    check_results_belong(plan, work)  # no results yet
    (work / "results" / "materials" / "Yellow").mkdir(parents=True)
    check_results_belong(plan, work)  # an empty folder holds no results
    (work / "results" / "materials" / "Yellow" / "fit.json").write_text("{}")
    with pytest.raises(ConfigError, match=r"holds results of \['Yellow'\].*rm -r results/materials/Yellow"):
        check_results_belong(plan, work)


def test_shards_of_another_setup_get_a_new_setup_stamp_and_sound_ones_an_old_one(tmp_path):
    import os

    from stepedge.formats.setup_stamp import read_setup_stamp
    from stepedge.pipeline.preflight import SETUP_STAMP, check_dictionary_setup, rebuild_missing_store
    from stepedge.pipeline.workflow import make_plan

    data = tiny_data()
    plan = make_plan(data)
    shards = tmp_path / "results" / "dictionary" / "shards"
    shards.mkdir(parents=True)
    render_all_shards(load_config(data), shards)
    assert check_dictionary_setup(plan, tmp_path) == []  # sound shards, no stamp: one as old as they
    stamp = tmp_path / SETUP_STAMP
    oldest = min(p.stat().st_mtime_ns for p in shards.iterdir())
    assert read_setup_stamp(stamp) == plan.digest and stamp.stat().st_mtime_ns == oldest
    other = make_plan(tiny_data(seed=8))
    notes = check_dictionary_setup(other, tmp_path)  # the shards are seed 7's
    assert len(notes) == 1 and "shard-00000.npz (and 2 more) was rendered for another setup" in notes[0]
    assert read_setup_stamp(stamp) == other.digest
    assert stamp.stat().st_mtime > max(p.stat().st_mtime for p in shards.iterdir())
    # sound shards beside a store of another setup (copied in): the store alone is dated back
    sound = make_plan(data)
    assert check_dictionary_setup(sound, tmp_path) == []
    store = tmp_path / "results" / "dictionary" / "dictionary.zarr"
    store.mkdir()
    (store / "zarr.json").write_text(json.dumps({"attributes": {"digest": "f" * 64}}))
    (note,) = check_dictionary_setup(sound, tmp_path)
    assert note.startswith("results/dictionary/dictionary.zarr was assembled for another setup (setup digest ffff")
    assert store.stat().st_mtime == 0
    shutil.rmtree(store)
    # a missing store whose readers' outputs remain: they are dated back
    fit = tmp_path / "results" / "fit" / "measurement.json"
    fit.parent.mkdir(parents=True)
    fit.write_text("{}")
    assert rebuild_missing_store(tmp_path) == ["results/fit/measurement.json"]
    assert os.stat(fit).st_mtime == 0


# the checks tests/test_bad_runs.py drives through the workflow, called directly (fast tier)

RECORD = load_config(tiny_data()).setup.record
X_MM = np.linspace(-6, 6, 481)


def _checked(x, v, sd=None):
    from stepedge.capture.profile import user_profile_on_record

    return user_profile_on_record(x, v, RECORD, source="p.csv", stderr=sd)


def test_profiles_without_a_usable_step_are_refused_or_flagged():
    from conftest import step_profile

    step = step_profile(X_MM, 0.5, 0.05, 0.5)
    assert _checked(X_MM, step).no_step is None
    ramp = np.array([[0.05] * 3, [0.27] * 3, [0.5] * 3])
    with pytest.raises(ValueError, match=r"p\.csv: 3 positions, 1 of them on the record, 6 mm apart: coarser"):
        _checked(np.array([-6.0, 0.0, 6.0]), ramp)
    with pytest.raises(ValueError, match=r"R_sd 10, G_sd 10, B_sd 10, median\) exceed the profile's whole range"):
        _checked(X_MM, step, np.full_like(step, 10.0))
    assert _checked(X_MM, step, np.full_like(step, 0.01)).no_step is None
    flat = _checked(X_MM, np.full((X_MM.size, 3), 0.3))
    assert flat.no_step is not None and "no step at the edge" in flat.no_step


def test_a_material_without_a_step_in_any_profile_is_refused_and_one_flat_profile_warned():
    from types import SimpleNamespace as NS

    from stepedge.pipeline.preflight import check_profiles_show_a_step

    rows = [NS(material="Cyan", line=2 + i, path=f"c{i}.csv") for i in range(2)]
    flat, good = NS(no_step="no step at the edge: ..."), NS(no_step=None)
    with pytest.raises(ConfigError, match=r"s\.tsv: Cyan: no profile shows a step \(rows 2, 3\): row 2: c0\.csv"):
        check_profiles_show_a_step("s.tsv", rows, [flat, flat])
    (note,) = check_profiles_show_a_step("s.tsv", rows, [good, flat])
    assert note.startswith("s.tsv: row 3: c1.csv: no step at the edge") and "adds nothing to the fit" in note


def test_positions_in_micrometres_are_named_as_such():
    from conftest import step_profile

    with pytest.raises(ValueError, match=r"must be in millimetres; they look like micrometres: divide x_mm by 1000"):
        _checked(X_MM * 1000, step_profile(X_MM, 0.5, 0.05, 0.5))


def test_a_sheet_with_a_bom_reads_and_a_directory_or_an_empty_config_is_named(tmp_path):
    from stepedge.formats.sheets import load_sample_sheet
    from stepedge.formats.user_profiles import read_user_profile_csv
    from stepedge.pipeline.cli import check_workflow_config_file

    (tmp_path / "a.dng").write_bytes(b"")
    (tmp_path / "raws").mkdir()
    sheet = tmp_path / "samples.tsv"
    sheet.write_bytes(b"\xef\xbb\xbfmaterial\tthickness_mm\tcapture\tpath\nCyan\t0.5\t1\ta.dng\n")
    assert [r.material for r in load_sample_sheet(sheet).rows] == ["Cyan"]
    sheet.write_text("material\tthickness_mm\tcapture\tpath\nCyan\t0.5\t1\traws\n")
    with pytest.raises(ValueError, match=r"row 2: .*raws is a directory, not a file"):
        load_sample_sheet(sheet)
    with pytest.raises(ValueError, match=r"raws: is a directory, not a profile file"):
        read_user_profile_csv(tmp_path / "raws")
    (tmp_path / "empty.yaml").write_text("")
    with pytest.raises(ConfigError, match=r"empty\.yaml: empty configuration file"):
        check_workflow_config_file(tmp_path / "empty.yaml")
    (tmp_path / "braces.yaml").write_text("{}\n")  # an empty mapping: no keys changed, not refused
    assert check_workflow_config_file(tmp_path / "braces.yaml") == {}


def test_a_planning_table1_that_is_no_results_json_and_a_cuda_variant_without_a_gpu_are_refused(tmp_path, monkeypatch):
    import ctypes

    from stepedge.pipeline import preflight
    from stepedge.pipeline.workflow import check_plan

    table = tmp_path / "table1.csv"
    table.write_text("material,channel\nCyan,R\n")
    data = merged(tiny_data(), {"planning": {"source": "table1", "table1": str(table)}})
    with pytest.raises(
        ConfigError, match=r"planning\.table1: .*table1\.csv is not the results JSON of a run \(a table"
    ):
        check_plan(data, root=tmp_path)

    def no_driver(name):
        raise OSError(name)

    monkeypatch.setattr(ctypes, "CDLL", no_driver)
    assert preflight.cuda_problem("llvm_ad_rgb") is None
    assert preflight.cuda_problem("cuda_ad_rgb") == "no CUDA driver (libcuda.so.1) on this machine"
    cuda = merged(tiny_data(), {"render": {"variant": "cuda_ad_rgb"}})
    with pytest.raises(ConfigError, match=r"render\.variant: 'cuda_ad_rgb' needs a GPU, and no CUDA driver"):
        check_plan(cuda, root=tmp_path)
    plan, lines = check_plan(cuda, local=False, root=tmp_path)  # a cluster's nodes may have one
    assert any(line.startswith("expected cost from nothing") for line in lines)
