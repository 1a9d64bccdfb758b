"""The material dictionary (paper Sect. 5.3): grid, shards, seeds, the Zarr store and its provenance.

Records are enumerated in C order over (t, g, mu, alpha). A shard is a contiguous run of
records: ``render.shard_size`` records for the stock ``volpath`` renderer, ``render.shard_size``
path sets for the fast renderer (:mod:`stepedge.fastpath`), where one path set is one (t, g, mu)
with its whole alpha axis. Each shard is rendered by one job into a shard file (``.npz``, written
atomically) that carries the digest of everything that determines the records. Assembly checks
every shard (readable, same digest, the expected records, finite values) and writes one chunked
Zarr v3 store with named dimensions (t, g, mu, alpha, channel, pixel), coordinate arrays and the
full provenance in its attributes. The store is written under a temporary name and renamed only
when complete, with ``complete: true`` set last, so a store that looks complete is complete.

A record's seed derives from the base seed and the record's own coordinates (:func:`record_seed`;
for the fast renderer a path set's seed from the base seed and (t, g, mu),
:func:`stepedge.fastpath.set_seed`), so the store's bytes do not depend on the shard size or the
core count.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import zipfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from stepedge import __version__
from stepedge.config import Config, Grid
from stepedge.io import atomic_output, source_hash
from stepedge.render import derive_seed

__all__ = [
    "CHANNELS",
    "DIMENSIONS",
    "DictionaryError",
    "Dictionary",
    "record_coordinates",
    "record_seed",
    "shard_ranges",
    "config_shard_ranges",
    "records_per_shard",
    "n_shards",
    "software_versions",
    "provenance",
    "setup_digest",
    "render_shard",
    "read_shard",
    "assemble_store",
    "open_dictionary",
]

CHANNELS = ("R", "G", "B")
DIMENSIONS = ("t", "g", "mu", "alpha", "channel", "pixel")


class DictionaryError(ValueError):
    """A shard or store is missing, corrupt, incomplete or was made from another setup."""


def record_coordinates(grid: Grid, flat_index: int) -> tuple[float, float, float, float]:
    """(t_mm, g, mu_per_mm, alpha) of the record with the given C-order flat index."""
    it, ig, imu, ia = np.unravel_index(flat_index, grid.shape)
    return grid.t_mm[it], grid.g[ig], grid.mu_per_mm[imu], grid.alpha[ia]


def record_seed(base_seed: int, t_mm: float, g: float, mu_per_mm: float, alpha: float) -> int:
    """Seed of one record, from the base seed and the record's coordinate values."""
    return derive_seed(int(base_seed), float(t_mm), float(g), float(mu_per_mm), float(alpha))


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


#: Modules whose code determines the records' values: their source is hashed into the provenance, so
#: that a change of the renderer invalidates stores even without a version bump.
RECORD_MODULES = ("config", "setup", "scene", "render", "fastpath")


def code_digest() -> str:
    """SHA-256 over the source of :data:`RECORD_MODULES`."""
    return source_hash(*RECORD_MODULES)


def provenance(config: Config) -> dict[str, Any]:
    """Everything that determines the records' bytes, as JSON-compatible data."""
    return {
        "setup": dataclasses.asdict(config.setup),
        "grid": dataclasses.asdict(config.grid),
        "render": config.render.determining(),
        "seed_rule": ("path set seed = sha256('base|fast|t|g|mu')[:4] LE; pass k seed = sha256('set|pass|k')[:4] LE"
                      if config.render.integrator == "fast" else
                      "record seed = sha256('base|t|g|mu|alpha')[:4] LE; pass k seed = sha256('record|pass|k')[:4] LE"),
        "versions": software_versions(),
        "code": code_digest(),
    }


