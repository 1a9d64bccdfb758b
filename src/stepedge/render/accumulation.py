"""Reflectance factors from a traced path set (:class:`PathSet`): every alpha of an axis and every band's
reflector albedos at once, each pixel integrated exactly over its width, and the exact derivatives with
respect to the albedos (:func:`accumulate`; the albedo reuse and shift invariance of
:mod:`stepedge.render.fastpath`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import sparse

__all__ = ["PathSet", "accumulate"]


@dataclass(frozen=True)
class PathSet:
    """The traced paths of one pass, in NumPy, sorted canonically.

    weight : (n_paths,) float64, escape weight (radiance / white reference, albedo-free, 0 when the
        path did not escape within max_depth); k : (n_paths,) scattering events;
    hit_path, hit_x : reflector hits (path index, lateral offset from the path start in mm), sorted
        by path, then by offset.
    """

    weight: np.ndarray
    k: np.ndarray
    hit_path: np.ndarray
    hit_x: np.ndarray
    n_paths: int
    nan_paths: int


def _factor_derivatives(
    b: np.ndarray, wc: np.ndarray, expo: np.ndarray, base: np.ndarray, g_i: np.ndarray, g_j: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """d/dw and d/db (bands, groups) of the groups' factors ``b**i w**j (w - b)`` and, for a base term,
    ``b**n`` (n = i): each exponent times one power less."""
    with np.errstate(under="ignore"):
        pb = np.power(b[:, None], expo[None, :])
        pw = np.power(wc[:, None], expo[None, :])
        pb_less = expo[None, :] * np.power(b[:, None], np.maximum(expo - 1.0, 0.0)[None, :])
        pw_less = expo[None, :] * np.power(wc[:, None], np.maximum(expo - 1.0, 0.0)[None, :])
        d_white = np.where(base[None, :], 0.0, pb[:, g_i] * (pw_less[:, g_j] * (wc - b)[:, None] + pw[:, g_j]))
        d_black = np.where(
            base[None, :], pb_less[:, g_i], pw[:, g_j] * (pb_less[:, g_i] * (wc - b)[:, None] - pb[:, g_i])
        )
    return d_white, d_black


def _terms(ps: PathSet, live: np.ndarray, pixels: int, width_mm: float) -> tuple[np.ndarray, ...]:
    """The terms of :func:`accumulate` (base terms of the live paths, then the hits' breakpoints): their
    factor ids, columns, weights and scattering counts, with the exponent bound ``ne`` and ``nb``."""
    h = width_mm / pixels
    n_hits = np.bincount(ps.hit_path, minlength=ps.weight.size)
    # hits are sorted by path, then offset ascending: the hit at position pos of its path's n has
    # rank r = n - pos counted from the largest offset, so its exponents are (n - r, r - 1) = (pos, n - 1 - pos)
    pos = np.arange(ps.hit_path.size) - (np.cumsum(n_hits) - n_hits)[ps.hit_path]
    n_of_hit = n_hits[ps.hit_path]
    u = (-ps.hit_x + 0.5 * width_mm) / h
    q = np.floor(u)
    f = u - q
    q = q.astype(np.int64)
    wh = ps.weight[ps.hit_path]
    inside = (q >= 0) & (q < pixels) & (wh != 0.0)
    keep = inside | ((q < 0) & (wh != 0.0))  # a breakpoint left of the record raises every pixel
    n_live = n_hits[live]
    # factor ids: n for a base term b**n, ne + i * ne + j for a hit's exponent pair (i, j)
    ne = int(max(n_of_hit.max(initial=0), n_live.max(initial=0))) + 1
    hit_id = ne + pos * ne + (n_of_hit - 1 - pos)
    nb = pixels + 1  # columns: 0..pixels the cumulated part (0: base and left hits), then pixels direct ones
    factor_id = np.concatenate([n_live, hit_id[keep], hit_id[inside]])
    column = np.concatenate([np.zeros(live.size, np.int64), np.maximum(q + 1, 0)[keep], nb + q[inside]])
    weight = np.concatenate([ps.weight[live], wh[keep], (wh * (1.0 - f))[inside]])
    k_hit = ps.k[ps.hit_path]
    ks = np.concatenate([ps.k[live], k_hit[keep], k_hit[inside]])
    return factor_id, column, weight, ks, ne, nb


def accumulate(
    ps: PathSet,
    alphas: Sequence[float],
    black_albedo: Sequence[float],
    white_albedo: Sequence[float],
    pixels: int,
    width_mm: float,
    albedo_derivatives: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean reflectance factors (alpha, channel, pixel) of one path set, every pixel integrated over its width;
    one channel per entry of ``black_albedo`` and ``white_albedo`` (the bands' albedos, any number of them).
    With ``albedo_derivatives`` also their exact derivatives with respect to each band's white and
    black albedo (the same groups weighed by the factors' derivatives): (mean, d/dwhite, d/dblack).

    For a path of weight W with k scattering events and n reflector hits at offsets d_i, a start at
    s gives W alpha**k b**m(s) w**(n - m(s)), m(s) = #{i: s + d_i < 0}. With the offsets sorted
    descending, the r-th breakpoint in s is e_r = -d_(r) and crossing it changes the value by
    delta_r = b**(n-r) w**(r-1) (w - b); below every breakpoint the value is b**n. A breakpoint in
    pixel q at fraction f adds delta (1 - f) to pixel q and delta to every pixel right of it
    (a difference array: column q + 1 of the cumulated part, column q of the direct part).

    Every term is thus W alpha**k times a band factor that depends only on the exponent pair
    (n - r, r - 1) (or on n for the base term b**n), placed in one column. Terms with the same column
    and exponent pair are one group; the alpha dependence is summed per group once for all bands
    (``G = S @ alpha**k``, S the groups' weights per k), and each band only weighs the groups by its
    factor (``M @ G``, one sparse row per band and column). A band costs (groups x alphas)
    multiply-adds, not a pass over (k values x pixels x alphas): bands come almost free.
    """
    alphas = np.asarray(alphas, np.float64)
    b = np.asarray(black_albedo, np.float64)
    wc = np.asarray(white_albedo, np.float64)
    if b.ndim != 1 or b.shape != wc.shape or b.size == 0:
        raise ValueError(f"one black and one white albedo per band: got {b.size} black and {wc.size} white")
    n_ch = b.size
    live = np.flatnonzero(ps.weight != 0.0)
    if ps.n_paths == 0 or live.size == 0:
        zero = np.zeros((alphas.size, n_ch, pixels))
        return (zero, zero.copy(), zero.copy()) if albedo_derivatives else zero
    factor_id, column, weight, ks, ne, nb = _terms(ps, live, pixels, width_mm)
    k_vals, k_inv = np.unique(ks, return_inverse=True)
    n_ids = ne * (ne + 1)
    group_key, group_inv = np.unique(column * n_ids + factor_id, return_inverse=True)  # sorted by column
    with np.errstate(under="ignore"):
        powers = np.power(alphas[None, :], k_vals[:, None].astype(np.float64))  # (k values, alphas)
    s_mat = sparse.csr_array((weight, (group_inv, k_inv)), shape=(group_key.size, k_vals.size))
    grouped = s_mat @ powers  # (groups, alphas)
    g_col = group_key // n_ids
    g_id = group_key % n_ids
    base = g_id < ne
    g_i = np.where(base, g_id, (g_id - ne) // ne)
    g_j = np.where(base, 0, (g_id - ne) % ne)
    expo = np.arange(ne, dtype=np.float64)
    with np.errstate(under="ignore"):
        pb = np.power(b[:, None], expo[None, :])
        pw = np.power(wc[:, None], expo[None, :])
        factor = np.where(base[None, :], pb[:, g_i], pb[:, g_i] * pw[:, g_j] * (wc - b)[:, None])  # (bands, groups)
    n_col = nb + pixels
    per_col = np.bincount(g_col, minlength=n_col)
    indptr = np.concatenate([[0], np.cumsum(np.tile(per_col, n_ch))])

    def weigh(f: np.ndarray) -> np.ndarray:
        m_mat = sparse.csr_array(
            (f.ravel(), np.tile(np.arange(group_key.size), n_ch), indptr), shape=(n_ch * n_col, group_key.size)
        )
        cols = (m_mat @ grouped).reshape(n_ch, n_col, alphas.size)
        v = np.cumsum(cols[:, :nb], axis=1)[:, :pixels] + cols[:, nb:]  # (band, pixel, alpha)
        return np.ascontiguousarray(v.transpose(2, 0, 1)) / ps.n_paths

    mean = weigh(factor)
    if not albedo_derivatives:
        return mean
    d_white, d_black = _factor_derivatives(b, wc, expo, base, g_i, g_j)
    return mean, weigh(d_white), weigh(d_black)
