"""The embedded demo data set: raw DNG captures of the five Vero materials, made from the virtual setup.

For each material and channel of the paper's Table 1 (``table1-vero.csv``, g = 0.4), the truth
profile is a record of the virtual setup at that (mu, alpha, g) and each sample thickness, rendered
with the fast renderer (an independent seed and more paths than the dictionary). The slab's scene is
the continuous profile the record is the pixel average of (:func:`continuous_profile`). A camera model
(:mod:`stepedge.capture.synthetic`: RGGB Bayer mosaic, black and white level, Poisson shot and Gaussian read
noise, vignetting, slight defocus) photographs the slab lying on the step-edge reflector with a
small rotation of the edge, twice per sample with the stack shifted in between; the calibration
images (colour checker with colour's spectral reflectances seen through a camera sensitivity from
colour's data sets, flat field, bare checkerboard reflector) go through the same camera. Everything
is seeded, so a rerun writes the same files.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stepedge.capture.synthetic import (
    CameraModel,
    EdgeGeometry,
    capture_to_dng,
    checkerboard_scene,
    colour_checker_scene,
    default_checker_corners,
    flat_field_scene,
    slab_scene,
)
from stepedge.config import DEFAULT_BANDS, Config
from stepedge.render.fastpath import FastRenderer
from stepedge.seeds import set_seed

__all__ = [
    "DemoSpec",
    "Material",
    "calibration_rng",
    "continuous_profile",
    "read_table1",
    "read_truth_profiles",
    "truth_profiles",
    "write_demo_dataset",
]


@dataclass(frozen=True)
class Material:
    name: str
    mu_per_mm: tuple[float, float, float]
    alpha: tuple[float, float, float]
    g: float


@dataclass(frozen=True)
class DemoSpec:
    """Geometry and camera of the demo captures (developed pixels after 2 x 2 Bayer binning)."""

    pixel_pitch_um: float = 50.0
    capture_shape_px: tuple[int, int] = (300, 280)  # rows, cols
    sample_rows_px: tuple[float, float] = (35.0, 265.0)
    edge_angles_deg: tuple[float, float] = (0.6, -0.4)
    capture_shift_px: float = 6.0
    reflector_square_mm: float = 3.0
    thicknesses_mm: tuple[float, ...] = (0.5, 1.0)
    camera: CameraModel = CameraModel(
        black_level=512,
        white_level=16383,
        exposure_dn=12000.0,
        channel_gain_rgb=(0.6, 1.0, 0.8),
        electrons_per_dn=1.0,
        read_noise_dn=2.0,
        vignetting=0.03,
        blur_sigma_px=0.8,
    )
    seed: int = 2021
    #: The state of the seed's PCG64 generator that the calibration images' noise starts from: where the
    #: demo's first captures (the records interpolated linearly onto the photosites) left it. Kept, so
    #: that the calibration images, and the dictionary rendered with the reflector albedos measured on
    #: them, stay what they were when the sample captures changed; the captures' noise is the seed's.
    calibration_rng_state: int = 139004208454062420717502159351639894052


def calibration_rng(spec: DemoSpec) -> np.random.Generator:
    """The generator the calibration images' noise is drawn from: the seed's PCG64 at
    ``spec.calibration_rng_state``."""
    bits = np.random.PCG64(spec.seed)
    state = bits.state
    state["state"]["state"] = int(spec.calibration_rng_state)
    bits.state = state
    return np.random.Generator(bits)


DEMO_README = """# The embedded demo data set

Made by `scripts/make_demo_data.py` (seeded; rerun with `--force` to regenerate) from the virtual setup
at the parameters of the paper's Table 1 (g = 0.4), so that the pipeline's result can be checked
against known truth. Nothing here is a real photograph.

- `captures/<Material>_t<t>mm_<k>.dng`: two captures per sample (t = 0.5 and 1 mm), the stack shifted
  between them, the edge slightly rotated; the slab photographed is the continuous profile whose
  pixel averages are the truth profiles (an area-preserving cubic spline). RGGB mosaic, black level
  512, white level 16383, Poisson shot noise, read noise, 3 % vignetting, slight defocus; {pitch} um
  per developed pixel.
- `calibration/colour_checker.dng`, `flat_field.dng`, `reflector.dng`: the calibration images
  (ColorChecker N Ohta reflectances through the Nikon 5100 sensitivities under D55; white paper;
  the bare checkerboard reflector with 3 mm squares).
- `truth_profiles.csv`: the virtual-setup records the captures were made from (reflectance factors).
- `truth_parameters.json`: the materials' parameters, reflector albedos, camera model (seed {seed}) and
  how the truth was rendered (`truth_render`: fast-renderer paths per set and seed).
