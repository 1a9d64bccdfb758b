"""Each material's ``results/materials/<M>/profiles.csv``: the combined profiles,
``thickness_mm,x_mm,R,G,B,R_sd,G_sd,B_sd,captures_disagree``, one row per thickness and pixel, with one
value column ``<band>`` and one uncertainty column ``<band>_sd`` per band of the config's ``bands``
(R, G, B by default); ``captures_disagree`` names the channels (``;``-separated, empty when none) whose
captures at that thickness disagreed beyond their noise and were combined anyway. A last column
``thickness_sd_mm`` (the sd of the sample's thickness from the sample sheet, empty where not given) is
written only when the sheet gives one. The reader takes the bands from the header: every column but
``thickness_mm``, ``x_mm``, ``captures_disagree``, ``thickness_sd_mm`` and the ``_sd`` columns, in the
file's order.

The profiles are a :class:`stepedge.capture.profiles.Profiles` (values and standard errors per band, shape
``(t, band, pixel)``), written and read here unchanged; the type lives in the capture layer, which builds it
(layers import downwards only), this module owns only its file."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from stepedge.capture.profiles import Profiles
from stepedge.config import DEFAULT_BANDS

__all__ = [
    "PROFILE_COLUMNS",
    "profile_columns",
    "profiles_frame",
    "write_profiles_csv",
    "read_profiles_csv",
    "profiles_from_frame",
]

_NOT_BANDS = ("thickness_mm", "x_mm", "captures_disagree", "thickness_sd_mm")


def profile_columns(channels: Sequence[str] = DEFAULT_BANDS) -> tuple[str, ...]:
    """The columns of a profile table for these bands, in order."""
    return ("thickness_mm", "x_mm", *channels, *(f"{c}_sd" for c in channels), "captures_disagree")


#: The columns of an RGB profile table.
PROFILE_COLUMNS = profile_columns(DEFAULT_BANDS)


def profiles_frame(profiles: Profiles) -> pd.DataFrame:
    """Long-format table with :func:`profile_columns`, one row per thickness and pixel."""
    if profiles.stderr is None:
        raise ValueError(f"material {profiles.material!r}: profiles without standard errors are not written")
    bands = tuple(profiles.bands)
    if profiles.values.shape[1] != len(bands):
        raise ValueError(
            f"profiles of {profiles.material!r} have {profiles.values.shape[1]} channels, bands are {list(bands)}"
        )
    disagreeing = profiles.disagreeing or ((),) * len(profiles.thickness_mm)
    frames = []
    for j, t in enumerate(profiles.thickness_mm):
        d = {"thickness_mm": np.full(profiles.x_mm.size, t), "x_mm": profiles.x_mm}
        for c, name in enumerate(bands):
            d[name] = profiles.values[j, c]
        for c, name in enumerate(bands):
            d[f"{name}_sd"] = profiles.stderr[j, c]
        d["captures_disagree"] = [";".join(disagreeing[j])] * profiles.x_mm.size
        if profiles.thickness_sd_mm:
            d["thickness_sd_mm"] = np.full(profiles.x_mm.size, profiles.thickness_sd_mm[j])
        frames.append(pd.DataFrame(d))
    columns = list(profile_columns(bands)) + (["thickness_sd_mm"] if profiles.thickness_sd_mm else [])
    return pd.concat(frames, ignore_index=True)[columns]


def write_profiles_csv(path: str | Path, profiles: Profiles) -> None:
    """Write the combined profiles of one material (7 significant digits)."""
    profiles_frame(profiles).to_csv(path, index=False, float_format="%.7g")


def _bands_of(frame: pd.DataFrame) -> tuple[str, ...]:
    """The band columns of a profile table, in the file's order."""
    return tuple(str(c) for c in frame.columns if str(c) not in _NOT_BANDS and not str(c).endswith("_sd"))


