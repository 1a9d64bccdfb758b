"""The dictionary's files: render shards (``.npz``) and the assembled chunked Zarr v3 store.

A shard file carries the digest of everything that determines its records
(:func:`stepedge.render.dictionary.setup_digest`) and is written atomically. The store has named dimensions
(t, g, mu, alpha, channel, pixel), coordinate arrays with units, and the provenance in its
attributes; it is written under a temporary name and renamed only when complete, with
``complete: true`` set last, so a store that looks complete is complete.

Integrity. Every chunk of every array is encoded ``bytes`` (little endian) -> ``zstd`` -> ``crc32c``
(:data:`CODECS`): any Zarr v3 reader refuses a chunk whose bytes changed. The store's attributes hold
``integrity``, the SHA-256 of every file of its arrays (metadata and chunks), and ``content_sha256``, the
SHA-256 of that list. :func:`verify_store` checks them without decoding anything, and
:func:`open_dictionary` verifies before it reads; a changed, missing or truncated chunk is reported
with the store, the array and the chunk.
"""

from __future__ import annotations

import itertools
import json
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stepedge.io import atomic_output
from stepedge.provenance import file_sha256, json_sha256
from stepedge.render.dictionary import DIMENSIONS, ShardRecords

__all__ = [
    "DictionaryError",
    "Dictionary",
    "CODECS",
    "ARRAYS",
    "DERIVATIVES",
    "write_shard",
    "read_shard",
    "write_store",
    "store_manifest",
    "verify_store",
    "store_problem",
    "open_dictionary",
]

#: Units of the store's coordinate arrays.
COORDINATE_UNITS = {
    "t": "mm",
    "g": "1",
    "mu": "1/mm",
    "alpha": "1",
    "channel": "index into attrs.channels",
    "pixel": "mm (pixel centre across the edge; edge at 0, black reflector at x < 0)",
}


#: The arrays of a store: records and their standard errors, dropped samples, the coordinates.
ARRAYS = ("records", "stderr", "error_cov", "nan_samples", *DIMENSIONS)

#: The records' derivatives with respect to the setup parameters (t, g, mu, alpha, parameter, channel,
#: pixel), in a store whose ``derivative_parameters`` attribute names them.
DERIVATIVES = "derivatives"


#: How every array of the store is encoded: the checksum comes last, so it covers the bytes as stored.
CODECS = "bytes (little endian) -> zstd (level 0) -> crc32c"


def _codecs() -> dict[str, Any]:
    """:data:`CODECS` as zarr's ``create_array`` keywords."""
    from zarr.codecs import BytesCodec, Crc32cCodec, ZstdCodec

    return {"serializer": BytesCodec(endian="little"), "compressors": (ZstdCodec(level=0), Crc32cCodec())}


class DictionaryError(ValueError):
    """A shard or store is missing, corrupt, incomplete or was made from another setup."""


@dataclass(frozen=True)
class Dictionary:
    """A dictionary read into memory: records and stderr are (t, g, mu, alpha, channel, pixel)."""

    records: np.ndarray
    stderr: np.ndarray
    error_cov: np.ndarray | None
    t_mm: np.ndarray
    g: np.ndarray
    mu_per_mm: np.ndarray
    alpha: np.ndarray
    x_mm: np.ndarray
    channels: tuple[str, ...]
    digest: str
    attrs: dict[str, Any]
    derivatives: np.ndarray | None = None
    derivative_parameters: tuple[str, ...] = ()


def write_shard(path: str | Path, shard: ShardRecords, *, digest: str) -> None:
    """Write one shard atomically (and fsync it), tagged with the setup digest."""
    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        np.savez(
            fh,
            digest=np.array(digest),
            flat_index=shard.flat_index,
            mean=shard.mean,
            stderr=shard.stderr,
            error_cov=shard.error_cov,
            nan_samples=shard.nan_samples,
            variant=np.array(shard.variant),
            **({} if shard.derivatives is None else {"derivatives": shard.derivatives}),
        )
        fh.flush()
        os.fsync(fh.fileno())


