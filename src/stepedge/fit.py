"""Dictionary fit of measured step-edge profiles (Elek et al. 2021, Sects. 4.2, 5.6 and 6).

The measurement compares each acquired profile ``P_A`` (per material, channel and sample thickness)
with every simulated record ``P_S(nu)``, ``nu = (mu, alpha, g)``, of a precomputed dictionary:

* Eq. (2), the distance ``d(P_A, P_S) = ||P_A - P_S||_2 + lambda * || |grad P_A| - |grad P_S| ||_2``;
* Eq. (1), the fit ``argmin_nu sum_t d(gamma * P_A|t, P_S|t(nu))``, an exhaustive search;
* Eq. (3), the scale ``gamma``: ``argmin_gamma (1/gamma) sum_m sum_c min_nu sum_t d(...)`` over a grid;
* Eq. (4), the anisotropy: constrained fits at every dictionary ``g``, keeping the ``g`` with the lowest
  global error; results are reported both at that ``g`` and with ``g`` free.

Speed. Both terms of Eq. (2) are Euclidean norms of ``gamma * a - b`` (the gradient estimator below is
positively homogeneous, ``|grad(gamma a)| = gamma |grad a|`` for ``gamma > 0``), so
``||gamma a - b||^2 = gamma^2 a.a - 2 gamma a.b + b.b``: three coefficients per record and thickness,
obtained with one matrix-vector product against the dictionary (float64). The full ``gamma`` sweep then
needs no pass over the pixels. Each record's objective ``f_n(gamma) = sum_t (sqrt(q1) + lambda sqrt(q2))``
is convex in ``gamma`` (a sum of norms of affine maps), so the sweep evaluates all records only at a few
anchor values of ``gamma`` (value and slope), bounds every record from below on each anchor segment by
its two tangents, and evaluates exactly only the records whose bound can beat the segment's best upper
bound. The result is exact (identical to evaluating every record at every ``gamma``).

Untrustworthy channels (Sect. 6) are detected by :func:`assess_flatness`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pandas as pd
import pywt

__all__ = [
    "GRADIENT_WAVELET",
    "GRADIENT_LEVEL",
    "GRADIENT_THRESHOLD_SIGMAS",
    "GRADIENT_SPACING",
    "FitConfig",
    "Measurement",
    "PreparedDictionary",
    "QuadraticCoefficients",
    "RecordMatch",
    "FlatnessReport",
    "ChannelFit",
    "MeasurementResult",
    "estimate_noise_sigma",
    "wavelet_gradient_magnitude",
    "profile_distance",
    "prepare_dictionary",
    "measurement_from_frame",
    "validate_measurement",
    "gamma_grid",
    "quadratic_coefficients",
    "objective_at_gamma",
    "min_objective_sweep",
    "naive_min_objective_sweep",
    "gamma_objective",
    "g_objective",
    "noise_distance",
    "assess_flatness",
    "fit_measurements",
]

#: Wavelet of the stationary transform used for gradient estimation (near-symmetric, 8 taps).
GRADIENT_WAVELET = "sym4"
#: Decomposition depth (scales 2..16 px, i.e. 0.1..0.8 mm at 0.05 mm pixels).
GRADIENT_LEVEL = 4
#: Spacing of the gradient in Eq. 2: 1, i.e. gradients per record pixel (differences of neighbouring
#: profile values), the natural gradient of the profile vector. With it the paper's lambda = 20 balances
#: the two terms of Eq. 2; gradients per mm would weigh the second term 20 times more (at 0.05 mm
#: pixels), making the fit chase the edge's sharpness, which the camera's slight defocus changes.
GRADIENT_SPACING = 1.0
#: Shrinkage threshold in units of the estimated per-pixel noise sigma.
GRADIENT_THRESHOLD_SIGMAS = 3.0
_MAD_TO_SIGMA = 1.0 / 0.6744897501960817
_PAD_PX = 24
_FLAT_NOISE_DRAWS = 8


# --------------------------------------------------------------------------------------------------
# configuration and containers


@dataclass(frozen=True)
class FitConfig:
    """Settings of the fit (config section ``fit``).

    Attributes
    ----------
    lambda_ : float
        ``fit.lambda``, weight of the gradient term of Eq. (2) (paper: 20).
    gamma_mode : {"search", "fixed"}
        ``fit.gamma.mode``: linear search of Eq. (3), or ``gamma_value``.
    gamma_min, gamma_max, gamma_step : float
        ``fit.gamma.min/max/step``, the search grid (paper: 0.8, 1.0, 0.001).
    gamma_value : float
        ``fit.gamma.value``, used when ``gamma_mode == "fixed"``.
    g_mode : {"select", "fixed", "free"}
        ``fit.g.mode``: choose ``g`` by Eq. (4), use ``g_value``, or report the unconstrained fit as
        the constrained one.
    g_value : float or None
        ``fit.g.value`` for ``g_mode == "fixed"`` (must be a dictionary ``g``).
    n_runner_up : int
        ``fit.n_runner_up``, records listed per fit (best first, the best included).
    flat_noise_factor : float
        ``fit.flat.noise_factor``, a neighbour closer than this many noise distances is indistinguishable.
    flat_mu_factor, flat_coalbedo_factor : float
        ``fit.flat.mu_factor`` / ``fit.flat.coalbedo_factor``: the probed neighbours sit at ``mu * f``
        and ``mu / f`` (``1 - alpha`` times / over ``f``), at least one grid step away.
    flat_axes : tuple of str
        ``fit.flat.axes``: which flat axes flag a channel, of ``"mu"`` and ``"coalbedo"``. Default
        ``("mu",)``: the paper's problematic channels are those whose extinction cannot be resolved
        (absorbing ones, flat profiles); very white materials often leave ``1 - alpha`` unresolved by a
        factor 2 at 0.5-1 mm without that mattering for appearance (reported as ``coalbedo_flat``).
    wavelet, wavelet_level, threshold_sigmas :
        ``fit.gradient.wavelet/level/threshold_sigmas``, the gradient estimator.
    """

    lambda_: float = 20.0
    gamma_mode: Literal["search", "fixed"] = "search"
    gamma_min: float = 0.8
    gamma_max: float = 1.0
    gamma_step: float = 0.001
    gamma_value: float = 1.0
    g_mode: Literal["select", "fixed", "free"] = "select"
    g_value: float | None = None
    n_runner_up: int = 5
    flat_noise_factor: float = 1.0
    flat_mu_factor: float = 1.25
    flat_coalbedo_factor: float = 2.0
    flat_axes: tuple[str, ...] = ("mu",)
    wavelet: str = GRADIENT_WAVELET
    wavelet_level: int = GRADIENT_LEVEL
    threshold_sigmas: float = GRADIENT_THRESHOLD_SIGMAS

    @classmethod
    def from_mapping(cls, fit: Mapping[str, Any] | None) -> FitConfig:
        """Build from the ``fit:`` section of the workflow config (missing keys keep defaults)."""
        fit = dict(fit or {})
        gamma = dict(fit.get("gamma") or {})
        g = dict(fit.get("g") or {})
        flat = dict(fit.get("flat") or {})
        grad = dict(fit.get("gradient") or {})
        d = cls()
        return cls(
            lambda_=float(fit.get("lambda", d.lambda_)),
            gamma_mode=gamma.get("mode", d.gamma_mode),
            gamma_min=float(gamma.get("min", d.gamma_min)),
            gamma_max=float(gamma.get("max", d.gamma_max)),
            gamma_step=float(gamma.get("step", d.gamma_step)),
            gamma_value=float(gamma.get("value", d.gamma_value)),
            g_mode=g.get("mode", d.g_mode),
            g_value=None if g.get("value") is None else float(g["value"]),
            n_runner_up=int(fit.get("n_runner_up", d.n_runner_up)),
            flat_noise_factor=float(flat.get("noise_factor", d.flat_noise_factor)),
            flat_mu_factor=float(flat.get("mu_factor", d.flat_mu_factor)),
            flat_coalbedo_factor=float(flat.get("coalbedo_factor", d.flat_coalbedo_factor)),
            flat_axes=tuple(flat.get("axes", d.flat_axes)),
            wavelet=str(grad.get("wavelet", d.wavelet)),
            wavelet_level=int(grad.get("level", d.wavelet_level)),
            threshold_sigmas=float(grad.get("threshold_sigmas", d.threshold_sigmas)),
        )

    def __post_init__(self) -> None:
        if self.gamma_mode not in ("search", "fixed"):
            raise ValueError(f"fit.gamma.mode must be 'search' or 'fixed', got {self.gamma_mode!r}")
        if self.g_mode not in ("select", "fixed", "free"):
            raise ValueError(f"fit.g.mode must be 'select', 'fixed' or 'free', got {self.g_mode!r}")
        if self.g_mode == "fixed" and self.g_value is None:
            raise ValueError("fit.g.mode 'fixed' needs fit.g.value")
        if self.gamma_mode == "search" and not (0 < self.gamma_min <= self.gamma_max and self.gamma_step > 0):
            raise ValueError("fit.gamma needs 0 < min <= max and step > 0")
        if self.gamma_mode == "fixed" and not self.gamma_value > 0:
            raise ValueError("fit.gamma.value must be positive")
        if not self.flat_axes or not set(self.flat_axes) <= {"mu", "coalbedo"}:
            raise ValueError(f"fit.flat.axes must be a non-empty subset of ['mu', 'coalbedo'], got {self.flat_axes!r}")
        if self.lambda_ < 0:
            raise ValueError("fit.lambda must be non-negative")


@dataclass(frozen=True, eq=False)
class Measurement:
    """Measured profiles of one material.

    Attributes
    ----------
    material : str
    thickness_mm : tuple of float
        Sample thicknesses, one per row of ``profiles``.
    profiles : ndarray, shape (n_thickness, n_channel, n_pixel)
        Reflectance factors on the ``x_mm`` grid.
    x_mm : ndarray, shape (n_pixel,)
    sd : ndarray or None
        Per-pixel standard uncertainty of ``profiles`` (same shape), if known.
    channel : tuple of str
    """

    material: str
    thickness_mm: tuple[float, ...]
    profiles: np.ndarray
    x_mm: np.ndarray
    sd: np.ndarray | None = None
    channel: tuple[str, ...] = ("R", "G", "B")


@dataclass(frozen=True, eq=False)
class PreparedDictionary:
    """Dictionary rearranged for the fit, with its gradient magnitudes precomputed (once).

    ``profiles`` and ``gradients`` have shape (n_t, n_channel, n_record, n_pixel) in float64, records
    flattened from (g, mu, alpha) in C order; ``sq_profiles``/``sq_gradients`` are their squared norms.
    """

    t_mm: np.ndarray
    g: np.ndarray
    mu_per_mm: np.ndarray
    alpha: np.ndarray
    channel: tuple[str, ...]
    x_mm: np.ndarray
    profiles: np.ndarray
    gradients: np.ndarray
    sq_profiles: np.ndarray
    sq_gradients: np.ndarray
    stderr: np.ndarray | None
    wavelet: str = GRADIENT_WAVELET
    wavelet_level: int = GRADIENT_LEVEL
    threshold_sigmas: float = GRADIENT_THRESHOLD_SIGMAS

    @property
    def dx_mm(self) -> float:
        return float(self.x_mm[1] - self.x_mm[0])

    @property
    def gradient_spacing(self) -> float:
        """Sample spacing of the gradients of Eq. 2: :data:`GRADIENT_SPACING` (per record pixel)."""
        return GRADIENT_SPACING

    @property
    def grid_shape(self) -> tuple[int, int, int]:
        return (self.g.size, self.mu_per_mm.size, self.alpha.size)

    @property
    def n_record(self) -> int:
        return self.g.size * self.mu_per_mm.size * self.alpha.size

    def parameters(self, index: int) -> tuple[float, float, float]:
        """(mu_per_mm, alpha, g) of a flat record index."""
        ig, im, ia = np.unravel_index(int(index), self.grid_shape)
        return float(self.mu_per_mm[im]), float(self.alpha[ia]), float(self.g[ig])

    def gradient_kwargs(self) -> dict[str, Any]:
        return {"wavelet": self.wavelet, "level": self.wavelet_level,
                "threshold_sigmas": self.threshold_sigmas}


@dataclass(frozen=True)
class QuadraticCoefficients:
    """Coefficients of the squared norms of Eq. (2) as quadratics in gamma, for one material.

    ``||gamma a - b||^2 = gamma^2 aa - 2 gamma ab + bb``; ``g*`` the same for gradient magnitudes.
    ``aa``/``gaa`` shape (n_channel, n_thickness); ``ab, bb, gab, gbb`` (n_channel, n_thickness, n_record).
    """

    material: str
    aa: np.ndarray = field(repr=False)
    ab: np.ndarray = field(repr=False)
    bb: np.ndarray = field(repr=False)
    gaa: np.ndarray = field(repr=False)
    gab: np.ndarray = field(repr=False)
    gbb: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class RecordMatch:
    """One dictionary record and its Eq. (1) objective."""

    mu_per_mm: float
    alpha: float
    g: float
    distance: float


@dataclass(frozen=True)
class FlatnessReport:
    """Discriminability of a fit's minimum (Sect. 6, "issues with strongly absorbing materials").

    Attributes
    ----------
    noise_distance : float
        Expected Eq. (1) distance produced by noise alone (measurement sd scaled by gamma, combined with
        the dictionary stderr), summed over thicknesses.
    neighbour_ratios : tuple of (str, float, float, float)
        (axis, mu_per_mm, alpha, separation / noise_distance) for each probed neighbour.
    mu_flat, coalbedo_flat : bool
        A probed neighbour along that axis is within ``noise_factor`` noise distances of the best
        record (the minimum is not resolved towards it).
    flagged : bool
        An axis of ``FitConfig.flat_axes`` is flat (default: ``mu_flat``): the channel is untrustworthy
        (the paper's bold entries).
    decay_per_mm : float
        Beer-Lambert rate ``k`` of the neighbour separation vs thickness, ``s(t) = s(t0) exp(-k (t-t0))``.
    decay_source : str
        ``"dictionary_interpolated"`` (between two dictionary thicknesses that bracket the threshold),
        ``"dictionary"`` (log-linear fit over the dictionary thicknesses) or ``"beer_lambert_2mu"``.
    suggested_thickness_mm : float or None
        Thickness at which the separation reaches the noise threshold (flagged channels only).
    suggestion_is_upper_bound : bool
        True when the separation at the thinnest dictionary thickness was below the dictionary's noise
        floor and the floor was used in its place: the needed thickness is then at most the suggestion.
    """

    noise_distance: float
    neighbour_ratios: tuple[tuple[str, float, float, float], ...]
    mu_flat: bool
    coalbedo_flat: bool
    flagged: bool
    decay_per_mm: float
    decay_source: str
    suggested_thickness_mm: float | None
    suggestion_is_upper_bound: bool = False


@dataclass(frozen=True)
class ChannelFit:
    """Result of Eq. (1) for one material and channel."""

    material: str
    channel: str
    mu_per_mm: float
    alpha: float
    g: float
    fit_error: float
    runner_up: tuple[RecordMatch, ...]
    flatness: FlatnessReport

    @property
    def flagged(self) -> bool:
        return self.flatness.flagged


@dataclass(frozen=True)
class MeasurementResult:
    """The whole measurement: gamma (Eq. 3), g (Eq. 4) and the fits (Eq. 1).

    ``constrained`` holds the fits at ``g_selected``; ``free`` the unconstrained ones (with
    ``fit.g.mode == "free"`` both hold the unconstrained fits; ``g_selected`` is still Eq. (4)'s choice).
    """

    gamma: float
    gamma_grid: tuple[float, ...]
    gamma_objective: tuple[float, ...]
    g_grid: tuple[float, ...]
    g_objective: tuple[float, ...]
    g_selected: float
    lambda_: float
    constrained: tuple[ChannelFit, ...]
    free: tuple[ChannelFit, ...]


# --------------------------------------------------------------------------------------------------
# gradient estimation and distance (Eq. 2)


def _finest_detail(padded: np.ndarray, wavelet: str) -> np.ndarray:
    return pywt.swt(padded, wavelet, level=1, axis=-1)[0][1]


def _pad(profiles: np.ndarray, level: int) -> tuple[np.ndarray, int]:
    n = profiles.shape[-1]
    block = 2**level
    total = int(np.ceil((n + 2 * _PAD_PX) / block) * block)
    left = (total - n) // 2
    widths = [(0, 0)] * (profiles.ndim - 1) + [(left, total - n - left)]
    return np.pad(profiles, widths, mode="symmetric"), left


def estimate_noise_sigma(profiles: np.ndarray, wavelet: str = GRADIENT_WAVELET) -> np.ndarray:
    """Per-profile white-noise sigma from the finest stationary-wavelet details (MAD / 0.6745).

    Parameters
    ----------
    profiles : ndarray, shape (..., n_pixel)

    Returns
    -------
    ndarray, shape (...,)
        Robust noise estimate; positively homogeneous: ``sigma(gamma P) = gamma sigma(P)``.
    """
    p = np.asarray(profiles)
    padded, _ = _pad(p, 1)
    d1 = _finest_detail(padded, wavelet)
    return np.median(np.abs(d1), axis=-1) * _MAD_TO_SIGMA


def _garrote(d: np.ndarray, thr: np.ndarray) -> np.ndarray:
    mag2 = d * d
    thr2 = thr * thr
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(mag2 > thr2, 1.0 - thr2 / np.where(mag2 > 0, mag2, 1.0), 0.0)
    return d * factor


def wavelet_gradient_magnitude(
    profiles: np.ndarray,
    spacing: float = GRADIENT_SPACING,
    *,
    wavelet: str = GRADIENT_WAVELET,
    level: int = GRADIENT_LEVEL,
    threshold_sigmas: float = GRADIENT_THRESHOLD_SIGMAS,
) -> np.ndarray:
    """Robust gradient magnitude ``|grad P|`` for Eq. (2), after Luo et al.'s wavelet approach.

    Decomposition: a ``level``-deep *stationary* (undecimated, a-trous) wavelet transform with the
    near-symmetric ``sym4`` wavelet (``pywt.swt``) of the profile padded symmetrically to a multiple of
    ``2**level`` (plus a margin, so the flat tails stay flat). The detail coefficients of every level are
    shrunk with the non-negative garrote at ``threshold_sigmas * sigma``, where ``sigma`` is the noise
    estimated from the finest details (MAD); the undecimated transform keeps the same white-noise
    variance at every level, so one threshold fits all levels. The inverse transform (``pywt.iswt``)
    averages all circular shifts, so each band acts as a zero-phase filter: the denoised profile, and
    hence the edge, is not shifted (a decimated DWT would shift it by up to ``2**level`` px). The
    gradient is then the central difference of the denoised profile. Why: Monte Carlo and sensor noise is
    white and small-scale, whereas the edge is a large, localized structure that survives shrinkage at
    every scale; a noise-free profile (sigma = 0) passes unchanged. Garrote shrinkage biases large
    coefficients less than soft thresholding and is continuous, unlike hard thresholding.

    The estimator is positively homogeneous (``sigma`` scales with the profile), so
    ``|grad(gamma P)| = gamma |grad P|`` exactly for ``gamma > 0``, which the closed-form gamma sweep uses.

    Parameters
    ----------
    profiles : ndarray, shape (..., n_pixel)
    spacing : float
        Sample spacing the gradient is taken over: the fit uses :data:`GRADIENT_SPACING` (1, per record
        pixel); pass the pixel pitch in mm for a gradient per mm.

    Returns
    -------
    ndarray, same shape, float64 (float32 input stays float32)
    """
    p = np.asarray(profiles)
    if p.dtype not in (np.float32, np.float64):
        p = p.astype(np.float64)
    n = p.shape[-1]
    padded, left = _pad(p, level)
    coeffs = pywt.swt(padded, wavelet, level=level, axis=-1)
    sigma = np.median(np.abs(coeffs[-1][1]), axis=-1, keepdims=True) * _MAD_TO_SIGMA
    thr = (threshold_sigmas * sigma).astype(p.dtype)
    shrunk = [(a, _garrote(d, thr)) for a, d in coeffs]
    smooth = pywt.iswt(shrunk, wavelet, axis=-1)[..., left:left + n]
    return np.abs(np.gradient(smooth, spacing, axis=-1))


def profile_distance(
    pa: np.ndarray,
    ps: np.ndarray,
    spacing: float = GRADIENT_SPACING,
    lambda_: float = 20.0,
    *,
    grad_pa: np.ndarray | None = None,
    grad_ps: np.ndarray | None = None,
    **gradient_kwargs: Any,
) -> np.ndarray:
    """Eq. (2): ``||PA - PS||_2 + lambda || |grad PA| - |grad PS| ||_2`` along the last axis.

    Gradient magnitudes are estimated with :func:`wavelet_gradient_magnitude` unless given.
    """
    pa = np.asarray(pa, dtype=np.float64)
    ps = np.asarray(ps, dtype=np.float64)
    ga = wavelet_gradient_magnitude(pa, spacing, **gradient_kwargs) if grad_pa is None else grad_pa
    gs = wavelet_gradient_magnitude(ps, spacing, **gradient_kwargs) if grad_ps is None else grad_ps
    return np.linalg.norm(pa - ps, axis=-1) + lambda_ * np.linalg.norm(ga - gs, axis=-1)


# --------------------------------------------------------------------------------------------------
# dictionary and measurements


def prepare_dictionary(
    records: np.ndarray,
    *,
    t_mm: Sequence[float],
    g: Sequence[float],
    mu_per_mm: Sequence[float],
    alpha: Sequence[float],
    channel: Sequence[str],
    x_mm: Sequence[float],
    stderr: np.ndarray | None = None,
    wavelet: str = GRADIENT_WAVELET,
    wavelet_level: int = GRADIENT_LEVEL,
    threshold_sigmas: float = GRADIENT_THRESHOLD_SIGMAS,
    chunk_records: int = 8192,
) -> PreparedDictionary:
    """Rearrange a dictionary (t, g, mu, alpha, channel, pixel) and precompute its gradients once.

    Gradients are estimated per record with the same estimator that is applied to measured profiles.
    """
    rec = np.asarray(records)
    coords = [np.asarray(v, dtype=np.float64) for v in (t_mm, g, mu_per_mm, alpha)]
    x = np.asarray(x_mm, dtype=np.float64)
    ch = tuple(str(c) for c in channel)
    expected = tuple(v.size for v in coords) + (len(ch), x.size)
    if rec.shape != expected:
        raise ValueError(f"dictionary records have shape {rec.shape}, coordinates imply {expected}")
    if stderr is not None and np.shape(stderr) != expected:
        raise ValueError(f"dictionary stderr has shape {np.shape(stderr)}, expected {expected}")
    n_t, n_g, n_mu, n_a, n_c, n_p = expected
    n_rec = n_g * n_mu * n_a
    flat = np.moveaxis(rec.reshape(n_t, n_rec, n_c, n_p), 2, 1)  # (t, c, rec, px)
    profiles = np.ascontiguousarray(flat, dtype=np.float64)
    dx = GRADIENT_SPACING
    gradients = np.empty_like(profiles)
    src = profiles.reshape(-1, n_p)
    dst = gradients.reshape(-1, n_p)
    for start in range(0, src.shape[0], chunk_records):
        block = src[start:start + chunk_records].astype(np.float32)
        dst[start:start + chunk_records] = wavelet_gradient_magnitude(
            block, dx, wavelet=wavelet, level=wavelet_level, threshold_sigmas=threshold_sigmas)
    se = None
    if stderr is not None:
        se = np.ascontiguousarray(np.moveaxis(np.asarray(stderr).reshape(n_t, n_rec, n_c, n_p), 2, 1),
                                  dtype=np.float32)
    return PreparedDictionary(
        t_mm=coords[0], g=coords[1], mu_per_mm=coords[2], alpha=coords[3], channel=ch, x_mm=x,
        profiles=profiles, gradients=gradients,
        sq_profiles=np.einsum("tcnp,tcnp->tcn", profiles, profiles),
        sq_gradients=np.einsum("tcnp,tcnp->tcn", gradients, gradients),
        stderr=se, wavelet=wavelet, wavelet_level=wavelet_level, threshold_sigmas=threshold_sigmas,
    )


def measurement_from_frame(material: str, frame: pd.DataFrame,
                           channel: Sequence[str] = ("R", "G", "B")) -> Measurement:
    """Measurement from the long CSV layout ``thickness_mm,x_mm,R,G,B[,R_sd,G_sd,B_sd]``."""
    missing = [c for c in ("thickness_mm", "x_mm", *channel) if c not in frame.columns]
    if missing:
        raise ValueError(f"material {material!r}: profile table lacks columns {missing}")
    sd_cols = [f"{c}_sd" for c in channel]
    has_sd = all(c in frame.columns for c in sd_cols) and not frame[sd_cols].isna().all().all()
    thicknesses = sorted(float(t) for t in frame["thickness_mm"].unique())
    profiles, sds, x_ref = [], [], None
    for t in thicknesses:
        part = frame[frame["thickness_mm"] == t].sort_values("x_mm")
        x = part["x_mm"].to_numpy(dtype=np.float64)
        if x_ref is None:
            x_ref = x
        elif x.shape != x_ref.shape or not np.allclose(x, x_ref, atol=1e-6):
            raise ValueError(f"material {material!r}, thickness {t} mm: pixel grid differs between thicknesses")
        profiles.append(part[list(channel)].to_numpy(dtype=np.float64).T)
        if has_sd:
            sds.append(part[sd_cols].to_numpy(dtype=np.float64).T)
    return Measurement(material, tuple(thicknesses), np.stack(profiles), np.asarray(x_ref),
                       np.stack(sds) if has_sd else None, tuple(channel))


def validate_measurement(prepared: PreparedDictionary, measurement: Measurement) -> np.ndarray:
    """Check a measurement against the dictionary; return the dictionary index of each thickness.

    Raises
    ------
    ValueError
        NaN/inf values, a thickness the dictionary lacks, a channel set or pixel grid that differs,
        with a message naming the material, thickness and problem.
    """
    m = measurement.material
    p = np.asarray(measurement.profiles)
    n_th = len(measurement.thickness_mm)
    if p.ndim != 3 or p.shape[0] != n_th:
        raise ValueError(f"material {m!r}: profiles must be (n_thickness={n_th}, n_channel, n_pixel), got {p.shape}")
    if tuple(measurement.channel) != prepared.channel:
        raise ValueError(f"material {m!r}: channels {tuple(measurement.channel)} do not match dictionary {prepared.channel}")
    if p.shape[1] != len(prepared.channel):
        raise ValueError(f"material {m!r}: {p.shape[1]} channel rows for channels {prepared.channel}")
    x = np.asarray(measurement.x_mm, dtype=np.float64)
    if x.shape != prepared.x_mm.shape or p.shape[2] != prepared.x_mm.size:
        raise ValueError(f"material {m!r}: pixel grid has {x.size} px (profiles {p.shape[2]}), "
                         f"dictionary has {prepared.x_mm.size} px")
    if not np.allclose(x, prepared.x_mm, atol=1e-6 + 1e-3 * prepared.dx_mm):
        off = float(np.max(np.abs(x - prepared.x_mm)))
        raise ValueError(f"material {m!r}: pixel grid does not match the dictionary's x_mm (max offset {off:.4g} mm)")
    idx = []
    for i, t in enumerate(measurement.thickness_mm):
        hit = np.flatnonzero(np.isclose(prepared.t_mm, float(t), rtol=0, atol=1e-6))
        if hit.size == 0:
            raise ValueError(f"material {m!r}: thickness {t} mm not in the dictionary "
                             f"(available: {', '.join(f'{v:g}' for v in prepared.t_mm)} mm)")
        for c, name in enumerate(measurement.channel):
            bad = int(np.count_nonzero(~np.isfinite(p[i, c])))
            if bad:
                raise ValueError(f"material {m!r}, thickness {t} mm, channel {name}: profile has {bad} NaN/inf values")
        idx.append(int(hit[0]))
    if len(set(idx)) != len(idx):
        raise ValueError(f"material {m!r}: thickness listed twice")
    if measurement.sd is not None:
        sd = np.asarray(measurement.sd)
        if sd.shape != p.shape:
            raise ValueError(f"material {m!r}: sd shape {sd.shape} differs from profiles {p.shape}")
        if not np.all(np.isfinite(sd)):
            raise ValueError(f"material {m!r}: sd has NaN/inf values")
    return np.asarray(idx, dtype=int)


def gamma_grid(gamma_min: float, gamma_max: float, gamma_step: float) -> np.ndarray:
    """Linear search grid of Eq. (3), both ends included (paper: 0.8..1.0 step 0.001, 201 values)."""
    n = int(np.floor((gamma_max - gamma_min) / gamma_step + 1e-9)) + 1
    return gamma_min + gamma_step * np.arange(n)


# --------------------------------------------------------------------------------------------------
# closed-form objective and gamma sweep (Eqs. 1 and 3)


def quadratic_coefficients(prepared: PreparedDictionary,
                           measurements: Measurement | Sequence[Measurement]
                           ) -> QuadraticCoefficients | list[QuadraticCoefficients]:
    """Dot products giving the squared norms of Eq. (2) as quadratics in gamma.

    For a sequence of measurements the profiles of all materials sharing a (thickness, channel) are
    stacked, so each dictionary block is multiplied once (one matrix product per thickness, channel
    and term). Returns one :class:`QuadraticCoefficients` per measurement (a single one for a single
    measurement).
    """
    single = isinstance(measurements, Measurement)
    meas = [measurements] if single else list(measurements)
    t_idx = [validate_measurement(prepared, m) for m in meas]
    a = [np.asarray(m.profiles, dtype=np.float64) for m in meas]
    ga = [wavelet_gradient_magnitude(p, prepared.gradient_spacing, **prepared.gradient_kwargs()) for p in a]
    n_c = len(prepared.channel)
    ab = [np.empty((n_c, ti.size, prepared.n_record)) for ti in t_idx]
    gab = [np.empty_like(x) for x in ab]
    for ti_dict in np.unique(np.concatenate(t_idx)):
        users = [(k, int(np.flatnonzero(ti == ti_dict)[0])) for k, ti in enumerate(t_idx) if ti_dict in ti]
        for c in range(n_c):
            pa = np.stack([a[k][j, c] for k, j in users], axis=1)
            pg = np.stack([ga[k][j, c] for k, j in users], axis=1)
            prod = prepared.profiles[ti_dict, c] @ pa
            gprod = prepared.gradients[ti_dict, c] @ pg
            for col, (k, j) in enumerate(users):
                ab[k][c, j] = prod[:, col]
                gab[k][c, j] = gprod[:, col]
    out = []
    for k, m in enumerate(meas):
        out.append(QuadraticCoefficients(
            m.material,
            np.einsum("tcp,tcp->ct", a[k], a[k]), ab[k], np.moveaxis(prepared.sq_profiles[t_idx[k]], 0, 1),
            np.einsum("tcp,tcp->ct", ga[k], ga[k]), gab[k], np.moveaxis(prepared.sq_gradients[t_idx[k]], 0, 1)))
    return out[0] if single else out


def _objective(aa, ab, bb, gaa, gab, gbb, gammas, lambda_, slope=False):
    """f (and df/dgamma) for gammas (K,) and records: coefficient arrays (n_t, n) -> (K, n)."""
    gm = np.asarray(gammas, dtype=np.float64)[:, None]
    f = np.zeros((gm.shape[0], ab.shape[-1]))
    df = np.zeros_like(f) if slope else None
    for j in range(ab.shape[0]):
        for A, B, C, w in ((aa[j], ab[j], bb[j], 1.0), (gaa[j], gab[j], gbb[j], lambda_)):
            if w == 0:
                continue
            q = np.maximum((gm * A - 2.0 * B) * gm + C, 0.0)
            r = np.sqrt(q)
            f += w * r
            if slope:
                with np.errstate(divide="ignore", invalid="ignore"):
                    s = np.where(r > 0, (gm * A - B) / r, 0.0)
                lim = np.sqrt(A)
                df += w * np.clip(s, -lim, lim)
    return f, df


def objective_at_gamma(coeffs: QuadraticCoefficients, gamma: float, lambda_: float) -> np.ndarray:
    """Eq. (1) objective ``sum_t d(gamma P_A, P_S(nu))`` for every record; shape (n_channel, n_record)."""
    out = np.empty(coeffs.ab.shape[::2])
    for c in range(out.shape[0]):
        out[c] = _objective(coeffs.aa[c], coeffs.ab[c], coeffs.bb[c], coeffs.gaa[c], coeffs.gab[c],
                            coeffs.gbb[c], [gamma], lambda_)[0][0]
    return out


def min_objective_sweep(coeffs: QuadraticCoefficients, gammas: np.ndarray, lambda_: float,
                        records: np.ndarray | None = None, anchor_every: int = 25) -> np.ndarray:
    """``min_nu sum_t d(gamma P_A, P_S(nu))`` for every channel and gamma; shape (n_channel, n_gamma).

    Exact, via convexity pruning (module docstring): values and slopes at anchors every
    ``anchor_every`` grid points, tangent lower bounds per segment, exact evaluation of the survivors.
    ``records`` optionally restricts the search to a subset of flat record indices.
    """
    gam = np.asarray(gammas, dtype=np.float64)
    n_gam = gam.size
    sel = slice(None) if records is None else np.asarray(records)
    out = np.empty((coeffs.ab.shape[0], n_gam))
    anchors = np.unique(np.r_[np.arange(0, n_gam, max(1, anchor_every)), n_gam - 1])
    for c in range(out.shape[0]):
        args = (coeffs.aa[c], coeffs.ab[c][:, sel], coeffs.bb[c][:, sel], coeffs.gaa[c],
                coeffs.gab[c][:, sel], coeffs.gbb[c][:, sel])
        if anchors.size < 3:
            out[c] = _objective(*args, gam, lambda_)[0].min(axis=1)
            continue
        f, df = _objective(*args, gam[anchors], lambda_, slope=True)
        g1, g2 = gam[anchors[:-1], None], gam[anchors[1:], None]
        f1, f2, d1, d2 = f[:-1], f[1:], df[:-1], df[1:]
        # min over the segment of max(tangent at g1, tangent at g2): at an end or at the crossing
        at1 = np.maximum(f1, f2 + d2 * (g1 - g2))
        at2 = np.maximum(f2, f1 + d1 * (g2 - g1))
        lb = np.minimum(at1, at2)
        den = d1 - d2
        with np.errstate(divide="ignore", invalid="ignore"):
            gx = (f2 - f1 + d1 * g1 - d2 * g2) / den
        inside = (den < 0) & (gx > g1) & (gx < g2)
        lb = np.where(inside, np.minimum(lb, f1 + d1 * (gx - g1)), lb)
        ub = np.maximum(f1, f2).min(axis=1, keepdims=True)
        slack = 1e-9 * (1.0 + np.abs(ub))
        keep = np.flatnonzero(np.any(lb <= ub + slack, axis=0))
        sub = tuple(a if a.ndim == 1 else a[:, keep] for a in args)
        out[c] = _objective(*sub, gam, lambda_)[0].min(axis=1)
    return out


def naive_min_objective_sweep(prepared: PreparedDictionary, measurement: Measurement,
                              gammas: np.ndarray, lambda_: float,
                              records: np.ndarray | None = None) -> np.ndarray:
    """Straightforward reference for :func:`min_objective_sweep`: for every gamma, scale the measured
    profile, re-estimate its gradient and recompute Eq. (2) against every record pixel by pixel."""
    t_idx = validate_measurement(prepared, measurement)
    a = np.asarray(measurement.profiles, dtype=np.float64)
    sel = slice(None) if records is None else np.asarray(records)
    out = np.empty((a.shape[1], len(gammas)))
    for k, gamma in enumerate(gammas):
        scaled = gamma * a
        gs = wavelet_gradient_magnitude(scaled, prepared.gradient_spacing, **prepared.gradient_kwargs())
        for c in range(a.shape[1]):
            total = 0.0
            for j, ti in enumerate(t_idx):
                total = total + profile_distance(
                    scaled[j, c], prepared.profiles[ti, c][sel], prepared.gradient_spacing, lambda_,
                    grad_pa=gs[j, c], grad_ps=prepared.gradients[ti, c][sel])
            out[c, k] = np.min(total)
    return out


def gamma_objective(min_objectives: Sequence[np.ndarray], gammas: np.ndarray) -> np.ndarray:
    """Eq. (3): ``(1/gamma) sum_m sum_c min_nu sum_t d`` from per-material (n_channel, n_gamma) minima."""
    total = np.sum([np.sum(m, axis=0) for m in min_objectives], axis=0)
    return total / np.asarray(gammas, dtype=np.float64)


def g_objective(objectives: Sequence[np.ndarray], grid_shape: tuple[int, int, int]) -> np.ndarray:
    """Eq. (4): ``sum_m sum_c min_{mu,alpha} sum_t d`` for each dictionary g, from (n_channel, n_record)
    objectives at the chosen gamma."""
    n_g = grid_shape[0]
    return np.sum([o.reshape(o.shape[0], n_g, -1).min(axis=2).sum(axis=0) for o in objectives], axis=0)


# --------------------------------------------------------------------------------------------------
# flatness / discriminability (Sect. 6)


def noise_distance(profiles: np.ndarray, sigma: np.ndarray, spacing: float, lambda_: float,
                   n_draws: int = _FLAT_NOISE_DRAWS, seed: int = 12345, **gradient_kwargs: Any) -> np.ndarray:
    """Expected Eq. (2) distance between profiles and noisy copies of themselves.

    Parameters
    ----------
    profiles : ndarray, shape (..., n_pixel)
    sigma : ndarray, broadcastable to profiles
        Per-pixel noise standard deviation.

    Returns
    -------
    ndarray, shape (...,)
        Mean over ``n_draws`` seeded Gaussian draws (deterministic).
    """
    p = np.asarray(profiles, dtype=np.float64)
    rng = np.random.default_rng(seed)
    noisy = p + np.asarray(sigma) * rng.standard_normal((n_draws,) + p.shape)
    return profile_distance(noisy, p, spacing, lambda_, **gradient_kwargs).mean(axis=0)


def _neighbour_indices(values: np.ndarray, i: int, factor: float, log_of) -> list[int]:
    """Grid indices on either side of i, nearest to value*factor^(+-1) (in log), >= 1 step away."""
    lv = np.log(log_of(values))
    out = []
    for side in (-1, 1):
        cand = np.arange(i - 1, -1, -1) if side < 0 else np.arange(i + 1, values.size)
        if cand.size == 0:
            continue
        target = lv[i] + np.sign(lv[cand[0]] - lv[i]) * np.log(factor)
        out.append(int(cand[np.argmin(np.abs(lv[cand] - target))]))
    return out


def assess_flatness(
    prepared: PreparedDictionary,
    best_index: int,
    channel_index: int,
    t_idx: np.ndarray,
    measurement_sigma: np.ndarray,
    gamma: float,
    config: FitConfig,
) -> FlatnessReport:
    """Is the minimum at ``best_index`` discriminable given the noise? (Sect. 6)

    Method. Neighbours of the best record (same g) are probed along the two axes of the paper's Fig. 10:
    along mu, the records nearest to ``mu*f_mu`` and ``mu/f_mu``, along co-albedo ``1-alpha`` those nearest
    to ``(1-alpha)*f`` and ``(1-alpha)/f`` (at least one grid step away, so a dense grid does not make a
    good fit look flat). Their separation ``s = sum_t d(P_S(best), P_S(nb))`` is compared with the
    noise distance ``delta = sum_t E d(P_S + eps, P_S)``, ``eps`` Gaussian with the measurement sd (times
    gamma) combined with the dictionary stderr. An axis is *flat* when every probed neighbour on it has
    ``s < noise_factor * delta``: the data cannot tell those records apart (by the triangle inequality
    their fit objectives differ by at most ``s``). Flat along an axis of ``config.flat_axes`` -> flagged.

    Suggested thickness. The separation is carried by light transmitted through the slab, so it is
    modelled with Beer-Lambert, ``s(t) = s(t0) exp(-k (t - t0))`` for the flattest axis. ``k`` (and
    ``s(t0)``) come from a log-linear least-squares fit over the dictionary thicknesses when at least two
    give separations above the dictionary's own noise floor (``E d`` for two stderr-noisy copies);
    otherwise ``k = 2 mu`` (double-pass extinction of the best record) anchored at the thinnest
    dictionary thickness. The suggestion is the ``t`` where ``s(t)`` equals ``noise_factor`` times the
    per-thickness noise distance, assuming the noise stays as measured. Absorbing channels give
    ``k > 0`` and a thinner sample (the paper: ~0.1 mm); a separation growing with thickness (``k < 0``,
    e.g. weak absorption of a very white material) gives a thicker one; None if no positive ``t`` works
    or the channel is not flagged.
    """
    n_g, n_mu, n_a = prepared.grid_shape
    ig, im, ia = np.unravel_index(int(best_index), prepared.grid_shape)
    c = channel_index
    dx = prepared.gradient_spacing
    kw = prepared.gradient_kwargs()
    best_p = prepared.profiles[t_idx, c, best_index]  # (n_t, px)
    best_g = prepared.gradients[t_idx, c, best_index]
    sig_meas = gamma * np.asarray(measurement_sigma, dtype=np.float64)
    if prepared.stderr is not None:
        se = prepared.stderr[t_idx, c, best_index].astype(np.float64)
    else:
        se = np.zeros_like(best_p)
    sig_tot = np.sqrt(sig_meas**2 + se**2)
    delta_t = noise_distance(best_p, sig_tot, dx, config.lambda_, **kw)
    delta = float(delta_t.sum())

    def flat_index(jg, jm, ja):
        return int(np.ravel_multi_index((jg, jm, ja), prepared.grid_shape))

    probes = [("mu", flat_index(ig, j, ia)) for j in _neighbour_indices(prepared.mu_per_mm, im, config.flat_mu_factor, lambda v: v)]
    probes += [("coalbedo", flat_index(ig, im, j)) for j in
               _neighbour_indices(prepared.alpha, ia, config.flat_coalbedo_factor, lambda v: np.clip(1.0 - v, 1e-12, None))]
    sep_t = {}
    ratios = []
    for axis, n in probes:
        s_t = (np.linalg.norm(prepared.profiles[t_idx, c, n] - best_p, axis=-1)
               + config.lambda_ * np.linalg.norm(prepared.gradients[t_idx, c, n] - best_g, axis=-1))
        sep_t.setdefault(axis, []).append(s_t)
        mu_n, a_n, _ = prepared.parameters(n)
        ratios.append((axis, mu_n, a_n, float(s_t.sum() / delta) if delta > 0 else float("inf")))
    thr = config.flat_noise_factor
    # an axis is flat when the minimum does not rise above the noise towards at least one neighbour:
    # the data then cannot tell the best record from that neighbour
    flat = {axis: any(r[3] < thr for r in ratios if r[0] == axis) for axis in ("mu", "coalbedo")}
    flagged = any(flat[axis] for axis in config.flat_axes)

    # separation per thickness of the flattest axis: its nearer (less separated) neighbour
    axes = [a for a in sep_t]
    s_axis = {a: np.min(np.stack(sep_t[a]), axis=0) for a in axes}
    pool = [a for a in axes if a in config.flat_axes and flat[a]] or axes
    worst = min(pool, key=lambda a: s_axis[a].sum()) if pool else None
    mu_best = prepared.parameters(best_index)[0]
    k, source = 2.0 * mu_best, "beer_lambert_2mu"
    suggestion = None
    upper = False
    if worst is not None:
        # the separation at every thickness the dictionary holds, not only the sample's: records at
        # thinner (or thicker) t show where the channel becomes discriminable
        t_all = np.arange(prepared.t_mm.size)
        best_all = prepared.profiles[t_all, c, best_index]
        best_g_all = prepared.gradients[t_all, c, best_index]
        s = np.min([np.linalg.norm(prepared.profiles[t_all, c, n] - best_all, axis=-1)
                    + config.lambda_ * np.linalg.norm(prepared.gradients[t_all, c, n] - best_g_all, axis=-1)
                    for a, n in probes if a == worst], axis=0)
        se_all = (prepared.stderr[t_all, c, best_index].astype(np.float64) if prepared.stderr is not None
                  else np.zeros_like(best_all))
        floor_all = noise_distance(best_all, np.sqrt(2.0) * se_all, dx, config.lambda_, **kw)
        t = prepared.t_mm
        order = np.argsort(t)
        # one extra sample must beat the noise distance of the measurement (taken as that at the
        # sample's own thicknesses)
        target = thr * float(delta_t.mean())
        ok = s > floor_all
        t_star = np.nan
        for lo, hi in zip(order[:-1], order[1:]):  # a bracket: resolved at lo, not at hi (or vice versa)
            if ok[lo] and ok[hi] and (s[lo] - target) * (s[hi] - target) < 0:
                frac = (np.log(target) - np.log(s[lo])) / (np.log(s[hi]) - np.log(s[lo]))
                t_star, source = float(t[lo] + frac * (t[hi] - t[lo])), "dictionary_interpolated"
                k = float(-(np.log(s[hi]) - np.log(s[lo])) / (t[hi] - t[lo]))
                break
        if not np.isfinite(t_star) and np.count_nonzero(ok) >= 2 and np.ptp(t[ok]) > 0:
            slope, intercept = np.polyfit(t[ok], np.log(s[ok]), 1)
            k, source = float(-slope), "dictionary"
            t_star = (np.log(target) - intercept) / slope if slope != 0 else np.nan
        elif not np.isfinite(t_star):
            t0 = float(t[order[0]])
            upper = bool(s[order[0]] <= floor_all[order[0]])
            s0 = float(max(s[order[0]], floor_all[order[0]], 1e-300))
            t_star = t0 - np.log(target / s0) / k
        if flagged and np.isfinite(t_star) and t_star > 0:
            suggestion = float(t_star)
    return FlatnessReport(delta, tuple(ratios), bool(flat["mu"]), bool(flat["coalbedo"]), bool(flagged),
                          float(k), source, suggestion, bool(upper and suggestion is not None))


# --------------------------------------------------------------------------------------------------
# the measurement


def _channel_fit(prepared, meas, c, objective, candidates, t_idx, sigma, gamma, config) -> ChannelFit:
    vals = objective[candidates]
    order = np.argsort(vals, kind="stable")[: max(1, config.n_runner_up)]
    best = int(candidates[order[0]])
    matches = tuple(RecordMatch(*prepared.parameters(candidates[i]), float(vals[i])) for i in order)
    mu, alpha, g = prepared.parameters(best)
    flat = assess_flatness(prepared, best, c, t_idx, sigma[:, c], gamma, config)
    return ChannelFit(meas.material, meas.channel[c], mu, alpha, g, float(objective[best]), matches, flat)


def _measurement_sigma(meas: Measurement, prepared: PreparedDictionary) -> np.ndarray:
    if meas.sd is not None:
        return np.asarray(meas.sd, dtype=np.float64)
    sigma = estimate_noise_sigma(np.asarray(meas.profiles, dtype=np.float64), prepared.wavelet)
    return np.broadcast_to(sigma[..., None], np.shape(meas.profiles))


def fit_measurements(prepared: PreparedDictionary, measurements: Sequence[Measurement],
                     config: FitConfig = FitConfig()) -> MeasurementResult:
    """The whole measurement: gamma by Eq. (3), g by Eq. (4), fits by Eq. (1) at that g and free.

    Parameters
    ----------
    prepared : PreparedDictionary
    measurements : sequence of Measurement
        One per material; each may have its own set of thicknesses (all present in the dictionary).
    config : FitConfig

    Returns
    -------
    MeasurementResult
    """
    if not measurements:
        raise ValueError("no measurements to fit")
    names = [m.material for m in measurements]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate material names: {names}")
    coeffs = quadratic_coefficients(prepared, list(measurements))
    lam = config.lambda_
    if config.gamma_mode == "search":
        gammas = gamma_grid(config.gamma_min, config.gamma_max, config.gamma_step)
        curve = gamma_objective([min_objective_sweep(q, gammas, lam) for q in coeffs], gammas)
        gamma = float(gammas[int(np.argmin(curve))])
    else:
        gammas = np.array([config.gamma_value])
        gamma = config.gamma_value
        curve = gamma_objective([objective_at_gamma(q, gamma, lam).min(axis=1, keepdims=True)
                                 for q in coeffs], gammas)
    objectives = [objective_at_gamma(q, gamma, lam) for q in coeffs]
    g_curve = g_objective(objectives, prepared.grid_shape)
    if config.g_mode == "fixed":
        hit = np.flatnonzero(np.isclose(prepared.g, config.g_value, atol=1e-9))
        if hit.size == 0:
            raise ValueError(f"fit.g.value {config.g_value} is not a dictionary g ({list(prepared.g)})")
        ig = int(hit[0])
    else:
        ig = int(np.argmin(g_curve))
    per_g = prepared.n_record // prepared.g.size
    constrained_idx = np.arange(ig * per_g, (ig + 1) * per_g)
    all_idx = np.arange(prepared.n_record)
    constrained, free = [], []
    for meas, obj in zip(measurements, objectives):
        t_idx = validate_measurement(prepared, meas)
        sigma = _measurement_sigma(meas, prepared)
        for c in range(obj.shape[0]):
            fr = _channel_fit(prepared, meas, c, obj[c], all_idx, t_idx, sigma, gamma, config)
            free.append(fr)
            if config.g_mode == "free":
                constrained.append(fr)
            else:
                constrained.append(_channel_fit(prepared, meas, c, obj[c], constrained_idx, t_idx,
                                                sigma, gamma, config))
    g_sel = float(prepared.g[ig])
    return MeasurementResult(
        gamma=gamma, gamma_grid=tuple(float(v) for v in gammas),
        gamma_objective=tuple(float(v) for v in curve),
        g_grid=tuple(float(v) for v in prepared.g), g_objective=tuple(float(v) for v in g_curve),
        g_selected=g_sel, lambda_=float(lam), constrained=tuple(constrained), free=tuple(free))
