"""The captures of one sample: whether they agree within their noise, and their mean with its noise
(paper Sect. 5.5: several captures of each sample, averaged).

:func:`check_capture_agreement` refuses (or warns about) captures that disagree beyond their noise, a
capture of another sample in the sheet for instance; :func:`combine_captures` merges them into one
:class:`stepedge.capture.profile.CombinedProfile`, and :func:`material_profiles` joins a material's thicknesses into
its :class:`stepedge.capture.profiles.Profiles`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stepedge.capture.profile import CombinedProfile, ExtractedProfile, common_grid, roughness_sd
from stepedge.capture.profiles import Profiles
from stepedge.config import DEFAULT_BANDS, CaptureAgreementSettings

__all__ = ["CaptureAgreement", "capture_agreement", "check_capture_agreement", "combine_captures", "material_profiles"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CaptureAgreement:
    """How far each capture of one sample lies from the mean of the others (:func:`capture_agreement`):
    ``chi2[i, c]`` the reduced chi-square of capture ``i`` in channel ``c``, ``rms[i, c]`` the rms of its
    difference and ``noise[i, c]`` the rms of the noise it is measured in (reflectance factors)."""

    sources: tuple[str, ...]
    chi2: np.ndarray
    rms: np.ndarray
    noise: np.ndarray

    @property
    def worst(self) -> tuple[int, int]:
        """(capture, channel) of the largest reduced chi-square."""
        i, c = np.unravel_index(int(np.argmax(self.chi2)), self.chi2.shape)
        return int(i), int(c)


def capture_agreement(
    profiles: Sequence[ExtractedProfile], *, floor_relative: float, floor_absolute: float
) -> CaptureAgreement:
    """The agreement of the captures of one sample, in units of their noise.

    For capture ``i`` and channel ``c``, the difference ``d = x_i - mean_{j != i} x_j`` per pixel has the
    variance ``v_i + sum_{j != i} v_j / (n - 1)^2`` for independent captures, where ``v_j`` is capture
    ``j``'s noise: its standard error ``stderr`` squared (or, for a profile without one, the squared
    white-noise sd of its pixel-to-pixel roughness) plus the floors ``(floor_relative * level)^2 +
    floor_absolute^2``, ``level`` the captures' mean. The reduced chi-square is the mean of
    ``d^2 / variance`` over the pixels: about 1 for captures that differ by their noise only, growing
    with the square of any real difference (another sample's file, another thickness, a changed light).
    """
    if len(profiles) < 2:
        raise ValueError("capture agreement needs at least two captures")
    stack = np.stack([np.asarray(p.values, float) for p in profiles])  # (n, pixel, band)
    n = stack.shape[0]
    level = np.abs(stack.mean(axis=0))
    floor2 = (floor_relative * level) ** 2 + floor_absolute**2
    var = []
    for p in profiles:
        se = np.asarray(p.stderr, float)
        own = se**2 if np.any(se > 0) else np.broadcast_to(roughness_sd(p.values) ** 2, se.shape)
        var.append(own + floor2)
    var = np.stack(var)
    chi2 = np.empty((n, stack.shape[2]))
    rms = np.empty_like(chi2)
    noise = np.empty_like(chi2)
    for i in range(n):
        others = [j for j in range(n) if j != i]
        d = stack[i] - stack[others].mean(axis=0)
        v = var[i] + var[others].sum(axis=0) / (n - 1) ** 2
        chi2[i] = np.mean(d**2 / v, axis=0)
        rms[i] = np.sqrt(np.mean(d**2, axis=0))
        noise[i] = np.sqrt(np.mean(v, axis=0))
    return CaptureAgreement(sources=tuple(p.source for p in profiles), chi2=chi2, rms=rms, noise=noise)


def check_capture_agreement(
    profiles: Sequence[ExtractedProfile],
    settings: CaptureAgreementSettings,
    *,
    label: str,
    captures: Sequence[str] | None = None,
    channels: Sequence[str] = DEFAULT_BANDS,
) -> CaptureAgreement | None:
    """Refuse (``settings.mode`` 'refuse') or warn about (``'warn'``) captures of one sample that disagree
    beyond their noise: a reduced chi-square of :func:`capture_agreement` above ``settings.max_chi2``.

    ``label`` names the sample (e.g. "Cyan, t = 0.5 mm"), ``captures`` the captures (their names in the
    sample sheet; default 1, 2, ...). Returns the agreement, or None for a single capture.

    Raises
    ------
    ValueError
        Naming the sample, the captures that disagree, the channel, the statistic and the files.
    """
    if len(profiles) < 2:
        return None
    names = [str(c) for c in (captures if captures is not None else range(1, len(profiles) + 1))]
    ag = capture_agreement(profiles, floor_relative=settings.floor_relative, floor_absolute=settings.floor_absolute)
    i, c = ag.worst
    if ag.chi2[i, c] <= settings.max_chi2:
        return ag
    if len(profiles) == 2:
        who = f"captures {names[0]} and {names[1]} disagree"
    else:
        rest = ", ".join(names[j] for j in range(len(names)) if j != i)
        who = f"capture {names[i]} disagrees with captures {rest}"
    files = ", ".join(f"{names[j]}: {ag.sources[j]}" for j in range(len(names)))
    message = (
        f"{label}: {who} beyond their noise (channel {channels[c]}: reduced chi-square {ag.chi2[i, c]:.3g} > "
        f"profile.capture_agreement.max_chi2 {settings.max_chi2:g}; rms difference {ag.rms[i, c]:.3g}, noise "
        f"{ag.noise[i, c]:.3g}): a capture of another sample in the sheet? ({files})"
    )
    if settings.mode == "refuse":
        raise ValueError(message + "; profile.capture_agreement.mode: warn combines them anyway")
    log.warning("%s; combined anyway (profile.capture_agreement.mode: warn)", message)
    return ag


def _running_mean(v: np.ndarray, half_width: int) -> np.ndarray:
    """Mean over +-half_width pixels along axis 0 (the window shrinks at the ends)."""
    if half_width <= 0:
        return v
    c = np.cumsum(np.concatenate([np.zeros((1,) + v.shape[1:]), v]), axis=0)
    i = np.arange(v.shape[0])
    lo, hi = np.maximum(i - half_width, 0), np.minimum(i + half_width + 1, v.shape[0])
    return (c[hi] - c[lo]) / (hi - lo).reshape((-1,) + (1,) * (v.ndim - 1))


def combine_captures(
    profiles: Sequence[ExtractedProfile], thickness_mm: float, sd: str, *, smoothing_px: int = 0
) -> CombinedProfile:
    """Mean of the captures of one sample, with the per-pixel noise of that mean.

    The noise (``stderr``) is one estimate, the captures' own: for ``sd="sem"`` (the default) the
    standard error of their mean from each capture's own standard error (a raw capture's spread over
    the crop's rows, hundreds of degrees of freedom per pixel; a profile file's ``_sd`` columns),
    zero where the captures carry none (the fit then estimates the white noise from the combined
    profile itself, :func:`stepedge.fit.measurement.measurement_sigma`). The spread between the
    captures is checked against that noise before they are combined (:func:`check_capture_agreement`);
    with two captures it has one degree of freedom per pixel, too few to be the noise a chi-square
    is measured in. ``sd="std"`` takes the between-capture standard deviation instead (ddof 1,
    smoothed over ``+-smoothing_px`` pixels), a conservative choice.

    Parameters
    ----------
    profiles : sequence of ExtractedProfile
        Captures on the same grid.
    thickness_mm : float
    sd : {"sem", "std"}
    """
    if not profiles:
        raise ValueError("no captures to combine")
    x = common_grid(profiles)
    stack = np.stack([p.values for p in profiles])
    mean = stack.mean(axis=0)
    n = len(profiles)
    own = np.sqrt(np.mean(np.stack([p.stderr for p in profiles]) ** 2, axis=0) / n)
    if n > 1 and sd == "std":
        s = np.sqrt(_running_mean(stack.var(axis=0, ddof=1), smoothing_px))
        kind = "between_captures_std"
    else:
        s = own
        kind = "standard_error_of_mean" if n > 1 else "standard_error_single_capture"
    return CombinedProfile(
        thickness_mm=float(thickness_mm),
        x_mm=x,
        values=mean,
        stderr=s,
        disagreement=float(np.sqrt(np.mean(stack.var(axis=0, ddof=1)))) if n > 1 else 0.0,
        n_captures=n,
        sd_kind=kind,
    )


def material_profiles(
    material: str, combined: Sequence[CombinedProfile], bands: Sequence[str] = DEFAULT_BANDS
) -> Profiles:
    """One material's combined profiles, one per thickness, as its :class:`Profiles` (sorted by thickness;
    ``values`` and ``stderr`` of shape ``(t, band, pixel)``).

    Raises
    ------
    ValueError
        For no profile, a profile whose number of bands is not ``len(bands)``, or pixel grids that differ.
    """
    bands = tuple(bands)
    if not combined:
        raise ValueError(f"material {material!r}: no profiles")
    ordered = sorted(combined, key=lambda q: q.thickness_mm)
    x_mm = ordered[0].x_mm
    for p in ordered:
        if p.values.shape[1] != len(bands):
            raise ValueError(
                f"profile at t = {p.thickness_mm:g} mm has {p.values.shape[1]} channels, bands are {list(bands)}"
            )
        if p.x_mm.shape != x_mm.shape or not np.allclose(p.x_mm, x_mm, atol=1e-6):
            raise ValueError(
                f"material {material!r}, thickness {p.thickness_mm:g} mm: pixel grid differs between thicknesses"
            )
    return Profiles(
        material=material,
        thickness_mm=tuple(float(p.thickness_mm) for p in ordered),
        x_mm=x_mm,
        values=np.stack([p.values.T for p in ordered]),
        stderr=np.stack([p.stderr.T for p in ordered]),
        bands=bands,
        disagreeing=tuple(tuple(p.disagreeing) for p in ordered),
    )
