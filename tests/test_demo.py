"""The embedded demo end to end: raw captures -> calibration -> profiles -> fit, against known truth.

The demo captures were made from the virtual setup at the paper's Table 1 (resources/demo/), so the
pipeline's profiles must agree with the records they were made from within the camera's noise, and
its Table 1 must agree with the paper's.
"""

from __future__ import annotations

import base64
import csv
import json
import os
import re
import shutil
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import copy_workflow
from slurm.harness import copy_run

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
TABLE1 = REPO / "tests" / "data" / "paper" / "table1-vero.csv"
K_SIGMA = 4.0
#: Within this distance of the edge the camera's defocus (0.8 photosites) and the rectifying
#: resampling redistribute light between neighbouring pixels; there the test compares the integral.
EDGE_ZONE_MM = 0.5


def calibration_sigma(cal: dict, cam: dict, spacing_px: float, level: np.ndarray, channel: int) -> np.ndarray:
    """Standard error of a reflectance factor from the calibration's neutral-patch fit (gain, and offset
    when the calibration fits one):
    each patch mean carries the camera's Poisson noise averaged over its window (the calibration's
    patch_window_fraction of the patch spacing, squared), and the weighted linear fit propagates it to
    (measured - offset) / gain."""
    ref = np.asarray(cal["neutral_patches"]["reference_rgb"], float)[:, channel]
    meas = np.asarray(cal["neutral_patches"]["measured_rgb"], float)[:, channel]
    n_px = (cal["config"]["patch_window_fraction"] * spacing_px) ** 2
    photosites = (1.0, 2.0, 1.0)[channel]
    electrons_per_unit = (cam["white_level"] - cam["black_level"]) * cam["electrons_per_dn"] * photosites
    sigma = np.sqrt(np.maximum(meas, 1e-6) / electrons_per_unit / n_px)
    gain = cal["linearity"]["RGB"[channel]]["gain"]
    if cal["config"]["linearity_offset"] == "zero":  # through the origin: only the gain is uncertain
        var_gain = 1.0 / float((ref**2 / sigma**2).sum())
        return np.abs(level) * np.sqrt(var_gain) / gain
    x = np.column_stack([ref, np.ones_like(ref)])
    cov = np.linalg.inv(x.T @ (x / sigma[:, None] ** 2))  # [[var_gain, cov], [cov, var_offset]]
    var = cov[1, 1] + level**2 * cov[0, 0] + 2 * level * cov[0, 1]
    return np.sqrt(np.maximum(var, 0.0)) / gain


def flat_field_relative_sigma(demo: Path, cal: dict) -> np.ndarray:
    """Relative noise, per channel, of the smoothed flat-field map that every profile is divided by:
    the white paper's Poisson noise per developed pixel (one R or B photosite, two G photosites of the
    2 x 2 Bayer quad) averaged by the map's Gaussian smoothing (effective 4 pi sigma^2 pixels)."""
    cam = json.loads((demo / "truth_parameters.json").read_text())["camera"]
    paper_reflectance = 0.85  # flat_field_scene of scripts/make_demo_data.py
    electrons = (
        paper_reflectance
        * cam["exposure_dn"]
        * np.array(cam["channel_gain_rgb"])
        * cam["electrons_per_dn"]
        * np.array([1.0, 2.0, 1.0])
    )
    sigma_px = cal["flat_field"]["sigma_px"]
    return 1.0 / np.sqrt(electrons) / np.sqrt(4 * np.pi * sigma_px**2)


#: Bound on the largest |z| of a profile's ~150 residuals: their noise is estimated from a 21-pixel
#: pool (t distribution with ~20 degrees of freedom, whose 1e-5 two-sided quantile is about 6), for a
#: family-wise false alarm of about 5 % over 30 profiles.
MAX_Z_RESID = 6.0
#: Pixels at each end of a profile left out of the comparison (resampled from the crop's border).
CROP_BORDER_PX = 3
#: The extraction places the edge within this many pixels (its round-trip tests: <= 0.03 px); near
#: the edge the comparison allows that much lateral offset of the step.
EDGE_POSITION_TOL_PX = 0.1