def read_shard(
    path: str | Path,
    *,
    digest: str,
    start: int,
    stop: int,
    n_pixels: int,
    n_channels: int = 3,
    n_derivatives: int = 0,
) -> ShardRecords:
    """Read and check one shard file (``n_channels`` bands, ``n_derivatives`` setup derivatives); raise
    :class:`DictionaryError` naming the file and the problem."""
    path = Path(path)
    keys = ("digest", "flat_index", "mean", "stderr", "error_cov", "nan_samples", "variant")
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            data = {k: z[k] for k in keys + (("derivatives",) if n_derivatives else ())}
    except FileNotFoundError:
        raise DictionaryError(f"{path}: shard file missing") from None
    except (zipfile.BadZipFile, OSError, ValueError, KeyError, EOFError) as exc:
        raise DictionaryError(f"{path}: shard file is truncated or corrupt ({exc})") from None
    if str(data["digest"]) != digest:
        raise DictionaryError(
            f"{path}: shard was rendered for another setup (digest {str(data['digest'])[:12]}, expected {digest[:12]})"
        )
    if not np.array_equal(data["flat_index"], np.arange(start, stop)):
        raise DictionaryError(f"{path}: shard holds records {data['flat_index'][:1]}.. not {start}..{stop - 1}")
    if data["mean"].shape != (stop - start, n_channels, n_pixels) or data["stderr"].shape != data["mean"].shape:
        raise DictionaryError(
            f"{path}: shard arrays have shape {data['mean'].shape}, expected {(stop - start, n_channels, n_pixels)}"
        )
    if data["error_cov"].shape != (stop - start, n_channels, 3):
        raise DictionaryError(
            f"{path}: shard's error_cov has shape {data['error_cov'].shape}, expected {(stop - start, n_channels, 3)}"
        )
    want = (stop - start, n_derivatives, n_channels, n_pixels)
    if n_derivatives and data["derivatives"].shape != want:
        raise DictionaryError(f"{path}: shard's derivatives have shape {data['derivatives'].shape}, expected {want}")
    if not all(
        np.isfinite(data[k]).all() for k in ("mean", "stderr", "error_cov") + (("derivatives",) * bool(n_derivatives))
    ):
        raise DictionaryError(f"{path}: shard holds non-finite values")
    return ShardRecords(
        flat_index=data["flat_index"],
        mean=data["mean"],
        stderr=data["stderr"],
        error_cov=data["error_cov"],
        nan_samples=data["nan_samples"],
        variant=str(data["variant"]),
        derivatives=data.get("derivatives"),
    )


def write_store(
    path: str | Path,
    *,
    records: np.ndarray,
    stderr: np.ndarray,
    error_cov: np.ndarray,
    nan_samples: np.ndarray,
    coordinates: Mapping[str, np.ndarray],
    attrs: Mapping[str, Any],
    derivatives: np.ndarray | None = None,
    derivative_parameters: tuple[str, ...] = (),
) -> None:
    """Write the chunked Zarr v3 dictionary atomically: ``records``/``stderr`` (t, g, mu, alpha, channel,
    pixel) in float32, chunked by (t, g), ``error_cov`` (t, g, mu, alpha, channel, 3; the records'
    error along ``[1, s]``, :mod:`stepedge.render.mc_error`), ``nan_samples`` (t, g, mu, alpha), the coordinate
    arrays of :data:`stepedge.render.dictionary.DIMENSIONS` with their units, every chunk with a CRC32C
    (:data:`CODECS`) and written even when it holds only the fill value, and ``attrs`` with the
    integrity manifest (:func:`store_manifest`) and ``complete: true`` last (derivatives too)."""
    import zarr

    shape, codecs, every_chunk = records.shape, _codecs(), {"write_empty_chunks": True}
    with atomic_output(path) as tmp:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        chunks = (1, 1, *shape[2:])
        for name, arr in (("records", records), ("stderr", stderr)):
            a = root.create_array(
                name,
                shape=arr.shape,
                dtype="float32",
                chunks=chunks,
                dimension_names=DIMENSIONS,
                fill_value=np.nan,
                config=every_chunk,
                **codecs,
            )
            a[...] = arr
        a = root.create_array(
            "error_cov",
            shape=error_cov.shape,
            dtype="float32",
            chunks=(1, 1, *error_cov.shape[2:]),
            dimension_names=(*DIMENSIONS[:5], "coefficient"),
            fill_value=np.nan,
            config=every_chunk,
            **codecs,
        )
        a[...] = error_cov
        a.attrs["coefficients"] = ["var c0", "cov(c0, c1)", "var c1"]
        _write_derivatives(root, derivatives, derivative_parameters, shape, codecs, every_chunk)
        a = root.create_array(
            "nan_samples",
            shape=shape[:4],
            dtype="int64",
            chunks=shape[:4],
            dimension_names=DIMENSIONS[:4],
            fill_value=0,
            config=every_chunk,
            **codecs,
        )
        a[...] = nan_samples
        for dim in DIMENSIONS:
            values = np.asarray(coordinates[dim])
            c = root.create_array(
                dim,
                shape=values.shape,
                dtype=values.dtype,
                chunks=values.shape,
                dimension_names=(dim,),
                config=every_chunk,
                **codecs,
            )
            c[...] = values
            c.attrs["units"] = COORDINATE_UNITS[dim]
        root.attrs.update(dict(attrs))
        root.attrs["derivative_parameters"] = list(derivative_parameters) if derivatives is not None else []
        files = store_manifest(tmp)
        root.attrs["integrity"] = {"algorithm": "sha256", "codecs": CODECS, "files": files}
        root.attrs["content_sha256"] = _manifest_digest(files)
        root.attrs["complete"] = True  # last: a store without it is refused


