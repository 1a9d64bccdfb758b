"""Sample-sheet, calibration-sheet and user-profile validation."""

from __future__ import annotations

import numpy as np
import pytest

from stepedge.config import RecordGeometry
from stepedge.formats import sheets as sm
from stepedge.formats.user_profiles import read_user_profile_csv

RECORD = RecordGeometry(pixels=200, width_mm=10.0, height_mm=10.0)

MATERIALS = ["vero_white", "vero_cyan"]
HEADER = "material\tthickness_mm\tcapture\tpath\n"


@pytest.fixture
def tree(tmp_path):
    (tmp_path / "raw").mkdir()
    for n in ("a.dng", "b.dng", "c.dng"):
        (tmp_path / "raw" / n).write_bytes(b"x")
    return tmp_path


def _sheet(tree, body: str):
    p = tree / "samples.tsv"
    p.write_text(HEADER + body)
    return p


def test_valid_sheet(tree):
    p = _sheet(
        tree, f"vero_white\t0.5\t1\traw/a.dng\nvero_white\t0.5\t2\traw/b.dng\nvero_cyan\t1\t1\t{tree}/raw/c.dng\n"
    )
    s = sm.load_sample_sheet(p, MATERIALS)
    assert len(s.rows) == 3 and s.rows[0].path == tree / "raw" / "a.dng"
    assert s.samples() == (("vero_white", 0.5), ("vero_cyan", 1.0))
    assert len(s.captures("vero_white", 0.5)) == 2


@pytest.mark.parametrize(
    "body, pattern",
    [
        ("vero_white\t0.5\t1\traw/missing.dng\n", r"row 2: file .*missing\.dng does not exist"),
        ("vero_white\t0.5\t1\traw/a.dng\nvero_white\t0.50\t1\traw/b.dng\n", r"row 3: duplicate .* row 2"),
        ("vero_pink\t0.5\t1\traw/a.dng\n", r"row 2: unknown material 'vero_pink'"),
        ("vero_white\t-1\t1\traw/a.dng\n", r"row 2: thickness_mm '-1' is not a positive number"),
        ("vero_white\tthick\t1\traw/a.dng\n", r"row 2: thickness_mm 'thick'"),
        ("vero_white\tnan\t1\traw/a.dng\n", r"row 2: thickness_mm 'nan'"),
        ("vero_white\t0.5\t1\n", r"row 2: expected 4"),
    ],
)
def test_sheet_errors_name_file_and_row(tree, body, pattern):
    p = _sheet(tree, body)
    with pytest.raises(ValueError, match=pattern) as info:
        sm.load_sample_sheet(p, MATERIALS)
    assert "samples.tsv" in str(info.value)


def test_missing_header_column(tree):
    p = tree / "s.tsv"
    p.write_text("material\tthickness_mm\tpath\nvero_white\t1\traw/a.dng\n")
    with pytest.raises(ValueError, match=r"s\.tsv: row 1 \(header\): missing columns \['capture'\]"):
        sm.load_sample_sheet(p)


def test_calibration_sheet_yaml_and_tsv(tree):
    y = tree / "cal.yaml"
    y.write_text(
        "colour_checker: raw/a.dng\nflat_field: raw/b.dng\nreflector: raw/c.dng\nsquare_mm: 20\n"
        "checker_corners_px: [[1, 2], [3, 2], [3, 4], [1, 4]]\npatch_grid: [4, 6]\n"
    )
    c = sm.load_calibration_sheet(y)
    assert c.square_mm == 20 and c.checker_corners_px[1] == (3.0, 2.0) and c.patch_grid == (4, 6)
    t = tree / "cal.tsv"
    t.write_text("colour_checker\traw/a.dng\nflat_field\traw/b.dng\nreflector\traw/c.dng\nsquare_mm\t20\n")
    assert sm.load_calibration_sheet(t).reflector == tree / "raw" / "c.dng"


