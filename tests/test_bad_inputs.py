"""Bad inputs and faults, made the way a hostile but ordinary user makes them.

Every case runs the real workflow (Snakemake, in a copy of it, on the tiny 8-record dictionary of
tests/conftest.py) and asserts what the user sees: a non-zero exit (or the documented warning and a
zero one), the culprit (file, row, key, value, capture, chunk) named in the first error line stepedge
prints, no traceback for a user mistake, and nothing partial or stale under ``results/``: a refused
configuration leaves no ``results/`` at all, a failed job leaves no output of its own and none of the
outputs of earlier runs that it would have redone.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import (
    PROFILE_MATERIALS,
    REPO,
    copy_workflow,
    merged,
    profile_workflow,
    step_profile,
    tiny_data,
    write_profile_csv,
)

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
CONFIG = "run.yaml"
TARGET = "results/table1.csv"
MATERIALS = PROFILE_MATERIALS


def _run(work: Path, *args: str, tool: str = "snakemake", timeout: float = 600) -> subprocess.CompletedProcess:
    cmd = [str(BIN / tool), *(("run",) if tool == "stepedge" else ()), *args]
    return subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=timeout)


def _error_line(out: str) -> str:
    """The first error line stepedge prints (what the user reads first)."""
    for line in out.splitlines():
        if re.match(r"^stepedge: (configuration )?error", line):
            return line
    raise AssertionError(f"no stepedge error line in:\n{out[-4000:]}")


def _files(root: Path) -> dict[str, float]:
    return (
        {str(p.relative_to(root)): p.stat().st_mtime for p in root.rglob("*") if p.is_file()} if root.exists() else {}
    )


def _refused(res: subprocess.CompletedProcess, *culprits: str) -> str:
    out = res.stdout + res.stderr
    assert res.returncode != 0, out[-4000:]
    assert "Traceback" not in out, out[-6000:]
    line = _error_line(out)
    for c in culprits:
        assert c in line, f"{c!r} not in the first error line:\n{line}\n\n{out[-3000:]}"
    return line


def _raw_workflow(dest: Path, rows: list[str], data: dict[str, Any] | None = None, *, real: bool = False) -> Path:
    """A workflow copy with raw captures: the demo's calibration and captures (``real``) or empty files
    standing in for them (enough for every check made before the first job)."""
    work = copy_workflow(dest, extra=("resources",) if real else ())
    if not real:
        raw = work / "raw"
        raw.mkdir()
        for name in ("checker.dng", "flat.dng", "board.dng", "a.dng", "b.dng", "c.dng"):
            (raw / name).write_bytes(b"")
        (work / "config" / "calibration.yaml").write_text(
            "colour_checker: ../raw/checker.dng\nflat_field: ../raw/flat.dng\nreflector: ../raw/board.dng\n"
            "square_mm: 3.0\n"
        )
    (work / "config" / "samples.tsv").write_text("material\tthickness_mm\tcapture\tpath\n" + "\n".join(rows) + "\n")
    base = tiny_data()
    base.update(
        {
            "samples": "config/samples.tsv",
            "calibration_sheet": "config/calibration.yaml",
            "sample_input": "raw",
            "materials": ["Cyan", "Magenta"],
        }
    )
    (work / CONFIG).write_text(yaml.safe_dump(merged(base, data or {})))
    return work


RAW_ROWS = ["Cyan\t0.5\t1\t../raw/a.dng", "Cyan\t0.5\t2\t../raw/b.dng", "Magenta\t1\t1\t../raw/c.dng"]


# ----------------------------------------------------------------------------------------------------
# refused before the first job: the configuration


CONFIG_CASES: list[tuple[str, dict[str, Any], tuple[str, ...]]] = [
    ("unknown key", {"grid": {"colour": [1]}}, ("unknown key grid.colour",)),
    ("mu not positive", {"grid": {"mu_per_mm": [0.0, 2.0]}}, ("grid.mu_per_mm.0",)),
    ("alpha above 1", {"grid": {"alpha": [0.5, 1.5]}}, ("grid.alpha.1",)),
    ("|g| = 1", {"grid": {"g": [1.0]}}, ("grid.g.0",)),
    ("empty grid", {"grid": {"t_mm": []}}, ("grid.t_mm",)),
    ("grid not increasing", {"grid": {"alpha": [0.95, 0.5]}}, ("grid.alpha", "strictly increasing")),
    ("infinite mu", {"grid": {"mu_per_mm": [2.0, float("inf")]}}, ("grid.mu_per_mm.1: inf is not a finite number",)),
    ("NaN thickness", {"setup": {"gel": {"thickness_mm": float("nan")}}}, ("setup.gel.thickness_mm: nan",)),
    ("wrong type", {"render": {"spp": "many"}}, ("render.spp",)),
    ("spp not a multiple of the pass", {"render": {"spp": 40}}, ("render.spp (40)", "render.spp_per_pass (16)")),
    (
        "ring reversed",
        {"setup": {"illumination": {"theta_min_deg": 60.0, "theta_max_deg": 30.0}}},
        ("setup.illumination",),
    ),
    ("fixed g not rendered", {"fit": {"g": {"mode": "fixed", "value": 0.5}}}, ("fit.g.value: 0.5",)),
    ("gamma range reversed", {"fit": {"gamma": {"min": 1.1, "max": 0.9}}}, ("fit.gamma: min (1.1)",)),
    (
        "capture agreement mode",
        {"profile": {"capture_agreement": {"mode": "ignore"}}},
        ("profile.capture_agreement.mode",),
    ),
    ("missing sample sheet", {"samples": "config/nowhere.tsv"}, ("samples: file", "nowhere.tsv")),
    ("missing calibration sheet", {"calibration_sheet": "config/nowhere.yaml"}, ("calibration_sheet: file",)),
    (
        "calibrated albedos without a sheet",
        {"calibration_sheet": None, "setup": {"reflector": {"albedo_source": "calibration"}}},
        ("setup.reflector.albedo_source",),
    ),
]


@pytest.mark.parametrize("patch, culprits", [c[1:] for c in CONFIG_CASES], ids=[c[0] for c in CONFIG_CASES])
def test_a_bad_configuration_stops_before_any_job(tmp_path, patch, culprits):
    work = profile_workflow(tmp_path / "w", patch)
    _refused(_run(work, TARGET, "--cores", "1", "--configfile", CONFIG), *culprits)
    assert not (work / "results").exists()


YAML_CASES = [
    (
        "a block written twice",
        "grid:\n  g: [0.4]\nfit:\n  lambda: 10\ngrid:\n  t_mm: [0.5]\n",
        "bad.yaml:5:1: duplicate key 'grid' (first on line 1)",
    ),
    (
        "a key written twice",
        "render:\n  spp: 32\n  seed: 1\n  spp: 64\n",
        "bad.yaml:4:3: duplicate key 'spp' (first on line 2)",
    ),
]


@pytest.mark.parametrize("text, culprit", [c[1:] for c in YAML_CASES], ids=[c[0] for c in YAML_CASES])
def test_a_key_written_twice_in_a_configfile_is_refused_with_its_line(tmp_path, text, culprit):
    work = profile_workflow(tmp_path / "w")
    (work / "bad.yaml").write_text(text)
    _refused(_run(work, TARGET, "-n", "--configfile", CONFIG, "bad.yaml"), culprit)
    assert not (work / "results").exists()


def test_a_yaml_syntax_error_in_the_default_config_names_file_and_line(tmp_path):
    work = profile_workflow(tmp_path / "w")
    config = work / "config" / "config.yaml"
    config.write_text(config.read_text().replace("  g: [0.2, 0.4, 0.6]", "  g: [0.2, 0.4, 0.6"))
    line = _refused(_run(work, TARGET, "-n", "--configfile", CONFIG), "config/config.yaml:")
    assert re.search(r"config\.yaml:\d+:\d+: ", line), line
    assert not (work / "results").exists()


@pytest.mark.parametrize(
    "args, culprits",
    [
        (("--configfile", "broken.yaml"), ("broken.yaml:3:1: expected", "flow sequence on line 2")),
        (("--configfile", "nowhere.yaml"), ("nowhere.yaml: configuration file not found",)),
        (("--configfile", CONFIG, TARGET), (TARGET, "looks like a target", "put targets before --configfile")),
        (("--configfile",), ("--configfile: needs a configuration file",)),
    ],
    ids=["syntax error", "missing configfile", "target after --configfile", "no file"],
)
def test_the_command_line_configfiles_are_checked_by_stepedge_run(tmp_path, args, culprits):
    work = profile_workflow(tmp_path / "w")
    (work / "broken.yaml").write_text("grid:\n  g: [0.4\n")
    _refused(_run(work, "-n", *args, tool="stepedge"), *culprits)
    assert not (work / "results").exists()
    # the same commands through plain Snakemake are at least never taken for a valid configuration
    plain = _run(work, "-n", *args)
    assert plain.returncode != 0


def test_a_results_file_swallowed_by_configfile_is_refused_by_the_workflow(tmp_path):
    work = profile_workflow(tmp_path / "w")
    (work / "results" / "fit").mkdir(parents=True)
    (work / "results" / "fit" / "measurement.json").write_text('{"gamma": 0.9}')  # valid JSON: Snakemake loads it
    _refused(
        _run(work, "-n", "--configfile", CONFIG, "results/fit/measurement.json"),
        "results/fit/measurement.json",
        "looks like a target",
    )


# ----------------------------------------------------------------------------------------------------
# refused before the first job: the sheets


SHEET_CASES: list[tuple[str, list[str] | None, str, tuple[str, ...]]] = [
    (
        "missing raw file",
        RAW_ROWS[:2] + ["Magenta\t1\t1\t../raw/nowhere.dng"],
        "",
        ("samples.tsv", "row 4", "nowhere.dng does not exist"),
    ),
    ("duplicate row", RAW_ROWS + ["Cyan\t0.50\t1\t../raw/c.dng"], "", ("row 5: duplicate", "already on row 2")),
    ("unknown material", RAW_ROWS + ["Teal\t1\t1\t../raw/c.dng"], "", ("row 5: unknown material 'Teal'",)),
    ("thickness not positive", RAW_ROWS + ["Cyan\t-0.5\t3\t../raw/c.dng"], "", ("row 5: thickness_mm '-0.5'",)),
    (
        "thickness not in the dictionary",
        RAW_ROWS + ["Cyan\t0.7\t1\t../raw/c.dng"],
        "",
        ("row 5: thickness_mm 0.7 is not a thickness of the dictionary (grid.t_mm: [0.5, 1.0])",),
    ),
    ("short row", RAW_ROWS + ["Cyan\t1\t1"], "", ("row 5: expected 4 tab-separated fields",)),
    (
        "comma-separated",
        None,
        "material,thickness_mm,capture,path\nCyan,0.5,1,../raw/a.dng\n",
        ("samples.tsv: row 1 (header): missing columns", "separated by tabs, not ','"),
    ),
    (
        "missing column",
        None,
        "material\tthickness_mm\tpath\nCyan\t0.5\t../raw/a.dng\n",
        ("row 1 (header): missing columns ['capture']",),
    ),
]


@pytest.mark.parametrize("rows, text, culprits", [c[1:] for c in SHEET_CASES], ids=[c[0] for c in SHEET_CASES])
def test_a_bad_sample_sheet_stops_before_any_job(tmp_path, rows, text, culprits):
    work = _raw_workflow(tmp_path / "w", rows or RAW_ROWS)
    if text:
        (work / "config" / "samples.tsv").write_text(text)
    _refused(_run(work, "--cores", "1", "--configfile", CONFIG), "samples.tsv", *culprits)
    assert not (work / "results").exists()


CALIBRATION_CASES = [
    (
        "missing key",
        "colour_checker: ../raw/checker.dng\nflat_field: ../raw/flat.dng\nsquare_mm: 3\n",
        ("missing required key 'reflector'",),
    ),
    (
        "key twice",
        "colour_checker: ../raw/checker.dng\nflat_field: ../raw/flat.dng\nreflector: ../raw/board.dng\n"
        "square_mm: 3\nflat_field: ../raw/a.dng\n",
        ("calibration.yaml:5:1: duplicate key 'flat_field'",),
    ),
    (
        "syntax error",
        "colour_checker: ../raw/checker.dng\nflat_field: [../raw/flat.dng\nreflector: ../raw/board.dng\n",
        ("calibration.yaml:3:",),
    ),
    (
        "missing raw file",
        "colour_checker: ../raw/checker.dng\nflat_field: ../raw/nowhere.dng\n"
        "reflector: ../raw/board.dng\nsquare_mm: 3\n",
        ("key 'flat_field'", "nowhere.dng does not exist"),
    ),
    (
        "square size",
        "colour_checker: ../raw/checker.dng\nflat_field: ../raw/flat.dng\nreflector: ../raw/board.dng\nsquare_mm: -3\n",
        ("key 'square_mm': square_mm -3 is not a positive number",),
    ),
]


@pytest.mark.parametrize("text, culprits", [c[1:] for c in CALIBRATION_CASES], ids=[c[0] for c in CALIBRATION_CASES])
def test_a_bad_calibration_sheet_stops_before_any_job(tmp_path, text, culprits):
    work = _raw_workflow(tmp_path / "w", RAW_ROWS)
    (work / "config" / "calibration.yaml").write_text(text)
    _refused(_run(work, "--cores", "1", "--configfile", CONFIG), "calibration.yaml", *culprits)
    assert not (work / "results").exists()


def test_raw_captures_without_a_calibration_sheet_stop_before_any_job(tmp_path):
    work = _raw_workflow(tmp_path / "w", RAW_ROWS, {"calibration_sheet": None})
    _refused(_run(work, "--cores", "1", "--configfile", CONFIG), "samples: raw captures need a calibration_sheet")
    assert not (work / "results").exists()


# ----------------------------------------------------------------------------------------------------
# refused before the first job: the profile files


def _step(x):
    return step_profile(x, 0.5, *MATERIALS["Cyan"])


PROFILE_CASES: list[tuple[str, Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], tuple[str, ...]]] = [
    ("0-255 scale", lambda x: (x, np.round(_step(x) * 255)), ("on its plateau", "8-bit (0-255) or raw sensor values")),
    ("percent", lambda x: (x, _step(x) * 100), ("on its plateau", "percent (0-100)")),
    ("negative", lambda x: (x, _step(x) - 0.1), ("channel R reads -0.05", "not negative beyond its noise")),
    ("right half zero", lambda x: (x, np.where(x[:, None] > 0, 0.0, _step(x))), ("exactly 0 from x = ",)),
    ("shifted", lambda x: (x, _step(x - 1.0)), ("the edge lies at x = +1.0", "shift x_mm by -1.0")),
    ("mirrored and shifted", lambda x: (x, _step(-x + 1.0)), ("(after flipping)",)),
    ("short of the record", lambda x: (x[x > -4.5], _step(x[x > -4.5])), ("do not cover the record",)),
]


@pytest.mark.parametrize("make, culprits", [c[1:] for c in PROFILE_CASES], ids=[c[0] for c in PROFILE_CASES])
def test_a_profile_that_is_not_a_reflectance_step_stops_before_any_job(tmp_path, make, culprits):
    work = profile_workflow(tmp_path / "w")
    bad = work / "user_profiles" / "Cyan_t0.5mm_2.csv"
    write_profile_csv(bad, *make(np.linspace(-6, 6, 481)))
    _refused(_run(work, TARGET, "--cores", "1", "--configfile", CONFIG), "profiles.tsv: row 3", bad.name, *culprits)
    assert not (work / "results").exists()


@pytest.mark.parametrize(
    "text, culprits",
    [
        ("x_mm,R,G,B\n-6,0.1,0.1,0.1\n0,abc,0.1,0.1\n6,0.5,0.5,0.5\n", ("row 3: non-numeric",)),
        ("x_mm,R,G,B\n-6,0.1,0.1,0.1\n6,0.5,0.5,0.5\n0,0.3,0.3,0.3\n", ("row 4: x_mm 0 not greater than previous 6",)),
        ("position,R,G\n-6,0.1,0.1\n6,0.5,0.5\n", ("row 1 (header): need columns x_mm",)),
    ],
    ids=["non-numeric value", "positions not increasing", "missing columns"],
)
def test_an_unreadable_profile_file_stops_before_any_job(tmp_path, text, culprits):
    work = profile_workflow(tmp_path / "w")
    bad = work / "user_profiles" / "Magenta_t1mm_1.csv"
    bad.write_text(text)
    _refused(_run(work, TARGET, "--cores", "1", "--configfile", CONFIG), "profiles.tsv: row 8", bad.name, *culprits)
    assert not (work / "results").exists()


def test_a_mirrored_profile_is_flipped_with_a_warning_and_a_pixel_centre_one_goes_through(tmp_path):
    work = profile_workflow(tmp_path / "w", {"setup": {"record": {"pixels": 200}}})
    x = np.linspace(-6, 6, 481)
    mirrored = work / "user_profiles" / "Cyan_t0.5mm_2.csv"
    write_profile_csv(mirrored, -x[::-1], _step(x)[::-1])  # dark side at x > 0
    centres = work / "user_profiles" / "Magenta_t1mm_1.csv"
    xc = -5 + (np.arange(200) + 0.5) * 0.05  # the record's own pixel centres, -4.975 .. 4.975 mm
    write_profile_csv(centres, xc, step_profile(xc, 1.0, *MATERIALS["Magenta"]))
    res = _run(work, TARGET, "-n", "--configfile", CONFIG)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-3000:]
    warnings = [line for line in out.splitlines() if line.startswith("stepedge: warning:")]
    assert (
        len(warnings) == 1 and mirrored.name in warnings[0] and "mirrored" in warnings[0] and "flipped" in warnings[0]
    )


# ----------------------------------------------------------------------------------------------------
# refused by a job: raw captures


@pytest.fixture(scope="module")
def demo_raw(tmp_path_factory) -> Path:
    """A workflow copy on the demo's calibration and captures, calibrated once."""
    demo = "../resources/demo/captures"
    rows = [f"Cyan\t0.5\t1\t{demo}/Cyan_t0.5mm_1.dng", f"Cyan\t0.5\t2\t{demo}/Cyan_t0.5mm_2.dng"]
    work = _raw_workflow(tmp_path_factory.mktemp("demo") / "w", rows, {"materials": ["Cyan"]}, real=True)
    shutil.copy2(REPO / "config" / "calibration.yaml", work / "config" / "calibration.yaml")
    res = _run(work, "results/calibration/calibration.json", "--cores", "1", "--configfile", CONFIG)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    return work