def _pooled(sd: np.ndarray, width: int = 21) -> np.ndarray:
    """Per-pixel between-capture sd pooled over a running window (two captures give one degree of
    freedom per pixel; the pool gives ~width)."""
    kernel = np.ones(width) / width
    return np.sqrt(np.convolve(sd**2, kernel, mode="same") / np.convolve(np.ones_like(sd), kernel, mode="same"))


def profile_agreement(results: Path, demo: Path) -> dict[tuple[str, float, str], dict[str, float]]:
    """Compare each extracted profile with the record it was made from, in units of the camera noise.

    The noise has four parts: the captures' own (their between-capture spread) and the records'
    Monte Carlo noise that the camera's defocus smooths away, both independent per pixel, and the
    calibration's neutral-patch fit and the flat field, common to all pixels of a profile. (The
    records' own Monte Carlo error is not noise here: the captures were made from them.) Away from the edge:
    ``z_common``, the mean difference over the calibration and capture
    noise; ``mean_z2_resid`` and ``max_z_resid``, the pixel-to-pixel residual (after a common gain and
    offset) over the capture noise. Near the edge: ``z_edge``, the integral of the difference over
    its noise plus the step times EDGE_POSITION_TOL_PX (the camera's defocus and the resampling move
    light between neighbouring pixels but keep the integral)."""
    import yaml

    cal = json.loads((results / "calibration" / "calibration.json").read_text())
    cam = json.loads((demo / "truth_parameters.json").read_text())["camera"]
    sheet = yaml.safe_load((demo.parent.parent / "config" / "calibration.yaml").read_text())
    corners = np.asarray(sheet["checker_corners_px"], float)
    spacing_px = (corners[1, 0] - corners[0, 0]) / (cal["config"]["grid_cols"] - 1)
    ff_rel = flat_field_relative_sigma(demo, cal)
    truth = pd.read_csv(demo / "truth_profiles.csv")
    out = {}
    for material, part in truth.groupby("material"):
        prof = pd.read_csv(results / "materials" / material / "profiles.csv")
        for t, tp in part.groupby("thickness_mm"):
            pp = prof[np.isclose(prof["thickness_mm"], t)].sort_values("x_mm")
            tp = tp.sort_values("x_mm")
            x = pp["x_mm"].to_numpy()
            assert np.allclose(x, tp["x_mm"].to_numpy(), atol=1e-6)
            # the outermost pixels are resampled from the crop's own border: left out
            inner = np.abs(x) < np.abs(x).max() - CROP_BORDER_PX * (x[1] - x[0])
            far, edge = (np.abs(x) > EDGE_ZONE_MM) & inner, np.abs(x) <= EDGE_ZONE_MM
            for c, ch in enumerate("RGB"):
                a, b = pp[ch].to_numpy(), tp[ch].to_numpy()
                d = a - b
                capture = _pooled(
                    pp[f"{ch}_sd"].to_numpy()
                )  # the standard error of the captures' mean (profile.sd: sem)
                # the records carry Monte Carlo noise from pixel to pixel, which the camera's defocus
                # partly smooths away: count the records' pixel-scale roughness as noise too
                rough = b - np.convolve(np.pad(b, 1, mode="edge"), np.ones(3) / 3, mode="valid")
                capture = np.sqrt(capture**2 + _pooled(rough) ** 2)
                common = np.sqrt(calibration_sigma(cal, cam, spacing_px, b, c) ** 2 + (ff_rel[c] * b) ** 2)
                n_far = int(far.sum())
                z_common = abs(d[far].mean()) / np.sqrt(common[far].mean() ** 2 + (capture[far] ** 2).mean() / n_far)
                design = np.column_stack([b[far], np.ones(n_far)])
                resid = d[far] - design @ np.linalg.lstsq(design, d[far], rcond=None)[0]
                z_resid = resid / capture[far]
                step = abs(b[x > EDGE_ZONE_MM][:10].mean() - b[x < -EDGE_ZONE_MM][-10:].mean())
                sig_edge = np.sqrt((capture[edge] ** 2).sum() + common[edge].sum() ** 2)
                z_edge = abs(d[edge].sum()) / (K_SIGMA * sig_edge + step * EDGE_POSITION_TOL_PX) * K_SIGMA
                out[(material, float(t), ch)] = {
                    "z_common": float(z_common),
                    "mean_z2_resid": float((z_resid**2).mean()),
                    "max_z_resid": float(np.abs(z_resid).max()),
                    "z_edge": float(z_edge),
                }
    return out


