"""Is a fit's minimum discriminable given the noise, and which thickness would make it so?

Elek et al., "Robust and practical measurement of volume transport parameters in solid photo-polymer
materials for 3D printing", Optics Express 29(5), 2021, Sect. 6 ("issues with strongly absorbing
materials"): strongly absorbing channels give flat profiles whose neighbouring records cannot be
told apart, and a thinner sample would resolve them.

Method. Neighbours of the best record (same g) are probed along the two axes of the paper's Fig. 10:
along mu, the records nearest to ``mu*f_mu`` and ``mu/f_mu``; along co-albedo ``1-alpha``, those nearest
to ``(1-alpha)*f`` and ``(1-alpha)/f`` (at least one grid step away, so a dense grid does not make a good
fit look flat). Their separation ``s = sum_t d(P_S(best), P_S(nb))`` (Eq. 2) is compared with the noise
distance ``delta = sum_t E d(P_S + eps, P_S)``, ``eps`` Gaussian with the measurement sd (times gamma)
combined with the dictionary stderr. An axis is *flat* when a probed neighbour on it has
``s < noise_factor * delta``: the data cannot tell those records apart (by the triangle inequality
their fit objectives differ by at most ``s``).

Which thickness. The same terms at every thickness of the dictionary judge any set ``T`` of them:
``r(T) = sum_{t in T} s_t / sum_{t in T} delta_t`` per neighbour, the set discriminable when no judged
axis has ``r < noise_factor``. :func:`resolving_set` picks such a set (fewest, then the widest margin);
the sample plan (:mod:`stepedge.studies.planning`) calls it over its candidate thicknesses at the
planned noise, the fit over the dictionary's thicknesses at the measured noise, so that the fit's
suggestion is the plan's answer for the fitted record. The separation is carried by the light
transmitted through the slab and falls with thickness where the channel absorbs, so a thinner set
resolves an absorbing channel (the paper: ~0.1 mm); summing dilutes, so a thin sample beside a thick
one must be thinner than it would have to be alone.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stepedge.config import FlatnessSettings
from stepedge.fit.distance import noise_distance
from stepedge.fit.search import PreparedDictionary

__all__ = [
    "FlatnessReport",
    "PointTerms",
    "MIN_SET_SIZE",
    "probe_neighbours",
    "separation",
    "flatness_terms",
    "axis_ratios",
    "judged_ratio",
    "is_discriminable",
    "resolving_set",
    "assess_flatness",
]


@dataclass(frozen=True)
class FlatnessReport:
    """Discriminability of a fit's minimum (Sect. 6).

    Attributes
    ----------
    noise_distance : float
        Expected Eq. 1 distance produced by noise alone (measurement sd scaled by gamma, combined with
        the dictionary stderr), summed over the sample's thicknesses.
    neighbour_ratios : tuple of (str, float, float, float)
        (axis, mu_per_mm, alpha, separation / noise_distance) for each probed neighbour.
    mu_flat, coalbedo_flat : bool
        A probed neighbour along that axis is within ``noise_factor`` noise distances of the best
        record (the minimum is not resolved towards it).
    flagged : bool
        An axis of ``fit.flat.axes`` is flat (default: ``mu_flat``): the channel is untrustworthy
        (the paper's bold entries).
    resolving_thicknesses_mm : tuple of float
        The sample plan's answer for the best record at the measured noise (:func:`resolving_set` over
        every thickness of the dictionary): of the sets of them at which no judged axis is flat, the
        fewest thicknesses, then the widest margin; empty when none is.
    suggested_thickness_mm : float or None
        The sample to print: the thinnest thickness of ``resolving_thicknesses_mm`` that the sample
        lacks; None when that set is empty or made of the sample's own thicknesses. Given whether or not
        the channel is flagged (a channel whose intervals say it is flat may pass the criterion by a
        hair); Table 1 shows it for a channel whose status is flat.
    """

    noise_distance: float
    neighbour_ratios: tuple[tuple[str, float, float, float], ...]
    mu_flat: bool
    coalbedo_flat: bool
    flagged: bool
    resolving_thicknesses_mm: tuple[float, ...]
    suggested_thickness_mm: float | None


@dataclass(frozen=True, eq=False)
class PointTerms:
    """The flatness terms of one record on one channel at every thickness of the prepared dictionary:
    ``separation`` (n_probe, n_t) the Eq. 2 distance to each probed neighbour (its axis in ``axes``),
    ``noise`` (n_t,) the expected Eq. 2 noise distance. ``target`` labels it (the plan's target)."""

    target: str
    channel: str
    record: int
    mu_per_mm: float
    alpha: float
    axes: tuple[str, ...]
    separation: np.ndarray
    noise: np.ndarray


def _neighbour_indices(values: np.ndarray, i: int, factor: float) -> list[int]:
    """Grid indices on either side of i, nearest to value*factor^(+-1) in log, at least one step away."""
    lv = np.log(values)
    out = []
    for side in (-1, 1):
        cand = np.arange(i - 1, -1, -1) if side < 0 else np.arange(i + 1, values.size)
        if cand.size == 0:
            continue
        target = lv[i] + np.sign(lv[cand[0]] - lv[i]) * np.log(factor)
        out.append(int(cand[np.argmin(np.abs(lv[cand] - target))]))
    return out


def probe_neighbours(
    prepared: PreparedDictionary, best_index: int, settings: FlatnessSettings
) -> list[tuple[str, int]]:
    """(axis, flat record index) of the neighbours probed around ``best_index``: along mu at
    ``mu * mu_factor**(+-1)`` and along co-albedo at ``(1 - alpha) * coalbedo_factor**(+-1)``, same g."""
    ig, im, ia = np.unravel_index(int(best_index), prepared.grid_shape)

    def flat(jg: int, jm: int, ja: int) -> int:
        return int(np.ravel_multi_index((jg, jm, ja), prepared.grid_shape))

    probes = [("mu", flat(ig, j, ia)) for j in _neighbour_indices(prepared.mu_per_mm, im, settings.mu_factor)]
    coalbedo = np.clip(1.0 - prepared.alpha, 1e-12, None)
    probes += [("coalbedo", flat(ig, im, j)) for j in _neighbour_indices(coalbedo, ia, settings.coalbedo_factor)]
    return probes


def separation(
    prepared: PreparedDictionary, channel_index: int, t_idx: np.ndarray, a: int, b: int, lambda_: float
) -> np.ndarray:
    """Eq. 2 distance between records ``a`` and ``b`` at each dictionary thickness of ``t_idx``."""
    c = channel_index
    return np.linalg.norm(
        prepared.profiles[t_idx, c, b] - prepared.profiles[t_idx, c, a], axis=-1
    ) + lambda_ * np.linalg.norm(prepared.gradients[t_idx, c, b] - prepared.gradients[t_idx, c, a], axis=-1)


def flatness_terms(
    prepared: PreparedDictionary,
    record: int,
    channel_index: int,
    sd: np.ndarray,
    probes: Sequence[tuple[str, int]],
    lambda_: float,
    target: str = "",
) -> PointTerms:
    """The flatness terms of ``record`` on a channel at every thickness of the dictionary: the Eq. 2
    separation from each probed neighbour (:func:`separation`) and the noise distance
    ``delta_t = E d(P + eps, P)``, ``eps`` Gaussian with the per-pixel ``sd`` (n_t, n_pixel) combined
    with the record's Monte Carlo stderr (:func:`stepedge.fit.distance.noise_distance`, over every
    thickness at once). The fit and the sample plan both judge a set of thicknesses on these."""
    c = channel_index
    t_all = np.arange(prepared.t_mm.size)
    best = prepared.profiles[t_all, c, record]
    se = prepared.stderr[t_all, c, record].astype(np.float64) if prepared.stderr is not None else np.zeros_like(best)
    sd = np.asarray(sd, dtype=np.float64)
    delta = noise_distance(best, np.sqrt(sd**2 + se**2), lambda_=lambda_, gradient=prepared.gradient)
    sep = (
        np.stack([separation(prepared, c, t_all, record, n, lambda_) for _, n in probes])
        if probes
        else np.zeros((0, t_all.size))
    )
    m = prepared.medium(record)
    return PointTerms(
        target=target,
        channel=prepared.channel[c],
        record=int(record),
        mu_per_mm=m.mu_per_mm,
        alpha=m.alpha,
        axes=tuple(a for a, _ in probes),
        separation=sep,
        noise=np.asarray(delta),
    )


def axis_ratios(terms: PointTerms, t_idx: Sequence[int]) -> dict[str, float]:
    """Per probed axis, the smallest ratio ``sum_t s_t / sum_t delta_t`` over its neighbours on ``t_idx``
    (the separations and noise distances summed over the set, as the fit sums Eq. 1)."""
    t = np.asarray(t_idx, dtype=int)
    delta = float(terms.noise[t].sum())
    out: dict[str, float] = {}
    for axis, s in zip(terms.axes, terms.separation):
        r = float(s[t].sum() / delta) if delta > 0 else math.inf
        out[axis] = min(out.get(axis, math.inf), r)
    return out


def judged_ratio(ratios: Mapping[str, float], flat: FlatnessSettings) -> float:
    """The ratio on the worst axis of ``flat.axes`` (inf when no judged axis has a neighbour)."""
    return min((ratios[a] for a in flat.axes if a in ratios), default=math.inf)


def is_discriminable(terms: PointTerms, t_idx: Sequence[int], flat: FlatnessSettings) -> bool:
    """No axis of ``flat.axes`` is flat on ``t_idx`` (every neighbour at least ``noise_factor`` noise
    distances away): the fit would not flag the channel for flatness."""
    return judged_ratio(axis_ratios(terms, t_idx), flat) >= flat.noise_factor


#: The fewest thicknesses of a set the plan and the fit consider (the paper's two samples).
MIN_SET_SIZE = 2


def resolving_set(
    terms: PointTerms, t_mm: Sequence[float], candidates: Sequence[int], flat: FlatnessSettings, max_size: int
) -> tuple[float, ...]:
    """The set of the ``candidates`` (dictionary thickness indices), from :data:`MIN_SET_SIZE` up to
    ``max_size`` thicknesses, that the sample plan would recommend for this one point: of the sets at
    which it is discriminable (:func:`is_discriminable`), the fewest thicknesses, then the largest ratio
    on the worst judged axis. Its thicknesses in mm, increasing; empty when no set is (every thickness
    that can be made absorbs too much: the colour chart, Sect. 6)."""
    t = np.asarray(t_mm, dtype=np.float64)
    cand = sorted(int(i) for i in candidates)
    for size in range(MIN_SET_SIZE, max_size + 1):
        margins = {combo: judged_ratio(axis_ratios(terms, combo), flat) for combo in itertools.combinations(cand, size)}
        ways = [combo for combo, r in margins.items() if r >= flat.noise_factor]
        if ways:
            best = min(ways, key=lambda combo: (-margins[combo], combo))
            return tuple(float(t[i]) for i in best)
    return ()


def assess_flatness(
    prepared: PreparedDictionary,
    best_index: int,
    channel_index: int,
    t_idx: np.ndarray,
    measurement_sigma: np.ndarray,
    gamma: float,
    settings: FlatnessSettings,
    lambda_: float,
) -> FlatnessReport:
    """Is the minimum at ``best_index`` discriminable given the noise? (module docstring)

    ``measurement_sigma`` is the measured profiles' per-pixel sd at the sample's thicknesses ``t_idx``
    (before scaling by ``gamma``); at the dictionary's other thicknesses the noise is taken to stay as
    measured (its mean over the sample's thicknesses, per pixel). A channel is flagged when an axis of
    ``settings.axes`` is flat at ``t_idx``. The thickness suggestion is the sample plan's criterion and
    choice (:func:`resolving_set`) over every thickness of the dictionary.
    """
    t_idx = np.asarray(t_idx, dtype=int)
    sig = gamma * np.asarray(measurement_sigma, dtype=np.float64)
    sd = np.broadcast_to(sig.mean(axis=0), (prepared.t_mm.size, sig.shape[-1])).copy()
    sd[t_idx] = sig
    probes = probe_neighbours(prepared, best_index, settings)
    terms = flatness_terms(prepared, best_index, channel_index, sd, probes, lambda_)
    delta = float(terms.noise[t_idx].sum())
    ratios = []
    for (axis, n), s in zip(probes, terms.separation):
        nb = prepared.medium(n)
        ratios.append((axis, nb.mu_per_mm, nb.alpha, float(s[t_idx].sum() / delta) if delta > 0 else math.inf))
    # an axis is flat when the minimum does not rise above the noise towards at least one neighbour
    per_axis = axis_ratios(terms, t_idx)
    flat = {axis: per_axis.get(axis, math.inf) < settings.noise_factor for axis in ("mu", "coalbedo")}
    resolving = resolving_set(terms, prepared.t_mm, range(prepared.t_mm.size), settings, prepared.t_mm.size)
    own = {float(prepared.t_mm[i]) for i in t_idx}
    to_print = [t for t in resolving if not any(math.isclose(t, u, abs_tol=1e-9) for u in own)]
    return FlatnessReport(
        noise_distance=delta,
        neighbour_ratios=tuple(ratios),
        mu_flat=bool(flat["mu"]),
        coalbedo_flat=bool(flat["coalbedo"]),
        flagged=not is_discriminable(terms, t_idx, settings),
        resolving_thicknesses_mm=resolving,
        suggested_thickness_mm=min(to_print) if to_print else None,
    )
