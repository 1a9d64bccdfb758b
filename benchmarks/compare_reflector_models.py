"""Two models of the paper's glossy reflector compared on the same records: the coating geometry (a clear
coating under a GGX rough dielectric interface over the Lambertian base, what both renderers use) and
Mitsuba's ``roughplastic`` BSDF (the same roughness, coating IOR and diffuse albedo as one layered BSDF).

With ``config/paper.yaml``'s setup, the coated model is rendered with the fast renderer (2^21 paths
per set: its noise is negligible here) and ``roughplastic`` with stock volpath (the fast renderer
cannot factor it), for a few records (thin/medium, low/high albedo). At each record the script prints

* the mean reflectance factor on the black (x < -1 mm) and white (x > 1 mm) side of each model and
  their difference in standard errors,
* the Eq. 2 distance between the two profiles (channel mean, ``stepedge.fit.distance.profile_distance``),
  its Monte Carlo floor (``noise_distance`` at the two renders' combined stderr) and the distance
  with the floor removed in quadrature,
* a measurement's noise distance (``noise_distance`` at ``robustness.target.noise_sigma``, 0.002 per
  pixel) and the ratio of the corrected distance to it: above 1, one measured profile tells the two
  models apart.

Then the two models of the bare print in air (no gel, sample or glass; the calibration's view under
the ring light): the reflectance factor of the black and white print. Last, the energy Mitsuba's
single-scattering ``roughdielectric`` keeps at one interaction of diffuse (cosine-distributed) light
from inside the coating (coating IOR below, gel above): reflected plus transmitted, the transmitted
radiance weight divided by the squared index ratio.

With ``--part roughness`` it prints instead how the coated print's roughness alone changes a record
seen through the stack at a fixed base albedo (fast renderer): the black and white side of the
record (t 0.5 mm, mu 1/mm, alpha 0.99, g 0.4) at GGX 0 (a bare Lambertian print), 0.1, 0.15 and 0.2.

The coating model's rough interface is Mitsuba's single-scattering ``roughdielectric`` by default here
(``--interfaces single_scattering``), as ``roughplastic`` is a single-scattering model too; the
project's default interfaces conserve energy (``--interfaces multiple_scattering``).

    .venv/bin/python benchmarks/compare_reflector_models.py [--spp 32768] [--threads 2] [--part models|roughness]
        [--interfaces single_scattering|multiple_scattering]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import yaml

from stepedge.config import FitSettings, RobustnessTarget, load_config, section_defaults  # noqa: E402
from stepedge.fit.distance import noise_distance, profile_distance  # noqa: E402
from stepedge.medium import Medium  # noqa: E402
from stepedge.render.fastpath import FastRenderer  # noqa: E402
from stepedge.render.volpath import RecordRenderer  # noqa: E402

PAPER = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"


#: (label, t_mm, mu_per_mm, alpha, g): where the reflector shows through the slab
COMPARED = [
    ("thin, low albedo", 0.5, 2.0, 0.5, 0.4),
    ("thin, high albedo", 0.5, 2.0, 0.99, 0.4),
    ("medium, high albedo", 1.0, 5.0, 0.95, 0.4),
]


def _bare_print(setup, model: str, spp: int) -> tuple[float, float]:
    """Black and white reflectance factor of the bare print in air under the setup's light (stock
    volpath through the project's scene, with the stack above the print and the sample removed)."""
    import drjit as dr
    import mitsuba as mi

    from stepedge.render.scene import COATING, make_scene, select_variant
    from stepedge.render.setup import stack_interfaces, white_reference

    select_variant("llvm_ad_rgb")
    air = dataclasses.replace(setup, gel=dataclasses.replace(setup.gel, ior=1.0))  # the coating faces air
    d = make_scene(air, t_mm=0.5, medium=Medium(mu_per_mm=1.0, alpha=0.5, g=0.0), max_depth=64, reflector_model=model)
    for itf in stack_interfaces(air, 0.5):
        if itf.name != COATING:
            d.pop(itf.name, None)
    d.pop("sample_medium")
    scene = mi.load_dict(d)
    image = np.asarray(mi.render(scene, spp=spp, seed=5), np.float64)[0].mean(axis=-1) / white_reference(setup)
    x = setup.record.x_mm()
    dr.sync_thread()
    return float(image[x < -1.0].mean()), float(image[x > 1.0].mean())


