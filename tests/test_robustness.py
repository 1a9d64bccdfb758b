"""The setup sensitivity study (stepedge.studies.robustness, paper Sect. 6.1, Fig. 11)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import tiny_data

from stepedge.config import (
    ConfigError,
    FitSettings,
    RobustnessSettings,
    RobustnessTarget,
    load_config,
    section_defaults,
)
from stepedge.fit.distance import profile_distance
from stepedge.formats.robustness_files import advice_markdown, load_records, ranking_markdown, save_records
from stepedge.pipeline.robustness_analysis import robustness_analyse_stage
from stepedge.pipeline.robustness_render import robustness_render_stage
from stepedge.pipeline.stage import Rule
from stepedge.pipeline.workflow import robustness_runtime_min
from stepedge.plots.common import save_figure
from stepedge.plots.robustness import figure_robustness
from stepedge.studies import robustness as R
from stepedge.studies.robustness_analysis import (
    advice,
    analyse,
    record_distances,
    record_distances_corrected,
    sensitivity_maps,
    target_maps,
)

FIT = FitSettings.from_section()


def _tiny(**section):
    cfg = load_config(tiny_data(max_depth=128))
    sec = {
        "t_mm": [0.2, 0.5],
        "mu_per_mm": [3.0, 10.0],
        "alpha": [0.7, 0.98],
        "paths_per_set": 1024,
        "passes": 2,
        **section,
    }
    return cfg, RobustnessSettings.from_section(sec, render_seed=cfg.render.seed)


def test_settings_defaults_layouts_and_errors():
    cfg = load_config(tiny_data())
    demo = cfg.robustness
    assert demo.t_mm == (0.1, 0.2, 0.5, 1.0) and demo.g == 0.4 and demo.perturbed == R.PARAMETERS
    assert demo.deltas == section_defaults("robustness.deltas") and demo.seed == cfg.render.seed
    assert demo.n_records == 4 * 5 * 5
    paper = RobustnessSettings.from_section({"size": "paper"})
    assert paper.n_records == 2000  # x 15 profiles = 30k, like the paper
    assert np.all(np.diff(paper.alpha) > 0) and paper.alpha[-1] == pytest.approx(0.9995)
    assert RobustnessSettings.from_section({"deltas": {"gel_ior": 0.05}}).deltas["gel_thickness"] == 0.01
    for bad in (
        {"bogus": 1},
        {"size": "huge"},
        {"deltas": {"nope": 1}},
        {"perturbed": ["gel"]},
        {"paths_per_set": 1000, "passes": 3},
        {"target": {"mode": "both"}},
        {"alpha": [0.9, 0.5]},
    ):
        with pytest.raises(ConfigError, match="robustness"):
            RobustnessSettings.from_section(bad)


def test_the_schema_names_every_perturbable_parameter():
    assert tuple(section_defaults("robustness")["perturbed"]) == R.PARAMETERS
    assert set(section_defaults("robustness.deltas")) == set(R.PARAMETERS) == set(R.LABELS) == set(R.UNITS)


def test_sides_are_clamped_to_the_physical_bounds():
    cfg = load_config(tiny_data())
    s = cfg.setup  # roughnesses 0: the - side is clamped away
    plus, minus = R.plan_sides(s, "sample_roughness", 0.02, 0.5)
    assert plus.delta == 0.02 and minus.delta == 0.0
    plus, minus = R.plan_sides(s, "reflector_white", 0.05, 0.5)  # white 0.985: only 0.015 of room
    assert plus.delta == pytest.approx(1.0 - max(s.reflector.white_albedo)) and minus.delta == -0.05
    plus, minus = R.plan_sides(s, "sample_thickness", 0.2, 0.1)
    assert plus.delta == 0.2 and minus.value > 0
    assert R.perturb(s, "gel_ior", 0.02).gel.ior == pytest.approx(s.gel.ior + 0.02)
    assert R.perturb(s, "reflector_black", 0.01).reflector.black_albedo == pytest.approx(
        tuple(v + 0.01 for v in s.reflector.black_albedo)
    )


@pytest.mark.parametrize("parameter", ["gel_ior", "reflector_white", "sample_thickness"])
def test_zero_perturbation_gives_exactly_zero_distance(parameter):
    cfg, st = _tiny()
    eng = R.RobustnessEngine(cfg.render, st)
    base, _ = R.render_profiles(cfg.setup, cfg.render, st, 0.5, 3.0, engine=eng)
    zero, _ = R.render_profiles(cfg.setup, cfg.render, st, 0.5, 3.0, parameter, 0.0)  # fresh scene, same seed
    np.testing.assert_array_equal(zero, base)
    assert np.all(profile_distance(zero, base, lambda_=20.0, gradient=FIT.gradient) == 0.0)


def test_reflector_albedo_perturbations_move_the_right_side():
    cfg, st = _tiny()
    eng = R.RobustnessEngine(cfg.render, st)
    base, _ = R.render_profiles(cfg.setup, cfg.render, st, 0.2, 3.0, engine=eng)
    x = np.asarray(cfg.setup.record.x_mm())
    for parameter, bright in (("reflector_white", True), ("reflector_black", False)):
        up, _ = R.render_profiles(cfg.setup, cfg.render, st, 0.2, 3.0, parameter, 0.02, engine=eng)
        down, _ = R.render_profiles(cfg.setup, cfg.render, st, 0.2, 3.0, parameter, -0.02, engine=eng)
        moved, other = (x > 0.5, x < -0.5) if bright else (x < -0.5, x > 0.5)
        rise = (up - base)[..., moved]
        assert np.all(rise >= 0) and rise.mean() > 1e-3  # the same paths: exactly monotone in the albedo
        assert np.all((down - base)[..., moved] <= 0)
        assert (up - base)[..., moved].mean() > 3 * abs((up - base)[..., other].mean())


def test_end_to_end_on_a_tiny_grid(tmp_path):
    cfg, st = _tiny()
    recs = []
    for t in st.t_mm:
        rec = R.render_thickness(cfg.setup, cfg.render, st, t, progress=False)
        save_records(rec, tmp_path / f"t{t:g}.npz")
        recs.append(load_records(tmp_path / f"t{t:g}.npz"))
    rec = recs[0]
    n_p, n_mu, n_a = len(R.PARAMETERS), len(st.mu_per_mm), len(st.alpha)
    assert rec.profiles.shape == (n_p, 2, n_mu, n_a, 3, cfg.setup.record.pixels)
    assert set(rec.methods) == {"fast"}
    # the roughness sides at 0 are clamped away and are their base
    i = R.PARAMETERS.index("sample_roughness")
    assert rec.deltas[i, 1] == 0 and np.array_equal(rec.profiles[i, 1], rec.row_base[i])
    # rows on the fast renderer share the study's base (up to the float32 of the file)
    np.testing.assert_array_equal(rec.row_base[0], rec.base)
    raw, floor, corr = record_distances_corrected(rec, lambda_=20.0, gradient=FIT.gradient)
    np.testing.assert_allclose(raw, record_distances(rec, lambda_=20.0, gradient=FIT.gradient), rtol=1e-9, atol=1e-12)
    assert np.all(corr <= raw + 1e-12) and np.all(floor >= 0)
    assert np.all(raw[i, 1] == 0) and np.all(floor[i, 1] == 0)
    study = analyse(recs, st, FIT)
    dists, frame, ranking, adv = study.distances, study.distance_table, study.ranking, study.advice
    assert len(frame) == len(recs) * n_p * 2 * n_mu * n_a
    for scope, block in ranking.groupby("scope", sort=False):
        med = block["median_normalised"].to_numpy()
        assert np.all(np.diff(med) <= 0), scope  # sorted, largest effect first
        assert list(block["rank"]) == list(range(1, n_p + 1))
    assert list(ranking["scope"].unique()) == ["0.2", "0.5", "all"]
    md = ranking_markdown(ranking)
    assert "## all thicknesses" in md and "gel IOR" in md
    json.dumps(adv)
    assert set(adv["parameters"]) == set(R.PARAMETERS) and len(adv["most_important_at_deltas"]) >= 1
    for v in adv["parameters"].values():
        assert v["required_accuracy_worst"] <= v["required_accuracy_median"]
    assert "How accurately" in advice_markdown(adv)
    fixed = dataclasses.replace(st, target=RobustnessTarget(mode="fixed", distance=0.1, noise_sigma=0.002))
    t_maps = target_maps(recs, fixed, lambda_=20.0, gradient=FIT.gradient)
    adv2 = advice(recs, dists, fixed, t_maps)
    q = "reflector_white"
    s_all = np.concatenate([sensitivity_maps(r, d)[R.PARAMETERS.index(q)].ravel() for r, d in zip(recs, dists)])
    assert adv2["parameters"][q]["required_accuracy_worst"] == pytest.approx(0.1 / np.nanmax(s_all))
    save_figure(figure_robustness(recs, dists), tmp_path / "fig11.png")
    assert (tmp_path / "fig11.png").stat().st_size > 10_000


def test_stages_write_every_output(tmp_path):
    data = tiny_data(max_depth=128)
    data["robustness"] = {
        "t_mm": [0.5],
        "mu_per_mm": [4.0],
        "alpha": [0.9],
        "paths_per_set": 512,
        "passes": 2,
        "perturbed": ["reflector_white", "sample_thickness"],
    }
    npz = tmp_path / "records" / "t0.5mm.npz"
    robustness_render_stage(
        Rule(
            input={"calibration": []},
            output={"records": str(npz)},
            params={"config": data},
            wildcards={"thickness": "0.5"},
        )
    )
    with pytest.raises(ValueError, match="robustness.t_mm"):
        robustness_render_stage(
            Rule(output={"records": str(tmp_path / "x.npz")}, params={"config": data}, wildcards={"thickness": "0.3"})
        )
    names = ("distances", "figure", "ranking_csv", "ranking_md", "advice_md", "advice_json")
    outs = dict(zip(names, (str(tmp_path / n) for n in ("d.csv", "f.png", "r.csv", "r.md", "a.md", "a.json"))))
    robustness_analyse_stage(
        Rule(input={"calibration": [], "records": [str(npz)]}, output=outs, params={"config": data})
    )
    assert all(Path(p).is_file() for p in outs.values())
    assert json.loads(Path(outs["advice_json"]).read_text())["parameters"].keys() == {
        "reflector_white",
        "sample_thickness",
    }


def test_runtime_estimate_grows_with_thickness_and_paths():
    cfg = load_config(tiny_data())
    paper = dataclasses.replace(cfg, robustness=RobustnessSettings.from_section({"size": "paper"}))
    assert (
        5 <= robustness_runtime_min(cfg, 0.1) <= robustness_runtime_min(cfg, 1.0) < robustness_runtime_min(paper, 1.0)
    )


def test_reflector_roughness_row_renders_a_coated_base_with_the_fast_renderer():
    cfg, st = _tiny(
        t_mm=[0.5], mu_per_mm=[3.0], perturbed=["reflector_white", "reflector_roughness"], reflector_roughness_base=0.15
    )
    rec = R.render_thickness(cfg.setup, cfg.render, st, 0.5, progress=False)
    i = rec.parameters.index("reflector_roughness")
    assert rec.methods == ("fast", "fast") and rec.base_values[i] == 0.15
    assert np.allclose(rec.values[i], [0.2, 0.1]) and np.allclose(rec.deltas[i], [0.05, -0.05])
    # the row's own base is the coated reflector (the study's base is the bare, Lambertian print) ...
    assert not np.array_equal(rec.row_base[i], rec.base)
    np.testing.assert_array_equal(rec.row_base[rec.parameters.index("reflector_white")], rec.base)
    # ... the same print as the Lambertian one in air (its base albedo solved again), and a coated print
    # at zero delta is that base exactly (same seeds)
    coated = dataclasses.replace(cfg.setup, reflector=dataclasses.replace(cfg.setup.reflector, roughness=0.15))
    same = R.SamePrint(cfg.render).same_print(cfg.setup, coated)
    assert all(b > m for b, m in zip(same.reflector.white_albedo, cfg.setup.reflector.white_albedo))
    zero, _ = R.render_profiles(same, cfg.render, st, 0.5, 3.0, "reflector_roughness", 0.0)
    np.testing.assert_allclose(zero, rec.row_base[i, 0], rtol=1e-6, atol=1e-9)
    assert all(not np.array_equal(rec.profiles[i, j], rec.row_base[i]) for j in (0, 1))
    # holding the base albedo instead renders the coated print of the Lambertian print's base
    held = dataclasses.replace(st, reflector_roughness_holds="base")
    rec_base = R.render_thickness(cfg.setup, cfg.render, held, 0.5, progress=False)
    fixed, _ = R.render_profiles(coated, cfg.render, st, 0.5, 3.0, "reflector_roughness", 0.0)
    np.testing.assert_allclose(fixed, rec_base.row_base[i, 0], rtol=1e-6, atol=1e-9)


def test_the_same_print_reads_the_same_in_air_at_every_roughness():
    from stepedge.render.bare_print import ReflectorAlbedoError, in_air_response

    cfg, _ = _tiny(t_mm=[0.5], mu_per_mm=[3.0], perturbed=["reflector_roughness"])
    reference = cfg.setup  # a Lambertian print: it reads its albedos in air
    same_print = R.SamePrint(cfg.render)
    refl = reference.reflector
    for roughness in (0.05, 0.15, 0.2):
        other = dataclasses.replace(reference, reflector=dataclasses.replace(refl, roughness=roughness))
        same = same_print.same_print(reference, other)
        check = in_air_response(same, cfg.render, paths=1 << 20, seed=99)  # an independent render of the solved print
        measured = refl.white_albedo + refl.black_albedo
        for value, solved in zip(measured, same.reflector.white_albedo + same.reflector.black_albedo):
            got, sigma = check.reflectance(solved), check.stderr(solved)
            assert abs(got - value) < 3 * sigma + 1e-12 and abs(got / value - 1) < 0.004, (roughness, got, value)
    # a glossier coating sends more of the ring's light into the camera than the black print reflects
    rough = dataclasses.replace(reference, reflector=dataclasses.replace(refl, roughness=0.3))
    with pytest.raises(ReflectorAlbedoError, match=r"reflector-roughness row at GGX 0.3: black band 0"):
        same_print.same_print(reference, rough)
