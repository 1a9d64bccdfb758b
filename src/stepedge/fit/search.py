"""The dictionary fit of measured step-edge profiles: Eqs. 1 and 3 in closed form, and Eq. 4's curve.

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021, Sects. 4.2 and 5.6. Each acquired profile
``P_A`` (per material, channel and sample thickness) is compared with every simulated record
``P_S(nu)``, ``nu = (mu, alpha, g)``, of a precomputed dictionary:

* Eq. 2, the distance (:mod:`stepedge.fit.distance`);
* Eq. 1, the fit ``argmin_nu sum_t d(gamma * P_A|t, P_S|t(nu))``, an exhaustive search;
* Eq. 3, the scale ``gamma``: ``argmin_gamma (1/gamma) sum_m sum_c min_nu sum_t d(...)`` over a grid;
* Eq. 4, the anisotropy: constrained fits at every dictionary ``g``, keeping the ``g`` with the lowest
  global error (the whole measurement is :func:`stepedge.fit.measurement.fit_measurements`).

Speed. Both terms of Eq. 2 are Euclidean norms of ``gamma * a - b`` (the gradient estimator is
positively homogeneous, ``|grad(gamma a)| = gamma |grad a|`` for ``gamma > 0``), so
``||gamma a - b||^2 = gamma^2 a.a - 2 gamma a.b + b.b``: three coefficients per record and thickness,
obtained with one matrix-vector product against the dictionary (float64). The full ``gamma`` sweep then
needs no pass over the pixels. Each record's objective ``f_n(gamma) = sum_t (sqrt(q1) + lambda sqrt(q2))``
is convex in ``gamma`` (a sum of norms of affine maps), so the sweep evaluates all records only at a few
anchor values of ``gamma`` (value and slope), bounds every record from below on each anchor segment by
its two tangents, and evaluates exactly only the records whose bound can beat the segment's best upper
bound. The result is exact (identical to evaluating every record at every ``gamma``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d

from stepedge.capture.profiles import Profiles
from stepedge.config import GradientSettings
from stepedge.fit.distance import profile_distance, wavelet_gradient_magnitude
from stepedge.medium import Medium

__all__ = [
    "PreparedDictionary",
    "QuadraticCoefficients",
    "prepare_dictionary",
    "validate_measurement",
    "gamma_grid",
    "quadratic_coefficients",
    "objective_at_gamma",
    "min_objective_sweep",
    "naive_min_objective_sweep",
    "gamma_objective",
    "g_objective",
]


@dataclass(frozen=True, eq=False)
class PreparedDictionary:
    """Dictionary rearranged for the fit, with its gradient magnitudes precomputed (once).

    ``profiles`` and ``gradients`` have shape (n_t, n_channel, n_record, n_pixel) in float64, records
    flattened from (g, mu, alpha) in C order; ``sq_profiles``/``sq_gradients`` are their squared norms.
    ``error_cov`` (n_t, n_channel, n_record, 3) is the records' low-rank Monte Carlo error
    (:mod:`stepedge.render.mc_error`; zeros when the store has none), ``squared`` the profiles' squares per
    pixel and ``means`` their pixel means (n_t, n_channel, n_record), for the interval statistic;
    ``error_sharing`` which records share their Monte Carlo error: every alpha of a ``"path_set"``
    (the fast renderer: one path set per (t, g, mu)), or each ``"record"`` its own (volpath).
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
    gradient: GradientSettings
    error_cov: np.ndarray = field(repr=False)
    squared: np.ndarray = field(repr=False)
    means: np.ndarray = field(repr=False)
    error_sharing: str = "path_set"
    derivatives: np.ndarray | None = field(default=None, repr=False)
    derivative_parameters: tuple[str, ...] = ()
    setup_sd: Mapping[str, np.ndarray] = field(default_factory=dict)
    thickness_sd_mm: float = 0.0
    derivative_blur_mm: float = 0.0
    unblurred: np.ndarray | None = field(default=None, repr=False)

    def line_spread_derivative(self, t_idx: np.ndarray, channel: int, record: int) -> np.ndarray:
        """d(record)/d(sigma) of the records blurred by the line spread ``derivative_blur_mm``, (n_t, px):
        a central difference (steps of 5 % of sigma) of :func:`stepedge.fit.blur.blur_records`'s filter on
        the records as rendered (``unblurred``, (t, g, mu, alpha, channel, px)), so that it is the
        derivative of the blur the fit applies, sampled kernel and all."""
        if self.unblurred is None or not self.derivative_blur_mm > 0:
            raise ValueError("the line spread's derivative needs the records as rendered and a line spread > 0")
        ig, im, ia = np.unravel_index(int(record), self.grid_shape)
        raw = np.asarray(self.unblurred[np.asarray(t_idx), ig, im, ia, channel], dtype=np.float64)  # (n_t, px)
        h = 0.05 * self.derivative_blur_mm
        up, down = (
            gaussian_filter1d(raw, (self.derivative_blur_mm + s) / self.dx_mm, axis=-1, mode="nearest") for s in (h, -h)
        )
        return (up - down) / (2.0 * h)

    def budget_columns(
        self, t_idx: np.ndarray, channel: int, record: int, thickness_sd_mm: Sequence[float] | None = None
    ) -> tuple[tuple[str, ...], np.ndarray]:
        """The setup's uncertainty budget of one channel at ``record``: (names, columns (n_t, k, px)),
        one column per parameter with a derivative and an sd not 0, the derivative times the sd; a
        sample thickness is one parameter per thickness (its column zero at the others), with
        ``thickness_sd_mm`` (one per thickness; default :attr:`thickness_sd_mm`)."""
        t_idx = np.asarray(t_idx)
        names: list[str] = []
        cols: list[np.ndarray] = []
        if self.derivatives is None:
            return (), np.zeros((t_idx.size, 0, self.x_mm.size))
        ig, im, ia = np.unravel_index(int(record), self.grid_shape)
        d = np.asarray(self.derivatives[t_idx, ig, im, ia], dtype=np.float64)  # (n_t, parameter, channel, px)
        if self.derivative_blur_mm > 0:  # the records' blur (stepedge.fit.blur.blur_records) is linear
            d = gaussian_filter1d(d, self.derivative_blur_mm / self.dx_mm, axis=-1, mode="nearest")
        t_sd = np.full(t_idx.size, self.thickness_sd_mm) if thickness_sd_mm is None else np.asarray(thickness_sd_mm)
        for p, name in enumerate(self.derivative_parameters):
            if name == "thickness":
                for j in range(t_idx.size):
                    if t_sd[j] > 0:
                        col = np.zeros((t_idx.size, self.x_mm.size))
                        col[j] = d[j, p, channel] * t_sd[j]
                        names.append("thickness")
                        cols.append(col)
                continue
            given = np.asarray(self.setup_sd.get(name, 0.0), dtype=np.float64).reshape(-1)
            sd = float(given[0] if given.size == 1 else given[channel])
            if sd > 0:
                names.append(name)
                cols.append(d[:, p, channel] * sd)
        if not cols:
            return (), np.zeros((t_idx.size, 0, self.x_mm.size))
        return tuple(names), np.stack(cols, axis=1)

    @property
    def dx_mm(self) -> float:
        return float(self.x_mm[1] - self.x_mm[0])

    @property
    def grid_shape(self) -> tuple[int, int, int]:
        """(n_g, n_mu, n_alpha): the order of the flat record index."""
        return (self.g.size, self.mu_per_mm.size, self.alpha.size)

    @property
    def n_record(self) -> int:
        return self.g.size * self.mu_per_mm.size * self.alpha.size

    def medium(self, index: int) -> Medium:
        """The medium of a flat record index."""
        ig, im, ia = np.unravel_index(int(index), self.grid_shape)
        return Medium(mu_per_mm=float(self.mu_per_mm[im]), alpha=float(self.alpha[ia]), g=float(self.g[ig]))

    def record_index(self, medium: Medium) -> int:
        """The flat index of the record nearest to ``medium`` on every axis."""
        ig = int(np.argmin(np.abs(self.g - medium.g)))
        im = int(np.argmin(np.abs(self.mu_per_mm - medium.mu_per_mm)))
        ia = int(np.argmin(np.abs(self.alpha - medium.alpha)))
        return int(np.ravel_multi_index((ig, im, ia), self.grid_shape))

    def g_records(self, g_index: int) -> np.ndarray:
        """The flat indices of every record at the dictionary's ``g[g_index]``."""
        per_g = self.n_record // self.g.size
        return np.arange(g_index * per_g, (g_index + 1) * per_g)


