"""Stock volpath references of the statistical tests, rendered once and stored in ``tests/data/volpath/``.

The equivalence of the fast renderer with stock volpath (``tests/test_fastpath.py``) and the chart's patch
table against volpath (``tests/test_chart.py``) compare a render made at test time with a stock volpath
render of the same records. The volpath side costs minutes of CPU and depends only on the records, so
``tests/data/volpath/make_volpath_references.py`` renders it once and stores its arrays (``<name>.npz``)
with the key they were rendered for (``<name>.json``). The key holds every record's Mitsuba scene as
built now (its canonical JSON's SHA-256: geometry, media, BSDFs, light, integrator), its seed and sample
counts, the Mitsuba and Dr.Jit versions, and the SHA-256 of the source that turns a scene and seeds into
pixels: the ``stepedge`` modules :func:`code_modules` names and the test's own rendering function. A test
recomputes the key from its records and refuses a stored reference whose key differs (naming what
differs and the command that renders it again), so a reference cannot go stale silently; one cheap
record of each set is also rendered at test time and must give the stored bytes.
"""

from __future__ import annotations

import hashlib
import inspect
import json
from collections.abc import Callable, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from stepedge.io import import_closure, source_hash
from stepedge.provenance import json_sha256

DATA = Path(__file__).resolve().parent / "data" / "volpath"
#: renders every stored reference again (from the repository root)
REGENERATE = "PYTHONPATH=$PWD/src .venv/bin/python tests/data/volpath/make_volpath_references.py"


class StaleReference(AssertionError):
    """A stored reference is missing or was rendered for other records; the message says what differs."""


def code_modules() -> tuple[str, ...]:
    """The ``stepedge`` modules that turn a scene and seeds into volpath pixels: stock volpath's renderer
    and every module it imports, but the configuration's (its effect on a record is in the record's scene
    and settings, which the key holds)."""
    return tuple(m for m in import_closure("render.volpath") if m != "config" and not m.startswith("config."))


def canonical(value: Any) -> Any:
    """``value`` (a Mitsuba scene dict or part of one) as JSON-compatible data: transforms as their
    matrices, bitmaps and arrays as their shape, type and SHA-256."""
    if isinstance(value, Mapping):
        return {str(k): canonical(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [canonical(v) for v in value]
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, np.generic):
        return value.item()
    kind = type(value).__name__
    if hasattr(value, "matrix"):  # a Mitsuba transform
        return {kind: np.asarray(value.matrix, dtype=np.float64).tolist()}
    array = np.ascontiguousarray(np.asarray(value))
    return {kind: {"shape": list(array.shape), "dtype": str(array.dtype), "sha256": _sha256(array.tobytes())}}


def scene_digest(scene: Mapping[str, Any]) -> str:
    """SHA-256 of a Mitsuba scene dict's :func:`canonical` JSON."""
    return json_sha256(canonical(scene))


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def source_digest(*functions: Callable[..., Any]) -> str:
    """SHA-256 of the source of ``functions`` (a test's own rendering code)."""
    return _sha256("\0".join(inspect.getsource(f) for f in functions).encode())


def environment() -> dict[str, Any]:
    """What besides its records determines a stored reference: the software's versions and code."""
    versions = {}
    for pkg in ("mitsuba", "drjit"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    return {"versions": versions, "code": source_hash(*code_modules())}


def reference_key(records: Sequence[Mapping[str, Any]], code: str) -> dict[str, Any]:
    """The key of a reference of ``records`` rendered by a test function whose source digest is ``code``."""
    return {"environment": environment(), "render_code": code, "records": [dict(r) for r in records]}


def _differences(got: Any, want: Any, where: str = "key") -> list[str]:
    if isinstance(got, dict) and isinstance(want, dict):
        out = []
        for k in sorted(set(got) | set(want)):
            if k not in got or k not in want:
                out.append(f"{where}.{k}: {'missing' if k not in got else 'not expected'} in the stored key")
            else:
                out.extend(_differences(got[k], want[k], f"{where}.{k}"))
        return out
    if isinstance(got, list) and isinstance(want, list) and len(got) == len(want):
        return [d for i, (g, w) in enumerate(zip(got, want, strict=True)) for d in _differences(g, w, f"{where}[{i}]")]
    return [] if got == want else [f"{where}: stored {json.dumps(got)}, now {json.dumps(want)}"]


def load(name: str, key: Mapping[str, Any], directory: Path = DATA) -> dict[str, np.ndarray]:
    """The arrays of the stored reference ``name``, refused (:class:`StaleReference`) unless it was
    rendered for ``key``."""
    meta_path, arrays_path = directory / f"{name}.json", directory / f"{name}.npz"
    if not meta_path.is_file() or not arrays_path.is_file():
        raise StaleReference(f"{meta_path} or {arrays_path.name} is missing: render it with `{REGENERATE}`")
    meta = json.loads(meta_path.read_text())
    differ = _differences(meta.get("key"), json.loads(json.dumps(dict(key))))
    if differ:
        shown = "\n  ".join(differ[:8]) + (f"\n  ... and {len(differ) - 8} more" if len(differ) > 8 else "")
        raise StaleReference(
            f"{meta_path} was rendered for other records or software than the test's now:\n  {shown}\n"
            f"render it again with `{REGENERATE}` (about {meta.get('cpu_s', 0) / 60:.0f} CPU-minutes)"
        )
    with np.load(arrays_path) as data:
        arrays = {k: data[k] for k in data.files}
    if _sha256(arrays_path.read_bytes()) != meta.get("arrays_sha256"):
        raise StaleReference(f"{arrays_path} is not the file its key was written with: render it with `{REGENERATE}`")
    return arrays


def save(
    name: str, key: Mapping[str, Any], arrays: Mapping[str, np.ndarray], cpu_s: float, directory: Path = DATA
) -> None:
    """Store ``arrays`` as the reference ``name`` rendered for ``key`` in ``cpu_s`` CPU seconds."""
    arrays_path = directory / f"{name}.npz"
    np.savez_compressed(arrays_path, **{k: np.asarray(v) for k, v in arrays.items()})
    meta = {
        "key": json.loads(json.dumps(dict(key))),
        "arrays_sha256": _sha256(arrays_path.read_bytes()),
        "arrays": {k: list(np.shape(v)) for k, v in arrays.items()},
        "cpu_s": round(cpu_s, 1),
        "rendered_by": "tests/data/volpath/make_volpath_references.py",
    }
    (directory / f"{name}.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
