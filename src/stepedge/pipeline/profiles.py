"""Rule extract_profiles (paper Sect. 4, 5.5): one material's combined edge profiles and QA plots."""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stepedge.capture.combine import check_capture_agreement, combine_captures, material_profiles
from stepedge.capture.profile import (
    CombinedProfile,
    ExtractedProfile,
    check_profile_levels,
    extract_profile_from_file,
    stack_band_profiles,
)
from stepedge.config import Config, band_names, load_config
from stepedge.formats.calibration_json import read_calibration_json, read_flat_field_npz, reflectance_scale
from stepedge.formats.profiles_csv import write_profiles_csv
from stepedge.formats.sheets import load_profile_sheet, load_sample_sheet
from stepedge.io import atomic_output
from stepedge.pipeline.stage import Rule
from stepedge.plots.common import save_figure
from stepedge.plots.profiles import figure_profile_qa

__all__ = ["extract_material_stage"]

log = logging.getLogger(__name__)


def _band_captures(
    group: Sequence[Any],
    material: str,
    t: float,
    config: Config,
    scale: Any,
    flat: np.ndarray | None,
    qa_dir: Path,
    sheet_path: Path,
) -> ExtractedProfile:
    """One capture of monochrome raws, one per band: each band's profile on its own, with its QA plot."""
    rec, bands = config.setup.record, band_names(config.bands)
    parts = []
    for r in group:
        c = bands.index(r.band)
        try:
            part = extract_profile_from_file(
                r.path,
                scale=scale.channel(c),
                record=rec,
                settings=config.profile,
                bands=[r.band],
                flat_relative=None if flat is None else flat[..., c : c + 1],
            )
            check_profile_levels(part.values, rec, source=f"{r.path}", channels=[r.band])
        except ValueError as exc:
            raise ValueError(f"{sheet_path}: row {r.line}: band {r.band}: {exc}") from None
        save_figure(
            figure_profile_qa(
                part,
                title=f"{material}, t = {t:g} mm, capture {r.capture}, band {r.band} ({Path(r.path).name})",
                channels=[r.band],
            ),
            qa_dir / f"t{t:g}mm_capture-{r.capture}_band-{r.band}.png",
            dpi=80,
        )
        parts.append(part)
    return stack_band_profiles(parts)


def _raw_capture(
    row: Any,
    material: str,
    t: float,
    config: Config,
    scale: Any,
    flat: np.ndarray | None,
    qa_dir: Path,
    sheet_path: Path,
) -> ExtractedProfile:
    """One colour raw capture's profile, with its QA plot."""
    rec, bands = config.setup.record, band_names(config.bands)
    prof = extract_profile_from_file(
        row.path, scale=scale, record=rec, settings=config.profile, flat_relative=flat, bands=bands
    )
    check_profile_levels(prof.values, rec, source=f"{sheet_path}: row {row.line}: {row.path}")
    if prof.edge is not None and prof.edge.polarity < 0:
        log.info("%s: the dark side is at larger image x; the crop is mirrored so that it lies at x < 0", row.path)
    save_figure(
        figure_profile_qa(
            prof, title=f"{material}, t = {t:g} mm, capture {row.capture} ({Path(row.path).name})", channels=bands
        ),
        qa_dir / f"t{t:g}mm_capture-{row.capture}.png",
        dpi=80,
    )
    return prof


def _user_capture(up: Any, row: Any, config: Config) -> ExtractedProfile:
    """A user-given profile file as a capture: the file's own uncertainty when it has one; otherwise the
    noise is estimated from the profile itself (combine_captures)."""
    for note in up.warnings:
        log.warning("%s", note)
    se = up.stderr if up.stderr is not None else np.zeros_like(up.values)
    return ExtractedProfile(
        x_mm=config.setup.record.x_mm(),
        values=up.values,
        stderr=se,
        edge=None,
        pixel_pitch_um=float("nan"),
        source=str(row.path),
    )


