"""Table 1 in the paper's layout: ``results/table1.{csv,md}``, ``table1_free_g.csv`` and
``runner_up.csv``.

The CSV is long (one row per material and channel) in the layout of the paper's ``table1-vero.csv``;
the Markdown is the paper's wide Table 1, flagged channels in bold with their fit error N/A, followed
by where the numbers come from (:class:`stepedge.provenance.Provenance`) when it is given. The CSV
stays a plain table (one header line, no comments) that pandas and spreadsheets read as it is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from stepedge.config import DEFAULT_BANDS
from stepedge.fit.blur import blur_estimate_of
from stepedge.fit.chi2 import QUANTITIES, quantity_values
from stepedge.fit.measurement import ChannelFit, MeasurementResult
from stepedge.fit.results import g_constraint
from stepedge.provenance import Provenance

#: Status reasons that come with a thickness suggestion (Sect. 6: a thinner or thicker sample).
FLAT_REASONS = ("flat_mu", "flat_coalbedo")

__all__ = [
    "Which",
    "FLAT_REASONS",
    "STATUS_TEXT",
    "BANDS_NOTE",
    "bands_note",
    "channels_of",
    "fits_of",
    "fits_by_material",
    "provenance_markdown",
    "results_frame",
    "runner_up_frame",
    "table1_markdown",
    "write_results_csv",
    "write_results_markdown",
    "write_runner_up_csv",
    "read_results_csv",
]

Which = Literal["constrained", "free"]

#: What the channels are, said with every export: the coefficients belong to the camera's bands.
BANDS_NOTE = (
    "R, G and B are the measuring camera's own colour bands (its raw channels, through the "
    "calibration's neutral-patch gain), not sRGB or any standard RGB: a renderer working in sRGB "
    "primaries or spectrally reads these numbers as if they were its own, which shifts the hue of "
    "saturated materials. Render each band as a grey medium and combine the images with the camera's "
    "colour matrix, or measure with a camera whose bands match the renderer's."
)


def bands_note(channels: Sequence[str]) -> str:
    """What the channels are: :data:`BANDS_NOTE` for the camera's R, G, B; for other bands (config
    ``bands``) their names, each a band of its own to be rendered as a grey medium."""
    channels = tuple(channels)
    if channels == DEFAULT_BANDS:
        return BANDS_NOTE
    return (
        f"{len(channels)} band(s) {', '.join(channels)} as named in the config's bands, each measured on its "
        "own: render each band as a grey medium (or, with the bands' centre wavelengths, use the spectra "
        "of the Mitsuba export in a spectral variant)."
    )


def channels_of(result: MeasurementResult, which: Which = "constrained") -> tuple[str, ...]:
    """The channels of a result's fits, in order of first appearance."""
    return tuple(dict.fromkeys(f.channel for f in fits_of(result, which)))


def fits_of(result: MeasurementResult, which: Which) -> tuple[ChannelFit, ...]:
    """The constrained or the free fits of a result."""
    if which not in ("constrained", "free"):
        raise ValueError(f"which must be 'constrained' or 'free', got {which!r}")
    return result.constrained if which == "constrained" else result.free


def fits_by_material(
    result: MeasurementResult, which: Which, scene_unit_mm: float, renderer: str
) -> dict[str, list[ChannelFit]]:
    """The fits of each material (channel order), for a renderer's media: one g per material, since a
    homogeneous medium takes one Henyey-Greenstein g.

    Raises
    ------
    ValueError
        A scene unit that is not a positive number, or a material whose channels have different g
        (export the constrained fits).
    """
    if not (scene_unit_mm > 0 and math.isfinite(scene_unit_mm)):
        raise ValueError(f"export.scene_unit_mm must be positive, got {scene_unit_mm}")
    by_mat: dict[str, list[ChannelFit]] = {}
    for f in fits_of(result, which):
        by_mat.setdefault(f.material, []).append(f)
    for mat, fits in by_mat.items():
        gs = {f.medium.g for f in fits}
        if len(gs) != 1:
            raise ValueError(
                f"material {mat!r}: channels have different g {sorted(gs)}; {renderer}'s "
                "homogeneous medium takes one HG g (export the constrained fits)"
            )
    return by_mat


