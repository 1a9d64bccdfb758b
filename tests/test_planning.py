"""The sample plan (stepedge.studies.planning): it uses the fit's flatness criterion, its bad inputs stop with
a message naming the key or file, and a thickness it recommends makes the demo's flat channels fit
unflagged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stepedge.config import ConfigError, load_config

REPO = Path(__file__).resolve().parents[1]
TRUTH = json.loads((REPO / "resources" / "demo" / "truth_parameters.json").read_text())
#: The camera noise of the test (reflectance factor per pixel) and the records' paths per set.
NOISE_SD = 0.001
PATHS, PASSES = 32768, 8


def _truth(material: str, channel: str) -> tuple[float, float]:
    m = next(x for x in TRUTH["materials"] if x["name"] == material)
    c = "RGB".index(channel)
    return float(m["mu_per_mm"][c]), float(m["alpha"][c])


def _data(planning: dict, grid: dict | None = None, seed: int = 1) -> dict:
    data = {
        "samples": None,
        "calibration_sheet": None,
        "setup": {"reflector": {"albedo_source": "config"}},
        "render": {
            "max_depth": 256,
            "seed": seed,
            "integrator": "fast",
            "paths_per_set": PATHS,
            "passes": PASSES,
            "shard_size": 64,
        },
        "fit": {"gamma": {"max": 1.05}, "blur": {"mode": "none"}},
        "planning": planning,
    }
    if grid:
        data["grid"] = grid
    return data


@pytest.mark.parametrize(
    "planning, key",
    [
        ({"ranges": [{"channel": "R", "mu_per_mm": [9.0, 4.0], "alpha": [0.1, 0.2]}]}, "planning.ranges.0.mu_per_mm"),
        ({"ranges": [{"channel": "R", "mu_per_mm": [4.0, 9.0], "alpha": [0.1, 1.0]}]}, "planning.ranges.0.alpha.1"),
        ({"ranges": [{"channel": "X", "mu_per_mm": [4.0, 9.0], "alpha": [0.1, 0.2]}]}, "planning.ranges.0.channel"),
        ({"ranges": [{"channel": "R", "mu_per_mm": [4.0, 9.0], "alpha": [0.1, 0.2]}] * 2}, "planning.ranges"),
        ({"region": {"mu_per_mm": [9.0, 4.0]}}, "planning.region.mu_per_mm"),
        ({"thicknesses_mm": [0.5, 0.2]}, "planning.thicknesses_mm"),
        ({"thicknesses_mm": [0.5]}, "planning.thicknesses_mm"),
        ({"noise": {"sd_reflectance": 0.0}}, "planning.noise"),
        ({"paths_per_set": 1001, "passes": 8}, "planning.paths_per_set"),
    ],
)
def test_bad_planning_config_names_the_key(planning, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(_data(planning))


def test_without_ranges_every_band_is_planned_over_the_region():
    region = {"mu_per_mm": [2.0, 8.0], "alpha": [0.3, 0.9]}
    rgb = load_config(_data({"region": region})).planning.ranges
    assert [r.channel for r in rgb] == ["R", "G", "B"]
    data = _data({"region": region})
    data["bands"] = ["b450", "b550"]
    data["setup"]["reflector"].update(white_albedo=[0.9, 0.9], black_albedo=[0.03, 0.03])
    bands = load_config(data).planning.ranges
    assert [r.channel for r in bands] == ["b450", "b550"]
    assert all(r.mu_per_mm == (2.0, 8.0) and r.alpha == (0.3, 0.9) for r in rgb + bands)


def test_missing_table1_names_the_key_and_file(tmp_path):
    from stepedge.pipeline.planning import make_plan

    missing = tmp_path / "results" / "table1.json"
    with pytest.raises(FileNotFoundError, match=r"planning\.table1: .*table1\.json does not exist"):
        make_plan(_data({"source": "table1", "table1": str(missing), "robustness": False}))


def test_an_unknown_thickness_names_the_key():
    from synthetic_dictionary import small_prepared

    from stepedge.studies.planning import thickness_indices

    _, prepared = small_prepared()
    with pytest.raises(ValueError, match=r"planning\.thicknesses_mm: 0\.3 mm is not a thickness"):
        thickness_indices(prepared, [float(prepared.t_mm[0]), 0.3])


def test_the_lattice_probes_the_criterions_own_neighbours():
    """Around each range's centre the axes step by exactly mu_factor and coalbedo_factor, one step
    beyond the range, so the plan's neighbours are the ones the fit's flatness criterion probes."""
    from stepedge.config import FlatnessSettings
    from stepedge.studies.planning import PlanTarget, planning_grid

    flat = FlatnessSettings.from_section({"mu_factor": 1.25, "coalbedo_factor": 2.0})
    mu, alpha = planning_grid([PlanTarget(label="x", channel="R", mu_per_mm=(9.0, 9.0), alpha=(0.8, 0.8))], flat)
    np.testing.assert_allclose(mu, [9.0 / 1.25, 9.0, 9.0 * 1.25])
    np.testing.assert_allclose(1.0 - alpha, [0.4, 0.2, 0.1])


def test_the_fit_suggests_the_thickness_the_plan_recommends_and_it_resolves_the_channel():
    """An absorbing channel (mu 9/mm, alpha 0.05, like the demo's Cyan R) flat at a sample's 0.5 and
    1 mm: the fit's flatness report (``stepedge.fit.flatness.assess_flatness``, as the fit calls it)
    and the plan for that channel, on the same synthetic records at the same noise, choose the same
    set of the dictionary's thicknesses, and the fit's suggested thickness is its thinner sample. At
    that set the channel is discriminable by the plan's criterion, and the separation from the mu
    neighbours is larger at the suggested thickness than at 0.5 mm: the thinner slab transmits the
    light that tells the records apart (Sect. 6)."""
    from synthetic_dictionary import make_dictionary, prepare_synthetic

    from stepedge.config import FlatnessSettings, PlanningSettings
    from stepedge.fit.flatness import assess_flatness, is_discriminable
    from stepedge.medium import Medium
    from stepedge.studies.planning import PlanTarget, plan_samples, point_terms, thickness_indices

    flat, lambda_ = FlatnessSettings.from_section({}), 20.0
    # the plan's own lattice around the channel (mu times and over 1.25, 1 - alpha over 2)
    d = make_dictionary(t_mm=[0.1, 0.2, 0.5, 1.0], g=[0.4], mu_per_mm=[7.2, 9.0, 11.25], alpha=[0.05, 0.525], seed=3)
    prepared = prepare_synthetic(d)
    record = prepared.record_index(Medium(mu_per_mm=9.0, alpha=0.05, g=0.4))
    sample = thickness_indices(prepared, [0.5, 1.0])
    sigma = np.full((len(sample), prepared.x_mm.size), NOISE_SD)
    report = assess_flatness(prepared, record, 0, np.array(sample), sigma, 1.0, flat, lambda_)
    assert report.flagged and report.mu_flat, report

    settings = PlanningSettings.from_section(
        {
            "thicknesses_mm": [0.1, 0.2, 0.5, 1.0],
            "noise": {"sd_reflectance": NOISE_SD, "sd_relative": 0.0},
            "g": 0.4,
            "robustness": False,
        }
    )
    target = PlanTarget(label="absorbing R", channel="R", mu_per_mm=(9.0, 9.0), alpha=(0.05, 0.05))
    plan = plan_samples(prepared, [target], settings, flat, lambda_, records="dictionary")
    assert plan.recommended.all_discriminable, plan.recommended
    assert report.resolving_thicknesses_mm == plan.recommended.thicknesses_mm
    assert report.suggested_thickness_mm == min(t for t in plan.recommended.thicknesses_mm if t not in (0.5, 1.0))
    assert report.suggested_thickness_mm < 0.5

    terms = point_terms(prepared, record, 0, settings.noise, flat, lambda_)
    chosen = thickness_indices(prepared, report.resolving_thicknesses_mm)
    assert is_discriminable(terms, chosen, flat) and not is_discriminable(terms, sample, flat)
    (thin,) = thickness_indices(prepared, [report.suggested_thickness_mm])
    mu_probes = [i for i, a in enumerate(terms.axes) if a == "mu"]
    assert len(mu_probes) == 2
    assert np.all(terms.separation[mu_probes, thin] > terms.separation[mu_probes, sample[0]]), terms.separation

    # with only the sample's thicknesses to make, the plan finds no set either: the chart
    only = PlanningSettings.from_section(
        {"thicknesses_mm": [0.5, 1.0], "noise": {"sd_reflectance": NOISE_SD, "sd_relative": 0.0}, "g": 0.4}
    )
    (point,) = plan_samples(prepared, [target], only, flat, lambda_, records="dictionary").points
    assert not point["discriminable"] and point["resolving_thicknesses_mm"] == []
    assert point["way"].startswith("colour chart (chart_sheet)")


@pytest.mark.slow
def test_plan_recommends_a_thickness_that_makes_cyan_r_and_yellow_b_fit_unflagged():
    """The demo's Cyan R and Yellow B are flat at its 0.5 and 1 mm samples (Sect. 6). The plan, from a
    small fast-renderer dictionary at 0.1-1 mm, recommends a set at which both are discriminable (and
    says that 0.5 + 1 mm is not one); a dictionary at that set then fits noisy profiles rendered
    independently (another seed) at the truth with no flat status."""
    from stepedge.capture.profiles import Profiles
    from stepedge.fit.measurement import fit_measurements
    from stepedge.pipeline.planning import make_plan
    from stepedge.studies.planning import render_planning_dictionary

    cyan, yellow = _truth("Cyan", "R"), _truth("Yellow", "B")
    ranges = [
        {"channel": "R", "name": "Cyan R", "mu_per_mm": [cyan[0]] * 2, "alpha": [cyan[1]] * 2},
        {"channel": "B", "name": "Yellow B", "mu_per_mm": [yellow[0]] * 2, "alpha": [yellow[1]] * 2},
    ]
    planning = {
        "ranges": ranges,
        "thicknesses_mm": [0.1, 0.2, 0.5, 1.0],
        "noise": {"sd_reflectance": NOISE_SD},
        "paths_per_set": PATHS,
        "passes": PASSES,
        "robustness": False,
    }
    plan = make_plan(_data(planning))
    rec = plan.recommended
    assert rec.all_discriminable, rec
    paper = next(s for s in plan.sets if s.thicknesses_mm == (0.5, 1.0))
    assert paper.n_discriminable < paper.n_points, paper  # the demo's own samples leave them flat
    t_rec = list(rec.thicknesses_mm)

    # the fit's dictionary: the recommended thicknesses, a finer grid around both channels
    mu_axis = [6.5, 7.2, 8.0, 9.0, 10.0, 11.25, 12.5, 14.0, 15.2, 17.0, 19.0, 21.25, 23.75, 26.5]
    alpha_axis = [0.0, 0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4]
    grid = {"t_mm": t_rec, "g": [0.4], "mu_per_mm": mu_axis, "alpha": alpha_axis}
    config = load_config(_data(planning, grid=grid, seed=1))
    prepared = render_planning_dictionary(config)
    # the measurement: records at the truth from another seed, with the camera's noise
    truth_grid = {"t_mm": t_rec, "g": [0.4], "mu_per_mm": [cyan[0], yellow[0]], "alpha": sorted({cyan[1], yellow[1]})}
    truth = render_planning_dictionary(load_config(_data(planning, grid=truth_grid, seed=2)))
    rng = np.random.default_rng(3)
    measurements = []
    for name, (mu, alpha) in (("Cyan", cyan), ("Yellow", yellow)):
        from stepedge.medium import Medium

        idx = truth.record_index(Medium(mu_per_mm=mu, alpha=alpha, g=0.4))
        clean = truth.profiles[:, :, idx]  # (t, c, px)
        sd = np.sqrt(NOISE_SD**2 + truth.stderr[:, :, idx].astype(np.float64) ** 2)
        measurements.append(
            Profiles(
                material=name,
                thickness_mm=tuple(t_rec),
                values=clean + NOISE_SD * rng.standard_normal(clean.shape),
                x_mm=truth.x_mm,
                stderr=sd,
                bands=("R", "G", "B"),
            )
        )
    result = fit_measurements(prepared, measurements, config.fit)
    fits = {(f.material, f.channel): f for f in result.constrained}
    for key, (mu, _alpha) in ((("Cyan", "R"), cyan), (("Yellow", "B"), yellow)):
        f = fits[key]
        assert "flat_mu" not in f.status and "flat_coalbedo" not in f.status, (key, f.status, f.uncertainty.intervals)
        assert f.medium.mu_per_mm == pytest.approx(mu, rel=0.15), (key, f.medium)


def test_a_channel_no_candidate_thickness_resolves_is_sent_to_the_chart():
    """With only the paper's 0.5 and 1 mm samples to make (0.1 mm could not be polished, Sect. 6), the
    plan leaves Cyan R flat and says the colour chart is the way; a point one set resolves names it."""
    from stepedge.pipeline.planning import make_plan

    cyan = _truth("Cyan", "R")
    ranges = [{"channel": "R", "name": "Cyan R", "mu_per_mm": [cyan[0]] * 2, "alpha": [cyan[1]] * 2}]
    planning = {
        "ranges": ranges,
        "thicknesses_mm": [0.5, 1.0],
        "noise": {"sd_reflectance": NOISE_SD},
        "paths_per_set": PATHS,
        "passes": PASSES,
        "robustness": False,
    }
    plan = make_plan(_data(planning))
    (point,) = [p for p in plan.points if p["target"] == "Cyan R"]
    assert not point["discriminable"]
    assert point["way"].startswith("colour chart (chart_sheet)")
    planning["thicknesses_mm"] = [0.1, 0.5, 1.0]
    plan = make_plan(_data(planning))
    (point,) = [p for p in plan.points if p["target"] == "Cyan R"]
    assert point["discriminable"] and point["way"] == ""