def _sheet(work: Path, *rows: str) -> None:
    (work / "config" / "samples.tsv").write_text("material\tthickness_mm\tcapture\tpath\n" + "\n".join(rows) + "\n")


def test_captures_of_one_sample_that_disagree_are_refused_or_combined_with_a_warning(demo_raw):
    demo = "../resources/demo/captures"
    _sheet(demo_raw, f"Cyan\t0.5\t1\t{demo}/Cyan_t0.5mm_1.dng", f"Cyan\t0.5\t2\t{demo}/Magenta_t0.5mm_2.dng")
    out_csv = demo_raw / "results" / "materials" / "Cyan" / "profiles.csv"
    res = _run(demo_raw, str(out_csv.relative_to(demo_raw)), "--cores", "1", "--configfile", CONFIG)
    _refused(
        res,
        "samples.tsv: Cyan, t = 0.5 mm: captures 1 and 2 disagree beyond their noise",
        "reduced chi-square",
        "Magenta_t0.5mm_2.dng",
    )
    assert not out_csv.exists() and not (out_csv.parent / "qa").exists()
    warn = yaml.safe_load((demo_raw / CONFIG).read_text())
    warn["profile"] = {"capture_agreement": {"mode": "warn"}}
    (demo_raw / "warn.yaml").write_text(yaml.safe_dump(warn))
    res = _run(demo_raw, str(out_csv.relative_to(demo_raw)), "--cores", "1", "--configfile", "warn.yaml")
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-3000:]
    assert re.search(r"^stepedge: warning: .*Cyan, t = 0\.5 mm: captures 1 and 2 disagree.*combined anyway", out, re.M)
    assert out_csv.is_file()
    # the channels that disagreed travel with the profile to the fit's status
    from stepedge.formats.profiles_csv import read_profiles_csv

    assert read_profiles_csv(out_csv, "Cyan").captures_disagree


