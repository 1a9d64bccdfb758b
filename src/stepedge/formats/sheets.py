"""Sample sheets, calibration sheets and user-given profile files.

Sample sheet (TSV, header required)::

    material    thickness_mm    capture    path
    vero_white  0.5             1          raw/white_05_a.CR2

``path`` is relative to the sheet's folder or absolute. An optional ``thickness_sd_mm`` column gives
the standard deviation of a sample's thickness in mm (a micrometer's, say), the same on every row of
the sample, or empty where not known. An optional ``band``
column makes each row one capture of one band (a monochrome raw), for bands
other than the camera's R, G, B: the rows of one capture (material, thickness,
capture) across the bands make one multi-band capture, and every capture must
have a row for every band. The same layout with
``path`` naming profile CSV files (``x_mm`` (or ``position_mm``), ``R``, ``G``,
``B``; read by :mod:`stepedge.formats.user_profiles`) is the alternative input:
:func:`load_profile_sheet`.

Calibration sheet (YAML mapping, or TSV with ``key<TAB>value`` lines whose
values are parsed as YAML)::

    colour_checker: raw/checker.CR2
    flat_field: raw/paper.CR2
    reflector: raw/board.CR2
    square_mm: 20
    checker_corners_px: [[x, y], [x, y], [x, y], [x, y]]   # optional: centres of
        # the top-left, top-right, bottom-right, bottom-left patches
    patch_grid: [4, 6]                                       # optional

With bands other than R, G, B each of the three images may be a mapping from
band name to file (one monochrome raw per band)::

    colour_checker: {b450: raw/checker_450.dng, b550: raw/checker_550.dng}

Every validation problem raises ``ValueError`` naming the sheet file, the row
(line number in the file, header = line 1; for YAML the key) and the problem;
all problems of a sheet are reported together.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stepedge.capture.profile import CheckedProfile, user_profile_on_record
from stepedge.config import DEFAULT_BANDS, ConfigError, RecordGeometry, load_yaml_text
from stepedge.formats.user_profiles import read_user_profile_csv

__all__ = [
    "SampleRow",
    "SampleSheet",
    "CalibrationSheet",
    "SAMPLE_COLUMNS",
    "load_sample_sheet",
    "load_calibration_sheet",
    "load_profile_sheet",
]

SAMPLE_COLUMNS = ("material", "thickness_mm", "capture", "path")


@dataclass(frozen=True)
class SampleRow:
    """One capture of one sample; ``line`` is its line number in the sheet."""

    material: str
    thickness_mm: float
    capture: str
    path: Path
    line: int
    band: str | None = None
    thickness_sd_mm: float | None = None


@dataclass(frozen=True)
class SampleSheet:
    """A validated sample sheet."""

    path: Path
    rows: tuple[SampleRow, ...]

    @property
    def materials(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(r.material for r in self.rows))

    def captures(self, material: str, thickness_mm: float) -> tuple[SampleRow, ...]:
        """Rows of one sample (material, thickness)."""
        return tuple(r for r in self.rows if r.material == material and math.isclose(r.thickness_mm, thickness_mm))

    def samples(self) -> tuple[tuple[str, float], ...]:
        """Distinct (material, thickness_mm) pairs in sheet order."""
        return tuple(dict.fromkeys((r.material, r.thickness_mm) for r in self.rows))

    def thickness_sd_mm(self, material: str, thickness_mm: float) -> float | None:
        """The sd of one sample's thickness in mm (column ``thickness_sd_mm``), None where not given."""
        given = [r.thickness_sd_mm for r in self.captures(material, thickness_mm) if r.thickness_sd_mm is not None]
        return given[0] if given else None

    def capture_groups(self, material: str, thickness_mm: float) -> tuple[tuple[SampleRow, ...], ...]:
        """The captures of one sample, each as its rows: one row, or (with a ``band`` column) one row per
        band in the sheet's band order."""
        groups: dict[str, list[SampleRow]] = {}
        for r in self.captures(material, thickness_mm):
            groups.setdefault(r.capture, []).append(r)
        return tuple(tuple(rows) for rows in groups.values())