@dataclass(frozen=True)
class QuadraticCoefficients:
    """Coefficients of the squared norms of Eq. 2 as quadratics in gamma, for one material.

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


def prepare_dictionary(
    records: np.ndarray,
    *,
    t_mm: Sequence[float],
    g: Sequence[float],
    mu_per_mm: Sequence[float],
    alpha: Sequence[float],
    channel: Sequence[str],
    x_mm: Sequence[float],
    gradient: GradientSettings,
    stderr: np.ndarray | None = None,
    error_cov: np.ndarray | None = None,
    error_sharing: str = "path_set",
    chunk_records: int = 8192,
    derivatives: np.ndarray | None = None,
    derivative_parameters: Sequence[str] = (),
    setup_sd: Mapping[str, Sequence[float] | float] | None = None,
    thickness_sd_mm: float = 0.0,
    derivative_blur_mm: float = 0.0,
    unblurred: np.ndarray | None = None,
) -> PreparedDictionary:
    """Rearrange a dictionary (t, g, mu, alpha, channel, pixel) and precompute its gradients once (with
    the estimator applied to measured profiles). The budget (:meth:`PreparedDictionary.budget_columns`):
    ``derivatives`` (t, g, mu, alpha, parameter, channel, pixel) with respect to ``derivative_parameters``,
    ``setup_sd`` the sd of each, ``thickness_sd_mm`` a thickness's default sd, ``derivative_blur_mm`` the
    records' blur, ``unblurred`` the records before it (by reference, for the line spread's derivative)."""
    if error_sharing not in ("path_set", "record"):
        raise ValueError(f"error_sharing must be 'path_set' or 'record', got {error_sharing!r}")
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
    gradients = np.empty_like(profiles)
    src = profiles.reshape(-1, n_p)
    dst = gradients.reshape(-1, n_p)
    for start in range(0, src.shape[0], chunk_records):
        block = src[start : start + chunk_records].astype(np.float32)
        dst[start : start + chunk_records] = wavelet_gradient_magnitude(block, gradient)
    se = None
    if stderr is not None:
        se = np.ascontiguousarray(np.moveaxis(np.asarray(stderr).reshape(n_t, n_rec, n_c, n_p), 2, 1), dtype=np.float32)
    if error_cov is None:
        cov = np.zeros((n_t, n_c, n_rec, 3))
    else:
        if np.shape(error_cov) != expected[:5] + (3,):
            raise ValueError(f"dictionary error_cov has shape {np.shape(error_cov)}, expected {expected[:5] + (3,)}")
        cov = np.ascontiguousarray(
            np.moveaxis(np.asarray(error_cov).reshape(n_t, n_rec, n_c, 3), 2, 1), dtype=np.float64
        )
    return PreparedDictionary(
        t_mm=coords[0],
        g=coords[1],
        mu_per_mm=coords[2],
        alpha=coords[3],
        channel=ch,
        x_mm=x,
        profiles=profiles,
        gradients=gradients,
        sq_profiles=np.einsum("tcnp,tcnp->tcn", profiles, profiles),
        sq_gradients=np.einsum("tcnp,tcnp->tcn", gradients, gradients),
        stderr=se,
        gradient=gradient,
        error_cov=cov,
        squared=profiles * profiles,
        means=profiles.mean(axis=-1),
        error_sharing=error_sharing,
        **_budget_fields(derivatives, derivative_parameters, setup_sd, expected),
        thickness_sd_mm=float(thickness_sd_mm),
        derivative_blur_mm=float(derivative_blur_mm),
        unblurred=unblurred,
    )


def _budget_fields(
    derivatives: np.ndarray | None,
    parameters: Sequence[str],
    setup_sd: Mapping[str, Sequence[float] | float] | None,
    expected: tuple,
) -> dict[str, object]:
    """The derivatives (checked against the records' shape), their parameters and the sds."""
    want = expected[:4] + (len(parameters),) + expected[4:]
    if derivatives is not None and np.shape(derivatives) != want:
        raise ValueError(f"dictionary derivatives have shape {np.shape(derivatives)}, expected {want}")
    return {
        "derivatives": derivatives,
        "derivative_parameters": tuple(str(p) for p in parameters),
        "setup_sd": {str(k): np.asarray(v, dtype=np.float64) for k, v in (setup_sd or {}).items()},
    }


def validate_measurement(prepared: PreparedDictionary, measurement: Profiles) -> np.ndarray:
    """Check a measurement against the dictionary; return the dictionary index of each thickness.

    Raises
    ------
    ValueError
        NaN/inf values, a thickness the dictionary lacks, a channel set or pixel grid that differs,
        with a message naming the material, thickness and problem.
    """
    m = measurement.material
    p = np.asarray(measurement.values)
    n_th = len(measurement.thickness_mm)
    if p.ndim != 3 or p.shape[0] != n_th:
        raise ValueError(f"material {m!r}: profiles must be (n_thickness={n_th}, n_channel, n_pixel), got {p.shape}")
    if tuple(measurement.bands) != prepared.channel:
        raise ValueError(
            f"material {m!r}: channels {tuple(measurement.bands)} do not match dictionary {prepared.channel}"
        )
    if p.shape[1] != len(prepared.channel):
        raise ValueError(f"material {m!r}: {p.shape[1]} channel rows for channels {prepared.channel}")
    x = np.asarray(measurement.x_mm, dtype=np.float64)
    if x.shape != prepared.x_mm.shape or p.shape[2] != prepared.x_mm.size:
        raise ValueError(
            f"material {m!r}: pixel grid has {x.size} px (profiles {p.shape[2]}), "
            f"dictionary has {prepared.x_mm.size} px"
        )
    if not np.allclose(x, prepared.x_mm, atol=1e-6 + 1e-3 * prepared.dx_mm):
        off = float(np.max(np.abs(x - prepared.x_mm)))
        raise ValueError(f"material {m!r}: pixel grid does not match the dictionary's x_mm (max offset {off:.4g} mm)")
    idx = []
    for i, t in enumerate(measurement.thickness_mm):
        hit = np.flatnonzero(np.isclose(prepared.t_mm, float(t), rtol=0, atol=1e-6))
        if hit.size == 0:
            raise ValueError(
                f"material {m!r}: thickness {t} mm not in the dictionary "
                f"(available: {', '.join(f'{v:g}' for v in prepared.t_mm)} mm)"
            )
        for c, name in enumerate(measurement.bands):
            bad = int(np.count_nonzero(~np.isfinite(p[i, c])))
            if bad:
                raise ValueError(f"material {m!r}, thickness {t} mm, channel {name}: profile has {bad} NaN/inf values")
        idx.append(int(hit[0]))
    if len(set(idx)) != len(idx):
        raise ValueError(f"material {m!r}: thickness listed twice")
    if measurement.stderr is not None:
        sd = np.asarray(measurement.stderr)
        if sd.shape != p.shape:
            raise ValueError(f"material {m!r}: sd shape {sd.shape} differs from profiles {p.shape}")
        if not np.all(np.isfinite(sd)):
            raise ValueError(f"material {m!r}: sd has NaN/inf values")
    return np.asarray(idx, dtype=int)


def gamma_grid(gamma_min: float, gamma_max: float, gamma_step: float) -> np.ndarray:
    """Linear search grid of Eq. 3, both ends included (paper: 0.8..1.0 step 0.001, 201 values)."""
    n = int(np.floor((gamma_max - gamma_min) / gamma_step + 1e-9)) + 1
    return gamma_min + gamma_step * np.arange(n)


# --------------------------------------------------------------------------------------------------
# closed-form objective and gamma sweep (Eqs. 1 and 3)


def quadratic_coefficients(
    prepared: PreparedDictionary, measurements: Profiles | Sequence[Profiles]
) -> QuadraticCoefficients | list[QuadraticCoefficients]:
    """Dot products giving the squared norms of Eq. 2 as quadratics in gamma.

    For a sequence of measurements the profiles of all materials sharing a (thickness, channel) are
    stacked, so each dictionary block is multiplied once (one matrix product per thickness, channel
    and term). Returns one :class:`QuadraticCoefficients` per measurement (a single one for a single
    measurement).
    """
    single = isinstance(measurements, Profiles)
    meas = [measurements] if single else list(measurements)
    t_idx = [validate_measurement(prepared, m) for m in meas]
    a = [np.asarray(m.values, dtype=np.float64) for m in meas]
    ga = [wavelet_gradient_magnitude(p, prepared.gradient) for p in a]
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
        out.append(
            QuadraticCoefficients(
                m.material,
                np.einsum("tcp,tcp->ct", a[k], a[k]),
                ab[k],
                np.moveaxis(prepared.sq_profiles[t_idx[k]], 0, 1),
                np.einsum("tcp,tcp->ct", ga[k], ga[k]),
                gab[k],
                np.moveaxis(prepared.sq_gradients[t_idx[k]], 0, 1),
            )
        )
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
    """Eq. 1) objective ``sum_t d(gamma P_A, P_S(nu))`` for every record; shape (n_channel, n_record)."""
    out = np.empty(coeffs.ab.shape[::2])
    for c in range(out.shape[0]):
        out[c] = _objective(
            coeffs.aa[c], coeffs.ab[c], coeffs.bb[c], coeffs.gaa[c], coeffs.gab[c], coeffs.gbb[c], [gamma], lambda_
        )[0][0]
    return out


def min_objective_sweep(
    coeffs: QuadraticCoefficients,
    gammas: np.ndarray,
    lambda_: float,
    records: np.ndarray | None = None,
    anchor_every: int = 25,
) -> np.ndarray:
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
        args = (
            coeffs.aa[c],
            coeffs.ab[c][:, sel],
            coeffs.bb[c][:, sel],
            coeffs.gaa[c],
            coeffs.gab[c][:, sel],
            coeffs.gbb[c][:, sel],
        )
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


def naive_min_objective_sweep(
    prepared: PreparedDictionary,
    measurement: Profiles,
    gammas: np.ndarray,
    lambda_: float,
    records: np.ndarray | None = None,
) -> np.ndarray:
    """Straightforward reference for :func:`min_objective_sweep`: for every gamma, scale the measured
    profile, re-estimate its gradient and recompute Eq. 2 against every record pixel by pixel."""
    t_idx = validate_measurement(prepared, measurement)
    a = np.asarray(measurement.values, dtype=np.float64)
    sel = slice(None) if records is None else np.asarray(records)
    out = np.empty((a.shape[1], len(gammas)))
    for k, gamma in enumerate(gammas):
        scaled = gamma * a
        gs = wavelet_gradient_magnitude(scaled, prepared.gradient)
        for c in range(a.shape[1]):
            total = 0.0
            for j, ti in enumerate(t_idx):
                total = total + profile_distance(
                    scaled[j, c],
                    prepared.profiles[ti, c][sel],
                    lambda_=lambda_,
                    gradient=prepared.gradient,
                    grad_pa=gs[j, c],
                    grad_ps=prepared.gradients[ti, c][sel],
                )
            out[c, k] = np.min(total)
    return out


def gamma_objective(min_objectives: Sequence[np.ndarray], gammas: np.ndarray) -> np.ndarray:
    """Eq. 3): ``(1/gamma) sum_m sum_c min_nu sum_t d`` from per-material (n_channel, n_gamma) minima."""
    total = np.sum([np.sum(m, axis=0) for m in min_objectives], axis=0)
    return total / np.asarray(gammas, dtype=np.float64)


def g_objective(objectives: Sequence[np.ndarray], grid_shape: tuple[int, int, int]) -> np.ndarray:
    """Eq. 4): ``sum_m sum_c min_{mu,alpha} sum_t d`` for each dictionary g, from (n_channel, n_record)
    objectives at the chosen gamma."""
    n_g = grid_shape[0]
    return np.sum([o.reshape(o.shape[0], n_g, -1).min(axis=2).sum(axis=0) for o in objectives], axis=0)
