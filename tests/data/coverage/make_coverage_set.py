"""Write the coverage set: truth edge profiles of media off the test dictionary's grid, each material
seen through a setup drawn from the stated uncertainties, rendered once.

    .venv/bin/python tests/data/coverage/make_coverage_set.py [--force] [--volpath-spp N]

``tests/test_coverage.py`` fits these profiles, with the paper's noise added, against a dictionary it
renders with the *nominal* setup, and counts how often the intervals hold the truth. Everything the
truth differs in from that dictionary is drawn here, seeded (:data:`SEED`):

- the media: per material one Henyey-Greenstein g, per channel its own (mu, alpha), within the
  dictionary's range (:data:`GRID`) and at least :data:`AWAY` of a grid step from every grid point;
- the setup, per material: the gel's thickness, the sample's index and the reflector's white and black
  albedos (per band) drawn from normal distributions with the sds of :data:`SETUP_SD`; per sample,
  its thickness (the nominal 0.5 and 1 mm plus a draw of sd ``thickness_mm``);
- the seeds: every truth profile is rendered from seeds of its own (:data:`TRUTH_SEED`), never the
  dictionary's.

The truth is rendered with the fast renderer (``stepedge.render.fastpath``, tied to stock volpath by
``tests/test_fastpath.py``) at :data:`TRUTH_PATHS` paths per profile, 16 times the test dictionary's,
so that its own Monte Carlo error (mostly common to the pixels) is a sixteenth of the dictionary's in
variance. A few of the truth channels are rendered again by stock Mitsuba volpath
(``stepedge.render.volpath``, at ``--volpath-spp`` samples per pixel) through the same drawn setup:
the test checks that the two agree within their standard errors, which ties this set to the
independent reference.

Writes ``truth.npz`` (``values`` and ``stderr`` (material, thickness, band, pixel), ``x_mm``, the volpath
records ``volpath_values`` and ``volpath_stderr`` (record, band, pixel) and the fast renderer's of the
same (``volpath_fast``)) and ``truth.json`` (the draws, the render settings, the key of both, the
seconds) beside this script. The key (:func:`coverage_key`) is a hash of everything that determines
the profiles but the renderer's code; the test recomputes it from this file's definitions.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent

#: The test dictionary's grid: the paper's mu from 2 to 12 per mm and alpha from 0.5 to 0.999 (its
#: steps), g from 0.1 to 0.7 in steps of 0.2, the nominal thicknesses.
GRID = {
    "t_mm": [0.5, 1.0],
    "g": [0.1, 0.3, 0.5, 0.7],
    "mu_per_mm": [2.0, 2.25, 2.5, 2.75, 3.0, 3.25, 3.5, 3.75, 4.0, 4.5, 5.0, 5.5, 6.0, 6.5, 7.0, 7.5, 8.0]
    + [9.0, 10.0, 11.0, 12.0],
    "alpha": [0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.875, 0.9, 0.915, 0.92, 0.93, 0.94, 0.95, 0.96]
    + [0.97, 0.98, 0.99, 0.993, 0.995, 0.996, 0.997, 0.998, 0.999],
}
#: The setup's uncertainty (config ``setup.uncertainty``): the default thickness sd (a micrometer's),
#: and a gel thickness, a sample index and reflector albedos known to these sds.
SETUP_SD = {
    "thickness_mm": 0.01,
    "gel_thickness_mm": 0.005,
    "sample_ior": 0.02,
    "reflector_white_albedo": 0.004,
    "reflector_black_albedo": 0.002,
}
#: The nominal configuration both the dictionary and (with the drawn setup) the truth are rendered with.
NOMINAL: dict[str, Any] = {
    "samples": None,
    "calibration_sheet": None,
    "grid": GRID,
    "setup": {"reflector": {"albedo_source": "config"}, "uncertainty": SETUP_SD},
    "render": {"integrator": "fast", "paths_per_set": 16384, "passes": 8, "seed": 11, "shard_size": 1000},
}
MATERIALS = 72
SEED = 20261225
TRUTH_SEED = 977
TRUTH_PATHS = 262144
TRUTH_PASSES = 16
#: The truth's ranges, inside the grid's: (lo, hi) of g, of log mu and of logit alpha.
G_RANGE = (0.15, 0.65)
MU_RANGE = (2.5, 10.0)
ALPHA_RANGE = (0.55, 0.995)
#: A truth keeps at least this share of the local grid step from every grid point on each axis.
AWAY = 0.2
#: The truth channels stock volpath renders again: (material, thickness index, band index).
VOLPATH_RECORDS = ((0, 0, 1), (1, 1, 0), (2, 0, 2))
VOLPATH_SEED = 31
VOLPATH_SPP = 8192
#: The fast renderer's paths for its records of the volpath media: 16 times the truth's, so that the
#: comparison's standard error is volpath's.
TIE_PATHS = 16 * TRUTH_PATHS


def _logit(a: float) -> float:
    return math.log(a / (1 - a))


def _away(value: float, axis: list[float]) -> bool:
    """Whether ``value`` keeps :data:`AWAY` of the local step from every point of ``axis`` (same scale)."""
    ax = np.asarray(axis)
    i = int(np.clip(np.searchsorted(ax, value), 1, ax.size - 1))
    step = ax[i] - ax[i - 1]
    return bool(np.min(np.abs(ax - value)) >= AWAY * step)


def _draw_off_grid(rng: np.random.Generator, lo: float, hi: float, axis: list[float]) -> float:
    while True:
        v = float(rng.uniform(lo, hi))
        if _away(v, axis):
            return v


def draws() -> list[dict[str, Any]]:
    """The materials: per material its g, its channels' (mu, alpha), its drawn setup and its samples'
    thicknesses; deterministic (:data:`SEED`)."""
    rng = np.random.default_rng(SEED)
    log_mu = [math.log(m) for m in GRID["mu_per_mm"]]
    logit_alpha = [_logit(a) for a in GRID["alpha"]]
    out = []
    for k in range(MATERIALS):
        g = _draw_off_grid(rng, *G_RANGE, GRID["g"])
        channels = []
        for _ in range(3):
            mu = math.exp(_draw_off_grid(rng, math.log(MU_RANGE[0]), math.log(MU_RANGE[1]), log_mu))
            a = _logit(ALPHA_RANGE[0]), _logit(ALPHA_RANGE[1])
            alpha = 1 / (1 + math.exp(-_draw_off_grid(rng, *a, logit_alpha)))
            channels.append({"mu_per_mm": round(mu, 6), "alpha": round(alpha, 8)})
        white = [0.985, 0.972, 0.971]
        black = [0.024, 0.023, 0.026]
        out.append(
            {
                "material": f"M{k:03d}",
                "g": round(g, 6),
                "channels": channels,
                "thickness_mm": [round(t + SETUP_SD["thickness_mm"] * rng.standard_normal(), 6) for t in GRID["t_mm"]],
                "gel_thickness_mm": round(0.02 + SETUP_SD["gel_thickness_mm"] * rng.standard_normal(), 6),
                "sample_ior": round(1.5 + SETUP_SD["sample_ior"] * rng.standard_normal(), 6),
                "white_albedo": [
                    round(w + SETUP_SD["reflector_white_albedo"] * rng.standard_normal(), 6) for w in white
                ],
                "black_albedo": [
                    round(b + SETUP_SD["reflector_black_albedo"] * rng.standard_normal(), 6) for b in black
                ],
            }
        )
    return out


def truth_config(draw: dict[str, Any]) -> dict[str, Any]:
    """The configuration of one material's truth: the nominal one with its drawn setup."""
    cfg = json.loads(json.dumps(NOMINAL))
    cfg["setup"].update(
        {
            "gel": {"thickness_mm": draw["gel_thickness_mm"]},
            "sample": {"ior": draw["sample_ior"]},
            "reflector": {
                "albedo_source": "config",
                "white_albedo": draw["white_albedo"],
                "black_albedo": draw["black_albedo"],
            },
        }
    )
    cfg["render"].update({"paths_per_set": TRUTH_PATHS, "passes": TRUTH_PASSES, "seed": TRUTH_SEED})
    return cfg