def test_a_saturated_capture_is_refused_naming_it(demo_raw, tmp_path):
    import rawpy

    from stepedge.capture.synthetic import CameraModel, write_dng

    demo = demo_raw / "resources" / "demo" / "captures"
    with rawpy.imread(str(demo / "Cyan_t0.5mm_1.dng")) as raw:
        shape, white = raw.raw_image_visible.shape, int(raw.white_level)
    camera = CameraModel(white_level=white)
    burnt = write_dng(demo_raw / "burnt.dng", np.full(shape, white, np.uint16), camera)
    _sheet(demo_raw, "Cyan\t0.5\t1\t../burnt.dng", "Cyan\t0.5\t2\t../resources/demo/captures/Cyan_t0.5mm_2.dng")
    shutil.rmtree(demo_raw / "results" / "materials", ignore_errors=True)
    res = _run(demo_raw, "results/materials/Cyan/profiles.csv", "--cores", "1", "--configfile", CONFIG)
    _refused(res, burnt.name, "100% of the pixels are saturated", "reduce the exposure")
    assert not (demo_raw / "results" / "materials" / "Cyan" / "profiles.csv").exists()


# ----------------------------------------------------------------------------------------------------
# faults after a complete run: the dictionary store, a corrupt intermediate, a failed fit