def _disagreeing_of(material: str, part: pd.DataFrame, bands: Sequence[str]) -> tuple[str, ...]:
    """The bands named in one thickness's ``captures_disagree`` cells, in band order."""
    named: set[str] = set()
    if "captures_disagree" in part.columns:
        for v in part["captures_disagree"].dropna().unique():
            named |= {c for c in str(v).split(";") if c}
    unknown = sorted(named - set(bands))
    if unknown:
        raise ValueError(f"material {material!r}: captures_disagree names unknown channels {unknown}")
    return tuple(b for b in bands if b in named)


def _thickness_sd_of(material: str, t: float, part: pd.DataFrame) -> float:
    """One thickness's ``thickness_sd_mm`` (NaN: no column, or empty), one value on all its rows."""
    if "thickness_sd_mm" not in part.columns:
        return float("nan")
    sd = pd.to_numeric(part["thickness_sd_mm"], errors="coerce").to_numpy(np.float64)
    given = np.unique(sd[np.isfinite(sd)])
    if given.size > 1 or (given.size == 1 and (given[0] < 0 or not np.isfinite(sd).all())):
        raise ValueError(
            f"material {material!r}, thickness {t:g} mm: thickness_sd_mm must be one number >= 0 on all its "
            f"rows, or empty on all (got {sorted(set(part['thickness_sd_mm'].astype(str)))})"
        )
    return float(given[0]) if given.size else float("nan")


def profiles_from_frame(material: str, frame: pd.DataFrame, bands: Sequence[str] = DEFAULT_BANDS) -> Profiles:
    """Profiles from the long layout ``thickness_mm,x_mm,R,G,B[,R_sd,G_sd,B_sd]`` (one value and one
    optional ``_sd`` column per name of ``bands``)."""
    bands = tuple(bands)
    missing = [c for c in ("thickness_mm", "x_mm", *bands) if c not in frame.columns]
    if missing:
        raise ValueError(f"material {material!r}: profile table lacks columns {missing}")
    sd_cols = [f"{c}_sd" for c in bands]
    has_sd = all(c in frame.columns for c in sd_cols) and not frame[sd_cols].isna().all().all()
    thicknesses = sorted(float(t) for t in frame["thickness_mm"].unique())
    values, stderr, disagreeing, t_sd, x_ref = [], [], [], [], None
    for t in thicknesses:
        part = frame[frame["thickness_mm"] == t].sort_values("x_mm")
        x = part["x_mm"].to_numpy(dtype=np.float64)
        if x_ref is None:
            x_ref = x
        elif x.shape != x_ref.shape or not np.allclose(x, x_ref, atol=1e-6):
            raise ValueError(f"material {material!r}, thickness {t} mm: pixel grid differs between thicknesses")
        values.append(part[list(bands)].to_numpy(dtype=np.float64).T)
        if has_sd:
            stderr.append(part[sd_cols].to_numpy(dtype=np.float64).T)
        disagreeing.append(_disagreeing_of(material, part, bands))
        t_sd.append(_thickness_sd_of(material, t, part))
    return Profiles(
        material=material,
        thickness_mm=tuple(thicknesses),
        x_mm=np.asarray(x_ref),
        values=np.stack(values),
        stderr=np.stack(stderr) if has_sd else None,
        bands=bands,
        disagreeing=tuple(disagreeing),
        thickness_sd_mm=tuple(t_sd) if any(np.isfinite(t_sd)) else (),
    )


def read_profiles_csv(path: str | Path, material: str) -> Profiles:
    """Read one material's ``profiles.csv`` (its bands from its header); refuse an unreadable table or NaN or
    infinite values, naming
    the file."""
    try:
        frame = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a readable profile table ({exc})") from None
    bands = _bands_of(frame)
    if not bands:
        raise ValueError(
            f"{path}: profile table of {material} has no band columns (header {list(map(str, frame.columns))})"
        )
    values = frame[[c for c in ("thickness_mm", "x_mm", *bands) if c in frame.columns]]
    if not np.isfinite(values.apply(pd.to_numeric, errors="coerce").to_numpy(float)).all():
        raise ValueError(f"{path}: profile of {material} holds NaN, infinite or non-numeric values")
    try:
        return profiles_from_frame(material, frame, bands)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