def _grid_steps(values: list[float], a: float, b: float) -> int:
    return abs(int(np.argmin(np.abs(np.array(values) - a))) - int(np.argmin(np.abs(np.array(values) - b))))


#: What the demo run makes: Table 1 and the sample plan, in one invocation as ``scripts/run-demo.sh``
#: makes them before its report.
DEMO_TARGETS = ("results/table1.csv", "results/planning/plan.md")


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """The demo run (:data:`DEMO_TARGETS`); a test that changes its inputs changes a copy of it."""
    work = copy_workflow(tmp_path_factory.mktemp("demo"), extra=("resources",))
    res = subprocess.run(
        [SNAKEMAKE, "--cores", "2", *DEMO_TARGETS], cwd=work, capture_output=True, text=True, timeout=1800
    )
    assert res.returncode == 0, res.stdout[-5000:] + res.stderr[-5000:]
    return work


@pytest.mark.slow
def test_profiles_agree_with_the_records_they_were_made_from(demo_run):
    stats = profile_agreement(demo_run / "results", demo_run / "resources" / "demo")
    assert len(stats) == 5 * 2 * 3
    for key, s in stats.items():
        assert s["z_common"] < K_SIGMA, (key, s)
        assert s["mean_z2_resid"] < 2.0, (key, s)  # chi-square / 158 dof: 1 +- 0.11
        assert s["max_z_resid"] < MAX_Z_RESID, (key, s)
        assert s["z_edge"] < K_SIGMA, (key, s)


@pytest.mark.slow
def test_table1_matches_the_paper(demo_run):
    """The demo's captures were made at the paper's Table 1: each channel's record is within one grid
    step of it, and its intervals hold it (at least the stated share less two binomial standard
    errors of the channels); a channel the paper could tell apart is neither a poor fit nor on gamma's
    bound (the virtual setup explains its own captures), and one it could not is flagged flat or
    recovered."""
    import yaml

    from stepedge.formats.results_json import read_results_json

    grid = yaml.safe_load((demo_run / "config" / "config.yaml").read_text())["grid"]
    with open(demo_run / "results" / "table1.csv") as fh:
        ours = {(r["material"], r["channel"]): r for r in csv.DictReader(fh)}
    with open(TABLE1) as fh:
        paper = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    result = read_results_json(demo_run / "results" / "table1.json")
    fits = {(f.material, f.channel): f for f in result.constrained}
    assert len(paper) == 15
    inside = []
    for r in paper:
        o, f = ours[(r["material"], r["channel"])], fits[(r["material"], r["channel"])]
        mu, alpha = float(r["mu_per_mm"]), float(r["alpha"])
        ok = (
            _grid_steps(grid["mu_per_mm"], float(o["mu_per_mm"]), mu) <= 1
            and _grid_steps(grid["alpha"], float(o["alpha"]), alpha) <= 1
        )
        assert float(o["g"]) == pytest.approx(float(r["g"])), (r, o)
        iv = f.uncertainty.intervals
        inside.append(
            all(iv[q].lo * (1 - 1e-9) <= v <= iv[q].hi * (1 + 1e-9) for q, v in (("mu_per_mm", mu), ("alpha", alpha)))
        )
        if r["flagged"] == "false":
            assert ok, (r, o)  # within one grid step
            assert not {"poor_fit", "gamma_at_bound"} & set(f.status), (r, f.status)
        else:
            # a channel the paper could not discriminate is flagged flat, or else recovered within one step
            assert "flat_mu" in f.status or ok, (r, f.status)
    confidence = result.confidence
    assert np.mean(inside) >= confidence - 2 * np.sqrt(confidence * (1 - confidence) / len(inside)), inside


