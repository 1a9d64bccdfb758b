"""User-given profile files (``sample_input: profiles``): one CSV per capture with ``x_mm`` (or
``position_mm``) and one column of reflectance factors per band of the config's ``bands`` (``R``,
``G``, ``B`` by default), optionally each with its uncertainty ``<band>_sd``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from stepedge.config import DEFAULT_BANDS

__all__ = ["UserProfile", "read_user_profile_csv"]


@dataclass(frozen=True)
class UserProfile:
    """A user-given profile: positions (mm), ``values`` (sample, band) and, if the file has them, their
    per-pixel standard uncertainty ``stderr`` (the columns ``R_sd, G_sd, B_sd``: ``<band>_sd``)."""

    path: Path
    x_mm: np.ndarray = field(repr=False)
    values: np.ndarray = field(repr=False)
    stderr: np.ndarray | None = field(default=None, repr=False)


def read_user_profile_csv(path: str | Path, channels: Sequence[str] = DEFAULT_BANDS) -> UserProfile:
    """Read a user-given profile CSV: ``x_mm`` (or ``position_mm``), one column per band of ``channels``
    (``R``, ``G``, ``B`` by default) and optionally ``<band>_sd`` for every band (all or none), the
    per-pixel standard uncertainty of the values.

    Positions must be finite and strictly increasing, values finite, uncertainties finite and positive.

    Raises
    ------
    ValueError
        Naming the file, the row (line) and the problem.
    """
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{p}: is a directory, not a profile file: give the path of the CSV itself")
    if not p.is_file():
        raise ValueError(f"{p}: profile file does not exist")
    try:
        df = pd.read_csv(p)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: not a readable CSV ({exc})") from exc
    channels = tuple(channels)
    xcol = "x_mm" if "x_mm" in df.columns else ("position_mm" if "position_mm" in df.columns else None)
    missing = [c for c in channels if c not in df.columns]
    if xcol is None or missing:
        raise ValueError(
            f"{p}: row 1 (header): need columns x_mm (or position_mm), {', '.join(channels)} (one per "
            f"band of the config's bands); missing {missing or ['x_mm']}"
        )
    if len(df) < 2:
        raise ValueError(f"{p}: fewer than two profile rows")
    problems = []
    num = df[[xcol, *channels]].apply(pd.to_numeric, errors="coerce")
    bad = ~np.isfinite(num.to_numpy(float)).all(axis=1)
    for i in np.flatnonzero(bad)[:5]:
        problems.append(f"row {i + 2}: non-numeric or non-finite value")
    x = num[xcol].to_numpy(float)
    if not bad.any():
        nonincr = np.flatnonzero(np.diff(x) <= 0)
        for i in nonincr[:5]:
            problems.append(f"row {i + 3}: {xcol} {x[i + 1]:g} not greater than previous {x[i]:g}")
    sd_cols = [f"{c}_sd" for c in channels]
    present = [c for c in sd_cols if c in df.columns]
    sd = None
    if present and len(present) < len(sd_cols):
        problems.append(
            f"row 1 (header): the uncertainty columns come together: has {present}, lacks "
            f"{[c for c in sd_cols if c not in present]}"
        )
    elif present:
        sd = df[sd_cols].apply(pd.to_numeric, errors="coerce").to_numpy(float)
        bad_sd = ~(np.isfinite(sd) & (sd > 0)).all(axis=1)
        for i in np.flatnonzero(bad_sd)[:5]:
            problems.append(f"row {i + 2}: an uncertainty ({', '.join(sd_cols)}) is not a positive number")
    if problems:
        raise ValueError(f"{p}: " + "\n  ".join(problems))
    return UserProfile(p, x, num[list(channels)].to_numpy(float), sd)
