"""Benchmark: the closed-form measurement vs a straightforward one, on a paper-shaped dictionary.

Run from the repository root::

    .venv/bin/python benchmarks/bench_fit.py [--naive-gammas 5] [--repeat 3]

The dictionary is synthetic (tests/synthetic_dictionary.py) with the paper's grid: 38 mu x 41 alpha x
11 g x 2 t = 34,276 records x 3 channels x 200 px. The measurement is 5 materials x 3 channels x
2 thicknesses, with gamma searched over [0.8, 1.0] step 0.001 (201 values, Eq. 3), g chosen by Eq. (4),
and all fits (Eq. 1, at the chosen g and free, with runner-ups and flatness checks). Two figures: the
Eq. 1-4 search alone (the gamma sweep, the choice of g and every channel's best record, which is what
the straightforward implementation computes), and the whole measurement, which adds each channel's
intervals, refined estimate and status (stepedge.fit.intervals).

The straightforward implementation scales the measured profiles by each gamma, re-estimates their
wavelet gradients and recomputes Eq. (2) against every record pixel by pixel. It is run on a subset of
the gammas (always including the gamma the fast path selects) and its time extrapolated to all 201.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synthetic_dictionary import (  # noqa: E402
    BLACK_RGB,
    WHITE_RGB,
    clean_measurement_profiles,
    make_dictionary,
    paper_grid,
    synthetic_profiles,
)

from stepedge.capture.profiles import Profiles  # noqa: E402
from stepedge.config import FitSettings  # noqa: E402
from stepedge.fit.distance import profile_distance, wavelet_gradient_magnitude  # noqa: E402
from stepedge.fit.measurement import fit_measurements, select_gamma  # noqa: E402
from stepedge.fit.search import (  # noqa: E402  # noqa: E402
    g_objective,
    gamma_grid,
    objective_at_gamma,
    prepare_dictionary,
    quadratic_coefficients,
    validate_measurement,
)

MATERIALS = {  # Table 1 of the paper, g = 0.4 (channel G values)
    "Cyan": (4.5, 0.7),
    "Magenta": (3.0, 0.1),
    "Yellow": (3.75, 0.995),
    "BlackPlus": (5.5, 0.35),
    "PureWhite": (9.0, 0.9997),
}
GAMMA_TRUE = 0.913
NOISE_SD = 0.005


class AnalyticDerivatives:
    """The synthetic model's derivatives (t, g, mu, alpha, parameter, channel, pixel) with respect to the
    sample thickness and the white albedo, by central differences, evaluated where indexed (the fit reads
    only its reference records'; the whole array would be 0.2 GB)."""

    parameters = ("thickness", "reflector_white")

    def __init__(self, d) -> None:
        self.d = d
        self.shape = (d.t_mm.size, d.g.size, d.mu_per_mm.size, d.alpha.size, 2, 3, d.x_mm.size)

    def __getitem__(self, key):
        it, ig, im, ia = key
        d, h = self.d, 1e-4
        t = np.asarray(d.t_mm[it], dtype=float)[..., None]
        args = (d.mu_per_mm[im], d.alpha[ia], d.g[ig])
        out = np.empty(t.shape[:-1] + (2, 3, d.x_mm.size))
        for c in range(3):
            w, b = WHITE_RGB[c], BLACK_RGB[c]
            out[..., 0, c, :] = (
                synthetic_profiles(d.x_mm, t + h, *args, w, b) - synthetic_profiles(d.x_mm, t - h, *args, w, b)
            )[..., 0, :] / (2 * h)
            out[..., 1, c, :] = (
                synthetic_profiles(d.x_mm, t, *args, w + h, b) - synthetic_profiles(d.x_mm, t, *args, w - h, b)
            )[..., 0, :] / (2 * h)
        return out


def naive_objectives(prepared, measurements, gamma, lambda_):
    """Eq. (1) objective of every record for every material/channel, recomputed from pixels."""
    out = []
    for m in measurements:
        t_idx = validate_measurement(prepared, m)
        scaled = gamma * np.asarray(m.values, dtype=np.float64)
        grad = wavelet_gradient_magnitude(scaled, prepared.gradient)
        obj = np.zeros((scaled.shape[1], prepared.n_record))
        for c in range(scaled.shape[1]):
            for j, ti in enumerate(t_idx):
                obj[c] += profile_distance(
                    scaled[j, c],
                    prepared.profiles[ti, c],
                    lambda_=lambda_,
                    gradient=prepared.gradient,
                    grad_pa=grad[j, c],
                    grad_ps=prepared.gradients[ti, c],
                )
        out.append(obj)
    return out


def eq_1_to_4_search(prepared, measurements, cfg) -> list[np.ndarray]:
    """Gamma by Eq. 3, g by Eq. 4 and every channel's best record at that g and free (Eq. 1): the
    closed-form search, without intervals."""
    coeffs = quadratic_coefficients(prepared, list(measurements))
    gamma = select_gamma(coeffs, cfg)[0]
    objectives = [objective_at_gamma(q, gamma, cfg.lambda_) for q in coeffs]
    ig = int(np.argmin(g_objective(objectives, prepared.grid_shape)))
    per_g = prepared.n_record // prepared.g.size
    return [np.stack([o[:, ig * per_g : (ig + 1) * per_g].argmin(axis=1), o.argmin(axis=1)]) for o in objectives]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--naive-gammas", type=int, default=5, help="gammas the naive path evaluates")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of the fast measurement")
    ap.add_argument("--thickness-sd-mm", type=float, default=0.01, help="the budget's sd of each sample thickness (mm)")
    ap.add_argument("--white-sd", type=float, default=0.005, help="the budget's sd of the white albedo")
    args = ap.parse_args()

    cfg = FitSettings.from_section()
    t0 = time.perf_counter()
    d = make_dictionary(**paper_grid(), seed=1)
    t1 = time.perf_counter()
    prepared = prepare_dictionary(
        d.records,
        t_mm=d.t_mm,
        g=d.g,
        mu_per_mm=d.mu_per_mm,
        alpha=d.alpha,
        channel=d.channel,
        x_mm=d.x_mm,
        stderr=d.stderr,
        gradient=cfg.gradient,
    )
    t2 = time.perf_counter()
    budgeted = dataclasses.replace(
        prepared,
        derivatives=AnalyticDerivatives(d),
        derivative_parameters=AnalyticDerivatives.parameters,
        setup_sd={"reflector_white": np.array([args.white_sd])},
        thickness_sd_mm=args.thickness_sd_mm,
    )
    n_rec = prepared.n_record * prepared.t_mm.size
    print(
        f"dictionary: {n_rec} records x {len(d.channel)} channels x {d.x_mm.size} px "
        f"(synthetic, built {t1 - t0:.2f} s; one-time gradient precomputation {t2 - t1:.2f} s)"
    )

    rng = np.random.default_rng(7)
    ms = []
    for name, (mu, a) in MATERIALS.items():
        prof = clean_measurement_profiles(d, mu, a, 0.4) / GAMMA_TRUE
        prof = prof + NOISE_SD * rng.standard_normal(prof.shape)
        ms.append(
            Profiles(
                material=name,
                thickness_mm=tuple(float(t) for t in d.t_mm),
                values=prof,
                x_mm=d.x_mm,
                stderr=np.full(prof.shape, NOISE_SD),
                bands=tuple(d.channel),
            )
        )
    gs = cfg.gamma
    gammas = gamma_grid(gs.min, gs.max, gs.step)
    print(
        f"measurement: {len(ms)} materials x 3 channels x 2 thicknesses, {gammas.size} gammas "
        f"[{gs.min}, {gs.max}] step {gs.step}, g by Eq. 4, lambda {cfg.lambda_}"
    )

    load_before = os.getloadavg()[0]
    times, search_times, budget_times = [], [], []
    cpu = {"search": [], "whole": [], "budget": []}  # CPU seconds of this process, beside the wall clock
    for _ in range(max(1, args.repeat)):
        s, c = time.perf_counter(), time.process_time()
        eq_1_to_4_search(prepared, ms, cfg)
        search_times.append(time.perf_counter() - s)
        cpu["search"].append(time.process_time() - c)
        s, c = time.perf_counter(), time.process_time()
        res = fit_measurements(prepared, ms, cfg)
        times.append(time.perf_counter() - s)
        cpu["whole"].append(time.process_time() - c)
        s, c = time.perf_counter(), time.process_time()
        res_budget = fit_measurements(budgeted, ms, cfg)
        budget_times.append(time.perf_counter() - s)
        cpu["budget"].append(time.process_time() - c)
    fast, search, with_budget = min(times), min(search_times), min(budget_times)
    load_after = os.getloadavg()[0]

    # naive on a subset of gammas, always including the selected one
    k = max(2, args.naive_gammas)
    subset = np.unique(
        np.r_[np.linspace(0, gammas.size - 1, k - 1).round().astype(int), int(np.argmin(np.abs(gammas - res.gamma)))]
    )
    s = time.perf_counter()
    naive = {int(i): naive_objectives(prepared, ms, gammas[i], cfg.lambda_) for i in subset}
    naive_time = time.perf_counter() - s
    per_gamma = naive_time / subset.size
    naive_total = per_gamma * gammas.size

    # the same results?
    curve = np.array(res.gamma_objective)
    naive_curve = {i: sum(o.min(axis=1).sum() for o in objs) / gammas[i] for i, objs in naive.items()}
    curve_rel = max(abs(naive_curve[i] - curve[i]) / curve[i] for i in naive_curve)
    i_star = int(np.argmin(np.abs(gammas - res.gamma)))
    naive_best_in_subset = min(naive_curve, key=naive_curve.get)
    objs = naive[i_star]
    n_g = prepared.g.size
    naive_g = np.sum([o.reshape(o.shape[0], n_g, -1).min(axis=2).sum(axis=0) for o in objs], axis=0)
    ig = int(np.argmin(naive_g))
    per_g = prepared.n_record // n_g
    same_fits = True
    for mi, o in enumerate(objs):
        for c in range(o.shape[0]):
            f_con = res.constrained[3 * mi + c]
            f_free = res.free[3 * mi + c]
            b_con = ig * per_g + int(np.argmin(o[c, ig * per_g : (ig + 1) * per_g]))
            b_free = int(np.argmin(o[c]))
            same_fits &= prepared.medium(b_con) == f_con.medium
            same_fits &= prepared.medium(b_free) == f_free.medium
            same_fits &= abs(o[c, b_con] - f_con.fit_error) <= 1e-9 * f_con.fit_error

    print()
    print(f"{'':28s}{'closed form':>14s}{'naive':>16s}{'ratio':>10s}")
    print(
        f"{'Eq. 1-4 search [s]':28s}{search:14.3f}{naive_total:16.1f}{naive_total / search:10.0f}x"
        f"   (naive: {subset.size} gammas in {naive_time:.1f} s, {per_gamma:.2f} s/gamma, x {gammas.size})"
    )
    print(
        f"{'whole measurement [s]':28s}{fast:14.3f}{'':16s}{'':10s}   (the search, the intervals, refined "
        f"estimates and statuses of all {3 * len(ms)} channels)"
    )
    print(
        f"search runs [s]: {', '.join(f'{t:.3f}' for t in search_times)}; requirement < 2 s: "
        f"{'PASS' if search < 2.0 else 'FAIL'}"
    )
    print(
        f"{'... with the setup budget [s]':28s}{with_budget:14.3f}{'':16s}{'':10s}   (sd thickness "
        f"{args.thickness_sd_mm} mm per sample, white albedo {args.white_sd}: 3 columns; requirement < 2 s: "
        f"{'PASS' if with_budget < 2.0 else 'FAIL'})"
    )
    print(f"whole measurement runs [s]: {', '.join(f'{t:.3f}' for t in times)} (median {statistics.median(times):.3f})")
    print(
        f"with the budget [s]: {', '.join(f'{t:.3f}' for t in budget_times)} "
        f"(median {statistics.median(budget_times):.3f})"
    )
    print(
        f"CPU seconds (min of the runs): Eq. 1-4 search {min(cpu['search']):.3f}, whole measurement "
        f"{min(cpu['whole']):.3f}, with the budget {min(cpu['budget']):.3f} (budget / without "
        f"{min(cpu['budget']) / min(cpu['whole']):.2f}); load average {load_before:.2f} before, {load_after:.2f} after "
        f"on {os.cpu_count()} cores"
    )
    print()
    print(
        f"gamma selected: {res.gamma:.3f} (injected {GAMMA_TRUE}); naive best of its subset: "
        f"{gammas[naive_best_in_subset]:.3f}; g selected: fast {res.g_selected}, naive {prepared.g[ig]}"
    )
    print(f"Eq. 3 objective at the naive gammas, max relative difference: {curve_rel:.2e}")
    print(f"same best records (constrained and free, all 15 fits) and fit errors to 1e-9: {same_fits}")
    same = curve_rel < 1e-9 and same_fits and prepared.g[ig] == res.g_selected and naive_best_in_subset == i_star
    print(f"RESULT: both implementations give the same result: {same}")
    print()
    for f, fb in zip(res.constrained, res_budget.constrained):
        m = f.medium
        iv, ivb = f.uncertainty.intervals["mu_per_mm"], fb.uncertainty.intervals["mu_per_mm"]
        print(
            f"  {f.material:10s} {f.channel}  mu {m.mu_per_mm:6.2f}  alpha {m.alpha:<8g} g {m.g:.2f}  "
            f"error {f.fit_error:7.4f}  flagged {f.flagged}  mu [{iv.lo:.3g}, {iv.hi:.3g}], with the budget "
            f"[{ivb.lo:.3g}, {ivb.hi:.3g}] ({fb.uncertainty.dominant})"
        )


if __name__ == "__main__":
    main()