def roughness_alone(threads: int, interfaces: str) -> None:
    data = yaml.safe_load(PAPER.read_text())
    data.update(samples=None, calibration_sheet=None)
    data["setup"]["interfaces"] = interfaces
    data["render"].update(threads=threads, max_depth=1024, paths_per_set=1 << 21, passes=16)
    print(
        "coated print seen through the stack, record t 0.5 mm, mu 1/mm, alpha 0.99, g 0.4 (fast renderer, "
        f"{1 << 21} paths, {interfaces} interfaces), base albedo fixed: black / white side (stderr)"
    )
    for roughness in (0.0, 0.1, 0.15, 0.2):
        data["setup"]["reflector"]["roughness"] = roughness
        cfg = load_config(data)
        x = cfg.setup.record.x_mm()
        out = FastRenderer(cfg.setup, cfg.render, (0.99,)).render_set(t_mm=0.5, g=0.4, mu_per_mm=1.0, seed=3)
        m, se = out.mean[0], out.stderr[0]
        print(
            f"  GGX {roughness:4.2f}{' (bare Lambertian)' if roughness == 0 else ''}: "
            f"{m[:, x < -1].mean():.4f} ({se[:, x < -1].mean():.4f}) / {m[:, x > 1].mean():.4f} "
            f"({se[:, x > 1].mean():.4f})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=32768, help="volpath samples per pixel of the roughplastic records")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--part", choices=("models", "roughness"), default="models")
    ap.add_argument(
        "--interfaces",
        choices=("single_scattering", "multiple_scattering"),
        default="single_scattering",
        help="the coating model's rough interface (roughplastic is a single-scattering model: compare like with like)",
    )
    args = ap.parse_args()
    if args.part == "roughness":
        roughness_alone(args.threads, args.interfaces)
        return
    data = yaml.safe_load(PAPER.read_text())
    data.update(samples=None, calibration_sheet=None)
    data["setup"]["interfaces"] = args.interfaces
    data["render"].update(
        spp=args.spp,
        spp_per_pass=min(args.spp, 1024),
        threads=args.threads,
        max_depth=1024,
        paths_per_set=1 << 21,
        passes=16,
    )
    cfg = load_config(data)
    fit = FitSettings.from_section()
    sigma = RobustnessTarget(**section_defaults("robustness.target")).noise_sigma
    x = cfg.setup.record.x_mm()
    sides = {"black": x < -1.0, "white": x > 1.0}
    r = cfg.setup.reflector
    print(
        f"config/paper.yaml setup: reflector GGX {r.roughness}, coating IOR {r.coating_ior} "
        f"({r.coating_thickness_mm} mm for the coating model), sample GGX {cfg.setup.sample.roughness}; coating "
        f"model: fast renderer, {cfg.render.paths_per_set} paths; roughplastic: volpath {args.spp} spp; "
        f"{args.threads} threads; measurement noise {sigma} per pixel"
    )
    plastic = RecordRenderer(
        cfg.setup, dataclasses.replace(cfg.render, integrator="volpath"), reflector_model="roughplastic"
    )
    print(
        f"{'record':20s} {'black: coat / plastic (z)':>27s} {'white: coat / plastic (z)':>27s} {'Eq.2 d':>7s} "
        f"{'floor':>6s} {'corrected':>9s} {'meas. noise d':>13s} {'corrected / noise d':>19s}"
    )
    ratios = []
    for label, t, mu, alpha, g in COMPARED:
        fast = FastRenderer(cfg.setup, cfg.render, (alpha,)).render_set(t_mm=t, g=g, mu_per_mm=mu, seed=11)
        a_mean, a_se = fast.mean[0], fast.stderr[0]
        b = plastic.render(t_mm=t, medium=Medium(mu_per_mm=mu, alpha=alpha, g=g), seed=7)
        cols = []
        for _name, m in sides.items():
            diff = b.mean[:, m].mean() - a_mean[:, m].mean()
            # the fast renderer's error is common to its pixels; volpath's pixels are independent
            se = np.hypot(a_se[:, m].mean(), np.sqrt((b.stderr[:, m] ** 2).sum(axis=1)).mean() / m.sum())
            cols.append(f"{a_mean[:, m].mean():.4f} / {b.mean[:, m].mean():.4f} ({diff / se:+5.1f})")
        d = float(profile_distance(a_mean, b.mean, lambda_=fit.lambda_, gradient=fit.gradient).mean())
        floor = float(
            noise_distance(b.mean, np.sqrt(a_se**2 + b.stderr**2), lambda_=fit.lambda_, gradient=fit.gradient).mean()
        )
        corrected = float(np.sqrt(max(d**2 - floor**2, 0.0)))
        noise_d = float(noise_distance(a_mean, sigma, lambda_=fit.lambda_, gradient=fit.gradient).mean())
        ratios.append(corrected / noise_d)
        print(
            f"{label:20s} {cols[0]:>27s} {cols[1]:>27s} {d:7.4f} {floor:6.4f} {corrected:9.4f} {noise_d:13.4f} "
            f"{corrected / noise_d:19.2f}"
        )
    print(f"corrected distance / measurement noise distance: {min(ratios):.2f}-{max(ratios):.2f}")
    print(
        "bare print in air (the calibration's view), reflectance factor black / white "
        f"(base albedo {np.mean(r.black_albedo):.4f} / {np.mean(r.white_albedo):.4f}):"
    )
    for model in ("coating", "roughplastic"):
        black, white = _bare_print(cfg.setup, model, 256)
        print(f"  {model:13s} {black:.4f} / {white:.4f}")
    coating_energy(cfg.setup)