@pytest.mark.slow
def test_the_line_spread_is_the_one_between_truth_and_profiles(demo_run):
    """The line spread the fit used (fit.blur: measured, the calibration's with the profile stage's
    resampling and binning) is the Gaussian that best maps the records the captures were made from
    onto the extracted profiles, fitted here independently at the channels with sharp edges (least
    squares within half a millimetre of the edge)."""
    from scipy.ndimage import gaussian_filter1d

    from stepedge.formats.results_json import read_results_json

    chosen = read_results_json(demo_run / "results" / "table1.json").blur_sigma_mm
    truth = pd.read_csv(demo_run / "resources" / "demo" / "truth_profiles.csv")
    sigmas_px = np.arange(0.0, 2.0001, 0.05)
    cost = np.zeros(sigmas_px.size)
    dx = None
    for material in ("Yellow", "Magenta", "PureWhite"):
        prof = pd.read_csv(demo_run / "results" / "materials" / material / "profiles.csv")
        for t in (0.5, 1.0):
            p = prof[prof.thickness_mm == t].sort_values("x_mm")
            x = p["x_mm"].to_numpy()
            dx = float(x[1] - x[0])
            near = np.abs(x) < 0.5
            for ch in "RGB":
                a = truth[(truth.material == material) & (truth.thickness_mm == t)][ch].to_numpy()
                for i, s in enumerate(sigmas_px):
                    b = gaussian_filter1d(a, s, mode="nearest") if s > 0 else a
                    cost[i] += float((((p[ch].to_numpy() - b) / p[f"{ch}_sd"].to_numpy())[near] ** 2).sum())
    independent = float(sigmas_px[int(np.argmin(cost))]) * dx
    assert abs(chosen - independent) <= 0.005, (chosen, independent)