def _write_derivatives(
    root: Any,
    derivatives: np.ndarray | None,
    derivative_parameters: tuple[str, ...],
    shape: tuple[int, ...],
    codecs: dict[str, Any],
    every_chunk: dict[str, Any],
) -> None:
    """The store's :data:`DERIVATIVES` array (t, g, mu, alpha, parameter, channel, pixel), where given: the
    records' derivatives with respect to the setup parameters ``derivative_parameters``, chunked by (t, g)
    as the records."""
    if derivatives is None:
        return
    if derivatives.shape != (*shape[:4], len(derivative_parameters), *shape[4:]):
        raise ValueError(f"derivatives have shape {derivatives.shape} for {len(derivative_parameters)} parameters")
    a = root.create_array(
        DERIVATIVES,
        shape=derivatives.shape,
        dtype="float32",
        chunks=(1, 1, *derivatives.shape[2:]),
        dimension_names=(*DIMENSIONS[:4], "parameter", *DIMENSIONS[4:]),
        fill_value=np.nan,
        config=every_chunk,
        **codecs,
    )
    a[...] = derivatives
    a.attrs["parameters"] = list(derivative_parameters)
    a.attrs["units"] = "reflectance factor per unit of the parameter (thickness, gel_thickness: per mm)"


def store_manifest(path: str | Path) -> dict[str, str]:
    """SHA-256 of every file of the store's arrays (their ``zarr.json`` and chunks), by path relative to
    the store; the root's ``zarr.json`` (which holds the manifest) and foreign files are left out."""
    path = Path(path)
    out: dict[str, str] = {}
    for name in (*ARRAYS, DERIVATIVES):
        base = path / name
        if not base.is_dir():
            continue
        for f in sorted(base.rglob("*")):
            rel = f.relative_to(path).as_posix()
            if f.is_file() and (rel == f"{name}/zarr.json" or rel.startswith(f"{name}/c/")):
                out[rel] = file_sha256(f)
    return out


def _manifest_digest(files: Mapping[str, str]) -> str:
    return json_sha256(dict(files))


def _describe(rel: str) -> str:
    """``array records, chunk c/0/1/0/0/0/0`` for a store-relative file name."""
    array, _, rest = rel.partition("/")
    return f"array {array}, {'metadata' if rest == 'zarr.json' else 'chunk ' + rest}"


