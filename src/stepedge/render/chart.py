"""A printed colour chart's patches: the reflectance factor of an optically thick print, R(alpha, g).

The paper (Sect. 6, "Issues with strongly absorbing materials") resolves the channels its step edge
cannot (too absorbing at the samples' thicknesses) from a printed colour chart of mixtures of the
materials. A patch is modelled as a semi-infinite homogeneous medium under the sample's own surface
(``setup.sample.ior`` and ``roughness``, the rough interface model of ``setup.interfaces``) in air,
lit and seen as the step edge is (the setup's light, the orthographic camera straight down), its
radiance divided by the white reference (:func:`stepedge.render.setup.white_reference`): a
reflectance factor, as the calibrated patches of a capture are.

A semi-infinite medium has no length scale: its reflectance factor depends on alpha and g only, not
on mu. The fast renderer (:class:`stepedge.render.fastpath.FastTracer` over :func:`patch_interfaces`,
the air/sample interface with a black base plane far below: :data:`PATCH_DEPTH_MFP` mean free paths,
which no path of ``render.max_depth`` events reaches) traces one path set per g without absorption,
and the dictionary's albedo reuse (:func:`stepedge.render.fastpath.accumulate` with black and white
albedo 0, so that a path that met the base counts nothing) weighs every path by alpha**k for every
alpha of the table: one path set per g gives the whole alpha axis (:func:`render_chart_table`).

A patch printed from a recipe (volume fractions f_i of the materials) is a mixture whose
coefficients are linear in the fractions (:func:`mix_media`): sigma_s = sum f_i sigma_s,i,
sigma_a = sum f_i sigma_a,i and g = sum f_i sigma_s,i g_i / sigma_s. That holds where the printer's
voxels (tens of micrometres) are much smaller than the mixture's mean free path 1 / sigma_t, so that
a path crosses many voxels between events; a coarse dither of strongly scattering materials is not
a homogeneous medium.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stepedge.config import RenderSettings, Setup
from stepedge.io import import_closure, source_hash
from stepedge.medium import Medium
from stepedge.provenance import json_sha256
from stepedge.render.setup import Interface, trace_model
from stepedge.seeds import derive_seed, pass_seed

__all__ = [
    "CHART_PATHS",
    "CHART_PASSES",
    "CHART_ALPHAS",
    "CHART_COALBEDO_MIN",
    "PATCH_MU_PER_MM",
    "PATCH_DEPTH_MFP",
    "ChartTable",
    "ChartPatch",
    "patch_interfaces",
    "table_alphas",
    "table_g",
    "table_model",
    "table_key",
    "render_chart_table",
    "mix_media",
]

#: Paths per g of the chart table, in ``CHART_PASSES`` passes: a standard error of a few 1e-4 on R
CHART_PATHS = 1 << 21
CHART_PASSES = 16
#: Points of the table's alpha axis, geometric in the co-albedo 1 - alpha from 1 down to CHART_COALBEDO_MIN
CHART_ALPHAS = 97
CHART_COALBEDO_MIN = 1e-5
#: The largest step of the table's g axis: the dictionary's g, with points between where they lie farther
#: apart (R is interpolated over g; from the demo's three g, 0.2 apart, it was 0.14-0.6 % high between them)
CHART_G_STEP = 0.1
#: The extinction coefficient the scale-free patch is traced at, and the base's depth in mean free paths
PATCH_MU_PER_MM = 100.0
PATCH_DEPTH_MFP = 2000.0


@dataclass(frozen=True)
class ChartPatch:
    """One printed patch: its id, recipe (material -> volume fraction, summing to 1), and its measured
    reflectance factor and standard deviation per band."""

    patch_id: str
    fractions: Mapping[str, float]
    reflectance: Mapping[str, float]
    sd: Mapping[str, float]


def patch_interfaces(setup: Setup, thickness_mm: float) -> tuple[Interface, ...]:
    """A printed patch: the sample's surface (sample IOR below, air above, the sample's roughness) at
    ``thickness_mm`` over a black base plane, the medium in between (a tracer's stack signature)."""
    return (
        Interface(
            name="sample_gel",  # the plane whose layer below holds the medium (FastTracer.sample_layer)
            z_mm=thickness_mm,
            ior_below=setup.sample.ior,
            ior_above=1.0,
            medium_below=True,
            medium_above=False,
            roughness=setup.sample.roughness,
            microfacet=setup.interfaces,
        ),
    )


def table_alphas(n: int = CHART_ALPHAS, coalbedo_min: float = CHART_COALBEDO_MIN) -> tuple[float, ...]:
    """The table's alpha axis: 1 - alpha geometric from 1 (alpha 0) down to ``coalbedo_min``, increasing."""
    c = np.geomspace(1.0, coalbedo_min, n)
    return tuple(float(a) for a in 1.0 - c)


def table_g(grid_g: Sequence[float], step: float = CHART_G_STEP) -> tuple[float, ...]:
    """The table's g axis: the dictionary's g (``grid.g``), with evenly spaced points added between two
    that lie more than ``step`` apart."""
    g = sorted({float(x) for x in grid_g})
    out = [g[0]]
    for a, b in zip(g[:-1], g[1:], strict=True):
        n = max(1, math.ceil((b - a) / step - 1e-9))
        out += [round(a + (b - a) * k / n, 12) for k in range(1, n + 1)]
    return tuple(out)


def _patch_depth_mm(settings: RenderSettings) -> float:
    """The base's depth: far beyond the diffusion length of ``max_depth`` events (about sqrt(max_depth)
    mean free paths)."""
    return max(PATCH_DEPTH_MFP, 40.0 * math.sqrt(settings.max_depth)) / PATCH_MU_PER_MM


@dataclass(frozen=True)
class ChartTable:
    """The reflectance factor of a semi-infinite patch on a grid: ``per_pass`` (passes, g, alpha) of
    every pass, its mean ``values`` (g, alpha) and standard error ``stderr``; the model it was rendered
    for (:func:`table_model`) and its digest ``key``."""

    alphas: np.ndarray
    g: np.ndarray
    per_pass: np.ndarray
    paths: int
    model: Mapping[str, Any] = field(default_factory=dict)
    key: str = ""

    @property
    def values(self) -> np.ndarray:
        return self.per_pass.mean(axis=0)

    @property
    def stderr(self) -> np.ndarray:
        n = self.per_pass.shape[0]
        return self.per_pass.std(axis=0, ddof=1) / math.sqrt(n)

    def _interpolate(self, grid: np.ndarray, alpha: np.ndarray, g: np.ndarray) -> np.ndarray:
        from scipy.interpolate import make_interp_spline

        # along alpha: a cubic spline in log(1 - alpha), where R is smooth on the table's geometric axis
        u_axis = np.log1p(-self.alphas)
        c_min = 1.0 - self.alphas[-1]
        u = np.log(np.clip(1.0 - alpha, c_min, 1.0))
        along_alpha = make_interp_spline(u_axis[::-1], grid[:, ::-1], k=3, axis=1)(u.ravel())  # (g, points)
        if self.g.size == 1:
            return along_alpha[0].reshape(alpha.shape)
        k = min(3, self.g.size - 1)
        gg = np.clip(g.ravel(), self.g[0], self.g[-1])
        across = make_interp_spline(self.g, along_alpha, k=k, axis=0)
        cols = np.arange(gg.size)
        return across(gg)[cols, cols].reshape(alpha.shape)

    def reflectance(self, alpha: Any, g: Any) -> np.ndarray:
        """R at any (alpha, g) (broadcast), interpolated: cubic in log(1 - alpha), and over g as the
        table's g axis allows (cubic from four values, quadratic from three, linear from two); alpha is
        clamped to the table's range, g to its g axis."""
        a, gb = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(g, float))
        return self._interpolate(self.values, a, gb)

    def reflectance_stderr(self, alpha: Any, g: Any) -> np.ndarray:
        """The Monte Carlo standard error of :meth:`reflectance`, the table's interpolated."""
        a, gb = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(g, float))
        return np.abs(self._interpolate(self.stderr, a, gb))