@pytest.mark.slow
def test_rerunning_one_material_reextracts_only_it(demo_run, tmp_path):
    work = copy_run(demo_run, tmp_path / "demo")
    # a new photograph of one PureWhite sample (Snakemake compares contents, so a touch is not enough)
    captures = work / "resources" / "demo" / "captures"
    shutil.copyfile(captures / "PureWhite_t0.5mm_2.dng", captures / "PureWhite_t0.5mm_1.dng")
    res = subprocess.run(
        [
            SNAKEMAKE,
            "results/materials/PureWhite/profiles.csv",
            "results/materials/Cyan/profiles.csv",
            "-n",
            "--quiet",
            "rules",
        ],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    counts = {
        line.split()[0]: int(line.split()[1])
        for line in res.stdout.splitlines()
        if len(line.split()) == 2 and line.split()[1].isdigit()
    }
    assert counts.get("extract_profiles") == 1, res.stdout
    assert set(counts) <= {"extract_profiles", "total"}, res.stdout


@pytest.fixture(scope="module")
def demo_report(demo_run):
    """The demo's ``snakemake --report``: results/report.html, of Table 1 and the sample plan (built
    first, by :func:`demo_run`, as ``scripts/run-demo.sh`` does)."""
    args = [SNAKEMAKE, *DEMO_TARGETS, "--report", "results/report.html"]
    res = subprocess.run(args, cwd=demo_run, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return demo_run / "results" / "report.html"


@pytest.mark.slow
def test_report_gathers_the_figures(demo_report):
    html = demo_report.read_text(errors="replace")
    for name in (
        "fig8_gamma.png",
        "fig9_best_fit.png",
        "fig10_distance_maps.png",
        "fig6_flat_field.png",
        "table1.csv",
        "plan.md",
        "fig_discriminability.png",
    ):
        assert name in html, name


#: What a report() of the workflow shows as a picture (the report's own viewer: svg, png, jpeg).
FIGURE_SUFFIXES = (".png", ".svg", ".jpg", ".jpeg")
#: Where the browser test leaves its screenshot of the report (CI keeps only the log, which prints it).
SCREENSHOT = REPO / "results" / "test-artifacts" / "report.png"


def declared_report_figures(work: Path) -> set[str]:
    """Every figure on disk in ``work`` that a ``report(...)`` of the workflow's rules declares: the
    declared paths with their wildcards as globs (a ``directory(...)`` stands for its pictures)."""
    declared = re.findall(
        r'report\(\s*(directory\(\s*)?"([^"]+)"',
        "\n".join(p.read_text() for p in sorted((work / "workflow" / "rules").glob("*.smk"))),
    )
    assert declared, "no report(...) found in workflow/rules/*.smk"
    out = set()
    for is_dir, path in declared:
        pattern = re.sub(r"\{[^}]+\}", "*", path) + ("/*" if is_dir else "")
        out |= {str(p.relative_to(work)) for p in work.glob(pattern) if p.suffix.lower() in FIGURE_SUFFIXES}
    return out


def report_variable(html: str, name: str):
    """The JSON value of ``var <name> = ...;`` in the report's <script id="<name>">."""
    m = re.search(rf'<script id="{name}">\s*var \w+ = (.*?);\s*</script>', html, re.S)
    assert m, f"the report has no <script id={name!r}>: has Snakemake's report template changed?"
    return json.loads(m.group(1))


def png_size(data: bytes) -> tuple[int, int]:
    """Width and height of a whole PNG: every chunk's CRC checked up to IEND (Chromium draws a
    truncated PNG as far as it goes, at its full size, without an error)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR", "not a PNG"
    pos, kind = 8, b""
    while kind != b"IEND":
        assert pos + 12 <= len(data), "the PNG ends before its IEND chunk"
        n, kind = int.from_bytes(data[pos : pos + 4], "big"), data[pos + 4 : pos + 8]
        assert pos + 12 + n <= len(data), f"the PNG ends inside its {kind!r} chunk"
        crc = int.from_bytes(data[pos + 8 + n : pos + 12 + n], "big")
        assert zlib.crc32(data[pos + 4 : pos + 8 + n]) == crc, f"the PNG's {kind!r} chunk at {pos} is corrupt"
        pos += 12 + n
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


#: Opens one result the way its eye button does (``app`` is the report's React app), waits until
#: React has drawn it and the browser has decoded the picture, and says what the page shows.
SHOW_FIGURE_JS = """(async (path) => {
  const uri = results[path].data_uri;
  app.setView({content: "img", contentPath: uri, resultPath: path});
  for (let i = 0; i < 200; i++) {
    const img = [...document.images].find(im => im.getAttribute("src") === uri);
    if (img) {
      try { await img.decode(); } catch (err) { return {error: String(err)}; }
      const box = img.getBoundingClientRect();
      return {width: img.naturalWidth, height: img.naturalHeight, shownWidth: box.width, shownHeight: box.height};
    }
    await new Promise(r => setTimeout(r, 25));
  }
  return {error: "the report drew no <img> for it within 5 s"};
})"""

#: Opens a result's information in the side bar (a click on it in its category) and returns the
#: side bar's visible text.
SHOW_INFO_JS = """(async (path) => {
  app.showResultInfo(path);
  await new Promise(r => setTimeout(r, 300));
  const pre = [...document.querySelectorAll("pre")].filter(p => p.getBoundingClientRect().height > 0);
  return {text: document.querySelector("#app").innerText, literal: pre.map(p => p.innerText).join("\\n")};
})"""


@pytest.mark.slow
def test_report_in_a_browser_shows_every_figure_and_table1(demo_report, demo_run):
    """The report as a reader sees it, in a real headless Chromium: every figure a report() of the
    workflow declares is in it, byte for byte the file, and the report's own viewer draws it at the
    PNG's size; Table 1's rows are visible in the side bar of results/table1.md; no script error.
    A screenshot (Table 1 beside a figure) goes to results/test-artifacts/report.png."""
    from headless_browser import Browser, BrowserError, find_chromium

    html = demo_report.read_text()
    results = report_variable(html, "results")
    expected = declared_report_figures(demo_run)
    assert len(expected) >= 5 * 6 + 3, sorted(
        expected
    )  # per material fig9, fig10, 4 QA pictures; fig6, fig8, linearity
    shown = {p for p, r in results.items() if r["mime_type"].startswith("image/")}
    assert shown == expected, (
        f"missing from the report: {sorted(expected - shown)}; not declared: {sorted(shown - expected)}"
    )
    sizes = {}
    for path in sorted(expected):
        data = base64.b64decode(results[path]["data_uri"].split(",", 1)[1])
        assert data == (demo_run / path).read_bytes(), f"{path}: the report's copy differs from the file"
        try:
            sizes[path] = png_size(data)
        except AssertionError as exc:
            raise AssertionError(f"{path}: {exc}") from None

    chromium = find_chromium()
    if chromium is None:
        message = (
            "no Chromium to open the report in: scripts/bootstrap.sh installs Debian's chromium "
            "(apt-get install chromium fonts-liberation), or set CHROMIUM to one"
        )
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    try:
        browser = Browser(chromium)
    except BrowserError as exc:
        pytest.fail(f"Chromium ({chromium}) did not start: {exc}")
    with browser:
        browser.open(demo_report.resolve().as_uri())
        assert browser.evaluate("typeof app") == "object", "the report's React app did not start"
        menu = browser.evaluate('document.querySelector("#app").innerText')
        for category in report_variable(html, "categories"):
            assert category in menu, f"category {category!r} not in the report's menu:\n{menu[:2000]}"
        problems = []
        for path in sorted(expected):
            got = browser.evaluate(f"{SHOW_FIGURE_JS}({json.dumps(path)})")
            if "error" in got:
                problems.append(f"{path}: {got['error']}")
            elif (got["width"], got["height"]) != sizes[path] or got["shownWidth"] <= 0 or got["shownHeight"] <= 0:
                problems.append(f"{path}: drawn {got}, the PNG is {sizes[path]}")
        assert not problems, "figures the report does not show:\n" + "\n".join(problems)
        browser.evaluate(f"{SHOW_FIGURE_JS}({json.dumps('results/materials/Cyan/fig9_best_fit.png')})")
        info = browser.evaluate(f"{SHOW_INFO_JS}({json.dumps('results/table1.md')})")
        shot = browser.screenshot(SCREENSHOT)
        print(f"screenshot of the report: {shot}")
        errors = browser.console_errors()
    with open(demo_run / "results" / "table1.csv") as fh:
        rows = list(csv.DictReader(fh))
    for material in dict.fromkeys(r["material"] for r in rows):
        line = next((ln for ln in info["literal"].splitlines() if ln.startswith(f"| {material} (")), None)
        assert line, f"Table 1's row of {material} is not visible in the report:\n{info['text'][:3000]}"
        cells = [c.strip().strip("*") for c in line.strip().strip("|").split("|")]
        mu = {r["channel"]: float(r["mu_per_mm"]) for r in rows if r["material"] == material}
        shown_mu = [float(c) for c in cells[1 : 1 + len(mu)]]
        assert shown_mu == pytest.approx(list(mu.values()), rel=1e-5), (material, mu, line)
    assert not errors, f"the report's page logged errors: {errors}"


@pytest.mark.slow
def test_the_chart_resolves_the_channels_the_step_edge_leaves_flat(demo_run, tmp_path):
    """The demo with its colour chart (config/chart.tsv, Sect. 6): the channels its step edge leaves
    flat_mu (Cyan R, Yellow B) come from the chart, status from_chart, and their intervals hold the
    truth; the other channels are the step edge's, as without the chart."""
    work = copy_run(demo_run, tmp_path / "demo")
    res = subprocess.run(
        [SNAKEMAKE, "--cores", "2", "results/table1.csv", "--config", "chart_sheet=config/chart.tsv"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert res.returncode == 0, res.stdout[-5000:] + res.stderr[-5000:]
    truth = {
        m["name"]: m
        for m in json.loads((work / "resources" / "demo" / "truth_parameters.json").read_text())["materials"]
    }
    with open(work / "results" / "table1.csv") as fh:
        ours = {(r["material"], r["channel"]): r for r in csv.DictReader(fh)}
    with open(demo_run / "results" / "table1.csv") as fh:
        before = {(r["material"], r["channel"]): r for r in csv.DictReader(fh)}
    chart = [k for k, r in before.items() if "flat_mu" in r["status"]]
    assert {("Cyan", "R"), ("Yellow", "B")} <= set(chart), chart
    for key, row in ours.items():
        if key not in chart:
            assert row == before[key], key  # the step edge's own channels are untouched
            continue
        assert row["status"].split(";")[0] == "from_chart", (key, row["status"])
        m, c = truth[key[0]], "RGB".index(key[1])
        for q, v in (("mu_per_mm", m["mu_per_mm"][c]), ("alpha", m["alpha"][c])):
            assert float(row[f"{q}_lo"]) <= v <= float(row[f"{q}_hi"]), (key, q, v, row[f"{q}_lo"], row[f"{q}_hi"])
    assert "`from_chart`" in (work / "results" / "table1.md").read_text()