def _root_attributes(path: Path) -> dict[str, Any]:
    meta = path / "zarr.json"
    if not meta.is_file():
        raise DictionaryError(f"{path}: no dictionary store here (no zarr.json)")
    try:
        doc = json.loads(meta.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DictionaryError(f"{path}: the store's metadata (zarr.json) is unreadable ({exc})") from None
    attrs = doc.get("attributes") if isinstance(doc, dict) else None
    if not isinstance(attrs, dict):
        raise DictionaryError(f"{path}: the store's metadata (zarr.json) holds no attributes")
    return attrs


def verify_store(path: str | Path) -> dict[str, Any]:
    """Check a store without decoding it: complete, with an integrity manifest that is intact, and every
    file of its arrays present with the bytes it was written with. Returns the store's attributes.

    Raises
    ------
    DictionaryError
        Naming the store and, for a damaged file, the array and the chunk (every damaged one).
    """
    path = Path(path)
    attrs = _root_attributes(path)
    if attrs.get("complete") is not True:
        raise DictionaryError(f"{path}: dictionary store is incomplete (no 'complete: true'; interrupted assembly?)")
    integrity = attrs.get("integrity")
    files = integrity.get("files") if isinstance(integrity, dict) else None
    if not isinstance(files, dict) or not files:
        raise DictionaryError(
            f"{path}: dictionary store carries no integrity manifest (written by an older "
            "stepedge?); it has to be assembled again"
        )
    if attrs.get("content_sha256") != _manifest_digest(files):
        raise DictionaryError(
            f"{path}: the store's integrity manifest does not match its content_sha256 (the attributes were edited)"
        )
    bad = []
    for rel, want in sorted(files.items()):
        f = path / rel
        if not f.is_file():
            bad.append(f"{_describe(rel)}: missing")
        elif file_sha256(f) != want:
            bad.append(f"{_describe(rel)}: its bytes differ from those written (SHA-256 mismatch)")
    for name in ARRAYS + ((DERIVATIVES,) if attrs.get("derivative_parameters") else ()):
        if f"{name}/zarr.json" not in files:
            bad.append(f"array {name}: not in the integrity manifest")
    if bad:
        raise DictionaryError(
            f"{path}: dictionary store is corrupt: " + (bad[0] if len(bad) == 1 else "\n  " + "\n  ".join(bad))
        )
    return attrs


def store_problem(path: str | Path) -> str | None:
    """Why the store at ``path`` fails :func:`verify_store`, or None when it passes or is absent."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        verify_store(path)
    except DictionaryError as exc:
        return str(exc)
    return None


def _read_array(path: Path, root: Any, name: str) -> np.ndarray:
    """An array read chunk by chunk along its first two axes (the records' (t, g) chunks), so that a
    chunk that fails to decode is named."""
    arr = root[name]
    out = np.empty(arr.shape, dtype=arr.dtype)
    lead = min(arr.ndim, 2)
    for index in itertools.product(*(range(-(-n // c)) for n, c in zip(arr.shape[:lead], arr.chunks[:lead]))):
        sel = tuple(slice(i * c, (i + 1) * c) for i, c in zip(index, arr.chunks))
        try:
            out[sel] = arr[sel]
        except Exception as exc:  # noqa: BLE001 - any codec error (checksum, zstd, short data) is corruption
            key = "/".join(map(str, index + (0,) * (arr.ndim - lead)))
            raise DictionaryError(
                f"{path}: dictionary store is corrupt: array {name}, chunk c/{key}: {type(exc).__name__}: {exc}"
            ) from None
    return out


def open_dictionary(path: str | Path, expected_digest: str | None = None) -> Dictionary:
    """Open a complete dictionary store, verified (:func:`verify_store`); refuse an incomplete or corrupt
    one, or one from another setup."""
    import zarr

    path = Path(path)
    attrs = verify_store(path)
    digest = str(attrs.get("digest"))
    if expected_digest is not None and digest != expected_digest:
        raise DictionaryError(
            f"{path}: dictionary was rendered for another setup (digest {digest[:12]}, "
            f"expected {expected_digest[:12]}); re-render it for this calibration and config"
        )
    try:
        root = zarr.open_group(str(path), mode="r")
    except Exception as exc:  # noqa: BLE001 - unreadable metadata
        raise DictionaryError(f"{path}: cannot open the dictionary store ({type(exc).__name__}: {exc})") from None
    arrays = {name: _read_array(path, root, name) for name in ("records", "stderr", "t", "g", "mu", "alpha", "pixel")}
    return Dictionary(
        records=arrays["records"],
        stderr=arrays["stderr"],
        error_cov=_read_array(path, root, "error_cov") if "error_cov" in root else None,
        t_mm=arrays["t"],
        g=arrays["g"],
        mu_per_mm=arrays["mu"],
        alpha=arrays["alpha"],
        x_mm=arrays["pixel"],
        channels=tuple(attrs["channels"]),
        digest=digest,
        attrs=dict(root.attrs),
        derivatives=_read_array(path, root, DERIVATIVES) if attrs.get("derivative_parameters") else None,
        derivative_parameters=tuple(attrs.get("derivative_parameters") or ()),
    )
