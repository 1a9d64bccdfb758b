"""The camera's line spread: a global nuisance of the fit beside gamma.

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021, Sect. 3: the reconstruction "assumes a
near-perfect, blur-free step function"; the setup is focused on the reflector (Sect. 5.1). A real
profile still carries the camera's line spread: the lens's focus, the sensor's photosites (binned two
by two when the raw is developed) and the profile's own rectifying resampling and binning. The
virtual setup renders none of it. Eq. 2 hardly notices, but the interval statistic does: on the demo
(captures blurred by 0.8 photosites), the sharpest channels' chi-square at their true medium was 30 to
50 times its degrees of freedom, all of it within half a millimetre of the edge, and the fit moved to
media that scatter more to mimic the blur.

The line spread is modelled as a Gaussian of sd ``sigma_mm`` applied to every record along x
(:func:`blur_records`). One for all materials and channels, like gamma (Eq. 3): the same camera took
every capture. ``fit.blur.mode: measured`` (the default) takes the sd the calibration measured on the
bare reflector's edges (:mod:`stepedge.capture.line_spread`, the channels' mean) with raw input, and
none with profile input (no capture of the camera to measure it on; ``fixed`` gives it); ``none`` is
the paper's estimator (Eqs. 1-4 on the records as rendered). ``fit.blur.mode: search`` chooses it as
the minimum over a grid of sds of the statistic of :mod:`stepedge.fit.intervals` summed over every
channel, each channel's statistic minimised over its best records by Eq. 1 without blur
(``fit.blur.candidates``; blurring a record changes its statistic a great deal but its rank by Eq. 1
little). Media that scatter blur the edge themselves,
so only the channels with sharp edges choose the sd; a medium's own blur is the same at every sd and
drops out of the choice. Profiles rendered without blur (the volpath validation set) choose 0.

The line spread is an estimate like gamma (:func:`blur_estimate`): its standard deviation is the
measurement's standard error (``measured``) or the half-width of the summed statistic's profile
interval (``search``); it enters every channel's intervals as one more column of the setup's budget
(``blur``, :func:`stepedge.fit.measurement.fit_measurements`'s ``line_spread_mm``), and its interval is
reported beside gamma's. A ``fixed`` or ``none`` line spread is exact.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d
from threadpoolctl import threadpool_limits

from stepedge.capture.profiles import Profiles
from stepedge.config import FitSettings
from stepedge.fit.chi2 import channel_data, profiles_chi2
from stepedge.fit.measurement import measurement_sigma, select_gamma
from stepedge.fit.search import PreparedDictionary, objective_at_gamma, quadratic_coefficients, validate_measurement

__all__ = ["BlurChoice", "blur_records", "choose_blur", "blur_estimate", "blur_estimate_of", "line_spread_of"]


@dataclass(frozen=True)
class BlurChoice:
    """The line spread the records are blurred with: ``sigma_mm``, the ``mode`` that chose it, and
    for ``search`` the sds tried (``grid_mm``) with the summed statistic at each (``objective``), for
    ``measured`` the measurement's standard error (``sigma_mm_stderr``)."""

    mode: str
    sigma_mm: float
    grid_mm: tuple[float, ...] = ()
    objective: tuple[float, ...] = ()
    sigma_mm_stderr: float | None = None


def blur_records(records: np.ndarray, sigma_mm: float, dx_mm: float) -> np.ndarray:
    """Records (..., pixel) blurred along their last axis by a Gaussian of sd ``sigma_mm`` (pixel
    spacing ``dx_mm``; the end values continue beyond the record). A zero sd returns them unchanged."""
    if sigma_mm < 0:
        raise ValueError(f"fit.blur: the line spread's sd must be >= 0, got {sigma_mm}")
    if sigma_mm == 0:
        return records
    out = gaussian_filter1d(np.asarray(records, dtype=np.float64), sigma_mm / dx_mm, axis=-1, mode="nearest")
    return out.astype(np.asarray(records).dtype, copy=False)