def results_frame(
    result: MeasurementResult, which: Which = "constrained", codes: Mapping[str, str] | None = None
) -> pd.DataFrame:
    """Long table in the layout of ``table1-vero.csv`` (one row per material and channel).

    Columns: material, code, channel, mu_per_mm, alpha, g, fit_error, flagged, gamma,
    suggested_thickness_mm (a channel with a flat reason only), then status (``ok`` or the reasons,
    ``;``-separated), confidence, and for every quantity of :data:`stepedge.fit.chi2.QUANTITIES`
    (mu_per_mm, alpha, g, mu_a_per_mm, mu_s_per_mm, mu_s_reduced_per_mm) ``<name>_lo``, ``<name>_hi``
    and ``<name>_refined``, the derived ones also ``<name>`` (of the grid record); chi2_reduced
    (the statistic over its degrees of freedom at the refined estimate), interval_method and
    dominant_uncertainty (the covariance term with the largest share of the estimate's uncertainty:
    ``noise``, ``dictionary``, ``thickness``, ``reflector_white``, ...). With g
    constrained (:func:`stepedge.fit.results.g_constraint`) no channel estimates g: ``g`` is the
    constrained value and ``g_lo``/``g_hi`` its selection interval on every row, and there is no
    ``g_refined`` (the free-g table and ``per_material`` keep it).
    """
    constrained = g_constraint(result, which) is not None
    codes = dict(codes or {})
    rows = []
    for f in fits_of(result, which):
        u = f.uncertainty
        grid = quantity_values(
            np.array(
                [
                    f.medium.g,
                    np.log(f.medium.mu_per_mm),
                    np.log(max(f.medium.alpha, 1e-12) / max(1 - f.medium.alpha, 1e-12)),
                ]
            )
        )
        ref = quantity_values(
            np.array(
                [
                    u.refined.g,
                    np.log(u.refined.mu_per_mm),
                    np.log(max(u.refined.alpha, 1e-12) / max(1 - u.refined.alpha, 1e-12)),
                ]
            )
        )
        row = {
            "material": f.material,
            "code": codes.get(f.material, f.material[:1].upper()),
            "channel": f.channel,
            "mu_per_mm": f.medium.mu_per_mm,
            "alpha": f.medium.alpha,
            "g": f.medium.g,
            "fit_error": f.fit_error,
            "flagged": f.flagged,
            "gamma": result.gamma,
            "suggested_thickness_mm": (
                f.flatness.suggested_thickness_mm if any(r in FLAT_REASONS for r in f.status) else None
            ),
            "status": ";".join(f.status),
            "confidence": u.confidence,
        }
        for q in QUANTITIES:
            if q not in row:
                row[q] = float(grid[q])
            row[f"{q}_lo"], row[f"{q}_hi"] = u.intervals[q].lo, u.intervals[q].hi
            if not (constrained and q == "g"):
                row[f"{q}_refined"] = float(ref[q])
        row["chi2_reduced"] = u.chi2_min / max(u.dof, 1)
        row["interval_method"] = u.method
        row["dominant_uncertainty"] = u.dominant
        rows.append(row)
    return pd.DataFrame(rows)


