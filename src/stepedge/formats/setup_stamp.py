"""The dictionary's setup stamp, ``results/dictionary/setup.json``: the setup digest the render shards are
made for (:func:`stepedge.render.dictionary.setup_digest` of the configuration), an input of every render
job, so that the workflow renders them again when the stamp is made anew."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from stepedge.io import atomic_output

__all__ = ["write_setup_stamp", "read_setup_stamp", "recorded_digest"]


def write_setup_stamp(path: str | Path, digest: str) -> None:
    """Write the stamp of ``digest`` atomically."""
    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps({"setup_digest": digest}, indent=1) + "\n")


def read_setup_stamp(path: str | Path) -> str | None:
    """The digest a stamp holds, or None for a missing or unreadable one (it is made again)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    digest = doc.get("setup_digest") if isinstance(doc, dict) else None
    return digest if isinstance(digest, str) else None


def recorded_digest(path: str | Path) -> str | None:
    """The setup digest a render shard (``.npz``) or a dictionary store (a Zarr directory) records, read
    without reading its records; None for a missing or unreadable one (its own check names it)."""
    path = Path(path)
    try:
        if path.is_dir():
            attrs = json.loads((path / "zarr.json").read_text()).get("attributes", {})
            digest = attrs.get("digest") if isinstance(attrs, dict) else None
            return digest if isinstance(digest, str) else None
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            return str(z["digest"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, AttributeError, EOFError, zipfile.BadZipFile):
        return None
