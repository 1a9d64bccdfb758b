"""The Snakemake workflow: lint, planning, config errors before any job, and a small real run."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import copy_workflow, tiny_data

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))


def _snakemake(workdir: Path, *args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([SNAKEMAKE, *args], cwd=workdir, capture_output=True, text=True, timeout=timeout)


def test_lint_is_clean():
    res = _snakemake(REPO, "--lint")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "Lints for" not in res.stdout + res.stderr


def test_snakefmt_check_is_clean():
    """The Snakefile and the rule files are formatted as snakefmt formats them (the catalog's convention)."""
    snakefmt = str(Path(sys.executable).with_name("snakefmt"))
    res = subprocess.run(
        [snakefmt, "--check", "Snakefile", "workflow/"], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_catalog_conventions_are_in_place():
    """The workflow catalog's files: its usage file, the configuration's README naming every config file
    and sheet, and the report's global description, which the Snakefile declares."""
    catalog = yaml.safe_load((REPO / ".snakemake-workflow-catalog.yml").read_text())
    usage = catalog["usage"]
    assert set(usage) >= {"mandatory-flags", "software-stack-deployment", "report"} and usage["report"] is True
    assert any(usage["software-stack-deployment"].values())
    readme = (REPO / "config" / "README.md").read_text()
    for item in sorted(p.name for p in (REPO / "config").iterdir() if p.name != "README.md"):
        assert f"`{item}`" in readme, item
    assert 'report: "workflow/report/workflow.rst"' in (REPO / "Snakefile").read_text()
    assert "How to read the figures" in (REPO / "workflow" / "report" / "workflow.rst").read_text()


def test_paper_config_plans_every_record():
    res = _snakemake(REPO, "-n", "--configfile", "config/paper.yaml", "--quiet", "rules")
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert "dictionary of 34276 records" in out
    # the fast renderer: 836 path sets (t, g, mu), 8 per job
    assert any(line.split()[:2] == ["render_shard", "105"] for line in out.splitlines()), out


@pytest.mark.parametrize(
    "patch, key",
    [
        ({"grid": {"colour": [1]}}, "grid.colour"),
        ({"grid": {"mu_per_mm": [0.0]}}, "grid.mu_per_mm.0"),
        ({"grid": {"alpha": [1.5]}}, "grid.alpha.0"),
        ({"grid": {"g": [1.0]}}, "grid.g.0"),
        ({"grid": {"t_mm": []}}, "grid.t_mm"),
        ({"samples": "missing.tsv"}, "samples"),
    ],
)
def test_bad_config_stops_before_any_job(tmp_path, patch, key):
    work = copy_workflow(tmp_path)
    data = yaml.safe_load((work / "config" / "config.yaml").read_text())
    for section, values in patch.items():
        if isinstance(values, dict):
            data.setdefault(section, {}).update(values)
        else:
            data[section] = values
    (work / "bad.yaml").write_text(yaml.safe_dump(data))
    res = _snakemake(work, "--cores", "1", "--configfile", "bad.yaml")
    out = res.stdout + res.stderr
    assert res.returncode != 0
    assert key in out and "configuration error" in out, out
    assert not (work / "results").exists()


@pytest.mark.slow
def test_tiny_run_end_to_end_and_rerun_renders_only_missing(tmp_path):
    work = copy_workflow(tmp_path)
    (work / "tiny.yaml").write_text(yaml.safe_dump(tiny_data()))
    targets = ("results/dictionary/dictionary.zarr", "results/dictionary/fig7_dictionary.png")
    res = _snakemake(work, *targets, "--cores", "2", "--configfile", "tiny.yaml")
    assert res.returncode == 0, res.stdout + res.stderr
    store = work / "results" / "dictionary" / "dictionary.zarr"
    assert (store / "zarr.json").is_file()
    assert (work / "results" / "dictionary" / "fig7_dictionary.png").stat().st_size > 10_000
    before = {p: p.read_bytes() for p in sorted(store.rglob("*")) if p.is_file()}
    # an interrupted run: one shard and the store missing; the rerun renders exactly that shard and
    # assembles an identical store
    (work / "results" / "dictionary" / "shards" / "shard-00001.npz").unlink()
    shutil.rmtree(store)
    plan = _snakemake(work, *targets, "-n", "--configfile", "tiny.yaml", "--quiet", "rules")
    assert any(line.split()[:2] == ["render_shard", "1"] for line in plan.stdout.splitlines()), plan.stdout
    res = _snakemake(work, *targets, "--cores", "2", "--configfile", "tiny.yaml")
    assert res.returncode == 0, res.stdout + res.stderr
    after = {p: p.read_bytes() for p in sorted(store.rglob("*")) if p.is_file()}
    assert before == after


def test_params_carry_the_calibration_sheet_only_where_it_determines_the_output(tmp_path):
    from stepedge.pipeline.workflow import make_plan

    sheet = tmp_path / "cal.yaml"
    for name in ("cc.dng", "ff.dng", "rf.dng"):
        (tmp_path / name).write_bytes(b"")
    sheet.write_text("colour_checker: cc.dng\nflat_field: ff.dng\nreflector: rf.dng\nsquare_mm: 3\n")
    base = {**tiny_data(), "calibration_sheet": str(sheet)}
    by_config = make_plan(base)
    assert by_config.params("setup", "grid", "render")["calibration_sheet"] is None
    assert by_config.params("calibration", "calibration_sheet")["calibration_sheet"] == str(sheet)
    renamed = tmp_path / "renamed.yaml"
    sheet.rename(renamed)
    for other in ({**base, "calibration_sheet": str(renamed)}, {**base, "calibration_sheet": None}):
        plan = make_plan(other)
        for sections in (("setup", "grid", "render"), ("setup", "render", "robustness"), ("export", "material_codes")):
            assert plan.params(*sections) == by_config.params(*sections), sections
    calibrated = make_plan(
        {
            **base,
            "calibration_sheet": str(renamed),
            "setup": {**base["setup"], "reflector": {"albedo_source": "calibration"}},
        }
    )
    assert calibrated.params("setup", "grid", "render")["calibration_sheet"] == str(renamed)
    assert calibrated.params("export")["calibration_sheet"] is None


def test_retire_stale_outputs_removes_only_existing_results(tmp_path, capsys):
    from stepedge.pipeline.workflow import retire_stale_outputs

    (tmp_path / "results" / "materials" / "A" / "qa").mkdir(parents=True)
    (tmp_path / "results" / "materials" / "A" / "qa" / "t1.png").write_text("old")
    (tmp_path / "results" / "table1.csv").write_text("old")
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "samples.tsv").write_text("mine")
    removed = retire_stale_outputs(
        [
            ("tables", ["results/table1.csv", "results/table1.md"]),
            ("extract_profiles", ["results/materials/A/qa", "results/materials/A/profiles.csv"]),
            ("odd", ["config/samples.tsv", "../elsewhere.txt"]),
        ],
        root=tmp_path,
    )
    assert removed == ["results/materials/A/qa", "results/table1.csv"]
    assert (
        not (tmp_path / "results" / "table1.csv").exists()
        and not (tmp_path / "results" / "materials" / "A" / "qa").exists()
    )
    assert (tmp_path / "config" / "samples.tsv").read_text() == "mine"
    assert "removed 2 output(s) of earlier runs" in capsys.readouterr().err
    assert retire_stale_outputs([("tables", ["results/table1.csv"])], root=tmp_path) == []


def test_a_store_that_fails_its_check_is_dated_back_for_snakemake(tmp_path):
    import os

    from stepedge.pipeline.workflow import mark_store_for_rebuild

    store = tmp_path / "dictionary.zarr"
    assert mark_store_for_rebuild(store) is None  # absent: nothing to do
    store.mkdir()
    (store / ".snakemake_timestamp").write_text("")
    (store / "zarr.json").write_text('{"attributes": {"complete": true}}')
    problem = mark_store_for_rebuild(store)
    assert "carries no integrity manifest" in problem
    assert os.stat(store).st_mtime == 0 and os.stat(store / ".snakemake_timestamp").st_mtime == 0
    assert (store / "zarr.json").exists()  # nothing deleted


def test_configfile_arguments_of_a_snakemake_command_line():
    from stepedge.pipeline.cli import configfile_arguments

    assert configfile_arguments(["--cores", "2", "--configfile", "a.yaml", "b.yaml", "-n", "t"]) == ["a.yaml", "b.yaml"]
    assert configfile_arguments(["--configfile=a.yaml", "results/table1.csv"]) == ["a.yaml"]
    assert configfile_arguments(["results/x", "--configfile", "a.yaml", "--", "results/y"]) == ["a.yaml"]
    assert configfile_arguments(["--cores", "1"]) == []


@pytest.mark.slow
def test_renaming_or_dropping_the_calibration_sheet_or_changing_the_fit_re_renders_nothing(tmp_path):
    from conftest import profile_workflow
    from slurm.harness import CONFIG, planned

    small = {
        "render": {"paths_per_set": 1024, "passes": 2},  # the render-back's fast renderer
        "robustness": {
            "t_mm": [0.5],
            "mu_per_mm": [2.0],
            "alpha": [0.5, 0.9],
            "paths_per_set": 1024,
            "passes": 2,
            "perturbed": ["gel_ior", "reflector_white"],
        },
        "calibration_sheet": "config/calibration.yaml",
    }  # the demo's; albedos from the config
    work = profile_workflow(tmp_path / "w", small, config=CONFIG, extra=("resources",))
    res = _snakemake(work, "--cores", "2", "--configfile", CONFIG)
    assert res.returncode == 0, (res.stdout + res.stderr)[-4000:]
    assert (work / "results" / "calibration" / "calibration.json").is_file()
    assert (work / "results" / "robustness" / "advice.md").is_file()
    assert planned(work) == {}
    data = yaml.safe_load((work / CONFIG).read_text())

    def plan_with(**changes):
        (work / CONFIG).write_text(yaml.safe_dump({**data, **changes}))
        try:
            return {rule for rule in planned(work) if rule != "all"}
        finally:
            (work / CONFIG).write_text(yaml.safe_dump(data))

    renders = {"render_shard", "assemble_dictionary", "robustness_render"}
    sheet = work / "config" / "calibration.yaml"
    renamed = work / "config" / "calibration-renamed.yaml"
    sheet.rename(renamed)
    # the tables rerun (cheap): their provenance holds the config's digest, which the key changes;
    # with profile input and the config's albedos nothing else needs the calibration
    assert plan_with(calibration_sheet="config/calibration-renamed.yaml") == {"calibrate", "tables"}
    assert plan_with(calibration_sheet=None) == {"tables"}
    renamed.rename(sheet)
    refit = plan_with(fit={"lambda": 10.0})
    assert not renders & refit, refit
    assert {"fit_global", "fit_material", "tables", "robustness_analyse"} <= refit, refit


def test_run_logged_ends_a_bad_input_without_a_traceback_and_shows_warnings(tmp_path, capsys):
    import logging
    from types import SimpleNamespace

    from stepedge.pipeline.stage import run_logged

    job = SimpleNamespace(log=[str(tmp_path / "logs" / "rule.log")])

    def warns_then_refuses():
        logging.getLogger("stepedge.capture.profile").warning("captures 1 and 2 disagree")
        raise ValueError("samples.tsv: row 3: a bad row")

    root = logging.getLogger()
    saved = (root.handlers[:], root.level)  # run_logged configures the root logger, as in a job process
    try:
        with pytest.raises(SystemExit) as stop:
            run_logged(job, warns_then_refuses)
        with pytest.raises(ZeroDivisionError):  # a bug keeps its traceback, in the log
            run_logged(SimpleNamespace(log=[str(tmp_path / "logs" / "bug.log")]), lambda: 1 / 0)
    finally:
        root.handlers[:] = saved[0]
        root.setLevel(saved[1])
    assert stop.value.code == 1
    assert "Traceback" in (tmp_path / "logs" / "bug.log").read_text()
    err = capsys.readouterr().err
    assert "stepedge: warning: captures 1 and 2 disagree" in err
    assert "stepedge: error: samples.tsv: row 3: a bad row (log: " in err and "Traceback" not in err
    log = (tmp_path / "logs" / "rule.log").read_text()
    assert (
        "captures 1 and 2 disagree" in log and "stepedge: error: samples.tsv: row 3" in log and "Traceback" not in log
    )


def test_provenance_inputs_are_every_file_a_measurement_is_made_from():
    """The demo's Table 1 carries the SHA-256 of its sample sheet, every capture the sheet names, the
    calibration sheet and the calibration's three raw files (the tables rule takes them as inputs)."""
    from stepedge.pipeline.workflow import PROVENANCE_ROLES, make_plan

    plan = make_plan(yaml.safe_load((REPO / "config" / "config.yaml").read_text()))
    inputs = plan.provenance_inputs
    assert set(inputs) <= set(PROVENANCE_ROLES)
    rows = (REPO / "config" / "samples.tsv").read_text().splitlines()[1:]
    assert inputs["sample_sheet"] == ["config/samples.tsv"]
    assert sorted(Path(p).name for p in inputs["captures"]) == sorted(Path(r.split("\t")[-1]).name for r in rows)
    assert inputs["calibration_sheet"] == "config/calibration.yaml"
    assert {Path(inputs[k]).name for k in ("colour_checker", "flat_field", "reflector")} == {
        "colour_checker.dng",
        "flat_field.dng",
        "reflector.dng",
    }
    assert "**PLAN.provenance_inputs" in (REPO / "workflow" / "rules" / "fit.smk").read_text()


def test_planning_a_run_imports_neither_scipy_signal_nor_stats_nor_optimize():
    """Every Snakemake invocation imports stepedge.pipeline.workflow (the Snakefile plans the run with it);
    scipy.signal, .stats and .optimize took 0.6-0.8 of its 1.5-1.8 CPU-s, so the modules it imports
    import them where they are used (about 1 CPU-s for this test)."""
    heavy = ("scipy.signal", "scipy.stats", "scipy.optimize")
    code = f"import sys, stepedge.pipeline.workflow; print([m for m in {heavy!r} if m in sys.modules])"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.strip() == "[]", res.stdout
