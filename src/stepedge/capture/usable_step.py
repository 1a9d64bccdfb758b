"""Whether a user-given profile can carry a measurement at all: positions in millimetres, sampled at least
as finely as the record's pixels, a step between its plateaus, and uncertainties smaller than the step.

Captures of one sample that agree with each other pass the agreement check whatever they hold, and the fit
then reports only a status: a flat file, a ramp of three points, positions in micrometres or an ``_sd``
column in percent are caught here instead, naming the file and what to do."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from stepedge.config import DEFAULT_BANDS, RecordGeometry

__all__ = ["MAX_SPACING_PX", "check_position_units", "check_sampling", "no_step_reason", "check_uncertainty_scale"]

#: Coarsest median spacing of a profile's positions accepted, in record pixels: a coarser profile
#: (three points across the record) is a ramp of straight lines, whatever the sample did.
MAX_SPACING_PX = 2.0


def check_position_units(x_mm: np.ndarray, record: RecordGeometry, source: str = "") -> None:
    """Refuse positions that span a hundred record widths or more, with the hint that they are in
    micrometres when a thousandth of them would span the record (a micrometre profile otherwise covers
    the record with its few central samples and passes as a shifted edge)."""
    x = np.asarray(x_mm, float)
    span = float(x[-1] - x[0])
    if span < 100 * record.width_mm:
        return
    where = f"{source}: " if source else ""
    hint = (
        f"; they look like micrometres: divide x_mm by 1000 (the record spans {record.width_mm:g} mm)"
        if 0.5 * record.width_mm <= span / 1000 <= 100 * record.width_mm
        else ""
    )
    raise ValueError(
        f"{where}positions x_mm span {span:g} mm, {span / record.width_mm:.0f} times the record's width "
        f"(setup.record.width_mm {record.width_mm:g}): x_mm must be in millimetres{hint}"
    )


def check_sampling(x_mm: np.ndarray, record: RecordGeometry, source: str = "") -> None:
    """Refuse a profile whose positions are more than :data:`MAX_SPACING_PX` record pixels apart (median):
    interpolated onto the record, it is a ramp of straight lines that no sample makes."""
    x = np.asarray(x_mm, float)
    inside = x[(x >= -record.width_mm / 2) & (x <= record.width_mm / 2)]
    spacing = float(np.median(np.diff(x)))
    if spacing <= MAX_SPACING_PX * record.pixel_mm:
        return
    where = f"{source}: " if source else ""
    raise ValueError(
        f"{where}{x.size} positions, {inside.size} of them on the record, {spacing:g} mm apart: coarser than "
        f"{MAX_SPACING_PX:g} of the record's pixels ({record.pixel_mm:g} mm; setup.record.pixels "
        f"{record.pixels} over {record.width_mm:g} mm), so the profile cannot show the edge's shape; give it "
        "at the camera's resolution"
    )


def no_step_reason(contrast: np.ndarray, contrast_se: np.ndarray, channels: Sequence[str] = DEFAULT_BANDS) -> str:
    """Why a profile whose edge could not be placed shows no usable step: its plateaus' contrast per channel
    (bright minus dark) against its standard error."""
    parts = ", ".join(f"{c} {d:+.3g} (se {s:.2g})" for c, d, s in zip(channels, contrast, contrast_se))
    return (
        f"no step at the edge: the plateaus differ by {parts}, too little to place the edge (a flat profile, "
        "a sample too opaque to show the reflectors, or the profile of something else?)"
    )


def check_uncertainty_scale(
    values: np.ndarray, stderr: np.ndarray | None, source: str = "", channels: Sequence[str] = DEFAULT_BANDS
) -> None:
    """Refuse ``<band>_sd`` columns whose median exceeds the whole range of the profile's values (every
    channel, every pixel): no step is measurable under them, and every capture agrees with every other (an
    uncertainty in percent, or another column's numbers)."""
    if stderr is None:
        return
    v = np.asarray(values, float)
    span = float(v.max() - v.min())
    median = np.median(np.asarray(stderr, float), axis=0)
    big = [(c, float(m)) for c, m in zip(channels, median) if m > span]
    if not big:
        return
    where = f"{source}: " if source else ""
    listed = ", ".join(f"{c}_sd {m:.3g}" for c, m in big)
    raise ValueError(
        f"{where}the uncertainties ({listed}, median) exceed the profile's whole range of values ({span:.3g}): "
        "no step is measurable under them; give the standard error of each value as a reflectance factor "
        "(not in percent), or leave the _sd columns out"
    )