STORE = Path("results/dictionary/dictionary.zarr")
#: What a complete run of the tiny profile workflow leaves, besides logs and the dictionary.
RESULTS = [
    "results/fit/measurement.json",
    "results/materials/Cyan/fit.json",
    "results/materials/Magenta/fit.json",
    "results/table1.csv",
    "results/table1.md",
    "results/mitsuba/media.json",
    "results/mitsuba/media.xml",
]


@pytest.fixture(scope="module")
def complete(complete_profile_run) -> tuple[Path, dict[str, bytes]]:
    """The tiny profile workflow run to Table 1 once (tests/conftest.py), and the bytes of its store."""
    return complete_profile_run, _store_bytes(complete_profile_run)


def _store_bytes(work: Path) -> dict[str, bytes]:
    store = work / STORE
    return {
        str(p.relative_to(store)): p.read_bytes()
        for p in sorted(store.rglob("*"))
        if p.is_file() and p.name != ".snakemake_timestamp"
    }


def _fresh_copy(complete, dest: Path) -> Path:
    work, _ = complete
    shutil.copytree(work, dest, symlinks=True)
    return dest


def _up_to_date(work: Path) -> None:
    res = _run(work, TARGET, "-n", "--configfile", CONFIG)
    assert res.returncode == 0 and "Nothing to be done" in res.stdout + res.stderr, (res.stdout + res.stderr)[-3000:]


