"""The material dictionary (paper Sect. 5.3): its grid, its shards, its provenance and the rendering
of one shard.

Records are enumerated in C order over (t, g, mu, alpha). A shard is a contiguous run of records:
``render.shard_size`` records for the stock ``volpath`` renderer, ``render.shard_size`` path sets
for the fast renderer (:mod:`stepedge.render.fastpath`), where one path set is one (t, g, mu) with its whole
alpha axis. :func:`render_shard` renders one shard into memory; :mod:`stepedge.formats.store` writes
it (and reads it back, and writes and reads the assembled Zarr store). The digest of everything that
determines the records (:func:`setup_digest`) travels with every shard and store.

A record's seed derives from the base seed and the record's own coordinates
(:func:`stepedge.seeds.record_seed`; for the fast renderer a path set's seed from the base seed and
(t, g, mu), :func:`stepedge.seeds.set_seed`), so the store's bytes do not depend on the shard size or
the core count.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import numpy as np

from stepedge import __version__
from stepedge.config import DEFAULT_BANDS, Config, Grid, band_names
from stepedge.io import import_closure, source_hash
from stepedge.medium import GridPoint
from stepedge.progress import Progress
from stepedge.provenance import json_sha256
from stepedge.render.derivatives import ALBEDO_PARAMETERS, DERIVATIVE_STEPS
from stepedge.render.fastpath import FastRenderer, events_per_path
from stepedge.render.scene import KernelCensus
from stepedge.render.volpath import RecordRenderer
from stepedge.seeds import record_seed, set_seed

__all__ = [
    "DIMENSIONS",
    "channel_names",
    "RECORD_MODULES",
    "ShardRecords",
    "grid_point",
    "shard_ranges",
    "config_shard_ranges",
    "records_per_shard",
    "n_shards",
    "software_versions",
    "code_digest",
    "provenance",
    "setup_digest",
    "store_attributes",
    "render_shard",
    "derivative_parameters",
    "derivative_steps",
]

log = logging.getLogger(__name__)

DIMENSIONS = ("t", "g", "mu", "alpha", "channel", "pixel")

#: The renderers whose code (with everything they import) determines a record's values: their source is
#: hashed into the provenance, so that a change of the renderer invalidates stores even without a
#: version bump.
RECORD_MODULES = import_closure("render.volpath", "render.fastpath")


@dataclass(frozen=True, eq=False)
class ShardRecords:
    """The records of one shard: ``mean`` and ``stderr`` (record, channel, pixel) reflectance factors,
    ``error_cov`` (record, channel, 3) the covariance of their error along ``[1, s]``
    (:mod:`stepedge.render.mc_error`; zero for volpath, whose pixels are independent), ``nan_samples`` per
    record (dropped non-finite samples or paths), the Mitsuba variant used; ``derivatives`` (record,
    parameter, channel, pixel) the records' derivatives with respect to :func:`derivative_parameters`
    (None when there are none)."""

    flat_index: np.ndarray
    mean: np.ndarray
    stderr: np.ndarray
    error_cov: np.ndarray
    nan_samples: np.ndarray
    variant: str
    derivatives: np.ndarray | None = None


def derivative_parameters(config: Config) -> tuple[str, ...]:
    """The setup parameters whose record derivatives the dictionary stores (config ``setup.uncertainty``):
    with the fast renderer the reflector albedos' (free) and every geometric parameter's with an sd
    not 0; stock volpath renders none."""
    if config.render.integrator != "fast":
        return ()
    return ALBEDO_PARAMETERS + config.setup.uncertainty.rendered_geometric()


def derivative_steps(config: Config) -> dict[str, float]:
    """The central-difference step of each stored derivative (:data:`stepedge.render.fastpath.DERIVATIVE_STEPS`)."""
    return {k: DERIVATIVE_STEPS[k] for k in derivative_parameters(config)}


def channel_names(config: Config) -> tuple[str, ...]:
    """The dictionary's channels: the names of the configured bands (``bands``), in order."""
    return band_names(config.bands)


def grid_point(grid: Grid, flat_index: int) -> GridPoint:
    """The coordinates of the record with the given C-order flat index."""
    it, ig, imu, ia = np.unravel_index(flat_index, grid.shape)
    return GridPoint(t_mm=grid.t_mm[it], g=grid.g[ig], mu_per_mm=grid.mu_per_mm[imu], alpha=grid.alpha[ia])


def shard_ranges(n_records: int, shard_size: int) -> list[tuple[int, int]]:
    """Half-open flat-index ranges of the shards."""
    return [(s, min(s + shard_size, n_records)) for s in range(0, n_records, shard_size)]


def records_per_shard(config: Config) -> int:
    """Records in a full shard: shard_size records (volpath) or shard_size whole alpha axes (fast)."""
    r = config.render
    return r.shard_size * len(config.grid.alpha) if r.integrator == "fast" else r.shard_size