def table_model(
    setup: Setup,
    settings: RenderSettings,
    g_values: Sequence[float],
    *,
    paths: int = CHART_PATHS,
    passes: int = CHART_PASSES,
    alphas: Sequence[float] | None = None,
) -> dict[str, Any]:
    """Everything that determines the chart table, JSON-compatible: the sample's surface, the interfaces'
    model, the light, the render settings the fast renderer takes, the axes, the path count and the code."""
    return {
        "sample_ior": setup.sample.ior,
        "sample_roughness": setup.sample.roughness,
        "lateral_extent_mm": setup.lateral_extent_mm,
        **trace_model(setup, settings),
        "paths": paths,
        "passes": passes,
        "g": [float(x) for x in g_values],
        "alphas": [float(a) for a in (table_alphas() if alphas is None else alphas)],
        "code": source_hash(*import_closure("render.chart", "render.fastpath")),
    }


def table_key(setup: Setup, settings: RenderSettings, g_values: Sequence[float]) -> str:
    """SHA-256 of :func:`table_model`: a stored table with this key is this setup's."""
    return json_sha256(table_model(setup, settings, g_values))


def render_chart_table(
    setup: Setup,
    settings: RenderSettings,
    g_values: Sequence[float],
    *,
    paths: int = CHART_PATHS,
    passes: int = CHART_PASSES,
    alphas: Sequence[float] | None = None,
) -> ChartTable:
    """Render the semi-infinite patch's reflectance factor for every g of ``g_values`` over the table's
    alpha axis: one path set per g (``paths`` in ``passes`` passes, seeds derived from the render seed and
    g), weighed for every alpha by the albedo reuse."""
    from stepedge.render.fastpath import FastTracer, accumulate

    alphas = table_alphas() if alphas is None else tuple(float(a) for a in alphas)
    model = table_model(setup, settings, g_values, paths=paths, passes=passes, alphas=alphas)
    tracer = FastTracer(setup, dataclasses.replace(settings, integrator="fast"), stack=patch_interfaces)
    width = 2.0 * float(setup.lateral_extent_mm)
    out = np.zeros((passes, len(g_values), len(alphas)))
    per = paths // passes
    for j, g in enumerate(g_values):
        tracer.update(t_mm=_patch_depth_mm(settings), g=float(g), mu_per_mm=PATCH_MU_PER_MM)
        seed = derive_seed(int(settings.seed), "chart patch", float(g))
        for p in range(passes):
            ps = tracer.trace(pass_seed(seed, p), per, max(alphas))
            out[p, j] = accumulate(ps, alphas, [0.0], [0.0], 1, width)[:, 0, 0]
    return ChartTable(
        alphas=np.asarray(alphas),
        g=np.asarray(g_values, float),
        per_pass=out,
        paths=per * passes,
        model=model,
        key=json_sha256(model),
    )


def mix_media(media: Sequence[Medium], fractions: Sequence[float]) -> Medium:
    """The medium of a mixture printed from volume ``fractions`` of ``media``: sigma_s and sigma_a linear
    in the fractions, g the sigma_s-weighted mean (valid where the printer's voxels are much smaller than
    the mixture's mean free path)."""
    f = np.asarray(fractions, float)
    mu_s = np.array([m.mu_s_per_mm for m in media])
    mu_a = np.array([m.mu_a_per_mm for m in media])
    gs = np.array([m.g for m in media])
    s, a = float(f @ mu_s), float(f @ mu_a)
    mu = s + a
    return Medium(mu_per_mm=mu, alpha=s / mu if mu > 0 else 0.0, g=float(f @ (mu_s * gs)) / s if s > 0 else 0.0)
