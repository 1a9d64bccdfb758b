"""Fast renderer vs stock volpath on the paper's setup, its cost per event, and the paper dictionary's cost.

1. **Efficiency** with the paper's setup (``config/paper.yaml``: the glossy reflector of GGX roughness
   0.15 under its coating, GGX 0.05 sample surfaces, max_depth 4096). For each record of
   ``bench_volpath.RECORDS`` (thin/dense slab, low/high albedo, g = 0.4) the record is rendered with
   volpath and its whole path set (t, g, mu; all 41 albedos of the paper's alpha axis) with
   :mod:`stepedge.render.fastpath` in 64 passes of the paper config's pass size (the variance from 64 batch
   means). Printed: the per-pixel relative variance of each (median over pixels and channels), the
   efficiency 1 / (variance x time) of each and their ratio (the fast time is the set time divided
   by the 41 records the set yields; both on the same threads), the fast time of a set of the paper
   config's size, the share of it spent tracing, and the paths per set that reach volpath's noise
   at 250k spp.
2. **Cost per event** on the demo's smooth stack (Lambertian reflector): the stripped kernel of
   ``kernels.stripped_trace`` (the same sampling in plain Dr.Jit with analytic planes), the renderer
   (analytic planes, Mitsuba's BSDFs, medium and phase function) and the renderer as it was before,
   every step a ``scene.ray_intersect`` (``kernels.SceneTracer``): ns per event and the ratios.
3. **The paper dictionary** with ``config/paper.yaml`` as it stands (its paths per set, passes and
   shard size): path sets of 4 of its passes timed across the paper's mu axis (both thicknesses,
   g = 0.4; wall and CPU time), scaled to its paths per set and summed over
   the 836 sets, plus every render job's start on an empty Dr.Jit kernel cache (a job rendering
   one small set in a fresh process with ``HOME`` pointing at an empty folder, minus the same job on
   the warm cache's set time), in core-hours on this machine.

4. **Rough interfaces**: path sets of the paper's setup with the energy-conserving interfaces
   (``setup.interfaces: multiple_scattering``) and Mitsuba's single-scattering ``roughdielectric``
   side by side, with the same tracer: CPU and wall seconds per set, the ratio, and how much brighter
   a record is with the light the single-scattering model drops. Beside them the single-scattering sets
   with one path per lane (``fastpath.PATHS_PER_LANE = 1``), the tracer's cost before a lane chained
   its paths: the same paths bit for bit, so the last ratio compares an energy-conserving set with what
   a single-scattering set cost before.

    .venv/bin/python benchmarks/bench_fastpath.py [--spp 1024] [--threads 2] [--sections rough dictionary]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_volpath import PAPER_SPP, RECORDS  # noqa: E402
from kernels import SceneTracer, stripped_trace  # noqa: E402

from stepedge.config import load_config  # noqa: E402
from stepedge.medium import Medium  # noqa: E402
from stepedge.render import fastpath  # noqa: E402
from stepedge.render.dictionary import derivative_parameters, n_shards  # noqa: E402
from stepedge.render.fastpath import FastRenderer, FastTracer, accumulate  # noqa: E402
from stepedge.render.volpath import RecordRenderer  # noqa: E402
from stepedge.seeds import pass_seed  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "config" / "paper.yaml"
#: a render job of one small path set: its wall time in a fresh process is a job's start-up cost
JOB = """
import time, yaml, sys
t0 = time.perf_counter()
from stepedge.config import load_config
from stepedge.render.fastpath import FastRenderer
data = yaml.safe_load(open(sys.argv[1]))
data.update(samples=None, calibration_sheet=None)
data["render"].update(paths_per_set=4096, passes=4, threads=int(sys.argv[2]))
cfg = load_config(data)
r = FastRenderer(cfg.setup, cfg.render, cfg.grid.alpha)
t1 = time.perf_counter()
r.render_set(t_mm=0.5, g=0.4, mu_per_mm=2.0, seed=1)
t2 = time.perf_counter()
r.render_set(t_mm=1.0, g=0.4, mu_per_mm=30.0, seed=1)
print(t2 - t0, time.perf_counter() - t2)
"""


def _relvar(mean: np.ndarray, stderr: np.ndarray, n: int) -> float:
    """Median relative variance of one sample (path) per pixel: n * (stderr / mean)^2."""
    ok = mean > 1e-4
    return float(np.median(n * (stderr[ok] / mean[ok]) ** 2))


def _paper_config(threads: int) -> dict:
    data = yaml.safe_load(PAPER.read_text())
    data.update(samples=None, calibration_sheet=None)
    data["render"]["threads"] = threads
    return data


def efficiency(args, data) -> float:
    alphas = tuple(data["grid"]["alpha"])
    cfg = load_config(data)
    lanes = cfg.render.paths_per_set // cfg.render.passes  # the paper config's paths per pass
    args.paths = args.passes * lanes
    render = dataclasses.replace(cfg.render, paths_per_set=args.paths, passes=args.passes)
    n_pix = cfg.setup.record.pixels
    vol = RecordRenderer(
        cfg.setup, dataclasses.replace(render, integrator="volpath", spp=args.spp, spp_per_pass=min(args.spp, 1024))
    )
    fast = FastRenderer(cfg.setup, render, alphas)
    vol.render(t_mm=0.5, medium=Medium(mu_per_mm=2.0, alpha=0.5, g=0.4), seed=0)
    fast.render_set(t_mm=0.5, g=0.4, mu_per_mm=2.0, seed=0)  # compile kernels outside the timing
    s = cfg.setup
    print(
        f"1. paper setup (config/paper.yaml): reflector GGX {s.reflector.roughness} under a "
        f"{s.reflector.coating_thickness_mm} mm coating, sample GGX {s.sample.roughness}, max_depth "
        f"{render.max_depth}; variant {vol.variant}, {args.threads} threads; volpath {args.spp} spp x {n_pix} "
        f"pixels per record; fast {args.paths} paths per set in {args.passes} passes of {lanes} (the paper "
        f"config's pass size) for {len(alphas)} alphas, 3 channels"
    )
    print(
        f"{'record':20s} {'vol s':>7s} {'fast s/set':>10s} {'trace%':>6s} {'relvar vol':>10s} "
        f"{'relvar fast':>11s} {'eff. ratio':>10s} {'paths for paper noise':>21s}"
    )
    needed = []
    tr, refl = fast.tracer, cfg.setup.reflector
    for label, t, mu, alpha, g in RECORDS:
        t0 = time.perf_counter()
        v = vol.render(t_mm=t, medium=Medium(mu_per_mm=mu, alpha=alpha, g=g), seed=1)
        tv = time.perf_counter() - t0
        tr.update(t_mm=t, g=g, mu_per_mm=mu)
        per = args.paths // args.passes
        t_trace = t_acc = 0.0
        means = []
        for p in range(args.passes):
            t0 = time.perf_counter()
            ps = tr.trace(pass_seed(1000, p), per, max(alphas))
            t1 = time.perf_counter()
            means.append(accumulate(ps, alphas, refl.black_albedo, refl.white_albedo, n_pix, cfg.setup.record.width_mm))
            t_acc += time.perf_counter() - t1
            t_trace += t1 - t0
        m = np.stack(means)
        ia = int(np.argmin(np.abs(np.array(alphas) - alpha)))
        fm = m[:, ia].mean(axis=0)
        fs = m[:, ia].std(axis=0, ddof=1) / np.sqrt(args.passes)
        tf = t_trace + t_acc
        var_v = _relvar(v.mean, v.stderr, args.spp)  # per volpath sample of a pixel
        var_f = _relvar(fm, fs, args.paths)  # per fast path (each path serves every pixel)
        eff_v = 1.0 / ((var_v / args.spp) * tv)
        eff_f = 1.0 / ((var_f / args.paths) * (tf / len(alphas)))
        n_paper = var_f / var_v * PAPER_SPP  # paths per set for volpath@250k stderr
        needed.append(n_paper)
        print(
            f"{label:20s} {tv:7.2f} {tf * cfg.render.paths_per_set / args.paths:10.2f} {100 * t_trace / tf:6.1f} "
            f"{var_v:10.3f} {var_f:11.3f} "
            f"{eff_f / eff_v:10.0f} {n_paper:21.0f}"
        )
    return max(needed)


def cost_per_event(args) -> None:
    cfg = load_config(
        {
            "samples": None,
            "calibration_sheet": None,
            "render": {"integrator": "fast", "max_depth": 1024, "threads": args.threads},
        }
    )
    n = args.event_paths
    tracer, scene = FastTracer(cfg.setup, cfg.render), SceneTracer(cfg.setup, cfg.render)
    print(
        f"2. cost per event, demo stack (smooth interfaces, Lambertian reflector), {n} paths, "
        f"{args.threads} threads (best of 3):"
    )
    print(
        f"{'record':20s} {'events/path':>11s} {'stripped ns':>11s} {'renderer ns':>11s} {'scene ns':>9s} "
        f"{'renderer/stripped':>17s} {'scene/renderer':>14s} {'mean k: stripped, renderer, scene':>34s}"
    )
    for label, t, mu, _, g in (RECORDS[0], RECORDS[2]):
        tracer.update(t_mm=t, g=g, mu_per_mm=mu)
        scene.update(t_mm=t, g=g, mu_per_mm=mu)
        best = {"stripped": np.inf, "renderer": np.inf, "scene": np.inf}
        cap = int(n * (4 + 0.5 * mu * t))
        for rep in range(4):  # the first round compiles
            t0 = time.perf_counter()
            w_s, k_s, depth = stripped_trace(cfg.setup, t, mu, g, n, 11 + rep, cfg.render.max_depth, cap)
            t1 = time.perf_counter()
            ps = tracer.trace(21 + rep, n, 1.0)
            t2 = time.perf_counter()
            w_c, k_c, _ = scene.trace(31 + rep, n, cap)
            t3 = time.perf_counter()
            if rep:
                best = {
                    "stripped": min(best["stripped"], t1 - t0),
                    "renderer": min(best["renderer"], t2 - t1),
                    "scene": min(best["scene"], t3 - t2),
                }
        events = float(np.asarray(depth).mean())
        ns = {key: 1e9 * v / (n * events) for key, v in best.items()}
        ks = f"{np.asarray(k_s).mean():.2f}, {ps.k.mean():.2f}, {np.asarray(k_c).mean():.2f}"
        print(
            f"{label:20s} {events:11.1f} {ns['stripped']:11.1f} {ns['renderer']:11.1f} {ns['scene']:9.1f} "
            f"{ns['renderer'] / ns['stripped']:17.1f} {ns['scene'] / ns['renderer']:14.1f} {ks:>34s}"
        )


def _child_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def paper_dictionary(args, data, n_set_needed: float) -> None:
    cfg = load_config(data)
    r = cfg.render
    grid = cfg.grid
    alphas = grid.alpha
    print(
        f"3. paper dictionary (config/paper.yaml): {len(grid.mu_per_mm) * len(grid.g) * len(grid.t_mm)} path sets "
        f"x {r.paths_per_set} paths in {r.passes} passes ({n_set_needed:.0f} needed for the paper's noise at the "
        f"worst record above), {n_shards(cfg)} render jobs of {r.shard_size} sets, {args.threads} threads"
    )
    scan_mu = [1.0, 2.0, 4.0, 8.0, 14.0, 20.0, 30.0]
    lanes = r.paths_per_set // r.passes  # the paper's paths per pass, in 4 passes
    # the dictionary's record derivatives (setup.uncertainty), their geometric sides on the same share of
    # passes: 4 passes of the paper's, or as many as that share needs to be a whole pass
    derivs = derivative_parameters(cfg)
    u = cfg.setup.uncertainty
    share = u.geometric_passes(r.passes) / r.passes
    n_scan = max(4, round(1 / share)) if share > 0 else 4
    scan = dataclasses.replace(r, paths_per_set=n_scan * lanes, passes=n_scan, threads=args.threads)
    setup = dataclasses.replace(cfg.setup, uncertainty=dataclasses.replace(u, derivative_passes=round(n_scan * share)))
    print(
        f"   with the record derivatives {', '.join(derivs) or 'none'} (geometric sides on {share:.0%} of the passes)"
    )
    fr = FastRenderer(setup, scan, alphas, derivs)
    fr.render_set(t_mm=0.5, g=0.4, mu_per_mm=2.0, seed=0)  # kernels compiled outside the timing
    wall, cpu = {}, {}
    for t in grid.t_mm:
        wall[t], cpu[t] = [], []
        for mu in scan_mu:
            t0, c0 = time.perf_counter(), time.process_time()
            fr.render_set(t_mm=t, g=0.4, mu_per_mm=mu, seed=5)
            wall[t].append((time.perf_counter() - t0) / scan.paths_per_set)
            cpu[t].append((time.process_time() - c0) / scan.paths_per_set)
        print(
            f"   t {t}: s per set of {scan.paths_per_set} paths ({n_scan} passes of {lanes}), wall (CPU): "
            + " ".join(
                f"mu {mu:g}: {w * scan.paths_per_set:.2f} ({c * scan.paths_per_set:.2f})"
                for mu, w, c in zip(scan_mu, wall[t], cpu[t])
            )
        )

    def total(per_path):
        return (
            sum(float(np.interp(grid.mu_per_mm, scan_mu, per_path[t]).sum()) for t in grid.t_mm)
            * len(grid.g)
            * r.paths_per_set
        )

    sets_wall, sets_cpu = total(wall), total(cpu)
    # a render job's start (imports, plugins, kernels) on an empty and on a warm kernel cache
    with tempfile.TemporaryDirectory() as home, tempfile.NamedTemporaryFile("w", suffix=".yaml") as cfg_file:
        yaml.safe_dump(data, cfg_file)
        cfg_file.flush()
        starts = {}
        for name, extra in (("cold", {"HOME": home}), ("warm", {})):
            c0 = _child_cpu_s()
            out = subprocess.run(
                [sys.executable, "-c", JOB, cfg_file.name, str(args.threads)],
                env={**os.environ, **extra},
                capture_output=True,
                text=True,
                check=True,
            )
            first_wall, second_wall = (float(v) for v in out.stdout.split()[-2:])
            starts[name] = (first_wall, _child_cpu_s() - c0)
    jobs = n_shards(cfg)
    (cold_wall, cold_cpu), (warm_wall, warm_cpu) = starts["cold"], starts["warm"]
    print(
        f"   a job's start and two small sets in a fresh process: {cold_wall:.1f} s wall, {cold_cpu:.1f} s CPU on an "
        f"empty kernel cache; {warm_wall:.1f} s wall, {warm_cpu:.1f} s CPU on a warm one"
    )
    print(
        f"   paper dictionary: path sets {sets_cpu / 3600:.2f} CPU-hours ({sets_wall / 3600:.2f} h wall on "
        f"{args.threads} threads under the machine's load) + {jobs} cold job starts x {cold_cpu:.1f} s CPU = "
        f"{(sets_cpu + jobs * cold_cpu) / 3600:.2f} core-hours"
    )


def rough_interfaces(args, data) -> None:
    """The cost of energy-conserving rough interfaces: path sets of the paper's setup with
    ``setup.interfaces`` multiple_scattering (the default) and single_scattering (Mitsuba's
    roughdielectric), side by side in this run with the same tracer, best of 3 alternating rounds; CPU
    time (the process's, Dr.Jit's worker threads included: what a core-hour counts, and less disturbed
    by other processes on the machine than wall time) and wall time."""
    renderers = {}
    chained = fastpath.PATHS_PER_LANE
    per_lane = {"multiple_scattering": chained, "single_scattering": chained, "single, 1 path/lane": 1}
    for mode in per_lane:
        d = {**data, "setup": {**data["setup"], "interfaces": mode.replace("single, 1 path/lane", "single_scattering")}}
        cfg = load_config(d)
        lanes = cfg.render.paths_per_set // cfg.render.passes
        scan = dataclasses.replace(cfg.render, paths_per_set=4 * lanes, passes=4, threads=args.threads)
        renderers[mode] = FastRenderer(cfg.setup, scan, cfg.grid.alpha)
        fastpath.PATHS_PER_LANE = per_lane[mode]
        renderers[mode].render_set(t_mm=0.5, g=0.4, mu_per_mm=2.0, seed=0)  # compile outside the timing
    print(
        f"4. rough interfaces, paper setup: a path set of {scan.paths_per_set} paths (4 passes of {lanes}), "
        f"{args.threads} threads, best of 3; multiple_scattering (energy-conserving walk) vs single_scattering "
        "(roughdielectric), CPU seconds (wall seconds)"
    )
    head = f"{'set (t, mu, g 0.4)':20s} {'multiple s':>13s} {'single s':>13s} {'ratio':>11s}"
    print(f"{head} {'record (alpha 0.99) m/s':>24s} {'single, 1 path/lane s':>22s} {'ratio':>11s}")
    total = {(mode, clock): 0.0 for mode in renderers for clock in ("cpu", "wall")}
    for t, mu in ((0.5, 1.0), (0.5, 4.0), (1.0, 14.0), (1.0, 30.0)):
        best = {key: np.inf for key in total}
        level = {}
        for rep in range(3):
            for mode, fr in renderers.items():
                fastpath.PATHS_PER_LANE = per_lane[mode]
                t0, c0 = time.perf_counter(), time.process_time()
                res = fr.render_set(t_mm=t, g=0.4, mu_per_mm=mu, seed=40 + rep)
                best[mode, "cpu"] = min(best[mode, "cpu"], time.process_time() - c0)
                best[mode, "wall"] = min(best[mode, "wall"], time.perf_counter() - t0)
                ia = int(np.argmin(np.abs(np.array(fr.alphas) - 0.99)))
                level[mode] = float(res.mean[ia].mean())
        for key in total:
            total[key] += best[key]
        fastpath.PATHS_PER_LANE = chained
        cols = []
        for mode in renderers:
            cols.append(f"{best[mode, 'cpu']:6.2f} ({best[mode, 'wall']:4.2f})")
        ratio_cpu = best["multiple_scattering", "cpu"] / best["single_scattering", "cpu"]
        ratio_wall = best["multiple_scattering", "wall"] / best["single_scattering", "wall"]
        before_cpu = best["multiple_scattering", "cpu"] / best["single, 1 path/lane", "cpu"]
        before_wall = best["multiple_scattering", "wall"] / best["single, 1 path/lane", "wall"]
        lv = level["multiple_scattering"] / level["single_scattering"]
        print(
            f"{f't {t}, mu {mu:g}':20s} {cols[0]:>13s} {cols[1]:>13s} {ratio_cpu:4.2f} ({ratio_wall:4.2f}) {lv:24.3f}"
            f" {cols[2]:>22s} {before_cpu:4.2f} ({before_wall:4.2f})"
        )
    ratio = {
        (ref, clock): total["multiple_scattering", clock] / total[ref, clock]
        for ref in ("single_scattering", "single, 1 path/lane")
        for clock in ("cpu", "wall")
    }
    print(
        "   cost ratio over these sets (multiple / single scattering interfaces, same tracer): "
        f"{ratio['single_scattering', 'cpu']:.2f} in CPU time ({ratio['single_scattering', 'wall']:.2f} in wall time)"
    )
    print(
        "   cost ratio over these sets (multiple scattering / single scattering with one path per lane, the tracer "
        f"before it chained paths): {ratio['single, 1 path/lane', 'cpu']:.2f} in CPU time "
        f"({ratio['single, 1 path/lane', 'wall']:.2f} in wall time)"
    )


SECTIONS = ("efficiency", "events", "dictionary", "rough")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=1024, help="volpath samples per pixel")
    ap.add_argument(
        "--passes",
        type=int,
        default=64,
        help="fast: passes of the efficiency table (its variance estimate), each of the paper config's size",
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--event-paths", type=int, default=1 << 16, help="paths of the cost-per-event comparison")
    ap.add_argument(
        "--sections",
        nargs="+",
        choices=SECTIONS,
        default=list(SECTIONS),
        help="what to run (the dictionary's cost takes the efficiency table's paths per set, or the paper's)",
    )
    ap.add_argument(
        "--interfaces",
        choices=("multiple_scattering", "single_scattering"),
        default=None,
        help="setup.interfaces for sections 1-3 (default: config/paper.yaml's, the energy-conserving ones)",
    )
    args = ap.parse_args()
    data = _paper_config(args.threads)
    if args.interfaces is not None:
        data["setup"]["interfaces"] = args.interfaces
    n_set = efficiency(args, data) if "efficiency" in args.sections else float(data["render"]["paths_per_set"])
    if "events" in args.sections:
        cost_per_event(args)
    if "dictionary" in args.sections:
        paper_dictionary(args, data, n_set)
    if "rough" in args.sections:
        rough_interfaces(args, data)


if __name__ == "__main__":
    main()
