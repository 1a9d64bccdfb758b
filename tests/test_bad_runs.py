"""Runs that used to start and fail later, or mislead, stopped or repaired before the first job: profiles
without a usable step, positions in micrometres, a sheet with a BOM, a directory for a file, an empty
configuration file, a CUDA variant without a GPU, a planning.table1 that is no results JSON of these bands,
another configuration's results, a dictionary from another setup, a deleted store; ``stepedge
check-config`` gives the workflow's verdict and both print the run's expected cost.

Each case drives the real workflow (a copy of it on the tiny dictionary of tests/conftest.py) with a dry
run where that shows the verdict; the cases after a complete run share one run with those of
tests/test_bad_inputs.py (``complete_profile_run`` of tests/conftest.py). All are ``slow``;
tests/test_bad_config.py calls the same checks directly in the fast tier.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import PROFILE_MATERIALS, PROFILE_SHEET, profile_workflow, step_profile, write_profile_csv

pytestmark = pytest.mark.slow  # each runs Snakemake; tests/test_bad_config.py checks the same functions fast

BIN = Path(sys.executable).parent
CONFIG = "run.yaml"
TARGET = "results/table1.csv"
X = np.linspace(-6, 6, 481)


def _run(work: Path, *args: str, tool: str = "snakemake") -> subprocess.CompletedProcess:
    cmd = [str(BIN / tool), *args]
    return subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=600)


def _dry(work: Path, *args: str, config: str = CONFIG) -> subprocess.CompletedProcess:
    return _run(work, TARGET, "-n", "--cores", "1", "--configfile", config, *args)


def _refused(res: subprocess.CompletedProcess, *culprits: str) -> str:
    out = res.stdout + res.stderr
    assert res.returncode != 0, out[-3000:]
    assert "Traceback" not in out, out[-4000:]
    line = next((ln for ln in out.splitlines() if re.match(r"^stepedge: (configuration )?error", ln)), None)
    assert line is not None, out[-3000:]
    for c in culprits:
        assert c in line, f"{c!r} not in {line!r}"
    return line


def _step(t: float = 0.5) -> np.ndarray:
    return step_profile(X, t, *PROFILE_MATERIALS["Cyan"])


# ------------------------------------------------------------------------------------ item 4: no step


@pytest.mark.parametrize(
    "make, culprits",
    [
        (lambda: (np.array([-6.0, 0.0, 6.0]), np.array([[0.05] * 3, [0.27] * 3, [0.5] * 3])), ("3 positions",)),
        (lambda: (X, _step(), np.full((X.size, 3), 10.0)), ("R_sd 10", "exceed the profile's whole range")),
    ],
    ids=["three-point ramp", "sd of 10"],
)
def test_a_profile_without_a_usable_step_stops_before_any_job(tmp_path, make, culprits):
    work = profile_workflow(tmp_path / "w")
    bad = work / "user_profiles" / "Cyan_t0.5mm_2.csv"
    x, v, *sd = make()
    if sd:
        np.savetxt(bad, np.column_stack([x, v, sd[0]]), delimiter=",", comments="", fmt="%.8g",
                   header="x_mm,R,G,B,R_sd,G_sd,B_sd")  # fmt: skip
    else:
        write_profile_csv(bad, x, v)
    _refused(_dry(work), "profiles.tsv: row 3", bad.name, *culprits)
    assert not (work / "results").exists()


def test_a_material_whose_profiles_are_all_flat_stops_and_one_flat_profile_is_a_warning(tmp_path):
    work = profile_workflow(tmp_path / "w")
    flat = np.full((X.size, 3), 0.3)
    for f in sorted((work / "user_profiles").glob("Cyan_*.csv")):
        write_profile_csv(f, X, flat)
    _refused(_dry(work), "profiles.tsv: Cyan: no profile shows a step (rows 2, 3, 4, 5)", "no step at the edge")
    assert not (work / "results").exists()
    for f in sorted((work / "user_profiles").glob("Cyan_t1mm_*.csv")):
        write_profile_csv(f, X, step_profile(X, 1.0, *PROFILE_MATERIALS["Cyan"]))
    res = _dry(work)
    assert res.returncode == 0, res.stderr[-3000:]
    warnings = [ln for ln in res.stderr.splitlines() if ln.startswith("stepedge: warning:") and "no step" in ln]
    assert len(warnings) == 2 and "row 2:" in warnings[0] and "adds nothing to the fit" in warnings[0]


# ------------------------------------------------------------------------------- item 11: messages


def test_positions_in_micrometres_are_named_as_such(tmp_path):
    work = profile_workflow(tmp_path / "w")
    bad = work / "user_profiles" / "Cyan_t0.5mm_2.csv"
    write_profile_csv(bad, X * 1000, _step())
    line = _refused(_dry(work), "profiles.tsv: row 3", bad.name, "must be in millimetres", "divide x_mm by 1000")
    assert "shift x_mm" not in line


def test_a_sheet_with_a_bom_loads_and_a_directory_for_a_file_is_named(tmp_path):
    work = profile_workflow(tmp_path / "w")
    sheet = work / PROFILE_SHEET
    sheet.write_bytes(b"\xef\xbb\xbf" + sheet.read_bytes())  # as Excel writes UTF-8
    res = _dry(work)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = sheet.read_text(encoding="utf-8-sig").splitlines()
    lines[2] = lines[2].rsplit("\t", 1)[0] + "\t../user_profiles"
    sheet.write_text("\n".join(lines) + "\n")
    _refused(_dry(work), "profiles.tsv", "user_profiles is a directory, not a file")


def test_an_empty_configfile_is_named_by_stepedge_run(tmp_path):
    work = profile_workflow(tmp_path / "w")
    (work / "empty.yaml").write_text("")
    res = _run(work, "run", "-n", "--configfile", "empty.yaml", tool="stepedge")
    _refused(res, "empty.yaml: empty configuration file")


# ------------------------------------------------------------------------- item 6: variant, table1


def test_a_cuda_variant_without_a_gpu_stops_before_any_job(tmp_path):
    from stepedge.pipeline.preflight import cuda_problem

    if cuda_problem("cuda_ad_rgb") is None:
        pytest.skip("this machine has a GPU")
    work = profile_workflow(tmp_path / "w", {"render": {"variant": "cuda_ad_rgb"}})
    _refused(_dry(work), "render.variant: 'cuda_ad_rgb' needs a GPU", "use llvm_ad_rgb")
    assert not (work / "results").exists()


def test_a_planning_table1_that_is_a_csv_or_of_other_bands_stops_before_any_job(tmp_path):
    work = profile_workflow(tmp_path / "w", {"planning": {"source": "table1", "table1": "old/table1.csv"}})
    (work / "old").mkdir()
    (work / "old" / "table1.csv").write_text("material,channel,mu_per_mm\nCyan,R,3.0\n")
    _refused(_dry(work), "planning.table1: old/table1.csv is not the results JSON of a run", "table1.json")
    (work / "old" / "table1.csv").write_text("{}")  # a JSON document, but not of a run's results
    _refused(_dry(work), "planning.table1: old/table1.csv is not the results JSON of a run")


# ---------------------------------------------------------------- item 12: check-config, the cost


def test_check_config_gives_the_workflows_verdict_and_the_cost(tmp_path):
    work = profile_workflow(tmp_path / "w", {"materials": [*PROFILE_MATERIALS, "Yellow"]})
    res = _run(work, "check-config", CONFIG, tool="stepedge")
    assert res.returncode != 0 and f"{PROFILE_SHEET}: no rows for ['Yellow']" in res.stderr, res.stderr
    work = profile_workflow(tmp_path / "v", {"cost": {"warn_core_hours": 0.0001}})
    res = _run(work, "check-config", CONFIG, tool="stepedge")
    assert res.returncode == 0 and "valid for the workflow" in res.stdout, res.stderr
    cost = re.search(
        r"^stepedge: expected cost from nothing: (\d+) jobs \((\d+) render jobs\), about", res.stderr, re.M
    )
    assert cost and int(cost.group(2)) == 2, res.stderr
    assert re.search(
        r"^stepedge: warning: the dictionary takes about .* above cost.warn_core_hours 0.0001", res.stderr, re.M
    )
    dry = _dry(work)
    assert dry.returncode == 0 and "stepedge: expected cost from nothing: " in dry.stderr
    assert "above cost.warn_core_hours" in dry.stderr


# --------------------------------------------------------------- items 5, 8, 9: after a complete run


@pytest.fixture(scope="module")
def complete(complete_profile_run) -> Path:
    """The tiny profile workflow run to Table 1 once (tests/conftest.py): tests change copies of it."""
    return complete_profile_run


def _copy(complete: Path, dest: Path) -> Path:
    shutil.copytree(complete, dest, symlinks=True)
    return dest


def _up_to_date(work: Path) -> None:
    res = _dry(work)
    assert res.returncode == 0 and "Nothing to be done" in res.stdout + res.stderr, (res.stdout + res.stderr)[-3000:]


@pytest.mark.slow
def test_a_dictionary_of_another_setup_is_rendered_again_when_the_run_is_planned(complete, tmp_path):
    """Another seed, and no Snakemake metadata (results copied from elsewhere): its shards and store
    record another setup digest; a plain run renders them again, and is then up to date."""
    work = _copy(complete, tmp_path / "w")
    shutil.rmtree(work / ".snakemake")
    data = yaml.safe_load((work / CONFIG).read_text())
    data["render"]["seed"] += 1
    (work / CONFIG).write_text(yaml.safe_dump(data))
    dry = _dry(work)
    assert dry.returncode == 0, dry.stderr[-3000:]
    assert re.search(
        r"^stepedge: results/dictionary/shards/shard-00000\.npz .*was rendered for another setup", dry.stderr, re.M
    )
    assert "render_shard" in dry.stdout and "assemble_dictionary" in dry.stdout
    res = _run(work, TARGET, "--cores", "2", "--configfile", CONFIG)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    _up_to_date(work)


@pytest.mark.slow
def test_a_deleted_store_is_assembled_again_by_a_plain_run(complete, tmp_path):
    work = _copy(complete, tmp_path / "w")
    shutil.rmtree(work / "results" / "dictionary" / "dictionary.zarr")
    dry = _dry(work)
    assert dry.returncode == 0, dry.stderr[-3000:]
    assert "results/dictionary/dictionary.zarr is missing while results made from it remain" in dry.stderr
    assert "assemble_dictionary" in dry.stdout and "render_shard" not in dry.stdout
    res = _run(work, TARGET, "--cores", "2", "--configfile", CONFIG)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    assert (work / "results" / "dictionary" / "dictionary.zarr" / "zarr.json").is_file()
    _up_to_date(work)


@pytest.mark.slow
def test_a_second_configuration_in_one_results_directory_is_refused_before_any_job(complete, tmp_path):
    work = _copy(complete, tmp_path / "w")
    rows = [r for r in (work / PROFILE_SHEET).read_text().splitlines() if not r.startswith("Magenta")]
    (work / "config" / "cyan.tsv").write_text("\n".join(rows) + "\n")
    data = yaml.safe_load((work / CONFIG).read_text())
    data.update({"materials": ["Cyan"], "samples": "config/cyan.tsv"})
    (work / "cyan.yaml").write_text(yaml.safe_dump(data))
    before = (work / "results" / "materials" / "Magenta" / "fit.json").read_bytes()
    res = _dry(work, config="cyan.yaml")
    _refused(
        res,
        "results/materials/ holds results of ['Magenta']",
        "snakemake --directory",
        "rm -r results/materials/Magenta",
    )
    assert (work / "results" / "materials" / "Magenta" / "fit.json").read_bytes() == before
    check = _run(work, "check-config", "cyan.yaml", tool="stepedge")
    assert check.returncode != 0 and "holds results of ['Magenta']" in check.stderr


@pytest.mark.slow
def test_a_plan_from_a_previous_table1_recommends_thicknesses_for_its_channels(complete, tmp_path):
    """Item 13 of the issue: ``planning.source: table1`` plans for every fitted channel of the workflow's own
    ``results/table1.json``."""
    from conftest import merged, tiny_data

    from stepedge.pipeline.planning import make_plan

    table1 = complete / "results" / "table1.json"
    planning = {
        "source": "table1",
        "table1": str(table1),
        "records": "fast",
        "thicknesses_mm": [0.5, 1.0],
        "paths_per_set": 2048,
        "passes": 4,
        "noise": {"sd_reflectance": 0.002},
        "robustness": False,
    }
    plan = make_plan(merged(tiny_data(), {"planning": planning}))
    # the same results relabelled into another band: refused by the workflow before any job
    work = _copy(complete, tmp_path / "w")
    doc = json.loads(table1.read_text())
    for fit in doc["constrained"]:
        fit["channel"] = "NIR" if fit["channel"] == "R" else fit["channel"]
    (work / "old.json").write_text(json.dumps(doc))
    data = yaml.safe_load((work / CONFIG).read_text())
    data["planning"] = {"source": "table1", "table1": "old.json"}
    (work / CONFIG).write_text(yaml.safe_dump(data))
    _refused(_dry(work), "planning.table1: old.json holds channels ['B', 'G', 'NIR']", "of which ['NIR']")
    channels = {f"{m} {c}" for m in PROFILE_MATERIALS for c in "RGB"}
    assert {t.label for t in plan.targets} == channels == set(plan.recommended.per_target)
    fits = {f"{f['material']} {f['channel']}": f for f in json.loads(table1.read_text())["constrained"]}
    for t in plan.targets:  # each target spans its channel's fitted medium
        assert t.mu_per_mm[0] <= fits[t.label]["mu_per_mm"] <= t.mu_per_mm[1], t
    rec = plan.recommended
    assert set(rec.thicknesses_mm) == {0.5, 1.0} and 0 < rec.n_discriminable <= rec.n_points, rec
