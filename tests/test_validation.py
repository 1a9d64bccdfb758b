"""The measurement on data it did not make: profiles of off-grid media rendered by stock Mitsuba volpath
in an independently written scene (tests/data/validation/), fitted through the profile-CSV input of the
real workflow against a fast-renderer dictionary. The truth must lie inside the reported intervals.

The independent scene is the ideal setup (Lambertian print, smooth faces) on purpose: stock volpath can
be the reference only where its interfaces are the project's. On rough interfaces Mitsuba's stock
``roughdielectric`` is a single-scattering microfacet model that drops energy (19 % of a lossless
stack's light in the paper's configuration), while both renderers here use the energy-conserving
walk of ``stepedge.render.microfacet``. Rough stacks are therefore validated against invariants and
the smooth limit instead: the white furnace and the walk's reciprocity and Fresnel limit
(tests/test_microfacet.py), and the fast renderer against volpath on the same rough stack
(tests/test_fastpath.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import copy_workflow, true_quantities

from stepedge.formats.results_json import read_results_json

DATA = Path(__file__).resolve().parent / "data" / "validation"
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
PAPER_MU = [
    1.0,
    1.25,
    1.5,
    1.75,
    2.0,
    2.25,
    2.5,
    2.75,
    3.0,
    3.25,
    3.5,
    3.75,
    4.0,
    4.5,
    5.0,
    5.5,
    6.0,
    6.5,
    7.0,
    7.5,
    8.0,
    9.0,
    10.0,
    11.0,
    12.0,
    13.0,
    14.0,
    15.0,
    16.0,
    17.0,
    18.0,
    19.0,
    20.0,
]
PAPER_ALPHA = [
    0.05,
    0.1,
    0.15,
    0.2,
    0.25,
    0.3,
    0.35,
    0.4,
    0.45,
    0.5,
    0.55,
    0.6,
    0.65,
    0.7,
    0.75,
    0.8,
    0.85,
    0.875,
    0.9,
    0.915,
    0.92,
    0.93,
    0.94,
    0.95,
    0.96,
    0.97,
    0.98,
    0.99,
    0.993,
    0.995,
    0.996,
    0.997,
    0.998,
    0.999,
    0.9991,
    0.9993,
    0.9995,
    0.9997,
    0.9999,
    0.99993,
    0.99999,
]
#: The share of channels whose truth must lie inside every interval.
MIN_COVERED = 0.95
#: The intervals may not be decorative: the median relative half-width of mu_s' stays below this
#: (measured: 0.19).
MAX_MEDIAN_HALF_WIDTH = 0.25
QUANTITIES = ("mu_per_mm", "alpha", "g", "mu_a_per_mm", "mu_s_per_mm", "mu_s_reduced_per_mm")


def _truth(ch: dict, g: float) -> dict[str, float]:
    return true_quantities(ch["mu_per_mm"], ch["alpha"], g)


@pytest.fixture(scope="module")
def validation_fit(tmp_path_factory):
    truth = json.loads((DATA / "truth.json").read_text())
    work = copy_workflow(tmp_path_factory.mktemp("validation"))
    config = {
        "samples": str(DATA / "samples.tsv"),
        "sample_input": "profiles",
        "calibration_sheet": None,
        "materials": list(truth["materials"]),
        "material_codes": {},
        "setup": {"reflector": {"albedo_source": "config"}},
        "grid": {"t_mm": [0.5, 1.0], "g": [0.1, 0.3, 0.5, 0.7, 0.9], "mu_per_mm": PAPER_MU, "alpha": PAPER_ALPHA},
        "render": {"integrator": "fast", "paths_per_set": 16384, "passes": 8, "shard_size": 11, "seed": 5},
        "fit": {"g": {"mode": "per_material"}, "blur": {"mode": "search"}},
    }
    (work / "validation.yaml").write_text(yaml.safe_dump(config))
    res = subprocess.run(
        [SNAKEMAKE, "results/table1.csv", "--cores", "2", "--configfile", "validation.yaml"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=3000,
    )
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    return truth, read_results_json(work / "results" / "table1.json"), work


@pytest.mark.slow
def test_the_truth_lies_inside_the_intervals(validation_fit):
    truth, result, work = validation_fit
    covered, widths, missed = [], [], []
    for f in result.constrained:
        mat = truth["materials"][f.material]
        t = _truth(mat["channels"][f.channel], mat["g"])
        inside = {q: f.uncertainty.intervals[q].lo <= t[q] <= f.uncertainty.intervals[q].hi for q in QUANTITIES}
        covered.append(all(inside.values()))
        if not covered[-1]:
            missed.append((f.material, f.channel, [q for q, ok in inside.items() if not ok], f.status))
        iv = f.uncertainty.intervals["mu_s_reduced_per_mm"]
        widths.append(0.5 * (iv.hi - iv.lo) / t["mu_s_reduced_per_mm"])
    assert len(covered) == 24
    share = float(np.mean(covered))
    (work / "validation_summary.json").write_text(
        json.dumps(
            {"covered": share, "median_half_width_mu_s_reduced": float(np.median(widths)), "missed": missed}, indent=1
        )
    )
    print(
        f"truth inside every interval on {share:.0%} of channels; median relative half-width of mu_s' "
        f"{np.median(widths):.3f}; missed {missed}"
    )
    assert share >= MIN_COVERED, missed
    assert np.median(widths) < MAX_MEDIAN_HALF_WIDTH, np.median(widths)


@pytest.mark.slow
def test_the_truth_lies_inside_the_free_g_intervals(validation_fit):
    """Each channel on its own, g free: its g interval and the others hold the truth as well."""
    truth, result, _ = validation_fit
    covered = []
    for f in result.free:
        mat = truth["materials"][f.material]
        t = _truth(mat["channels"][f.channel], mat["g"])
        covered.append(all(f.uncertainty.intervals[q].lo <= t[q] <= f.uncertainty.intervals[q].hi for q in QUANTITIES))
    assert len(covered) == 24
    assert np.mean(covered) >= MIN_COVERED, covered


@pytest.mark.slow
def test_untrusted_channels_are_marked_in_the_media(validation_fit):
    _, result, work = validation_fit
    media = json.loads((work / "results" / "mitsuba" / "media.json").read_text())
    xml = (work / "results" / "mitsuba" / "media.xml").read_text()
    for f in result.constrained:
        entry = next(c for c in media["channels"][f.material] if c["channel"] == f.channel)
        assert entry["trusted"] == (f.status == ("ok",)) and entry["status"] == list(f.status)
        marked = f"NOT TRUSTED: {f.material} channel {f.channel}:" in xml
        assert marked == f.flagged


@pytest.mark.slow
def test_profiles_without_blur_choose_no_line_spread(validation_fit):
    """The validation profiles are rendered without a camera: the line spread chosen (fit.blur: search)
    is no blur within its own interval (stepedge.fit.blur.blur_estimate)."""
    from stepedge.fit.blur import blur_estimate_of

    _, result, _ = validation_fit
    assert result.blur_mode == "search", result.blur_mode
    _, lo, hi = blur_estimate_of(result)
    assert lo == 0.0 and hi < 0.025, (result.blur_sigma_mm, lo, hi)
