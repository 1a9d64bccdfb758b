"""Small file helpers shared by the stages: atomic outputs and hashes of the package's own source."""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
from importlib import resources
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_output", "source_hash"]


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling path (same suffix); rename it onto ``path`` only if the block succeeds,
    so an interrupted or failing writer leaves nothing behind. The block may write a file or build a
    directory there; a directory replaces the previous one at ``path`` whole."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial-{os.getpid()}{path.suffix}")
    _remove(tmp)  # left by an earlier process of the same pid
    try:
        yield tmp
        if tmp.is_dir() and path.is_dir():
            shutil.rmtree(path)
        os.replace(tmp, path)
    finally:
        _remove(tmp)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def source_hash(*modules: str) -> str:
    """SHA-256 over the source of the named ``stepedge`` modules (in sorted order; absent ones skipped)."""
    h = hashlib.sha256()
    for name in sorted(set(modules)):
        res = resources.files("stepedge").joinpath(f"{name}.py")
        if res.is_file():
            h.update(name.encode() + b"\0" + res.read_bytes() + b"\0")
    return h.hexdigest()