def coverage_key(volpath_spp: int = VOLPATH_SPP) -> str:
    """SHA-256 of everything that determines the stored profiles but the renderer's code."""
    from stepedge.config import load_config
    from stepedge.render.dictionary import provenance

    nominal = provenance(load_config(NOMINAL))
    doc = {
        "setup": nominal["setup"],
        "render": nominal["render"],
        "draws": draws(),
        "truth": {"paths": TRUTH_PATHS, "passes": TRUTH_PASSES, "seed": TRUTH_SEED},
        "volpath": {"records": VOLPATH_RECORDS, "seed": VOLPATH_SEED, "spp": volpath_spp, "fast_paths": TIE_PATHS},
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _render_truth(draw: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """One material's truth (thickness, band, pixel): each band from its own channel's medium."""
    from stepedge.config import load_config
    from stepedge.render.fastpath import FastRenderer
    from stepedge.seeds import set_seed

    cfg = load_config(truth_config(draw))
    n_t, n_c, n_p = len(GRID["t_mm"]), 3, cfg.setup.record.pixels
    values, stderr = np.empty((n_t, n_c, n_p)), np.empty((n_t, n_c, n_p))
    for c, ch in enumerate(draw["channels"]):
        renderer = FastRenderer(cfg.setup, cfg.render, [ch["alpha"]])
        for j, t in enumerate(draw["thickness_mm"]):
            seed = set_seed(cfg.render.seed, t_mm=t, g=draw["g"], mu_per_mm=ch["mu_per_mm"])
            res = renderer.render_set(t_mm=t, g=draw["g"], mu_per_mm=ch["mu_per_mm"], seed=seed)
            values[j, c], stderr[j, c] = res.mean[0, c], res.stderr[0, c]
    return values, stderr


def _render_volpath(draw: dict[str, Any], j: int, c: int, spp: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Stock volpath's record (band, pixel) of channel ``c``'s medium at thickness ``j``, drawn setup."""
    from stepedge.config import load_config
    from stepedge.medium import Medium
    from stepedge.render.volpath import RecordRenderer

    data = truth_config(draw)
    data["render"] = {"integrator": "volpath", "spp": spp, "spp_per_pass": spp // 16, "seed": VOLPATH_SEED}
    cfg = load_config(data)
    ch = draw["channels"][c]
    medium = Medium(mu_per_mm=ch["mu_per_mm"], alpha=ch["alpha"], g=draw["g"])
    res = RecordRenderer(cfg.setup, cfg.render).render(t_mm=draw["thickness_mm"][j], medium=medium, seed=VOLPATH_SEED)
    return res.mean, res.stderr, res.nan_samples


def tie_records(materials: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """The fast renderer's records (record, band, pixel) of the volpath records' media and drawn setups, at
    :data:`TIE_PATHS` paths, and their standard errors."""
    from stepedge.config import load_config
    from stepedge.render.fastpath import FastRenderer
    from stepedge.seeds import set_seed

    means, stderrs = [], []
    for m, j, c in VOLPATH_RECORDS:
        d = materials[m]
        data = truth_config(d)
        data["render"].update({"paths_per_set": TIE_PATHS})
        cfg = load_config(data)
        ch, t = d["channels"][c], d["thickness_mm"][j]
        seed = set_seed(cfg.render.seed, t_mm=t, g=d["g"], mu_per_mm=ch["mu_per_mm"])
        res = FastRenderer(cfg.setup, cfg.render, [ch["alpha"]]).render_set(
            t_mm=t, g=d["g"], mu_per_mm=ch["mu_per_mm"], seed=seed
        )
        means.append(res.mean[0])
        stderrs.append(res.stderr[0])
    return np.stack(means), np.stack(stderrs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="overwrite an existing set")
    ap.add_argument("--volpath-spp", type=int, default=VOLPATH_SPP)
    args = ap.parse_args(argv)
    if (HERE / "truth.npz").exists() and not args.force:
        print("truth.npz exists (--force to overwrite)", file=sys.stderr)
        return 1
    from stepedge.config import load_config

    materials = draws()
    t0 = time.process_time()
    out = [_render_truth(d) for d in materials]
    fast_s = time.process_time() - t0
    values = np.stack([v for v, _ in out]).astype(np.float32)
    stderr = np.stack([s for _, s in out]).astype(np.float32)
    vp_mean, vp_se, vp_nan = [], [], []
    t1 = time.process_time()
    for m, j, c in VOLPATH_RECORDS:
        mean, se, nan = _render_volpath(materials[m], j, c, args.volpath_spp)
        vp_mean.append(mean)
        vp_se.append(se)
        vp_nan.append(nan)
    volpath_s = time.process_time() - t1
    vp_fast, vp_fast_se = tie_records(materials)
    cfg = load_config(NOMINAL)
    n_p, w = cfg.setup.record.pixels, cfg.setup.record.width_mm
    x_mm = -w / 2 + (np.arange(n_p) + 0.5) * w / n_p
    tmp = HERE / "truth.tmp.npz"
    np.savez_compressed(
        tmp,
        values=values,
        stderr=stderr,
        x_mm=x_mm,
        volpath_values=np.stack(vp_mean).astype(np.float32),
        volpath_stderr=np.stack(vp_se).astype(np.float32),
        volpath_fast=vp_fast.astype(np.float32),
        volpath_fast_stderr=vp_fast_se.astype(np.float32),
    )
    tmp.replace(HERE / "truth.npz")
    doc = {
        "key": coverage_key(args.volpath_spp),
        "materials": materials,
        "setup_sd": SETUP_SD,
        "truth": {"paths": TRUTH_PATHS, "passes": TRUTH_PASSES, "seed": TRUTH_SEED},
        "volpath": {
            "records": VOLPATH_RECORDS,
            "seed": VOLPATH_SEED,
            "spp": args.volpath_spp,
            "fast_paths": TIE_PATHS,
            "nan_samples": vp_nan,
        },
        "cpu_seconds": {"fast_truth": round(fast_s, 1), "volpath": round(volpath_s, 1)},
    }
    (HERE / "truth.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {HERE / 'truth.npz'}: fast truth {fast_s:.0f} CPU s, volpath {volpath_s:.0f} CPU s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
