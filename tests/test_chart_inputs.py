"""The colour-chart sheet is checked when the plan is made, before any job: a patch outside its image, a
recipe whose fractions do not sum to 1, a material not in ``materials``, a capture that does not exist
and a missing column are refused naming the sheet and the row; with no chart the plan has no chart
files and no chart table target."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from conftest import REPO, merged, tiny_data

from stepedge.config import ConfigError
from stepedge.pipeline.workflow import CHART_TABLE, make_plan

MATERIALS = ["Cyan", "Magenta", "Yellow", "BlackPlus", "PureWhite"]
#: a demo capture: a real DNG whose developed image the windows are checked against
CAPTURE = REPO / "resources" / "demo" / "captures" / "Cyan_t0.5mm_1.dng"


def _raw_data(tmp_path: Path, rows: list[str]) -> dict:
    shutil.copy(CAPTURE, tmp_path / "chart.dng")
    sheet = tmp_path / "chart.tsv"
    sheet.write_text("patch\trecipe\tcapture\tx_px\ty_px\tsize_px\n" + "".join(r + "\n" for r in rows))
    calibration = tmp_path / "calibration.yaml"
    text = (REPO / "config" / "calibration.yaml").read_text().replace("../resources", str(REPO / "resources"))
    calibration.write_text(text)
    return merged(
        tiny_data(),
        {"materials": MATERIALS, "chart_sheet": str(sheet), "calibration_sheet": str(calibration)},
    )


def _refused(data: dict, *needles: str) -> str:
    with pytest.raises(ConfigError) as err:
        make_plan(data)
    message = str(err.value)
    for needle in needles:
        assert needle in message, message
    return message


def test_a_valid_raw_chart_is_planned_with_its_table(tmp_path):
    plan = make_plan(_raw_data(tmp_path, ["P1\tCyan:0.5,PureWhite:0.5\tchart.dng\t40\t40\t10"]))
    assert plan.chart_files == (str(tmp_path / "chart.tsv"), str(tmp_path / "chart.dng"))
    assert CHART_TABLE in plan.default_targets


def test_no_chart_no_chart_files_nor_table():
    plan = make_plan(tiny_data())
    assert plan.chart_files == ()
    assert CHART_TABLE not in plan.default_targets


def test_a_patch_outside_the_image_is_refused_naming_the_row(tmp_path):
    rows = ["P1\tCyan:1\tchart.dng\t40\t40\t10", "P2\tCyan:0.5,PureWhite:0.5\tchart.dng\t40\t100000\t10"]
    _refused(_raw_data(tmp_path, rows), "chart.tsv: row 3 (patch P2)", "is not inside chart.dng")


def test_fractions_not_summing_to_one_are_refused_naming_the_row(tmp_path):
    rows = ["P1\tCyan:0.5,PureWhite:0.4\tchart.dng\t40\t40\t10"]
    _refused(_raw_data(tmp_path, rows), "chart.tsv: row 2 (patch P1)", "fractions sum to 0.9, not 1")


def test_a_material_not_in_materials_is_refused_naming_the_row(tmp_path):
    rows = ["P1\tCyan:1\tchart.dng\t40\t40\t10", "P7\tVeroRed:0.5,PureWhite:0.5\tchart.dng\t40\t40\t10"]
    _refused(_raw_data(tmp_path, rows), "chart.tsv: row 3 (patch P7)", "'VeroRed' is not one of materials")


def test_a_missing_capture_a_repeated_id_and_a_missing_column_are_refused(tmp_path):
    _refused(_raw_data(tmp_path, ["P1\tCyan:1\tnone.dng\t40\t40\t10"]), "row 2 (patch P1)", "none.dng does not exist")
    rows = ["P1\tCyan:1\tchart.dng\t40\t40\t10", "P1\tCyan:1\tchart.dng\t50\t40\t10"]
    _refused(_raw_data(tmp_path, rows), "row 3 (patch P1)", "also on row 2")
    data = _raw_data(tmp_path, [])
    Path(data["chart_sheet"]).write_text("patch\trecipe\tcapture\nP1\tCyan:1\tchart.dng\n")
    _refused(data, "chart.tsv: columns ['x_px', 'y_px', 'size_px'] missing")


def test_profiles_chart_rows_need_a_reflectance_and_sd_per_band(tmp_path):
    sheet = tmp_path / "chart.tsv"
    head = "patch\trecipe\tR\tR_sd\tG\tG_sd\tB\tB_sd\n"
    data = merged(tiny_data(), {"materials": MATERIALS, "chart_sheet": str(sheet), "sample_input": "profiles"})
    sheet.write_text(head + "P1\tCyan:0.5,Yellow:0.5\t0.1\t0.002\t0.3\t0.002\t0.2\t0.002\n")
    assert make_plan(data).chart_files == (str(sheet),)
    sheet.write_text(head + "P1\tCyan:1\t0.1\t0.002\t1.3\t0.002\t0.2\t0.002\n")
    _refused(data, "row 2 (patch P1)", "G 1.3 is not a reflectance factor")
    sheet.write_text(head + "P1\tCyan:1\t0.1\t0\t0.3\t0.002\t0.2\t0.002\n")
    _refused(data, "row 2 (patch P1)", "R_sd '0' must be a finite positive number")