def choose_blur(
    prepared: PreparedDictionary,
    measurements: Sequence[Profiles],
    settings: FitSettings,
    measured_mm: tuple[float, float] | None = None,
) -> BlurChoice:
    """The camera's line spread for ``fit.blur`` (module docstring); ``prepared`` holds the records as
    rendered, ``measured_mm`` the calibration's measured sd and its standard error (raw input; None
    with profile input: ``measured`` is then no blur)."""
    bs = settings.blur
    if bs.mode == "measured":
        if measured_mm is None:
            return BlurChoice(mode="none", sigma_mm=0.0)
        return BlurChoice(mode="measured", sigma_mm=float(measured_mm[0]), sigma_mm_stderr=float(measured_mm[1]))
    if bs.mode == "none":
        return BlurChoice(mode="none", sigma_mm=0.0)
    if bs.mode == "fixed":
        return BlurChoice(mode="fixed", sigma_mm=float(bs.sigma_mm))
    sigmas = np.arange(0.0, bs.max_mm + 0.5 * bs.step_mm, bs.step_mm)
    coeffs = quadratic_coefficients(prepared, list(measurements))
    gamma = select_gamma(coeffs, settings)[0]
    total = np.zeros(sigmas.size)
    with threadpool_limits(limits=1, user_api="blas"):
        for meas, q in zip(measurements, coeffs):
            objective = objective_at_gamma(q, gamma, settings.lambda_)
            t_idx = validate_measurement(prepared, meas)
            sd = measurement_sigma(meas, prepared, settings.interval.min_sigma)
            for c in range(objective.shape[0]):
                cand = np.argsort(objective[c], kind="stable")[: bs.candidates]
                data = channel_data(prepared, c, t_idx, meas.values[:, c], sd[:, c], gamma, int(cand[0]))
                base = prepared.profiles[t_idx][:, c][:, cand]  # (n_t, K, px)
                cov = prepared.error_cov[t_idx][:, c][:, cand]
                for i, s in enumerate(sigmas):
                    total[i] += float(profiles_chi2(data, blur_records(base, float(s), prepared.dx_mm), cov).min())
    best = int(np.argmin(total))
    return BlurChoice(
        mode="search",
        sigma_mm=float(sigmas[best]),
        grid_mm=tuple(float(v) for v in sigmas),
        objective=tuple(float(v) for v in total),
    )


def blur_estimate(
    mode: str,
    sigma_mm: float,
    grid_mm: Sequence[float] = (),
    objective: Sequence[float] = (),
    stderr_mm: float | None = None,
    confidence: float = 0.95,
) -> tuple[float, float, float] | None:
    """The line spread's uncertainty as chosen by ``mode``: (sd, lo, hi) in mm, ``lo``-``hi`` its
    interval at ``confidence``. ``measured``: the measurement's standard error, the interval
    ``sigma +- z sd`` (its lower end at 0 at the least). ``search``: the profile interval of the summed
    statistic (a chi-square): the sds whose statistic is within ``chi2.ppf(confidence, 1)`` of its
    minimum, the ends interpolated linearly between the last grid point inside and the first outside (or
    the grid's end), the sd its half-width over z (the statistic hardly moves below a third of a pixel,
    so an interval can reach 0 while the minimum is not at 0). None for ``fixed`` and ``none`` (exact)."""
    from scipy import stats  # where used: planning a run imports this module

    z = float(stats.norm.ppf(0.5 + 0.5 * confidence))
    if mode == "measured":
        if stderr_mm is None or not np.isfinite(stderr_mm):
            return None
        return float(stderr_mm), max(0.0, sigma_mm - z * stderr_mm), sigma_mm + z * stderr_mm
    if mode != "search" or len(grid_mm) < 2:
        return None
    x, f = np.asarray(grid_mm, dtype=np.float64), np.asarray(objective, dtype=np.float64)
    best = int(np.argmin(f))
    level = f[best] + z * z
    lo_i, hi_i = best, best
    while lo_i > 0 and f[lo_i - 1] <= level:
        lo_i -= 1
    while hi_i < x.size - 1 and f[hi_i + 1] <= level:
        hi_i += 1

    def crossing(inside: int, outside: int) -> float:
        w = (level - f[inside]) / (f[outside] - f[inside])
        return float(x[inside] + w * (x[outside] - x[inside]))

    lo = float(x[0]) if lo_i == 0 else crossing(lo_i, lo_i - 1)
    hi = float(x[-1]) if hi_i == x.size - 1 else crossing(hi_i, hi_i + 1)
    return (hi - lo) / (2.0 * z), lo, hi


def blur_estimate_of(result: Any) -> tuple[float, float, float] | None:
    """A global fit's (or measurement's) line spread uncertainty, (sd, lo, hi) in mm at its confidence
    (:func:`blur_estimate` of its ``blur_*`` fields), or None where the line spread is exact."""
    return blur_estimate(
        result.blur_mode,
        result.blur_sigma_mm,
        result.blur_grid_mm,
        result.blur_objective,
        result.blur_sigma_mm_stderr,
        result.confidence,
    )


def line_spread_of(result: Any) -> tuple[float, float] | None:
    """A global fit's (or measurement's) line spread and its standard deviation, ``(sigma_mm, sd_mm)``
    (:func:`blur_estimate_of`), for the budget's ``blur`` column; None where it is exact or none."""
    est = blur_estimate_of(result)
    if est is None or not result.blur_sigma_mm > 0 or not est[0] > 0:
        return None
    return float(result.blur_sigma_mm), est[0]