"""


def read_table1(path: str | Path) -> list[Material]:
    """Materials of the paper's Table 1 (one row per material and channel in the CSV)."""
    rows: dict[str, dict[str, dict[str, str]]] = {}
    with open(path, newline="") as fh:
        for r in csv.DictReader(line for line in fh if not line.lstrip().startswith("#")):
            rows.setdefault(r["material"], {})[r["channel"]] = r
    out = []
    for name, ch in rows.items():
        missing = [c for c in DEFAULT_BANDS if c not in ch]
        if missing:
            raise ValueError(f"{path}: material {name} lacks channels {missing}")
        gs = {float(ch[c]["g"]) for c in DEFAULT_BANDS}
        if len(gs) != 1:
            raise ValueError(f"{path}: material {name} has several g values {sorted(gs)}")
        out.append(
            Material(
                name,
                tuple(float(ch[c]["mu_per_mm"]) for c in DEFAULT_BANDS),  # type: ignore[arg-type]
                tuple(float(ch[c]["alpha"]) for c in DEFAULT_BANDS),
                gs.pop(),
            )
        )  # type: ignore[arg-type]
    return out


def truth_profiles(
    config: Config, materials: Sequence[Material], thicknesses_mm: Sequence[float], paths_per_set: int, seed: int
) -> dict[tuple[str, float], np.ndarray]:
    """Records of the virtual setup at each material's parameters: {(material, t): (3, pixels)}.

    Channel c of a material is channel c of the record rendered at (mu_c, alpha_c, g): the medium
    differs per channel, the reflector albedos are the channel's own.
    """
    settings = dataclasses.replace(config.render, paths_per_set=paths_per_set)
    out: dict[tuple[str, float], np.ndarray] = {}
    cache: dict[tuple[float, float, float], np.ndarray] = {}
    alphas = sorted({a for m in materials for a in m.alpha})
    renderer = FastRenderer(config.setup, settings, alphas)
    for m in materials:
        for t in thicknesses_mm:
            prof = np.empty((3, config.setup.record.pixels))
            for c in range(3):
                key = (t, m.mu_per_mm[c], m.g)
                if key not in cache:
                    cache[key] = renderer.render_set(
                        t_mm=t,
                        g=m.g,
                        mu_per_mm=m.mu_per_mm[c],
                        seed=set_seed(seed, t_mm=t, g=m.g, mu_per_mm=m.mu_per_mm[c]),
                    ).mean
                prof[c] = cache[key][alphas.index(m.alpha[c]), c]
            out[(m.name, t)] = prof
    return out


def read_truth_profiles(path: str | Path) -> dict[tuple[str, float], np.ndarray]:
    """Truth profiles as written by :func:`write_demo_dataset` (``truth_profiles.csv``)."""
    import pandas as pd

    frame = pd.read_csv(path)
    out = {}
    for (name, t), part in frame.groupby(["material", "thickness_mm"], sort=False):
        out[(str(name), float(t))] = part.sort_values("x_mm")[list(DEFAULT_BANDS)].to_numpy().T
    return out


