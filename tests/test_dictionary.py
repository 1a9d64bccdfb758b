"""Dictionary plumbing: seeds, shards, the Zarr store, determinism and failure handling."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from conftest import render_all_shards, render_shard_file, tiny_data

from stepedge.config import load_config
from stepedge.formats.store import (
    DictionaryError,
    open_dictionary,
    read_shard,
    store_problem,
    verify_store,
    write_store,
)
from stepedge.medium import GridPoint
from stepedge.pipeline.dictionary import assemble_store
from stepedge.render.dictionary import DIMENSIONS, grid_point, n_shards, setup_digest, shard_ranges
from stepedge.render.fastpath import FastRenderer
from stepedge.render.volpath import RecordRenderer
from stepedge.seeds import record_seed, set_seed

#: render settings of the fast renderer for the tiny grid (4 path sets of 2048 paths)
FAST = {"integrator": "fast", "paths_per_set": 2048, "passes": 4}
INTEGRATORS = pytest.mark.parametrize("fast", [{}, FAST], ids=["volpath", "fast"])


_render_all = render_all_shards


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_shards_cover_the_grid_once():
    for n, size in [(1, 1), (7, 3), (34_276, 8), (10, 10), (10, 11)]:
        ranges = shard_ranges(n, size)
        covered = np.concatenate([np.arange(a, b) for a, b in ranges])
        assert np.array_equal(covered, np.arange(n))
        assert all(0 < b - a <= size for a, b in ranges)


def _point(t, g, mu, a):
    return GridPoint(t_mm=t, g=g, mu_per_mm=mu, alpha=a)


def test_record_seed_depends_on_coordinates_only():
    assert record_seed(1, _point(0.5, 0.4, 2.0, 0.9)) == record_seed(1, _point(0.5, 0.4, 2.0, 0.9))
    seeds = {
        record_seed(1, _point(t, g, mu, a))
        for t in (0.5, 1.0)
        for g in (0.0, 0.4)
        for mu in (1.0, 2.0)
        for a in (0.5, 0.9)
    }
    assert len(seeds) == 16
    assert record_seed(1, _point(0.5, 0.4, 2.0, 0.9)) != record_seed(2, _point(0.5, 0.4, 2.0, 0.9))


def test_digest_ignores_shard_size_and_threads_but_not_physics():
    base = load_config(tiny_data())
    assert setup_digest(base) == setup_digest(load_config(tiny_data(shard_size=1, threads=2)))
    assert setup_digest(base) != setup_digest(load_config(tiny_data(spp=64)))
    other = tiny_data()
    other["setup"]["gel"] = {"ior": 1.4}
    assert setup_digest(base) != setup_digest(load_config(other))


@INTEGRATORS
def test_store_layout_and_round_trip(tmp_path, fast):
    cfg = load_config(tiny_data(**fast))
    store = tmp_path / "dictionary.zarr"
    assemble_store(cfg, _render_all(cfg, tmp_path / "shards"), store)
    d = open_dictionary(store, expected_digest=setup_digest(cfg))
    assert d.records.shape == (2, 1, 2, 2, 3, 20)
    assert np.isfinite(d.records).all() and (d.stderr > 0).all()
    assert list(d.mu_per_mm) == [2.0, 8.0] and list(d.alpha) == [0.5, 0.95]
    assert np.allclose(d.x_mm, -5 + (np.arange(20) + 0.5) * 0.5)
    assert d.attrs["complete"] is True
    assert d.attrs["provenance"]["versions"]["mitsuba"]
    import zarr

    root = zarr.open_group(str(store), mode="r")
    assert tuple(root["records"].metadata.dimension_names) == DIMENSIONS
    # each record sits at its coordinates: the record rendered alone equals the stored one
    p = grid_point(cfg.grid, 5)
    it, ig, imu, ia = np.unravel_index(5, cfg.grid.shape)
    if fast:
        params = ("reflector_white", "reflector_black", "thickness")  # the default budget's
        assert d.derivative_parameters == params and d.derivatives.shape == (2, 1, 2, 2, 3, 3, 20)
        assert root["derivatives"].attrs["parameters"] == list(params)
        res = FastRenderer(cfg.setup, cfg.render, cfg.grid.alpha, params).render_set(
            t_mm=p.t_mm,
            g=p.g,
            mu_per_mm=p.mu_per_mm,
            seed=set_seed(cfg.render.seed, t_mm=p.t_mm, g=p.g, mu_per_mm=p.mu_per_mm),
        )
        assert np.array_equal(res.mean.astype(np.float32), d.records[it, ig, imu])
        assert np.array_equal(res.derivatives.astype(np.float32), d.derivatives[it, ig, imu])
        assert d.attrs["integrator"] == "fast" and n_shards(cfg) == 2  # 4 path sets, 3 per shard
    else:
        assert d.derivatives is None and "derivatives" not in root  # volpath renders none
        alone = RecordRenderer(cfg.setup, cfg.render).render(
            t_mm=p.t_mm, medium=p.medium, seed=record_seed(cfg.render.seed, p)
        )
        assert np.array_equal(alone.mean.astype(np.float32), d.records[it, ig, imu, ia])


@INTEGRATORS
def test_same_bytes_whatever_the_shard_size_or_threads(tmp_path, fast):
    stores = []
    for k, (shard_size, threads) in enumerate([(3, 1), (1, 2), (8, 2)]):
        cfg = load_config(tiny_data(shard_size=shard_size, threads=threads, **fast))
        store = tmp_path / f"d{k}.zarr"
        assemble_store(cfg, _render_all(cfg, tmp_path / f"s{k}"), store)
        stores.append(_tree_bytes(store))
    assert stores[0] == stores[1] == stores[2]


def test_corrupt_truncated_or_foreign_shards_are_refused_and_removed(tmp_path):
    cfg = load_config(tiny_data())
    paths = _render_all(cfg, tmp_path / "shards")
    good = paths[0].read_bytes()
    paths[1].write_bytes(paths[1].read_bytes()[: len(good) // 2])  # truncated
    paths[2].write_bytes(b"not a shard")  # corrupt
    store = tmp_path / "dictionary.zarr"
    with pytest.raises(DictionaryError) as err:
        assemble_store(cfg, paths, store)
    assert "shard-00001.npz" in str(err.value) and "shard-00002.npz" in str(err.value)
    assert not paths[1].exists() and not paths[2].exists() and paths[0].exists()
    assert not store.exists() and not any(tmp_path.glob(".*.partial-*"))
    other = load_config(tiny_data(spp=64))
    with pytest.raises(DictionaryError, match="another setup"):
        read_shard(paths[0], digest=setup_digest(other), start=0, stop=3, n_pixels=20)


def test_incomplete_or_foreign_store_is_refused(tmp_path):
    cfg = load_config(tiny_data())
    store = tmp_path / "dictionary.zarr"
    assemble_store(cfg, _render_all(cfg, tmp_path / "shards"), store)
    with pytest.raises(DictionaryError, match="another setup"):
        open_dictionary(store, expected_digest="0" * 64)
    import zarr

    zarr.open_group(str(store), mode="r+").attrs["complete"] = False
    with pytest.raises(DictionaryError, match="incomplete"):
        open_dictionary(store)
    with pytest.raises(DictionaryError, match="no dictionary store"):
        open_dictionary(tmp_path / "nothing.zarr")


def test_shard_written_atomically(tmp_path, monkeypatch):
    cfg = load_config(tiny_data())
    target = tmp_path / "shard-00000.npz"

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(RecordRenderer, "render", boom)
    with pytest.raises(KeyboardInterrupt):
        render_shard_file(cfg, 0, target)
    assert os.listdir(tmp_path) == []


@pytest.fixture(scope="module")
def sound_store(tmp_path_factory) -> tuple[Path, dict[str, bytes]]:
    """A tiny assembled store and the bytes of its files, to be damaged by copies of it."""
    base = tmp_path_factory.mktemp("sound")
    cfg = load_config(tiny_data())
    store = base / "dictionary.zarr"
    assemble_store(cfg, _render_all(cfg, base / "shards"), store)
    return store, _tree_bytes(store)


def _copy(sound, dest: Path) -> Path:
    store, files = sound
    for rel, data in files.items():
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        (dest / rel).write_bytes(data)
    return dest


def test_store_values_are_those_written_bitwise(tmp_path):
    rng = np.random.default_rng(3)
    shape = (2, 1, 3, 4, 3, 20)
    records = (rng.random(shape) * 1e-3 ** rng.integers(0, 3, shape)).astype(np.float32)
    records.flat[::97] = np.float32(np.nextafter(np.float32(0), np.float32(1)))  # denormals survive too
    stderr = rng.random(shape, dtype=np.float32)
    error_cov = rng.random(shape[:5] + (3,), dtype=np.float32)
    coords = {
        "t": np.array([0.5, 1.0]),
        "g": np.array([0.4]),
        "mu": np.array([1.0, 2.0, 3.0]),
        "alpha": np.linspace(0.5, 0.99, 4),
        "channel": np.arange(3),
        "pixel": np.linspace(-4.75, 4.75, 20),
    }
    write_store(
        tmp_path / "s.zarr",
        records=records,
        stderr=stderr,
        error_cov=error_cov,
        nan_samples=np.zeros(shape[:4], np.int64),
        coordinates=coords,
        attrs={"channels": ["R", "G", "B"], "digest": "x"},
    )
    d = open_dictionary(tmp_path / "s.zarr")
    assert d.records.dtype == np.float32 and d.records.tobytes() == records.tobytes()
    assert d.stderr.tobytes() == stderr.tobytes()
    assert d.error_cov.tobytes() == error_cov.tobytes()
    import zarr

    codecs = [c.to_dict()["name"] for c in zarr.open_array(str(tmp_path / "s.zarr" / "records")).metadata.codecs]
    assert codecs == ["bytes", "zstd", "crc32c"]


def test_a_bit_flipped_anywhere_in_a_record_chunk_is_found_and_named(tmp_path, sound_store):
    import zarr

    store = _copy(sound_store, tmp_path / "d.zarr")
    chunk = store / "records" / "c" / "1" / "0" / "0" / "0" / "0" / "0"
    raw = chunk.read_bytes()
    flips = [(k, k % 8) for k in range(len(raw))]  # every byte, a different bit each
    flips += [(k, b) for k in (*range(8), *range(len(raw) - 8, len(raw))) for b in range(8)]  # header, checksum
    arr = zarr.open_array(str(store / "records"), mode="r")
    missed_by_zarr, missed = [], []
    for k, b in flips:
        damaged = bytearray(raw)
        damaged[k] ^= 1 << b
        chunk.write_bytes(bytes(damaged))
        try:  # the chunk's own CRC32C: any Zarr v3 reader refuses it
            arr[1:2, 0:1]
            missed_by_zarr.append((k, b))
        except ValueError:
            pass
        try:
            verify_store(store)
            missed.append((k, b))
        except DictionaryError as exc:
            assert "array records, chunk c/1/0/0/0/0/0" in str(exc) and str(store) in str(exc)
    assert not missed and not missed_by_zarr, (missed, missed_by_zarr)
    damaged = bytearray(raw)
    damaged[len(raw) // 2] ^= 0x10
    chunk.write_bytes(bytes(damaged))
    with pytest.raises(
        DictionaryError,
        match=r"d\.zarr: dictionary store is corrupt: array records, chunk "
        r"c/1/0/0/0/0/0: its bytes differ",
    ):
        open_dictionary(store)


@pytest.mark.parametrize(
    "damage, message",
    [
        ("zeroed", r"array stderr, chunk c/0/0/0/0/0/0: its bytes differ"),
        ("truncated", r"array records, chunk c/1/0/0/0/0/0: its bytes differ"),
        ("missing", r"array records, chunk c/0/0/0/0/0/0: missing"),
        (
            "swapped",
            r"array records, chunk c/0/0/0/0/0/0: its bytes differ[\s\S]*chunk c/1/0/0/0/0/0: its bytes differ",
        ),
        ("metadata", r"array mu, metadata: its bytes differ"),
        ("complete", r"incomplete"),
        ("manifest", r"integrity manifest does not match its content_sha256"),
        ("old", r"carries no integrity manifest"),
        ("root", r"metadata \(zarr\.json\) is unreadable"),
    ],
)
def test_a_damaged_store_is_refused_naming_what(tmp_path, sound_store, damage, message):
    import json

    store = _copy(sound_store, tmp_path / "d.zarr")
    first, second = store / "records/c/0/0/0/0/0/0", store / "records/c/1/0/0/0/0/0"
    meta = json.loads((store / "zarr.json").read_text())
    if damage == "zeroed":
        f = store / "stderr/c/0/0/0/0/0/0"
        raw = bytearray(f.read_bytes())
        raw[10:30] = bytes(20)
        f.write_bytes(bytes(raw))
    elif damage == "truncated":
        second.write_bytes(second.read_bytes()[:-50])
    elif damage == "missing":
        first.unlink()
    elif damage == "swapped":
        a, b = first.read_bytes(), second.read_bytes()
        first.write_bytes(b)
        second.write_bytes(a)
    elif damage == "metadata":
        f = store / "mu" / "zarr.json"
        f.write_text(f.read_text().replace('"float64"', '"float32"'))
    elif damage == "complete":
        del meta["attributes"]["complete"]
    elif damage == "manifest":
        files = meta["attributes"]["integrity"]["files"]
        files["records/c/0/0/0/0/0/0"] = "0" * 64
    elif damage == "old":
        del meta["attributes"]["integrity"], meta["attributes"]["content_sha256"]
    elif damage == "root":
        (store / "zarr.json").write_bytes((store / "zarr.json").read_bytes()[:100])
    if damage in ("complete", "manifest", "old"):
        (store / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(DictionaryError, match=message) as err:
        open_dictionary(store)
    assert str(store) in str(err.value).splitlines()[0]
    assert store_problem(store) == str(err.value)
    assert (
        store_problem(tmp_path / "absent.zarr") is None and store_problem(_copy(sound_store, tmp_path / "ok")) is None
    )


def test_a_damaged_or_missing_derivatives_array_is_refused(tmp_path):
    cfg = load_config(tiny_data(**FAST))
    store = tmp_path / "dictionary.zarr"
    assemble_store(cfg, _render_all(cfg, tmp_path / "shards"), store)
    assert any(k.startswith("derivatives/c/") for k in verify_store(store)["integrity"]["files"])
    chunk = sorted((store / "derivatives" / "c").rglob("*"))[-1]
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x01
    chunk.write_bytes(bytes(data))
    with pytest.raises(DictionaryError, match="array derivatives, chunk"):
        verify_store(store)
    import shutil

    shutil.rmtree(store / "derivatives")
    with pytest.raises(DictionaryError, match="array derivatives"):
        open_dictionary(store)