def coating_energy(setup, samples: int = 1 << 20) -> None:
    import drjit as dr
    import mitsuba as mi

    eta2 = (setup.reflector.coating_ior / setup.gel.ior) ** 2
    print(
        f"roughdielectric {setup.reflector.coating_ior}/{setup.gel.ior}, diffuse light from the coating side, "
        f"{samples} samples: energy kept (reflected + transmitted)"
    )
    for alpha in (0.0, 0.05, 0.1, 0.15, 0.2):
        d = {"type": "roughdielectric", "distribution": "ggx", "alpha": alpha} if alpha else {"type": "dielectric"}
        bsdf = mi.load_dict({**d, "int_ior": setup.reflector.coating_ior, "ext_ior": setup.gel.ior})
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(1, samples)
        wi = mi.warp.square_to_cosine_hemisphere(sampler.next_2d())
        si = dr.zeros(mi.SurfaceInteraction3f, samples)
        si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
        si.wi = mi.Vector3f(wi.x, wi.y, -wi.z)
        bs, w = bsdf.sample(mi.BSDFContext(), si, sampler.next_1d(), sampler.next_2d(), True)
        w, up = np.asarray(w.x, np.float64), np.asarray(bs.wo.z) > 0
        reflected, transmitted = w[~up].sum() / samples, w[up].sum() / samples / eta2
        print(
            f"  GGX {alpha:4.2f}: reflected {reflected:.4f} + transmitted {transmitted:.4f} = "
            f"{reflected + transmitted:.4f} (lost {100 * (1 - reflected - transmitted):.1f} %)"
        )


if __name__ == "__main__":
    main()