def runner_up_frame(result: MeasurementResult, which: Which = "constrained") -> pd.DataFrame:
    """The best records of every fit, rank 1 first (columns material, channel, rank, mu_per_mm,
    alpha, g, distance)."""
    rows = [
        {
            "material": f.material,
            "channel": f.channel,
            "rank": k + 1,
            "mu_per_mm": r.medium.mu_per_mm,
            "alpha": r.medium.alpha,
            "g": r.medium.g,
            "distance": r.distance,
        }
        for f in fits_of(result, which)
        for k, r in enumerate(f.runner_up)
    ]
    return pd.DataFrame(rows)


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def table1_markdown(
    result: MeasurementResult,
    which: Which = "constrained",
    codes: Mapping[str, str] | None = None,
    provenance: Provenance | None = None,
) -> str:
    """Markdown table laid out like the paper's Table 1; flagged channels in bold, their fit error N/A;
    the channels' bands (:data:`BANDS_NOTE`) and, when given, the provenance below it."""
    df = results_frame(result, which, codes)
    chans = list(dict.fromkeys(df["channel"]))
    head = (
        ["Material"]
        + [f"mu [1/mm] {c}" for c in chans]
        + [f"alpha {c}" for c in chans]
        + [f"Fit error {c}" for c in chans]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for mat in dict.fromkeys(df["material"]):
        part = df[df["material"] == mat].set_index("channel")
        code = part["code"].iloc[0]

        def cell(c: str, col: str) -> str:
            if c not in part.index:
                return ""
            r = part.loc[c]
            if col == "fit_error" and r["flagged"]:
                return "N/A"
            text = _fmt(float(r[col]))
            return f"**{text}**" if r["flagged"] else text

        cells = (
            [f"{mat} ({code})"]
            + [cell(c, "mu_per_mm") for c in chans]
            + [cell(c, "alpha") for c in chans]
            + [cell(c, "fit_error") for c in chans]
        )
        lines.append("| " + " | ".join(cells) + " |")
    conf = f"{100 * result.confidence:g} %"
    gc = g_constraint(result, which)
    lines += ["", _caption(result, df, which, conf)]
    g_col = [] if gc is not None else ["g"]
    lines += [
        "",
        f"Refined estimates and {conf} intervals [lo, hi] (the interval statistic of stepedge.fit.intervals"
        + ("; mu and alpha over the g consistent with the data, above" if gc is not None else "")
        + "):",
        "",
        "| Material | ch | mu [1/mm] | alpha | "
        + "".join(f"{c} | " for c in g_col)
        + "mu_a [1/mm] | mu_s' [1/mm] | status | dominant uncertainty |",
        "|---|---|---|---|" + "---|" * len(g_col) + "---|---|---|---|",
    ]
    for _, r in df.iterrows():

        def iv(q: str) -> str:
            return f"{_fmt(r[q + '_refined'])} [{_fmt(r[q + '_lo'])}, {_fmt(r[q + '_hi'])}]"

        lines.append(
            f"| {r['material']} | {r['channel']} | {iv('mu_per_mm')} | {iv('alpha')} | "
            + "".join(f"{iv(c)} | " for c in g_col)
            + f"{iv('mu_a_per_mm')} | {iv('mu_s_reduced_per_mm')} | {r['status'].replace(';', ', ')} | "
            + f"{r['dominant_uncertainty'] or 'n/a'} |"
        )
    dominant = sorted({d for d in df["dominant_uncertainty"] if d})
    if dominant:
        lines += ["", "Dominant uncertainty (the term with the largest share of each estimate's uncertainty):"]
        lines += [f"- `{d}`: {UNCERTAINTY_TEXT.get(d, 'the setup parameter ' + d)}" for d in dominant]
    used = sorted({reason for st in df["status"] for reason in st.split(";") if reason != "ok"})
    if used:
        lines += ["", "Status:"] + [f"- `{reason}`: {STATUS_TEXT[reason]}" for reason in used]
    lines += ["", f"Channels: {bands_note(chans)}"]
    if provenance is not None:
        lines += ["", provenance_markdown(provenance).rstrip("\n")]
    return "\n".join(lines) + "\n"


def _gamma_interval(result: MeasurementResult) -> str:
    """`` +- sd (interval [lo, hi] at the confidence), propagated into every channel's intervals`` where
    gamma's sd is known."""
    sd = result.gamma_sd
    if not sd == sd:
        return ""
    from scipy import stats  # where used: planning a run imports this module

    z = float(stats.norm.ppf(0.5 + 0.5 * result.confidence))
    lo, hi = result.gamma - z * sd, result.gamma + z * sd
    return (
        f" +- {_fmt(sd)} ({_fmt(100 * result.confidence)} % interval [{_fmt(lo)}, {_fmt(hi)}], from the summed "
        "statistic's curvature; in every channel's intervals)"
    )


def _caption(result: MeasurementResult, df: pd.DataFrame, which: Which, conf: str) -> str:
    """The line under Table 1: the g the fits were made at (the constrained g and its selection
    interval once), gamma, lambda and the line spread."""
    gs = sorted(set(df["g"]))
    g_text = (
        f"g = {_fmt(gs[0])}" if len(gs) == 1 else ("g per material" if result.g_mode == "per_material" else "g free")
    )
    gc = g_constraint(result, which)
    if gc is not None:
        how = "Eq. 4 over every material and channel" if gc.mode == "select" else "fixed by fit.g.value"
        g_text = (
            f"g = {_fmt(gc.value)} ({how}; its selection interval, the g consistent with every material and "
            f"channel at {conf}: [{_fmt(gc.lo)}, {_fmt(gc.hi)}]; no channel estimates its own g)"
        )
    return (
        f"Constrained to {g_text}; gamma = {_fmt(result.gamma)}"
        f"{' (at an end of its search range)' if result.gamma_at_bound else ''}"
        f"{_gamma_interval(result)}, "
        f"lambda = {_fmt(result.lambda_)}; records blurred by the camera's line spread, sd "
        f"{_fmt(result.blur_sigma_mm)} mm{_blur_interval(result)} (fit.blur: {result.blur_mode}). Bold: a channel "
        "whose status is not ok (below)."
    )


def _blur_interval(result: MeasurementResult) -> str:
    """`` +- sd (interval [lo, hi] at the confidence, ...; in every channel's intervals)`` where the line
    spread has an uncertainty (measured, or searched: :func:`stepedge.fit.blur.blur_estimate`)."""
    est = blur_estimate_of(result)
    if est is None:
        return ""
    how = (
        "measured on the bare reflector's edges"
        if result.blur_mode == "measured"
        else "the summed statistic's profile interval"
    )
    return (
        f" +- {_fmt(est[0])} ({_fmt(100 * result.confidence)} % interval [{_fmt(est[1])}, "
        f"{_fmt(est[2])}] mm, {how}; in every channel's intervals where it is above 0)"
    )


def provenance_markdown(p: Provenance) -> str:
    """Where the numbers come from, as a Markdown section: software, command, digests, input files."""
    lines = ["## Provenance", "", "| | |", "|---|---|"]
    lines += [f"| {name} | {version} |" for name, version in p.software.items()]
    lines += [
        f"| command | `{p.command}` |",
        f"| config digest (SHA-256) | `{p.config_digest}` |",
        f"| dictionary setup digest | `{p.dictionary_digest}` |",
        f"| dictionary content SHA-256 | `{p.dictionary_content_sha256}` |",
        "",
        f"Input files ({len(p.inputs)}), SHA-256:",
        "",
        "| role | file | SHA-256 |",
        "|---|---|---|",
    ]
    lines += [f"| {f.role} | `{f.path}` | `{f.sha256}` |" for f in p.inputs]
    return "\n".join(lines) + "\n"


#: What each term of the interval statistic's covariance is, for Table 1's dominant uncertainty.
UNCERTAINTY_TEXT = {
    "noise": "the measured profiles' own noise: more captures or a longer exposure narrow the interval",
    "dictionary": "the dictionary's Monte Carlo error: more paths per record (render.paths_per_set) narrow it",
    "thickness": "the sample thickness's uncertainty (setup.uncertainty.thickness_mm, or the sheet's "
    "thickness_sd_mm): measure the thickness more precisely",
    "reflector_white": "the white reflector albedo's uncertainty (the calibration's standard error, or "
    "setup.uncertainty.reflector_white_albedo)",
    "reflector_black": "the black reflector albedo's uncertainty (the calibration's standard error, or "
    "setup.uncertainty.reflector_black_albedo)",
    "gel_thickness": "the gel layers' thickness uncertainty (setup.uncertainty.gel_thickness_mm)",
    "gel_ior": "the gel's refractive index uncertainty (setup.uncertainty.gel_ior)",
    "sample_ior": "the sample's refractive index uncertainty (setup.uncertainty.sample_ior)",
    "sample_roughness": "the sample surfaces' roughness uncertainty (setup.uncertainty.sample_roughness)",
    "gamma": "the global scale gamma's own uncertainty (Eq. 3)",
    "blur": "the camera's line spread's own uncertainty (fit.blur: measured on the bare reflector's edges, "
    "or searched)",
}


#: What each status reason means for a user of the numbers.
STATUS_TEXT = {
    "flat_mu": "the data cannot tell mu from its neighbours (the interval reaches mu times or over "
    "fit.flat.mu_factor); a thinner sample resolves an absorbing channel: suggested_thickness_mm is the one to "
    "print, from the set of the dictionary's thicknesses the sample plan would choose for this record "
    "(empty: no set of them resolves it; add thinner records, or fit a colour chart)",
    "flat_coalbedo": "the absorption mu_a = mu (1 - alpha) is not determined (the 1 - alpha interval reaches "
    "fit.flat.coalbedo_factor); use the interval, or measure a thicker sample",
    "interval_at_grid_edge": "the consistent region reaches the dictionary's edge: the truth may lie beyond "
    "it; extend the grid",
    "gamma_at_bound": "gamma landed on an end of its search range (fit.gamma.min/max): widen the range or "
    "check the calibration",
    "poor_fit": "the best fit is worse than the noise explains (a chi-square this large has a probability "
    "below fit.interval.poor_fit_p at its degrees of freedom): setup, calibration or sample differ from "
    "the virtual setup; the intervals are widened by the square root of chi-square over degrees of freedom",
    "captures_disagree": "the captures of a sample disagree beyond their noise",
    "from_chart": "the step edge alone left mu flat: the value and its intervals come from the colour chart's "
    "patches fitted together with the step edge (chart_sheet; the paper's Sect. 6), at the step edge's g",
    "not_refined": "the consistent region was too large to refine (fit.interval.max_cells): grid-step intervals",
}


def write_results_csv(
    result: MeasurementResult, path: str | Path, which: Which = "constrained", codes: Mapping[str, str] | None = None
) -> None:
    """Write :func:`results_frame` as CSV."""
    # explicit float_format: colour-science switches NumPy to legacy printing, which pandas would follow
    results_frame(result, which, codes).to_csv(path, index=False, float_format="%.10g")


def read_results_csv(path: str | Path) -> pd.DataFrame:
    """Read a Table 1 CSV written by :func:`write_results_csv`."""
    return pd.read_csv(path)


def write_results_markdown(
    result: MeasurementResult,
    path: str | Path,
    which: Which = "constrained",
    codes: Mapping[str, str] | None = None,
    provenance: Provenance | None = None,
) -> None:
    """Write :func:`table1_markdown`."""
    Path(path).write_text(table1_markdown(result, which, codes, provenance))


def write_runner_up_csv(result: MeasurementResult, path: str | Path, which: Which = "constrained") -> None:
    """Write :func:`runner_up_frame` as CSV."""
    runner_up_frame(result, which).to_csv(path, index=False, float_format="%.10g")