@pytest.mark.parametrize("damage", ["bit flip", "zeroed bytes", "complete removed", "chunk missing"])
def test_a_damaged_store_is_found_before_any_job_and_rebuilt_by_a_plain_rerun(complete, tmp_path, damage):
    work = _fresh_copy(complete, tmp_path / "w")
    store = work / STORE
    chunk = store / "records" / "c" / "1" / "0" / "0" / "0" / "0" / "0"
    if damage == "bit flip":
        raw = bytearray(chunk.read_bytes())
        raw[len(raw) // 3] ^= 0x08
        chunk.write_bytes(bytes(raw))
    elif damage == "zeroed bytes":
        raw = bytearray(chunk.read_bytes())
        raw[40:80] = bytes(40)
        chunk.write_bytes(bytes(raw))
    elif damage == "chunk missing":
        chunk.unlink()
    else:
        meta = json.loads((store / "zarr.json").read_text())
        del meta["attributes"]["complete"]
        (store / "zarr.json").write_text(json.dumps(meta))
    plan = _run(work, TARGET, "-n", "--configfile", CONFIG)
    out = plan.stdout + plan.stderr
    assert plan.returncode == 0 and "Traceback" not in out, out[-3000:]
    named = "incomplete" if damage == "complete removed" else "array records, chunk c/1/0/0/0/0/0"
    assert re.search(rf"^stepedge: results/dictionary/dictionary\.zarr: .*{re.escape(named)}", out, re.M), out[-3000:]
    assert "assemble_dictionary" in out and "fit_global" in out
    if damage in ("zeroed bytes", "chunk missing"):
        return  # planned the same way as the others, which are run
    res = _run(work, TARGET, "--cores", "2", "--configfile", CONFIG)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    assert _store_bytes(work) == complete[1]
    _up_to_date(work)


def test_a_failed_fit_leaves_no_earlier_result_looking_current(complete, tmp_path):
    work = _fresh_copy(complete, tmp_path / "w")
    profiles = work / "results" / "materials" / "Cyan" / "profiles.csv"
    lines = profiles.read_text().splitlines()
    fields = lines[5].split(",")
    fields[2] = "nan"  # an intermediate damaged by hand: one R value
    lines[5] = ",".join(fields)
    profiles.write_text("\n".join(lines) + "\n")
    res = _run(work, TARGET, "--cores", "2", "--configfile", CONFIG)
    _refused(res, str(profiles.relative_to(work)), "NaN")
    for stale in RESULTS:  # the fit failed: nothing downstream of it from the earlier run is left
        assert not (work / stale).exists(), stale
    assert "removed" in res.stderr and "results/table1.csv" in res.stderr
    assert _store_bytes(work) == complete[1]  # upstream of the failure: kept
    again = _run(work, TARGET, "--cores", "2", "--configfile", CONFIG)  # still bad: refused again, still clean
    _refused(again, str(profiles.relative_to(work)))
    assert not any((work / stale).exists() for stale in RESULTS)
    profiles.unlink()  # the cause removed: a plain rerun re-extracts it and reaches a consistent state
    ok = _run(work, TARGET, "--cores", "2", "--configfile", CONFIG)
    assert ok.returncode == 0, (ok.stdout + ok.stderr)[-3000:]
    assert all((work / r).is_file() for r in RESULTS)
    _up_to_date(work)


def test_a_corrupt_shard_fails_the_assembly_and_a_plain_rerun_renders_it(complete, tmp_path):
    work = _fresh_copy(complete, tmp_path / "w")
    shard = work / "results" / "dictionary" / "shards" / "shard-00001.npz"
    shard.write_bytes(shard.read_bytes()[:100])
    res = _run(work, TARGET, "--cores", "2", "--configfile", CONFIG)
    _refused(res, "shard-00001.npz", "truncated or corrupt")
    assert not (work / STORE).exists() and not shard.exists()
    assert not any((work / stale).exists() for stale in RESULTS)
    ok = _run(work, TARGET, "--cores", "2", "--configfile", CONFIG)
    assert ok.returncode == 0, (ok.stdout + ok.stderr)[-3000:]
    assert _store_bytes(work) == complete[1]
    _up_to_date(work)
