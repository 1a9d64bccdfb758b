"""Coverage of the intervals on truth the dictionary did not make (tests/data/coverage/): media off the
grid in mu, alpha, g and thickness, each material seen through a setup drawn from the stated
uncertainties (gel thickness, sample index, reflector albedos, each sample's thickness), rendered from
seeds of their own. The fit gets the nominal setup, the paper's noise (0.002 per pixel, added here,
seeded) and a dictionary the code under test renders with the nominal setup (fast renderer, with the
setup's derivatives). Per quantity, the Clopper-Pearson lower 95 % bound of the share of intervals
that hold the truth must be at least 0.90."""

from __future__ import annotations

import importlib.util
import json
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from conftest import true_quantities
from scipy import stats

from stepedge.capture.profiles import Profiles
from stepedge.config import FitSettings, load_config
from stepedge.fit.measurement import fit_measurements
from stepedge.fit.search import prepare_dictionary
from stepedge.pipeline.fit import setup_sd
from stepedge.render.dictionary import derivative_parameters, render_shard

DATA = Path(__file__).resolve().parent / "data" / "coverage"
#: The paper's noise: about 0.002 per pixel (its 250k samples per pixel), white.
NOISE_SD = 0.002
NOISE_SEED = 7
#: The confidence of the coverage's binomial bound.
CONFIDENCE = 0.95
#: Pass when the Clopper-Pearson lower 95 % bound of each quantity's coverage is at least this.
MIN_LOWER_BOUND = 0.90
MIN_INTERVALS = 200
#: The median relative half-width of mu_s' and mu_a on ``ok`` channels stays below these (measured:
#: 0.109 and 0.213).
MAX_HALF_WIDTH = {"mu_s_reduced_per_mm": 0.15, "mu_a_per_mm": 0.3}
QUANTITIES = ("mu_per_mm", "alpha", "g", "mu_a_per_mm", "mu_s_per_mm", "mu_s_reduced_per_mm")