def _combined(
    extracted: list[ExtractedProfile], t: float, config: Config, label: str, captures: Sequence[Any]
) -> CombinedProfile:
    """The captures of one thickness checked for agreement and combined; channels whose captures
    disagreed (``profile.capture_agreement.mode: warn``) are named for the fit's status."""
    bands = band_names(config.bands)
    agreement = check_capture_agreement(
        extracted, config.profile.capture_agreement, label=label, captures=list(captures), channels=bands
    )
    merged = combine_captures(extracted, t, sd=config.profile.sd, smoothing_px=config.profile.sd_smoothing_px)
    if agreement is not None:  # combined anyway (mode: warn): the fit's status says so
        worst = agreement.chi2.max(axis=0)
        merged = dataclasses.replace(
            merged,
            disagreeing=tuple(
                ch for ch, v in zip(bands, worst, strict=True) if v > config.profile.capture_agreement.max_chi2
            ),
        )
    return merged


def extract_material_stage(rule: Rule) -> None:
    """Profiles of one material: every capture extracted (raw input) or checked and put on the record grid
    (profile input), a QA plot per raw capture, the captures of each thickness checked for agreement
    (:func:`stepedge.capture.combine.check_capture_agreement`) and combined.

    ``rule``: input ``captures``, ``calibration`` and ``flat_field`` (raw input); output ``profiles``,
    ``qa`` (a directory); params ``config``; wildcard ``material``."""
    config = load_config(rule.params["config"])
    material = rule.wildcards["material"]
    calibration_json, flat_field_npz = rule.path("calibration"), rule.path("flat_field")
    if config.samples_path is None:
        raise ValueError("samples: no sample sheet configured")
    rec = config.setup.record
    bands = band_names(config.bands)
    combined: list[CombinedProfile] = []
    with atomic_output(rule.output["qa"]) as qa_tmp:  # the QA plots and the profiles appear together or not at all
        qa_tmp.mkdir()
        if config.sample_input == "profiles":
            sheet, user_profiles = load_profile_sheet(config.samples_path, config.materials, record=rec, channels=bands)
            by_row = dict(zip(sheet.rows, user_profiles))
        else:
            sheet = load_sample_sheet(config.samples_path, config.materials, bands=bands)
            if calibration_json is None:
                raise ValueError("raw captures need a calibration (calibration_sheet)")
            scale = reflectance_scale(read_calibration_json(calibration_json), bands)
            flat = read_flat_field_npz(flat_field_npz) if flat_field_npz else None
        samples = [(m, t) for m, t in sheet.samples() if m == material]
        if not samples:
            raise ValueError(f"{sheet.path}: no rows for material {material!r}")
        for _, t in samples:
            extracted = []
            groups = sheet.capture_groups(material, t)
            for group in groups:
                row = group[0]
                if row.band is not None:
                    extracted.append(_band_captures(group, material, t, config, scale, flat, qa_tmp, sheet.path))
                elif config.sample_input == "profiles":
                    extracted.append(_user_capture(by_row[row], row, config))
                else:
                    extracted.append(_raw_capture(row, material, t, config, scale, flat, qa_tmp, sheet.path))
            combined.append(
                _combined(
                    extracted, t, config, f"{sheet.path}: {material}, t = {t:g} mm", [g[0].capture for g in groups]
                )
            )
        if not all(np.isfinite(c.values).all() for c in combined):
            raise ValueError(f"{material}: extracted profile holds non-finite values")
        prof = material_profiles(material, combined, bands)
        t_sd = [sheet.thickness_sd_mm(material, t) for t in prof.thickness_mm]
        if any(v is not None for v in t_sd):  # the sheet's thickness sds travel with the profiles
            prof = dataclasses.replace(prof, thickness_sd_mm=tuple(float("nan") if v is None else v for v in t_sd))
        with atomic_output(rule.output["profiles"]) as tmp:
            write_profiles_csv(tmp, prof)