def config_shard_ranges(config: Config) -> list[tuple[int, int]]:
    """Half-open flat-index ranges of the shards of this configuration."""
    return shard_ranges(config.grid.size, records_per_shard(config))


def n_shards(config: Config) -> int:
    return len(config_shard_ranges(config))


def software_versions() -> dict[str, str]:
    """Versions of the software that determines the records (read without importing Mitsuba)."""
    out = {"stepedge": __version__}
    for pkg in ("mitsuba", "drjit"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def code_digest() -> str:
    """SHA-256 over the source of :data:`RECORD_MODULES`."""
    return source_hash(*RECORD_MODULES)


#: The reflector's albedos keep their former names in the provenance, so that the setup digest of the
#: same values is what it was before ``setup.reflector.white_rgb`` became ``white_albedo``.
PROVENANCE_REFLECTOR_KEYS = {"white_albedo": "white_rgb", "black_albedo": "black_rgb"}


def provenance(config: Config) -> dict[str, Any]:
    """Everything that determines the records' bytes, as JSON-compatible data; the bands (names and
    wavelengths) when they are not the camera's default R, G, B, so that a store names its channels
    rightly (the default adds nothing: an RGB store's provenance is what it was before bands)."""
    setup = dataclasses.asdict(config.setup)
    # the sds weigh the derivatives in the fit; only which derivatives are rendered determines the store
    del setup["uncertainty"]
    setup["reflector"] = {PROVENANCE_REFLECTOR_KEYS.get(k, k): v for k, v in setup["reflector"].items()}
    out = {
        "setup": setup,
        "grid": dataclasses.asdict(config.grid),
        "render": config.render.determining(),
        "seed_rule": (
            "path set seed = sha256('base|fast|t|g|mu')[:4] LE; pass k seed = sha256('set|pass|k')[:4] LE"
            if config.render.integrator == "fast"
            else "record seed = sha256('base|t|g|mu|alpha')[:4] LE; pass k seed = sha256('record|pass|k')[:4] LE"
        ),
        "versions": software_versions(),
        "code": code_digest(),
    }
    if derivative_parameters(config):
        out["derivatives"] = {
            "parameters": list(derivative_parameters(config)),
            "steps": derivative_steps(config),
            "geometric_passes": config.setup.uncertainty.geometric_passes(config.render.passes),
        }
    # the albedos in both meanings: what was given (measured in air, or the base) and the base rendered
    out["reflector_albedos"] = config.reflector_albedos.as_dict()
    if channel_names(config) != DEFAULT_BANDS or any(b.wavelength_nm is not None for b in config.bands):
        out["bands"] = [dataclasses.asdict(b) for b in config.bands]
    return out


def setup_digest(config: Config) -> str:
    """SHA-256 of :func:`provenance` in canonical JSON: equal digests mean equal records."""
    return json_sha256(provenance(config))


def store_attributes(config: Config) -> dict[str, Any]:
    """The assembled store's attributes: what the records are, and their full provenance. The reflector's
    albedos are the base albedos rendered (``reflector_white_albedo``, ``reflector_black_albedo``), with
    both meanings per band in ``reflector_albedos`` (:class:`stepedge.config.ReflectorAlbedos`)."""
    return {
        "title": "stepedge material dictionary (Elek et al. 2021, Sect. 5.3)",
        "quantity": "reflectance factor: radiance / radiance of an ideal white Lambertian reflector",
        "channels": list(channel_names(config)),
        "channel_wavelength_nm": [b.wavelength_nm for b in config.bands],
        "reflector_white_albedo": list(config.setup.reflector.white_albedo),
        "reflector_black_albedo": list(config.setup.reflector.black_albedo),
        # the bare print's reflectance factor in air (None where the base was given) and the base rendered
        "reflector_albedo_meaning": config.reflector_albedos.meaning,
        "reflector_albedos": config.reflector_albedos.as_dict(),
        "spp": (config.render.paths_per_set if config.render.integrator == "fast" else config.render.spp),
        "integrator": config.render.integrator,
        "base_seed": config.render.seed,
        "provenance": provenance(config),
        "digest": setup_digest(config),
    }


@dataclass
class _ShardArrays:
    """The arrays one shard's renders fill, record by record (rows ``0 .. stop - start``)."""

    mean: np.ndarray
    stderr: np.ndarray
    error_cov: np.ndarray
    nan_samples: np.ndarray
    derivatives: np.ndarray | None

    @classmethod
    def empty(cls, n_records: int, n_bands: int, n_pixels: int, n_derivatives: int = 0) -> _ShardArrays:
        mean = np.empty((n_records, n_bands, n_pixels), np.float32)
        return cls(
            mean=mean,
            stderr=np.empty_like(mean),
            error_cov=np.zeros((n_records, n_bands, 3), np.float32),
            nan_samples=np.empty(n_records, np.int64),
            derivatives=(
                np.empty((n_records, n_derivatives, n_bands, n_pixels), np.float32) if n_derivatives else None
            ),
        )


def _render_fast(config: Config, shard_index: int, start: int, stop: int, out: _ShardArrays) -> Any:
    """Fill ``out`` with the fast renderer: one path set per (t, g, mu), its whole alpha axis at once."""
    r = config.render
    census = KernelCensus().start(r.variant)
    renderer = FastRenderer(config.setup, r, config.grid.alpha, derivative_parameters(config))
    n_alpha = len(config.grid.alpha)
    firsts = list(range(0, stop - start, n_alpha))
    points = [grid_point(config.grid, start + i) for i in firsts]
    progress = Progress("set", [events_per_path(p.mu_per_mm * p.t_mm, r.max_depth) for p in points], "paths", log)
    log.info(
        "shard %d: %d path sets of %d paths (%d passes), %d albedos each, %s, %d threads",
        shard_index,
        len(points),
        r.paths_per_set,
        r.passes,
        n_alpha,
        renderer.variant,
        r.threads,
    )
    for i, p in zip(firsts, points):
        t_set = time.perf_counter()
        seed = set_seed(r.seed, t_mm=p.t_mm, g=p.g, mu_per_mm=p.mu_per_mm)
        res = renderer.render_set(t_mm=p.t_mm, g=p.g, mu_per_mm=p.mu_per_mm, seed=seed)
        out.mean[i : i + n_alpha], out.stderr[i : i + n_alpha] = res.mean, res.stderr
        out.error_cov[i : i + n_alpha] = res.error_cov
        out.nan_samples[i : i + n_alpha] = res.nan_paths
        if out.derivatives is not None:
            out.derivatives[i : i + n_alpha] = res.derivatives
        progress.step(f"(t {p.t_mm:g} mm, g {p.g:g}, mu {p.mu_per_mm:g}/mm)", res.paths, time.perf_counter() - t_set)
        census.take()
    return renderer, census


def _render_volpath(config: Config, shard_index: int, start: int, stop: int, out: _ShardArrays) -> Any:
    """Fill ``out`` with stock volpath, record by record."""
    r = config.render
    n_pix = config.setup.record.pixels
    census = KernelCensus().start(r.variant)
    renderer = RecordRenderer(config.setup, r)
    points = [grid_point(config.grid, flat) for flat in range(start, stop)]
    progress = Progress("record", [1.0] * len(points), "paths", log)
    log.info(
        "shard %d: %d records at %d samples per pixel, %s, %d threads",
        shard_index,
        len(points),
        r.spp,
        renderer.variant,
        r.threads,
    )
    for i, p in enumerate(points):
        t_rec = time.perf_counter()
        result = renderer.render(t_mm=p.t_mm, medium=p.medium, seed=record_seed(r.seed, p))
        out.mean[i], out.stderr[i], out.nan_samples[i] = result.mean, result.stderr, result.nan_samples
        progress.step(
            f"(t {p.t_mm:g} mm, g {p.g:g}, mu {p.mu_per_mm:g}/mm, alpha {p.alpha:g})",
            result.samples * n_pix,
            time.perf_counter() - t_rec,
        )
        census.take()
    return renderer, census


def render_shard(config: Config, shard_index: int) -> ShardRecords:
    """Render the records of one shard with a scene loaded once.

    volpath renders record by record; the fast renderer traces one path set per (t, g, mu) of the
    shard and fills that set's whole alpha axis from it (``nan_samples`` then counts the set's
    dropped paths).

    Raises
    ------
    IndexError
        If the grid has no shard ``shard_index``.
    ValueError
        For a glossy print whose base albedos are not solved (``config.reflector_albedos``).
    """
    if not config.reflector_albedos.solved:
        raise ValueError(
            "setup.reflector: a glossy print's albedos are measured values (albedo_meaning: measured), and "
            "its base albedos, which are rendered, are not solved yet: render with "
            "stepedge.render.bare_print.resolve_reflector(config), or give albedo_meaning: base"
        )
    ranges = config_shard_ranges(config)
    if not 0 <= shard_index < len(ranges):
        raise IndexError(f"shard {shard_index} does not exist: the grid has {len(ranges)} shards")
    start, stop = ranges[shard_index]
    n_deriv = len(derivative_parameters(config))
    out = _ShardArrays.empty(stop - start, len(config.bands), config.setup.record.pixels, n_deriv)
    t0 = time.perf_counter()
    render = _render_fast if config.render.integrator == "fast" else _render_volpath
    renderer, census = render(config, shard_index, start, stop, out)
    log.info("shard %d done in %.1f s; %s", shard_index, time.perf_counter() - t0, census.summary())
    return ShardRecords(
        flat_index=np.arange(start, stop),
        mean=out.mean,
        stderr=out.stderr,
        error_cov=out.error_cov,
        nan_samples=out.nan_samples,
        variant=str(renderer.variant),
        derivatives=out.derivatives,
    )