def setup_digest(config: Config) -> str:
    """SHA-256 of :func:`provenance` in canonical JSON: equal digests mean equal records."""
    text = json.dumps(provenance(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _atomic_savez(path: Path, **arrays: Any) -> None:
    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())


def render_shard(config: Config, shard_index: int, out_path: str | Path) -> None:
    """Render the records of one shard with a scene loaded once, and write the shard file atomically.

    volpath renders record by record; the fast renderer traces one path set per (t, g, mu) of the
    shard and fills that set's whole alpha axis from it (``nan_samples`` then counts the set's
    dropped paths).
    """
    ranges = config_shard_ranges(config)
    if not 0 <= shard_index < len(ranges):
        raise DictionaryError(f"shard {shard_index} does not exist: the grid has {len(ranges)} shards")
    start, stop = ranges[shard_index]
    n_pix = config.setup.record.pixels
    mean = np.empty((stop - start, 3, n_pix), np.float32)
    stderr = np.empty_like(mean)
    nan_samples = np.empty(stop - start, np.int64)
    if config.render.integrator == "fast":
        from stepedge.fastpath import FastRenderer, set_seed

        renderer = FastRenderer(config.setup, config.render, config.grid.alpha)
        n_alpha = len(config.grid.alpha)
        for i in range(0, stop - start, n_alpha):
            t, g, mu, _ = record_coordinates(config.grid, start + i)
            res = renderer.render_set(t, mu, g, set_seed(config.render.seed, t, g, mu))
            mean[i:i + n_alpha], stderr[i:i + n_alpha] = res.mean, res.stderr
            nan_samples[i:i + n_alpha] = res.nan_paths
    else:
        from stepedge.render import RecordRenderer

        renderer = RecordRenderer(config.setup, config.render)
        for i, flat in enumerate(range(start, stop)):
            t, g, mu, alpha = record_coordinates(config.grid, flat)
            result = renderer.render(t, mu, alpha, g, record_seed(config.render.seed, t, g, mu, alpha))
            mean[i], stderr[i], nan_samples[i] = result.mean, result.stderr, result.nan_samples
    _atomic_savez(Path(out_path), digest=np.array(setup_digest(config)), flat_index=np.arange(start, stop),
                  mean=mean, stderr=stderr, nan_samples=nan_samples, variant=np.array(renderer.variant))


def read_shard(path: str | Path, digest: str, start: int, stop: int, n_pixels: int) -> dict[str, np.ndarray]:
    """Read and check one shard file; raise :class:`DictionaryError` naming the file and the problem."""
    path = Path(path)
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            data = {k: z[k] for k in ("digest", "flat_index", "mean", "stderr", "nan_samples")}
    except FileNotFoundError:
        raise DictionaryError(f"{path}: shard file missing") from None
    except (zipfile.BadZipFile, OSError, ValueError, KeyError, EOFError) as exc:
        raise DictionaryError(f"{path}: shard file is truncated or corrupt ({exc})") from None
    if str(data["digest"]) != digest:
        raise DictionaryError(f"{path}: shard was rendered for another setup (digest {str(data['digest'])[:12]}, "
                              f"expected {digest[:12]})")
    if not np.array_equal(data["flat_index"], np.arange(start, stop)):
        raise DictionaryError(f"{path}: shard holds records {data['flat_index'][:1]}.. not {start}..{stop - 1}")
    if data["mean"].shape != (stop - start, 3, n_pixels) or data["stderr"].shape != data["mean"].shape:
        raise DictionaryError(f"{path}: shard arrays have shape {data['mean'].shape}, "
                              f"expected {(stop - start, 3, n_pixels)}")
    if not (np.isfinite(data["mean"]).all() and np.isfinite(data["stderr"]).all()):
        raise DictionaryError(f"{path}: shard holds non-finite values")
    return data


def _iter_shards(config: Config, shard_paths: Sequence[str | Path]) -> Iterator[tuple[int, int, dict[str, np.ndarray]]]:
    ranges = config_shard_ranges(config)
    if len(shard_paths) != len(ranges):
        raise DictionaryError(f"expected {len(ranges)} shard files, got {len(shard_paths)}")
    digest = setup_digest(config)
    bad: list[str] = []
    for (start, stop), p in zip(ranges, shard_paths):
        try:
            yield start, stop, read_shard(p, digest, start, stop, config.setup.record.pixels)
        except DictionaryError as exc:
            bad.append(str(exc))
            Path(p).unlink(missing_ok=True)  # our own intermediate: removed so that a rerun re-renders it
    if bad:
        raise DictionaryError("bad shard files (removed; rerun the workflow to re-render them):\n  "
                              + "\n  ".join(bad))


def assemble_store(config: Config, shard_paths: Sequence[str | Path], store_path: str | Path) -> None:
    """Check all shards and write the chunked Zarr v3 dictionary atomically.

    Nothing is left at ``store_path`` unless every shard is good; an existing store there is
    replaced only after the new one is complete.
    """
    import zarr

    store_path = Path(store_path)
    shape = config.grid.shape
    n_pix = config.setup.record.pixels
    records = np.full((*shape, 3, n_pix), np.nan, np.float32)
    stderr = np.full_like(records, np.nan)
    nan_samples = np.zeros(shape, np.int64)
    flat_records = records.reshape(-1, 3, n_pix)
    flat_stderr = stderr.reshape(-1, 3, n_pix)
    flat_nan = nan_samples.reshape(-1)
    for start, stop, data in _iter_shards(config, shard_paths):
        flat_records[start:stop] = data["mean"]
        flat_stderr[start:stop] = data["stderr"]
        flat_nan[start:stop] = data["nan_samples"]

    with atomic_output(store_path) as tmp:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        chunks = (1, 1, shape[2], shape[3], 3, n_pix)
        for name, arr in (("records", records), ("stderr", stderr)):
            a = root.create_array(name, shape=arr.shape, dtype="float32", chunks=chunks,
                                  dimension_names=DIMENSIONS, fill_value=np.nan)
            a[...] = arr
        a = root.create_array("nan_samples", shape=shape, dtype="int64", chunks=shape,
                              dimension_names=DIMENSIONS[:4], fill_value=0)
        a[...] = nan_samples
        coords = {"t": np.array(config.grid.t_mm), "g": np.array(config.grid.g),
                  "mu": np.array(config.grid.mu_per_mm), "alpha": np.array(config.grid.alpha),
                  "channel": np.arange(3), "pixel": np.array(config.setup.record.x_mm())}
        units = {"t": "mm", "g": "1", "mu": "1/mm", "alpha": "1", "channel": "index into attrs.channels",
                 "pixel": "mm (pixel centre across the edge; edge at 0, black reflector at x < 0)"}
        for dim, values in coords.items():
            c = root.create_array(dim, shape=values.shape, dtype=values.dtype, chunks=values.shape,
                                  dimension_names=(dim,))
            c[...] = values
            c.attrs["units"] = units[dim]
        prov = provenance(config)
        root.attrs.update({
            "title": "stepedge material dictionary (Elek et al. 2021, Sect. 5.3)",
            "quantity": "reflectance factor: radiance / radiance of an ideal white Lambertian reflector",
            "channels": list(CHANNELS),
            "reflector_white_rgb": list(config.setup.reflector.white_rgb),
            "reflector_black_rgb": list(config.setup.reflector.black_rgb),
            "spp": (config.render.paths_per_set if config.render.integrator == "fast" else config.render.spp),
            "integrator": config.render.integrator,
            "base_seed": config.render.seed,
            "provenance": prov,
            "digest": setup_digest(config),
        })
        root.attrs["complete"] = True  # last: a store without it is refused


@dataclass(frozen=True)
class Dictionary:
    """A dictionary read into memory: records and stderr are (t, g, mu, alpha, channel, pixel)."""

    records: np.ndarray
    stderr: np.ndarray
    t_mm: np.ndarray
    g: np.ndarray
    mu_per_mm: np.ndarray
    alpha: np.ndarray
    x_mm: np.ndarray
    channels: tuple[str, ...]
    digest: str
    attrs: dict[str, Any]


def open_dictionary(path: str | Path, expected_digest: str | None = None) -> Dictionary:
    """Open a complete dictionary store; refuse an incomplete one or one from another setup."""
    import zarr

    path = Path(path)
    if not (path / "zarr.json").is_file():
        raise DictionaryError(f"{path}: no dictionary store here")
    root = zarr.open_group(str(path), mode="r")
    attrs = dict(root.attrs)
    if attrs.get("complete") is not True:
        raise DictionaryError(f"{path}: dictionary store is incomplete (interrupted assembly?); rerun the workflow")
    digest = str(attrs.get("digest"))
    if expected_digest is not None and digest != expected_digest:
        raise DictionaryError(f"{path}: dictionary was rendered for another setup (digest {digest[:12]}, "
                              f"expected {expected_digest[:12]}); re-render it for this calibration and config")
    return Dictionary(
        records=np.asarray(root["records"][...]),
        stderr=np.asarray(root["stderr"][...]),
        t_mm=np.asarray(root["t"][...]),
        g=np.asarray(root["g"][...]),
        mu_per_mm=np.asarray(root["mu"][...]),
        alpha=np.asarray(root["alpha"][...]),
        x_mm=np.asarray(root["pixel"][...]),
        channels=tuple(attrs["channels"]),
        digest=digest,
        attrs=attrs,
    )