@dataclass(frozen=True)
class CalibrationSheet:
    """A validated calibration sheet: each image one file, or (bands other than R, G, B) one file per
    band, band name -> file in band order."""

    path: Path
    colour_checker: Path | dict[str, Path]
    flat_field: Path | dict[str, Path]
    reflector: Path | dict[str, Path]
    square_mm: float
    checker_corners_px: tuple[tuple[float, float], ...] | None = None
    patch_grid: tuple[int, int] | None = None

    def files(self, key: str) -> tuple[Path, ...]:
        """The file(s) of ``colour_checker``, ``flat_field`` or ``reflector``."""
        value = getattr(self, key)
        return tuple(value.values()) if isinstance(value, dict) else (value,)


def _resolve(sheet: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else (sheet.parent / p)


def _raise(sheet: Path, problems: list[str]) -> None:
    """All problems of a sheet: the first on the first line, with the sheet, the others below it."""
    if problems:
        raise ValueError(f"{sheet}: " + "\n  ".join(problems))


def _parse_thickness(text: str) -> float | None:
    try:
        t = float(text)
    except (TypeError, ValueError):
        return None
    return t if math.isfinite(t) and t > 0 else None


#: Separators a sheet meant to be tab-separated is often written with instead.
_OTHER_SEPARATORS = (",", ";")


def _separator_hint(fields: list[str]) -> str:
    text = "\t".join(fields)
    for sep in _OTHER_SEPARATORS:
        if sep in text:
            return f" (the line holds {sep!r}: the sheet's columns are separated by tabs, not {sep!r})"
    return ""


def load_sample_sheet(
    path: str | Path,
    materials: Iterable[str] | None = None,
    *,
    check_files: bool = True,
    thicknesses_mm: Iterable[float] | None = None,
    bands: Sequence[str] | None = None,
) -> SampleSheet:
    """Read and validate a sample sheet (TSV).

    Parameters
    ----------
    path : str or Path
        The sheet.
    materials : iterable of str, optional
        Allowed material names; ``None`` accepts any non-empty name.
    check_files : bool
        Require every ``path`` to exist.
    thicknesses_mm : iterable of float, optional
        The dictionary's thicknesses (``grid.t_mm``): a sample of another thickness cannot be fitted.
    bands : sequence of str, optional
        The configured bands of raw captures. A ``band`` column is taken only for bands other than the
        camera's R, G, B, and is required for more than one of those; without ``bands`` (profile
        files) a ``band`` column is refused.

    Raises
    ------
    FileNotFoundError
        The sheet itself is missing.
    ValueError
        Missing columns (comma-separated: a hint), missing file, duplicate (material, thickness,
        capture), unknown material, thickness not positive or not of ``thicknesses_mm``, a bad or
        inconsistent ``thickness_sd_mm``; a ``band`` column where none is taken, an unknown band, a
        capture without a row for every band, several bands other than R, G, B without a ``band`` column.
    """
    sheet = Path(path)
    if not sheet.is_file():
        raise FileNotFoundError(f"{sheet}: sample sheet not found")
    allowed = None if materials is None else set(materials)
    grid_t = None if thicknesses_mm is None else [float(t) for t in thicknesses_mm]
    problems: list[str] = []
    rows: list[SampleRow] = []
    seen: dict[tuple[str, float, str, str | None], int] = {}
    with sheet.open(newline="", encoding="utf-8-sig") as fh:  # a BOM (Excel) is not a column name
        reader = csv.reader((ln for ln in fh), delimiter="\t")
        header, idx, per_band = _sample_header(sheet, next(reader, None), bands)
        band_refused = False
        for rec in reader:
            line = reader.line_num
            if not rec or all(not v.strip() for v in rec) or rec[0].lstrip().startswith("#"):
                continue
            if len(rec) < len(header):
                problems.append(
                    f"row {line}: expected {len(header)} tab-separated fields, got {len(rec)}{_separator_hint(rec)}"
                )
                continue
            material, t, capture, fpath, t_sd, row_problems = _sample_fields(
                sheet, rec, line, idx, allowed, grid_t, check_files
            )
            band, band_problems, band_bad, band_refused = _sample_band(rec, line, idx, per_band, bands, band_refused)
            problems += row_problems + band_problems
            if row_problems or band_bad or t is None:
                continue
            key = (material, t, capture, band)
            if key in seen:
                what = "(material, thickness_mm, capture, band)" if per_band else "(material, thickness_mm, capture)"
                problems.append(
                    f"row {line}: duplicate {what} = "
                    f"({material}, {t:g}, {capture}{', ' + band if per_band else ''}) already on row {seen[key]}"
                )
                continue
            seen[key] = line
            rows.append(SampleRow(material, t, capture, fpath, line, band, t_sd))
    if per_band and bands is not None and not problems:
        problems += _missing_bands(rows, bands)
        rows = _in_band_order(rows, bands)
    _raise(sheet, problems + _thickness_sd_conflicts(rows))
    if not rows:
        raise ValueError(f"{sheet}: no sample rows")
    return SampleSheet(sheet, tuple(rows))


def _sample_header(
    sheet: Path, header: list[str] | None, bands: Sequence[str] | None
) -> tuple[list[str], dict[str, int], bool]:
    """The sample sheet's header, the column of each field, and whether it has a ``band`` column."""
    if header is None:
        raise ValueError(f"{sheet}: empty sample sheet")
    header = [h.strip() for h in header]
    missing = [c for c in SAMPLE_COLUMNS if c not in header]
    if missing:
        raise ValueError(
            f"{sheet}: row 1 (header): missing columns {missing}; need {list(SAMPLE_COLUMNS)}, "
            f"tab-separated{_separator_hint(header)}"
        )
    idx = {c: header.index(c) for c in SAMPLE_COLUMNS}
    if "thickness_sd_mm" in header:
        idx["thickness_sd_mm"] = header.index("thickness_sd_mm")
    per_band = "band" in header
    if per_band:
        idx["band"] = header.index("band")
    elif bands is not None and tuple(bands) != DEFAULT_BANDS and len(bands) > 1:
        raise ValueError(
            f"{sheet}: row 1 (header): no band column, but bands has {len(bands)}: {list(bands)}; "
            "raw captures of bands other than R, G, B come one monochrome raw per band, each row "
            "naming its band (column band)"
        )
    return header, idx, per_band


def _sample_fields(
    sheet: Path,
    rec: list[str],
    line: int,
    idx: dict[str, int],
    allowed: set[str] | None,
    grid_t: list[float] | None,
    check_files: bool,
) -> tuple[str, float | None, str, Path, float | None, list[str]]:
    """The material, thickness, capture, file and thickness sd of one sample-sheet row, and the row's
    problems."""
    problems: list[str] = []
    material = rec[idx["material"]].strip()
    t_text = rec[idx["thickness_mm"]].strip()
    capture = rec[idx["capture"]].strip()
    p_text = rec[idx["path"]].strip()
    if not material:
        problems.append(f"row {line}: empty material")
    elif allowed is not None and material not in allowed:
        problems.append(f"row {line}: unknown material {material!r} (known: {sorted(allowed)})")
    t = _parse_thickness(t_text)
    if t is None:
        problems.append(f"row {line}: thickness_mm {t_text!r} is not a positive number")
    elif grid_t is not None and not any(math.isclose(t, g, rel_tol=1e-9, abs_tol=1e-12) for g in grid_t):
        problems.append(
            f"row {line}: thickness_mm {t:g} is not a thickness of the dictionary "
            f"(grid.t_mm: {grid_t}); add it there, leave grid.t_mm out (the dictionary then renders "
            "the sheet's thicknesses), or correct the row"
        )
    if not capture:
        problems.append(f"row {line}: empty capture")
    if not p_text:
        problems.append(f"row {line}: empty path")
        fpath = Path()
    else:
        fpath = _resolve(sheet, p_text)
        if check_files and fpath.is_dir():
            problems.append(f"row {line}: {fpath} is a directory, not a file: give the path of the file itself")
        elif check_files and not fpath.is_file():
            problems.append(f"row {line}: file {fpath} does not exist")
    t_sd, sd_problems = _thickness_sd(rec, line, idx)
    return material, t, capture, fpath, t_sd, problems + sd_problems


def _thickness_sd(rec: list[str], line: int, idx: dict[str, int]) -> tuple[float | None, list[str]]:
    """A row's ``thickness_sd_mm`` (None: no column, or the cell is empty) and its problems."""
    if "thickness_sd_mm" not in idx or idx["thickness_sd_mm"] >= len(rec):
        return None, []
    text = rec[idx["thickness_sd_mm"]].strip()
    if not text:
        return None, []
    try:
        sd = float(text)
    except ValueError:
        sd = float("nan")
    if not (math.isfinite(sd) and sd >= 0):
        return None, [f"row {line}: thickness_sd_mm {text!r} is not a number >= 0 (mm), nor empty"]
    return sd, []


def _thickness_sd_conflicts(rows: Sequence[SampleRow]) -> list[str]:
    """A problem for every sample whose rows give different ``thickness_sd_mm`` (one sample, one slab)."""
    by_sample: dict[tuple[str, float], dict[float, int]] = {}
    for r in rows:
        if r.thickness_sd_mm is not None:
            by_sample.setdefault((r.material, r.thickness_mm), {}).setdefault(r.thickness_sd_mm, r.line)
    return [
        f"rows {', '.join(str(v) for v in sds.values())}: thickness_sd_mm of ({m}, {t:g}) differs between "
        f"its rows ({', '.join(f'{k:g}' for k in sds)}); one sample has one thickness sd"
        for (m, t), sds in by_sample.items()
        if len(sds) > 1
    ]


def _sample_band(
    rec: list[str], line: int, idx: dict[str, int], per_band: bool, bands: Sequence[str] | None, refused: bool
) -> tuple[str | None, list[str], bool, bool]:
    """The band of one sample-sheet row: (band, problems, whether the row is bad, whether a band column
    was refused already: that problem is reported once, every row has it)."""
    if not per_band:
        return None, [], False, refused
    band = rec[idx["band"]].strip()
    if bands is None or tuple(bands) == DEFAULT_BANDS:
        if refused:
            return band, [], True, True
        instead = (
            "profile files have one column per band instead"
            if bands is None
            else f"with bands {list(DEFAULT_BANDS)} each row is one colour raw"
        )
        return (
            band,
            [
                f"row {line}: band {band!r}: a band column takes one monochrome raw per band of "
                f"bands other than the camera's R, G, B; {instead} (drop the column)"
            ],
            True,
            True,
        )
    if band not in tuple(bands):
        return band, [f"row {line}: unknown band {band!r} (bands: {list(bands)})"], True, refused
    return band, [], False, refused


def _in_band_order(rows: Sequence[SampleRow], bands: Sequence[str]) -> list[SampleRow]:
    """The rows of a capture in band order, the captures in sheet order (of their first rows)."""
    order = {b: i for i, b in enumerate(bands)}
    first: dict[tuple[str, float, str], int] = {}
    for r in rows:
        first.setdefault((r.material, r.thickness_mm, r.capture), r.line)
    return sorted(rows, key=lambda r: (first[(r.material, r.thickness_mm, r.capture)], order[str(r.band)]))


def _missing_bands(rows: Sequence[SampleRow], bands: Sequence[str]) -> list[str]:
    """A problem for every capture that lacks a row for some band."""
    have: dict[tuple[str, float, str], dict[str, int]] = {}
    for r in rows:
        have.setdefault((r.material, r.thickness_mm, r.capture), {})[str(r.band)] = r.line
    out = []
    for (m, t, c), got in have.items():
        missing = [b for b in bands if b not in got]
        if missing:
            lines = sorted(got.values())
            out.append(
                f"row{'s' if len(lines) > 1 else ''} {', '.join(map(str, lines))}: "
                f"capture {c} of ({m}, {t:g}) has no row "
                f"for band(s) {missing} (bands: {list(bands)}); every capture needs one raw per band"
            )
    return out


_CAL_KEYS = ("colour_checker", "flat_field", "reflector", "square_mm")


def _read_calibration_mapping(sheet: Path) -> tuple[dict[str, Any], dict[str, str]]:
    """Key -> value, and key -> location text ("row N" or "key 'k'")."""
    if sheet.suffix.lower() in (".yaml", ".yml"):
        data = load_yaml_text(sheet.read_text(encoding="utf-8-sig"), str(sheet))  # names line and column
        if not isinstance(data, dict):
            raise ValueError(f"{sheet}: calibration sheet must be a mapping")
        return data, {k: f"key {k!r}" for k in data}
    data: dict[str, Any] = {}
    where: dict[str, str] = {}
    for line, text in enumerate(sheet.read_text(encoding="utf-8-sig").splitlines(), start=1):
        if not text.strip() or text.lstrip().startswith("#"):
            continue
        parts = text.split("\t")
        if len(parts) < 2:
            raise ValueError(f"{sheet}: row {line}: expected 'key<TAB>value'")
        key, value = parts[0].strip(), "\t".join(parts[1:]).strip()
        if key in ("key", "name") and value in ("value",):
            continue  # optional header
        if key in data:
            raise ValueError(f"{sheet}: row {line}: duplicate key {key!r} (first on {where[key]})")
        try:
            data[key] = load_yaml_text(value, "value")
        except ConfigError as exc:
            raise ValueError(f"{sheet}: row {line}: cannot parse the value of {key!r} ({exc})") from None
        where[key] = f"row {line}"
    return data, where


def _calibration_files(
    sheet: Path,
    data: Mapping[str, Any],
    where: Mapping[str, str],
    names: tuple[str, ...],
    check_files: bool,
    problems: list[str],
) -> dict[str, Any]:
    """Each image's file, or (bands other than R, G, B) band name -> file in band order; the problems
    are appended to ``problems``."""
    files: dict[str, Any] = {}
    own = names != DEFAULT_BANDS
    for k in ("colour_checker", "flat_field", "reflector"):
        value = data.get(k)
        if not value:
            continue
        if isinstance(value, dict):
            if not own:
                problems.append(
                    f"{where[k]}: {k} is given per band ({sorted(map(str, value))}), but the bands are "
                    f"{list(names)}: one colour raw gives them all; give one file"
                )
                continue
            unknown_b = [b for b in value if b not in names]
            missing_b = [b for b in names if b not in value]
            if unknown_b or missing_b:
                problems.append(
                    f"{where[k]}: {k} per band: "
                    + "; ".join(
                        ([f"unknown band(s) {unknown_b}"] if unknown_b else [])
                        + ([f"no file for band(s) {missing_b}"] if missing_b else [])
                    )
                    + f" (bands: {list(names)})"
                )
                continue
            files[k] = {b: _resolve(sheet, str(value[b])) for b in names}
        elif own and len(names) > 1:
            problems.append(
                f"{where[k]}: {k} is one file, but bands has {len(names)}: {list(names)}; give one "
                f"monochrome raw per band ({k}: {{{names[0]}: ..., {names[1]}: ...}})"
            )
            continue
        else:
            files[k] = _resolve(sheet, str(value))
        for f in files[k].values() if isinstance(files[k], dict) else (files[k],):
            if check_files and not f.is_file():
                problems.append(f"{where[k]}: {k} file {f} does not exist")
    return files


def _calibration_geometry(
    data: Mapping[str, Any], where: Mapping[str, str], problems: list[str]
) -> tuple[tuple[tuple[float, float], ...] | None, tuple[int, int] | None]:
    """The optional ``checker_corners_px`` and ``patch_grid``; the problems are appended to ``problems``."""
    corners = None
    if data.get("checker_corners_px") is not None:
        try:
            arr = np.asarray(data["checker_corners_px"], dtype=float)
            if arr.shape != (4, 2) or not np.isfinite(arr).all():
                raise ValueError
            corners = tuple((float(x), float(y)) for x, y in arr)
        except (ValueError, TypeError):
            problems.append(f"{where['checker_corners_px']}: checker_corners_px must be 4 [x, y] pairs")
    grid = None
    if data.get("patch_grid") is not None:
        g = data["patch_grid"]
        if isinstance(g, (list, tuple)) and len(g) == 2 and all(isinstance(v, int) and v > 0 for v in g):
            grid = (int(g[0]), int(g[1]))
        else:
            problems.append(f"{where['patch_grid']}: patch_grid must be [rows, cols] positive integers")
    return corners, grid


def load_calibration_sheet(
    path: str | Path, *, check_files: bool = True, bands: Sequence[str] | None = None
) -> CalibrationSheet:
    """Read and validate a calibration sheet (YAML or TSV), see module docstring.

    ``bands``: the configured bands. Other than the camera's R, G, B, an image may be given per band
    (band name -> file, every band); more than one such band needs it.

    Raises
    ------
    ValueError
        Missing key or file, square size not positive, malformed corners/grid; a per-band image where
        the bands are R, G, B, an unknown or missing band, one file for several bands.
    """
    sheet = Path(path)
    if not sheet.is_file():
        raise FileNotFoundError(f"{sheet}: calibration sheet not found")
    data, where = _read_calibration_mapping(sheet)
    problems: list[str] = []
    for k in _CAL_KEYS:
        if k not in data or data[k] in (None, ""):
            problems.append(f"missing required key {k!r}")
    unknown = set(data) - set(_CAL_KEYS) - {"checker_corners_px", "patch_grid"}
    for k in sorted(unknown):
        problems.append(f"{where[k]}: unknown key {k!r}")
    files = _calibration_files(
        sheet, data, where, DEFAULT_BANDS if bands is None else tuple(bands), check_files, problems
    )
    sq = _parse_thickness(str(data.get("square_mm"))) if "square_mm" in data else None
    if "square_mm" in data and sq is None:
        problems.append(f"{where['square_mm']}: square_mm {data['square_mm']!r} is not a positive number")
    corners, grid = _calibration_geometry(data, where, problems)
    _raise(sheet, problems)
    return CalibrationSheet(
        path=sheet,
        colour_checker=files["colour_checker"],
        flat_field=files["flat_field"],
        reflector=files["reflector"],
        square_mm=float(sq),  # type: ignore[arg-type]
        checker_corners_px=corners,
        patch_grid=grid,
    )


def load_profile_sheet(
    path: str | Path,
    materials: Iterable[str] | None = None,
    *,
    record: RecordGeometry,
    thicknesses_mm: Iterable[float] | None = None,
    channels: Sequence[str] = DEFAULT_BANDS,
) -> tuple[SampleSheet, tuple[CheckedProfile, ...]]:
    """Sample sheet whose paths are user-given profile CSVs: the sheet validated, every profile read
    (:func:`stepedge.formats.user_profiles.read_user_profile_csv`), checked and put on the record grid
    (:func:`stepedge.capture.profile.user_profile_on_record`), one column per band of ``channels``. The
    profiles' warnings (a mirrored profile
    flipped) are in their ``warnings``.

    Raises
    ------
    ValueError
        Naming the sheet, the row, the profile file and the problem; all rows' problems together.
    """
    sheet = load_sample_sheet(path, materials, thicknesses_mm=thicknesses_mm)
    profiles = []
    problems = []
    for r in sheet.rows:
        try:
            up = read_user_profile_csv(r.path, channels)
            profiles.append(
                user_profile_on_record(
                    up.x_mm, up.values, record, source=str(r.path), stderr=up.stderr, channels=channels
                )
            )
        except ValueError as exc:
            problems.append(f"row {r.line}: {exc}")
    _raise(sheet.path, problems)
    return sheet, tuple(
        CheckedProfile(
            values=p.values,
            edge_mm=p.edge_mm,
            mirrored=p.mirrored,
            warnings=tuple(f"{sheet.path}: row {r.line}: {w}" for w in p.warnings),
            stderr=p.stderr,
            no_step=p.no_step,
        )
        for r, p in zip(sheet.rows, profiles)
    )