def test_calibration_sheet_errors(tree):
    t = tree / "cal.tsv"
    t.write_text("colour_checker\traw/zz.dng\nflat_field\traw/b.dng\nsquare_mm\t-2\n")
    with pytest.raises(ValueError) as info:
        sm.load_calibration_sheet(t)
    msg = str(info.value)
    assert "cal.tsv" in msg and "row 1: colour_checker file" in msg
    assert "row 3: square_mm -2" in msg and "missing required key 'reflector'" in msg
    y = tree / "bad.yaml"
    y.write_text(
        "colour_checker: raw/a.dng\nflat_field: raw/b.dng\nreflector: raw/c.dng\nsquare_mm: 20\n"
        "checker_corners_px: [[1, 2]]\n"
    )
    with pytest.raises(ValueError, match=r"bad\.yaml: key 'checker_corners_px': .*4 \[x, y\]"):
        sm.load_calibration_sheet(y)


def test_user_profiles(tree):
    good = tree / "p1.csv"
    x = np.linspace(-5, 5, 11)
    good.write_text("x_mm,R,G,B\n" + "".join(f"{v},{0.1},{0.2},{0.3}\n" for v in x))
    bad = tree / "p2.csv"
    bad.write_text("x_mm,R,G,B\n0,0.1,0.1,0.1\n0,0.2,0.2,0.2\n1,abc,0.1,0.1\n")
    p = read_user_profile_csv(good)
    assert p.values.shape == (11, 3)
    with pytest.raises(ValueError, match=r"p2\.csv: row 4: non-numeric"):
        read_user_profile_csv(bad)
    stepped = tree / "p1_step.csv"  # a profile the sheet takes: a step, finer than the record's pixels
    fine = np.linspace(-5, 5, 401)
    stepped.write_text("x_mm,R,G,B\n" + "".join(f"{v},{0.1 + 0.4 / (1 + np.exp(-v / 0.2))},0.2,0.3\n" for v in fine))
    sheet = tree / "profiles.tsv"
    sheet.write_text(HEADER + "vero_white\t0.5\t1\tp1_step.csv\nvero_white\t1.0\t1\tp2.csv\n")
    with pytest.raises(ValueError, match=r"profiles\.tsv: row 3: .*p2\.csv"):
        sm.load_profile_sheet(sheet, MATERIALS, record=RECORD)
    nohead = tree / "p3.csv"
    nohead.write_text("pos,R,G\n1,2,3\n")
    with pytest.raises(ValueError, match=r"p3\.csv: row 1 \(header\)"):
        read_user_profile_csv(nohead)


def test_a_comma_separated_sheet_gets_a_hint(tree):
    p = tree / "samples.tsv"
    p.write_text("material,thickness_mm,capture,path\nvero_white,0.5,1,raw/a.dng\n")
    with pytest.raises(
        ValueError, match=r"samples\.tsv: row 1 \(header\): missing columns .*separated by tabs, not ','"
    ):
        sm.load_sample_sheet(p, MATERIALS)
    p.write_text(HEADER + "vero_white,0.5,1,raw/a.dng\n")
    with pytest.raises(ValueError, match=r"row 2: expected 4 tab-separated fields, got 1 .*not ','"):
        sm.load_sample_sheet(p, MATERIALS)


def test_a_thickness_outside_the_dictionary_is_refused_naming_the_row(tree):
    p = _sheet(tree, "vero_white\t0.5\t1\traw/a.dng\nvero_white\t0.7\t1\traw/b.dng\n")
    with pytest.raises(
        ValueError,
        match=r"samples\.tsv: row 3: thickness_mm 0\.7 is not a thickness of the "
        r"dictionary \(grid\.t_mm: \[0\.5, 1\.0\]\)",
    ):
        sm.load_sample_sheet(p, MATERIALS, thicknesses_mm=[0.5, 1.0])
    assert len(sm.load_sample_sheet(p, MATERIALS, thicknesses_mm=[0.5, 0.7]).rows) == 2


@pytest.mark.parametrize(
    "body, pattern",
    [
        (
            "colour_checker: raw/a.dng\nflat_field: raw/b.dng\nreflector: raw/c.dng\nsquare_mm: 20\nsquare_mm: 2\n",
            r"cal\.yaml:5:1: duplicate key 'square_mm' \(first on line 4\)",
        ),
        ("colour_checker: raw/a.dng\nflat_field: [raw/b.dng\nreflector: raw/c.dng\n", r"cal\.yaml:3:10: "),
    ],
)
def test_calibration_sheet_yaml_problems_name_the_line(tree, body, pattern):
    y = tree / "cal.yaml"
    y.write_text(body)
    with pytest.raises(ValueError, match=pattern):
        sm.load_calibration_sheet(y)