def continuous_profile(x_mm: np.ndarray, values: np.ndarray):
    """The continuous profile a record is the pixel average of, as a function of the distance from the
    edge (mm): the derivative of the cubic spline through the record's running integral at its pixel
    edges (an area-preserving spline), so that its mean over every record pixel is the record's value;
    beyond the record the end values are held.

    The fit compares a profile with the record blurred by the line spread alone (the camera's and the
    profile stage's, :func:`stepedge.capture.line_spread.profile_line_spread_mm`), so a capture that
    follows that model photographs the continuous radiance the record averages, not the record
    itself: interpolating the record linearly onto the photosites would add f (1 - f) px^2 at phase f
    (1/6 px^2 on average), a blur no camera has. The camera adds its own: the photosites' aperture
    (:func:`stepedge.capture.synthetic.slab_scene` averages each photosite's area) and the defocus
    (:class:`stepedge.capture.synthetic.CameraModel`).
    """
    from scipy.interpolate import CubicSpline

    x = np.asarray(x_mm, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    dx = float(np.mean(np.diff(x)))
    edges = np.concatenate([[x[0] - dx / 2], x + dx / 2])
    density = CubicSpline(edges, np.concatenate([[0.0], np.cumsum(v * dx)])).derivative()
    return lambda d: np.where(
        d < edges[0], v[0], np.where(d > edges[-1], v[-1], density(np.clip(d, edges[0], edges[-1])))
    )


def write_demo_dataset(
    out_dir: str | Path,
    config: Config,
    materials: Sequence[Material],
    truth: dict[tuple[str, float], np.ndarray],
    spec: DemoSpec = DemoSpec(),
    truth_render: Mapping[str, int] | None = None,
) -> dict[str, str]:
    """Write the DNG captures, calibration images, sheets' truth and a manifest; return the manifest.

    ``truth_render`` ({"paths_per_set": N, "seed": S}) says how the truth profiles were rendered; it is
    stored in ``truth_parameters.json``, so that a comparison can count the truth's own Monte Carlo
    error (a record's error is mostly common to its pixels: every path's weight spreads over them).
    """
    out = Path(out_dir)
    (out / "captures").mkdir(parents=True, exist_ok=True)
    (out / "calibration").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(spec.seed)
    cam = spec.camera
    white, black = config.setup.reflector.white_albedo, config.setup.reflector.black_albedo
    x_mm = np.array(config.setup.record.x_mm())
    rows, cols = spec.capture_shape_px
    manifest: dict[str, str] = {}
    sample_rows: list[tuple[str, float, int, str]] = []
    for m in materials:
        for t in spec.thicknesses_mm:
            prof = truth[(m.name, t)]
            fns = [continuous_profile(x_mm, prof[c]) for c in range(3)]
            for k, angle in enumerate(spec.edge_angles_deg):
                edge = EdgeGeometry(cols / 2 + 0.37 + 0.5 * k, rows / 2, angle)
                shift = spec.capture_shift_px * (1 if k else -1) * 0.5
                band = (spec.sample_rows_px[0] + shift, spec.sample_rows_px[1] + shift)
                scene = slab_scene(spec.capture_shape_px, edge, spec.pixel_pitch_um, fns, band, black, white)
                name = f"captures/{m.name}_t{t:g}mm_{k + 1}.dng"
                capture_to_dng(out / name, scene, cam, rng)
                sample_rows.append((m.name, t, k + 1, name))
    # the calibration images come from the same camera and framing as the captures (same image size:
    # the flat field corrects them all), their noise from a generator of their own
    rng = calibration_rng(spec)
    corners = default_checker_corners(spec.capture_shape_px)
    capture_to_dng(
        out / "calibration/colour_checker.dng", colour_checker_scene(spec.capture_shape_px, corners), cam, rng
    )
    capture_to_dng(out / "calibration/flat_field.dng", flat_field_scene(spec.capture_shape_px, 0.85), cam, rng)
    capture_to_dng(
        out / "calibration/reflector.dng",
        checkerboard_scene(
            spec.capture_shape_px, spec.pixel_pitch_um, spec.reflector_square_mm, black, white, angle_deg=0.3
        ),
        cam,
        rng,
    )
    with open(out / "truth_profiles.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["material", "thickness_mm", "x_mm", "R", "G", "B"])
        for (name, t), prof in truth.items():
            for i, x in enumerate(x_mm):
                w.writerow([name, t, f"{x:.6g}", *(f"{v:.7g}" for v in prof[:, i])])
    with open(out / "truth_parameters.json", "w") as fh:
        json.dump(
            {
                "materials": [dataclasses.asdict(m) for m in materials],
                "reflector_white_albedo": white,
                "reflector_black_albedo": black,
                "pixel_pitch_um": spec.pixel_pitch_um,
                "camera": dataclasses.asdict(cam),
                "truth_render": dict(truth_render) if truth_render else None,
            },
            fh,
            indent=1,
        )
    (out / "README.md").write_text(DEMO_README.format(pitch=spec.pixel_pitch_um, seed=spec.seed))
    manifest["samples"] = (
        "\n".join(
            ["material\tthickness_mm\tcapture\tpath"]
            + [f"{m}\t{t:g}\t{k}\t../resources/demo/{p}" for m, t, k, p in sample_rows]
        )
        + "\n"
    )
    manifest["calibration"] = (
        "# Calibration sheet of the embedded demo (written by scripts/make_demo_data.py).\n"
        "colour_checker: ../resources/demo/calibration/colour_checker.dng\n"
        "flat_field: ../resources/demo/calibration/flat_field.dng\n"
        "reflector: ../resources/demo/calibration/reflector.dng\n"
        f"square_mm: {spec.reflector_square_mm}\n"
        "# centres of the top-left, top-right, bottom-right and bottom-left patches, developed pixels\n"
        f"checker_corners_px: {json.dumps([[round(float(v), 3) for v in c] for c in corners])}\n"
    )
    return manifest
