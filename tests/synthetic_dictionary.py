"""Synthetic step-edge dictionaries for tests and benchmarks.

A smooth analytic stand-in for the Monte Carlo dictionary of the paper (Sect. 5.3): the profile seen
through a slab of thickness ``t`` over a black/white step reflector is modelled as

    P(x) = R_surface + R_slab + T_b * S(x; sigma_0) + T_d * S(x; sigma_d),

with ``S(x; s) = black + (white - black) * Phi(x / s)`` a blurred step, ``T_b = T exp(-2 mu_s t)`` the
unscattered (sharp) double-pass transmission, ``T_d`` the scattered (blurred) transmission whose blur
width grows with the reduced scattering ``mu_s (1 - g) t``, ``T = exp(-2 t mu_a (1 + 0.5 mu_s' t))`` the
absorption along the lengthened path, and ``R_slab`` the slab's own diffuse backscatter. It has the
qualitative behaviour of real records: absorption and thickness lower the level and the contrast of the
edge, scattering blurs it, and strongly absorbing slabs give nearly flat, undiscriminable profiles.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import ndtr

__all__ = [
    "SyntheticDictionary",
    "pixel_centres_mm",
    "synthetic_profiles",
    "make_dictionary",
    "small_grid",
    "paper_grid",
    "clean_measurement_profiles",
    "small_prepared",
    "WHITE_RGB",
    "BLACK_RGB",
]

WHITE_RGB = (0.985, 0.972, 0.971)
BLACK_RGB = (0.024, 0.023, 0.026)
R_SURFACE = 0.04


@dataclass(frozen=True, eq=False)
class SyntheticDictionary:
    """Arrays in the dictionary data contract (records shaped (t, g, mu, alpha, channel, pixel))."""

    records: np.ndarray
    stderr: np.ndarray
    t_mm: np.ndarray
    g: np.ndarray
    mu_per_mm: np.ndarray
    alpha: np.ndarray
    channel: tuple[str, ...]
    x_mm: np.ndarray
    error_cov: np.ndarray | None = None


def pixel_centres_mm(n_pixel: int = 200, width_mm: float = 10.0) -> np.ndarray:
    """Pixel centres across ``width_mm`` centred on the edge."""
    dx = width_mm / n_pixel
    return -width_mm / 2 + (np.arange(n_pixel) + 0.5) * dx


def synthetic_profiles(
    x_mm: np.ndarray,
    t_mm: np.ndarray | float,
    mu_per_mm: np.ndarray | float,
    alpha: np.ndarray | float,
    g: np.ndarray | float,
    white: float = WHITE_RGB[1],
    black: float = BLACK_RGB[1],
) -> np.ndarray:
    """Noise-free analytic edge profiles; parameters broadcast, pixels on a new last axis."""
    t = np.asarray(t_mm, dtype=float)[..., None]
    mu = np.asarray(mu_per_mm, dtype=float)[..., None]
    a = np.asarray(alpha, dtype=float)[..., None]
    gg = np.asarray(g, dtype=float)[..., None]
    mus = a * mu
    mua = (1.0 - a) * mu
    musp = mus * (1.0 - gg)
    trans = np.exp(-2.0 * t * mua * (1.0 + 0.5 * musp * t))
    t_b = trans * np.exp(-2.0 * mus * t)
    t_d = trans * (1.0 - np.exp(-2.0 * mus * t)) / (1.0 + 0.6 * musp * t)
    r_slab = 0.5 * musp / (musp + 3.0 * mua + 1e-12) * (1.0 - np.exp(-2.0 * (musp + mua) * t))
    sigma_0 = 0.03
    sigma_d = 0.04 + 0.35 * t * np.sqrt(1.0 - np.exp(-2.0 * musp * t)) + 0.08 * t * gg
    x = np.asarray(x_mm, dtype=float)
    contrast = white - black
    step_b = black + contrast * ndtr(x / sigma_0)
    step_d = black + contrast * ndtr(x / sigma_d)
    return R_SURFACE + r_slab + t_b * step_b + t_d * step_d


#: The fast renderer's Monte Carlo error (stepedge.render.mc_error): the share of a record's error variance in
#: its common offset, in its contrast direction, their correlation, and the rest, independent per pixel.
LOWRANK_OFFSET, LOWRANK_CONTRAST, LOWRANK_CORRELATION, LOWRANK_WHITE = 0.6, 0.35, 0.5, 0.05


def make_dictionary(
    t_mm,
    g,
    mu_per_mm,
    alpha,
    *,
    n_pixel: int = 200,
    rel_stderr: float = 0.002,
    seed: int = 0,
    lowrank: bool = False,
    common: str = "record",
) -> SyntheticDictionary:
    """Dictionary on the given grid with seeded Monte-Carlo-like noise.

    The per-pixel standard error is about ``rel_stderr * sqrt(P)`` (Poisson-like), and the records
    carry one seeded realisation of that noise: independent per pixel, or with ``lowrank`` like the
    fast renderer's (mostly a common offset ``c0`` and a change ``c1`` along the record's own
    contrast ``s = P - mean(P)``, :mod:`stepedge.render.mc_error`), whose coefficient covariance is returned
    as ``error_cov``. ``common`` says which records share the random numbers of the low-rank part:
    each ``"record"`` its own, every alpha of a ``"path_set"`` (t, g, mu) the same (the fast renderer),
    or every record of a ``"thickness"``.
    """
    t_mm, g, mu_per_mm, alpha = (np.asarray(v, dtype=float) for v in (t_mm, g, mu_per_mm, alpha))
    x = pixel_centres_mm(n_pixel)
    tt, gg, mm, aa = np.meshgrid(t_mm, g, mu_per_mm, alpha, indexing="ij")
    rng = np.random.default_rng(seed)
    shape = tt.shape + (3, n_pixel)
    records = np.empty(shape, dtype=np.float32)
    stderr = np.empty(shape, dtype=np.float32)
    error_cov = np.zeros(shape[:-1] + (3,), dtype=np.float32)
    for c in range(3):
        clean = synthetic_profiles(x, tt, mm, aa, gg, WHITE_RGB[c], BLACK_RGB[c])
        if not lowrank:
            se = rel_stderr * np.sqrt(np.clip(clean, 0.0, None))
            records[..., c, :] = clean + se * rng.standard_normal(clean.shape)
            stderr[..., c, :] = se
            continue
        level = rel_stderr * np.sqrt(np.clip(clean.mean(axis=-1), 1e-6, None))  # per record
        s = clean - clean.mean(axis=-1, keepdims=True)
        contrast = np.sqrt((s * s).mean(axis=-1))
        v0 = LOWRANK_OFFSET * level**2
        v1 = LOWRANK_CONTRAST * level**2 / np.maximum(contrast, 1e-6) ** 2
        v01 = LOWRANK_CORRELATION * np.sqrt(v0 * v1)
        zshape = {
            "record": v0.shape,
            "path_set": v0.shape[:-1] + (1,),
            "thickness": (v0.shape[0],) + (1,) * (v0.ndim - 1),
        }[common]
        z0 = np.broadcast_to(rng.standard_normal(zshape), v0.shape)
        z1 = LOWRANK_CORRELATION * z0 + np.sqrt(1 - LOWRANK_CORRELATION**2) * np.broadcast_to(
            rng.standard_normal(zshape), v0.shape
        )
        white = np.sqrt(LOWRANK_WHITE) * level[..., None] * np.ones_like(clean)
        wshape = clean.shape if common == "record" else zshape + (clean.shape[-1],)
        err = (
            np.sqrt(v0)[..., None] * z0[..., None]
            + np.sqrt(v1)[..., None] * z1[..., None] * s
            + white * np.broadcast_to(rng.standard_normal(wshape), clean.shape)
        )
        records[..., c, :] = clean + err
        stderr[..., c, :] = np.sqrt(v0[..., None] + 2 * v01[..., None] * s + v1[..., None] * s * s + white**2)
        error_cov[..., c, :] = np.stack([v0, v01, v1], axis=-1)
    return SyntheticDictionary(
        records, stderr, t_mm, g, mu_per_mm, alpha, ("R", "G", "B"), x, error_cov if lowrank else None
    )


def small_grid() -> dict[str, np.ndarray]:
    """A coarse grid (2 t x 4 g x 14 mu x 14 alpha) for fast tests."""
    return {
        "t_mm": np.array([0.5, 1.0]),
        "g": np.array([0.0, 0.2, 0.4, 0.6]),
        "mu_per_mm": np.array([1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0, 15.0, 20.0]),
        "alpha": np.array([0.05, 0.1, 0.2, 0.35, 0.5, 0.65, 0.8, 0.9, 0.95, 0.98, 0.99, 0.995, 0.998, 0.999]),
    }


def paper_grid() -> dict[str, np.ndarray]:
    """The paper's grid (38 mu x 41 alpha x 11 g x 2 t, paper-grid.yaml)."""
    mu = [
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
        22.0,
        24.0,
        26.0,
        28.0,
        30.0,
    ]
    alpha = [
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
    g = [0.0, 0.1, 0.2, 0.3, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7, 0.8]
    return {"t_mm": np.array([0.5, 1.0]), "g": np.array(g), "mu_per_mm": np.array(mu), "alpha": np.array(alpha)}


def clean_measurement_profiles(
    d: SyntheticDictionary, mu_per_mm: float, alpha: float, g: float, t_mm=None
) -> np.ndarray:
    """Noise-free model profiles (n_t, 3, n_pixel) at arbitrary (possibly off-grid) parameters."""
    ts = d.t_mm if t_mm is None else np.asarray(t_mm, dtype=float)
    return np.stack(
        [
            np.stack([synthetic_profiles(d.x_mm, t, mu_per_mm, alpha, g, w, b) for w, b in zip(WHITE_RGB, BLACK_RGB)])
            for t in ts
        ]
    )


def prepare_synthetic(d, **options):
    """:func:`stepedge.fit.search.prepare_dictionary` of a synthetic dictionary: its records, axes and
    stderr, the default gradient settings unless ``options`` give them, and ``options``."""
    from stepedge.config import GradientSettings
    from stepedge.fit.search import prepare_dictionary

    options.setdefault("gradient", GradientSettings.from_section())
    return prepare_dictionary(
        d.records,
        t_mm=d.t_mm,
        g=d.g,
        mu_per_mm=d.mu_per_mm,
        alpha=d.alpha,
        channel=d.channel,
        x_mm=d.x_mm,
        stderr=d.stderr,
        **options,
    )


@lru_cache(maxsize=2)
def small_prepared(seed: int = 0):
    """(SyntheticDictionary, PreparedDictionary) on :func:`small_grid`, cached per test session."""
    d = make_dictionary(**small_grid(), seed=seed)
    return d, prepare_synthetic(d)