def _generator():
    spec = importlib.util.spec_from_file_location("make_coverage_set", DATA / "make_coverage_set.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def clopper_pearson_lower(k: int, n: int, confidence: float = 0.95) -> float:
    """The one-sided lower ``confidence`` bound of a binomial share from ``k`` of ``n``."""
    return 0.0 if k == 0 else float(stats.beta.ppf(1 - confidence, k, n - k + 1))


@lru_cache(maxsize=1)
def coverage_dictionary():
    """The nominal setup's dictionary (fast renderer, one shard) prepared for the fit, and its CPU seconds."""
    gen = _generator()
    cfg = load_config(gen.NOMINAL)
    t0 = time.process_time()
    shard = render_shard(cfg, 0)
    seconds = time.process_time() - t0
    grid = cfg.grid
    shape = (len(grid.t_mm), len(grid.g), len(grid.mu_per_mm), len(grid.alpha))
    assert shard.flat_index.tolist() == list(range(int(np.prod(shape))))
    n_c, n_p = shard.mean.shape[1:]
    names = derivative_parameters(cfg)
    prepared = prepare_dictionary(
        shard.mean.reshape(shape + (n_c, n_p)),
        t_mm=grid.t_mm,
        g=grid.g,
        mu_per_mm=grid.mu_per_mm,
        alpha=grid.alpha,
        channel=("R", "G", "B"),
        x_mm=-cfg.setup.record.width_mm / 2 + (np.arange(n_p) + 0.5) * cfg.setup.record.width_mm / n_p,
        stderr=shard.stderr.reshape(shape + (n_c, n_p)),
        error_cov=shard.error_cov.reshape(shape + (n_c, 3)),
        error_sharing="path_set",
        gradient=FitSettings.from_section({}).gradient,
        derivatives=shard.derivatives.reshape(shape + (len(names), n_c, n_p)),
        derivative_parameters=names,
        setup_sd=setup_sd(cfg, None),
        thickness_sd_mm=cfg.setup.uncertainty.thickness_mm,
    )
    return prepared, seconds


def truth_of(draw: dict, c: int) -> dict[str, float]:
    ch = draw["channels"][c]
    return true_quantities(ch["mu_per_mm"], ch["alpha"], draw["g"])


def measurements(noise_seed: int = NOISE_SEED) -> tuple[list[Profiles], list[dict]]:
    """The stored truth with the paper's noise added, at the nominal thicknesses, and the draws."""
    doc = json.loads((DATA / "truth.json").read_text())
    with np.load(DATA / "truth.npz") as z:
        values, x_mm = z["values"].astype(np.float64), z["x_mm"]
    rng = np.random.default_rng(noise_seed)
    nominal = tuple(float(t) for t in _generator().GRID["t_mm"])
    out = []
    for k, draw in enumerate(doc["materials"]):
        noisy = values[k] + NOISE_SD * rng.standard_normal(values[k].shape)
        out.append(
            Profiles(
                material=draw["material"],
                thickness_mm=nominal,
                values=noisy,
                x_mm=x_mm,
                stderr=np.full_like(noisy, NOISE_SD),
                bands=("R", "G", "B"),
            )
        )
    return out, doc["materials"]


def coverage_table(prepared, meas, draws) -> dict:
    """Per quantity: covered of total and the lower bound; the median relative half-widths on ``ok``."""
    settings = FitSettings.from_section({"gamma": {"mode": "fixed", "value": 1.0}, "g": {"mode": "per_material"}})
    result = fit_measurements(prepared, meas, settings)
    by_material = {d["material"]: d for d in draws}
    bands = ("R", "G", "B")
    hits = {q: [] for q in QUANTITIES}
    widths = {"mu_s_reduced_per_mm": [], "mu_a_per_mm": []}
    missed = []
    for f in result.constrained:
        t = truth_of(by_material[f.material], bands.index(f.channel))
        inside = {}
        for q in QUANTITIES:
            iv = f.uncertainty.intervals[q]
            inside[q] = iv.lo <= t[q] <= iv.hi
            hits[q].append(inside[q])
        if not all(inside.values()):
            missed.append((f.material, f.channel, [q for q, v in inside.items() if not v], f.status))
        if f.status == ("ok",):
            for q in widths:
                iv = f.uncertainty.intervals[q]
                widths[q].append(0.5 * (iv.hi - iv.lo) / t[q])
    table = {
        q: {
            "covered": int(np.sum(h)),
            "total": len(h),
            "lower_bound": clopper_pearson_lower(int(np.sum(h)), len(h), CONFIDENCE),
            "median_half_width_ok": float(np.median(widths[q])) if q in widths else None,
        }
        for q, h in hits.items()
    }
    n_ok = sum(f.status == ("ok",) for f in result.constrained)
    return {"table": table, "ok": n_ok, "channels": len(result.constrained), "missed": missed}


def print_table(summary: dict) -> None:
    print(f"\n{summary['channels']} channels, {summary['ok']} ok")
    print("| quantity | covered | Clopper-Pearson lower 95 % | median relative half-width (ok) |")
    print("|---|---:|---:|---:|")
    for q, row in summary["table"].items():
        w = "" if row["median_half_width_ok"] is None else f"{row['median_half_width_ok']:.3f}"
        print(f"| {q} | {row['covered']} / {row['total']} | {row['lower_bound']:.3f} | {w} |")


def test_the_stored_set_is_what_its_script_renders_now():
    """The key of the stored profiles is the one the generator's definitions give now (the nominal setup,
    the draws, the render settings): a changed definition fails here until the set is rendered again."""
    gen = _generator()
    doc = json.loads((DATA / "truth.json").read_text())
    assert doc["key"] == gen.coverage_key(doc["volpath"]["spp"]), (
        "tests/data/coverage/truth.json is stale: run .venv/bin/python tests/data/coverage/make_coverage_set.py --force"
    )
    assert doc["materials"] == gen.draws()
    with np.load(DATA / "truth.npz") as z:
        assert z["values"].shape == (
            gen.MATERIALS,
            len(gen.GRID["t_mm"]),
            3,
            load_config(gen.NOMINAL).setup.record.pixels,
        )
        assert np.isfinite(z["values"]).all() and (z["stderr"] > 0).all()
        # the truth's own Monte Carlo error is well below the noise added to it
        assert np.median(z["stderr"]) < 0.5 * NOISE_SD


def test_the_truth_is_off_the_grid_and_its_setup_drawn():
    gen = _generator()
    draws = gen.draws()
    cfg = load_config(gen.NOMINAL)
    grid = cfg.grid
    log_mu, logit_a = np.log(grid.mu_per_mm), np.log(np.array(grid.alpha) / (1 - np.array(grid.alpha)))
    for d in draws:
        assert gen._away(d["g"], list(grid.g))
        for ch in d["channels"]:
            assert gen._away(np.log(ch["mu_per_mm"]), list(log_mu))
            assert gen._away(np.log(ch["alpha"] / (1 - ch["alpha"])), list(logit_a))
    # the drawn setups scatter by their stated sds (a standard error of 10 % at 72 draws, 144 thicknesses)
    sd = gen.SETUP_SD
    t = np.array([d["thickness_mm"] for d in draws]) - np.array(grid.t_mm)
    gel = np.array([d["gel_thickness_mm"] for d in draws]) - cfg.setup.gel.thickness_mm
    ior = np.array([d["sample_ior"] for d in draws]) - cfg.setup.sample.ior
    white = np.array([d["white_albedo"] for d in draws]) - np.array(cfg.setup.reflector.white_albedo)
    for value, want in ((t, sd["thickness_mm"]), (gel, sd["gel_thickness_mm"]), (ior, sd["sample_ior"])):
        assert 0.7 < np.std(value) / want < 1.3, (np.std(value), want)
    assert 0.7 < np.std(white) / sd["reflector_white_albedo"] < 1.3


def test_the_truth_agrees_with_stock_volpath():
    """Three truth channels rendered again by stock volpath through their drawn setups (every band, the
    channel's medium) against the fast renderer's records of the same media and setups at 16 times the
    truth's paths: their means over the record agree within 3 combined standard errors, and over
    20-pixel bins within 4, and those standard errors would catch a 1 % error of the record's mean. The
    truth's own records agree with the fast ones within 4 of theirs. The fast renderer's error is
    common to its pixels, so its standard error of a mean is the mean of its pixels' (not divided by
    the pixel count); volpath's pixels are independent."""
    with np.load(DATA / "truth.npz") as z:
        vp, vp_se = z["volpath_values"].astype(np.float64), z["volpath_stderr"].astype(np.float64)
        fast, fast_se = z["volpath_fast"].astype(np.float64), z["volpath_fast_stderr"].astype(np.float64)
        truth, truth_se = z["values"].astype(np.float64), z["stderr"].astype(np.float64)
    n_rec, n_c, n_p = vp.shape

    def z_score(width: int) -> tuple[np.ndarray, np.ndarray]:
        shape = (n_rec, n_c, n_p // width, width)
        se_vp = np.sqrt((vp_se.reshape(shape) ** 2).sum(-1)) / width
        se = np.hypot(se_vp, fast_se.reshape(shape).mean(-1))
        return (vp.reshape(shape).mean(-1) - fast.reshape(shape).mean(-1)) / se, se

    z_record, se_record = z_score(n_p)
    assert np.abs(z_record).max() < 3.0, z_record
    assert np.abs(z_score(20)[0]).max() < 4.0, z_score(20)[0]
    assert (0.01 * fast.mean(-1) > 3.0 * se_record[..., 0]).all(), 0.01 * fast.mean(-1) / se_record[..., 0]
    gen = _generator()
    for r, (m, j, c) in enumerate(gen.VOLPATH_RECORDS):
        diff = truth[m, j, c].mean() - fast[r, c].mean()
        assert abs(diff) < 4.0 * np.hypot(truth_se[m, j, c].mean(), fast_se[r, c].mean()), (r, diff)


@pytest.fixture(scope="module")
def coverage_summary():
    prepared, seconds = coverage_dictionary()
    meas, draws = measurements()
    t0 = time.process_time()
    summary = coverage_table(prepared, meas, draws)
    summary["cpu_seconds"] = {"dictionary": round(seconds, 1), "fit": round(time.process_time() - t0, 1)}
    return summary


@pytest.mark.slow
def test_the_intervals_cover_the_truth(coverage_summary):
    """Per quantity at least 200 intervals; the Clopper-Pearson lower 95 % bound of the share that holds
    the truth is at least 0.90."""
    print_table(coverage_summary)
    print("missed:", coverage_summary["missed"])
    print("CPU seconds:", coverage_summary["cpu_seconds"])
    for q, row in coverage_summary["table"].items():
        assert row["total"] >= MIN_INTERVALS, (q, row)
        assert row["lower_bound"] >= MIN_LOWER_BOUND, (q, row, coverage_summary["missed"])


@pytest.mark.slow
def test_the_intervals_are_not_decorative(coverage_summary):
    """Most channels are ``ok``, and their intervals are narrow enough to be of use: the median relative
    half-width of mu_s' and of mu_a on ``ok`` channels (:data:`MAX_HALF_WIDTH`)."""
    assert coverage_summary["ok"] >= 0.6 * coverage_summary["channels"], coverage_summary["ok"]  # measured: 165
    table = coverage_summary["table"]
    assert table["mu_s_reduced_per_mm"]["median_half_width_ok"] < MAX_HALF_WIDTH["mu_s_reduced_per_mm"]
    assert table["mu_a_per_mm"]["median_half_width_ok"] < MAX_HALF_WIDTH["mu_a_per_mm"]


def test_clopper_pearson_lower_bound():
    # k = n: the bound is (1 - confidence)^(1/n); the bound's coverage is at least its confidence
    assert clopper_pearson_lower(200, 200) == pytest.approx(0.05 ** (1 / 200), rel=1e-12)
    assert clopper_pearson_lower(0, 10) == 0.0
    p, n = 0.93, 216
    k = np.arange(n + 1)
    below = np.array([clopper_pearson_lower(int(i), n) <= p for i in k])
    assert stats.binom.pmf(k, n, p)[below].sum() >= 0.95


if __name__ == "__main__":
    import sys

    import stepedge.fit.measurement as measurement

    prepared, seconds = coverage_dictionary()
    meas, draws = measurements()
    print(f"dictionary: {seconds:.1f} CPU s")
    print_table(coverage_table(prepared, meas, draws))
    if "--without-budget" in sys.argv:
        import dataclasses

        print("\nwithout the setup's budget (the records' derivatives):")
        print_table(coverage_table(dataclasses.replace(prepared, derivatives=None), meas, draws))
    if "--without-spread" in sys.argv:
        measurement.dictionary_spread = lambda *args: 0.0
        print("\nwithout the dictionary's spread (stepedge.fit.chi2.dictionary_spread):")
        print_table(coverage_table(prepared, meas, draws))
