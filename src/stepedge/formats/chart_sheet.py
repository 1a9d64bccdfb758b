"""The colour-chart sheet (config ``chart_sheet``, e.g. ``config/chart.tsv``): one row per printed patch.

Tab-separated, a header line, ``#`` comments. Columns: ``patch`` (an id), ``recipe`` (volume fractions
of the materials, ``Cyan:0.5,PureWhite:0.5``; each a material of ``materials``, summing to 1), then with
``sample_input: raw`` the patch's ``capture`` (a raw file, relative to the sheet) and its location in
the developed image (``x_px``, ``y_px``: the centre of the square averaging window, ``size_px``: its
side; the image of :func:`stepedge.capture.raw.load_raw`, whose pixels are the raw's 2 x 2 quads), or
with ``sample_input: profiles`` the patch's measured reflectance factor per band (a column named as
the band) and its standard deviation (``<band>_sd``). Every problem is refused naming the sheet, the
row's line and the value (:func:`load_chart_sheet`); the patch windows are checked against their
images by :func:`check_patch_windows`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["ChartRow", "ChartSheet", "load_chart_sheet", "check_patch_windows", "FRACTION_TOLERANCE"]

#: How far a recipe's fractions may sum from 1
FRACTION_TOLERANCE = 1e-3


@dataclass(frozen=True)
class ChartRow:
    """One patch: its id, recipe (material -> volume fraction), line in the sheet, and its capture and
    window (raw) or its measured reflectance factors and sd per band (profiles)."""

    patch: str
    fractions: Mapping[str, float]
    line: int
    capture: Path | None = None
    x_px: float = 0.0
    y_px: float = 0.0
    size_px: int = 0
    reflectance: Mapping[str, float] = field(default_factory=dict)
    sd: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class ChartSheet:
    path: Path
    rows: tuple[ChartRow, ...]

    @property
    def captures(self) -> tuple[Path, ...]:
        """The distinct raw files of the patches, in sheet order."""
        return tuple(dict.fromkeys(r.capture for r in self.rows if r.capture is not None))


def _recipe(text: str, materials: Sequence[str], where: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for part in text.split(","):
        name, sep, value = part.strip().partition(":")
        name = name.strip()
        if not sep:
            raise ValueError(f"{where}: recipe part {part.strip()!r} is not material:fraction")
        if name not in materials:
            raise ValueError(f"{where}: recipe material {name!r} is not one of materials {list(materials)}")
        if name in out:
            raise ValueError(f"{where}: recipe names {name!r} twice")
        try:
            f = float(value)
        except ValueError:
            raise ValueError(f"{where}: recipe fraction {value.strip()!r} of {name} is not a number") from None
        if not (math.isfinite(f) and 0.0 <= f <= 1.0):
            raise ValueError(f"{where}: recipe fraction {f:g} of {name} is not in [0, 1]")
        out[name] = f
    total = sum(out.values())
    if abs(total - 1.0) > FRACTION_TOLERANCE:
        raise ValueError(f"{where}: recipe fractions sum to {total:g}, not 1 ({text.strip()})")
    return {m: f for m, f in out.items() if f > 0}


def _number(row: Mapping[str, str], key: str, where: str, *, positive: bool = False) -> float:
    text = (row.get(key) or "").strip()
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{where}: {key} {text!r} is not a number") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"{where}: {key} {text!r} must be a finite{' positive' if positive else ''} number")
    return v


def load_chart_sheet(
    path: str | Path, *, materials: Sequence[str], bands: Sequence[str], sample_input: str
) -> ChartSheet:
    """Read and check a chart sheet (module docstring).

    Raises
    ------
    ValueError
        Naming the sheet, the row's line and the problem: a missing column, a recipe with a material not in
        ``materials`` or fractions that do not sum to 1, a patch id given twice, a capture that does not
        exist, a window or reflectance that is not a number.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the chart sheet ({exc})") from None
    lines = [(i + 1, s) for i, s in enumerate(text.splitlines()) if s.strip() and not s.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path}: the chart sheet has no header and no patches")
    reader = csv.DictReader([s for _, s in lines], delimiter="\t")
    header = [h.strip() for h in (reader.fieldnames or [])]
    need = ["patch", "recipe"] + (
        ["capture", "x_px", "y_px", "size_px"] if sample_input == "raw" else [c for b in bands for c in (b, f"{b}_sd")]
    )
    missing = [c for c in need if c not in header]
    if missing:
        raise ValueError(
            f"{path}: columns {missing} missing (sample_input: {sample_input} needs {need}, tab-separated)"
        )
    rows: list[ChartRow] = []
    seen: dict[str, int] = {}
    for (line, _), raw in zip(lines[1:], reader, strict=True):
        row = {k.strip(): (v or "") for k, v in raw.items() if k is not None}
        pid = row["patch"].strip()
        where = f"{path}: row {line} (patch {pid})"
        if not pid:
            raise ValueError(f"{path}: row {line}: no patch id")
        if pid in seen:
            raise ValueError(f"{where}: patch id also on row {seen[pid]}")
        seen[pid] = line
        fractions = _recipe(row["recipe"], materials, where)
        if sample_input == "raw":
            capture = Path(row["capture"].strip())
            capture = capture if capture.is_absolute() else path.parent / capture
            if not capture.is_file():
                raise ValueError(f"{where}: capture {capture} does not exist")
            size = _number(row, "size_px", where, positive=True)
            if size != int(size):
                raise ValueError(f"{where}: size_px {size:g} is not a whole number of pixels")
            rows.append(
                ChartRow(
                    patch=pid,
                    fractions=fractions,
                    line=line,
                    capture=capture,
                    x_px=_number(row, "x_px", where),
                    y_px=_number(row, "y_px", where),
                    size_px=int(size),
                )
            )
        else:
            refl = {b: _number(row, b, where) for b in bands}
            sd = {b: _number(row, f"{b}_sd", where, positive=True) for b in bands}
            for b, v in refl.items():
                if not 0.0 <= v <= 1.0:
                    raise ValueError(f"{where}: {b} {v:g} is not a reflectance factor in [0, 1]")
            rows.append(ChartRow(patch=pid, fractions=fractions, line=line, reflectance=refl, sd=sd))
    if not rows:
        raise ValueError(f"{path}: the chart sheet lists no patches")
    return ChartSheet(path=path, rows=tuple(rows))


def check_patch_windows(sheet: ChartSheet, image_shape: Callable[[Path], tuple[int, int]]) -> None:
    """Every raw patch's window lies inside its developed image (``image_shape(capture)``: its (height,
    width) in pixels); ValueError naming the sheet, the row and the image's size otherwise."""
    shapes: dict[Path, tuple[int, int]] = {}
    for r in sheet.rows:
        if r.capture is None:
            continue
        if r.capture not in shapes:
            shapes[r.capture] = image_shape(r.capture)
        h, w = shapes[r.capture]
        half = r.size_px / 2.0
        if r.x_px - half < 0 or r.y_px - half < 0 or r.x_px + half > w or r.y_px + half > h:
            raise ValueError(
                f"{sheet.path}: row {r.line} (patch {r.patch}): its window ({r.size_px} px around x {r.x_px:g}, "
                f"y {r.y_px:g}) is not inside {r.capture.name} ({w} x {h} px developed)"
            )
