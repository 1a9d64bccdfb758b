"""Where a result comes from: the software that made it, the command, the digests of the config and
of the dictionary, and the SHA-256 of every input file, so that a reader can trust or redo the numbers.

The software versions are those of the process that writes the result
(:func:`stepedge.render.dictionary.software_versions`, read from the packages' metadata); the dictionary's setup
digest covers them too, and the fit refuses a store whose digest differs, so they are also the versions
that rendered the records. The command is
the one that started the workflow: the scheduling Snakemake process (or ``stepedge run``) records it in
the environment variable :data:`COMMAND_ENV`, which every job inherits (a command line in a rule's params
would rerun the rule whenever the command changed, ``--cores`` included).
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "COMMAND_ENV",
    "InputFile",
    "Provenance",
    "content_sha256",
    "file_sha256",
    "json_sha256",
    "config_digest",
    "record_command",
    "workflow_command",
    "input_files",
]

#: Environment variable holding the command that started the workflow (set once, by the first process).
COMMAND_ENV = "STEPEDGE_COMMAND"


@dataclass(frozen=True, kw_only=True)
class InputFile:
    """One file a result was made from: its ``role`` (``sample_sheet``, ``captures``, ``profiles``,
    ``calibration_sheet``, ``colour_checker``, ``flat_field``, ``reflector``), path as given and SHA-256."""

    role: str
    path: str
    sha256: str


@dataclass(frozen=True, kw_only=True)
class Provenance:
    """What a reader needs to trust or redo a result.

    ``software``: package -> version (stepedge, mitsuba, drjit); ``command``: the command that started
    the workflow; ``config_digest``: SHA-256 of the validated configuration (defaults filled) in canonical
    JSON; ``dictionary_digest``: the dictionary's setup digest (:func:`stepedge.render.dictionary.setup_digest`,
    equal digests mean equal records) and ``dictionary_content_sha256`` the digest of its integrity
    manifest (the bytes of every array file); ``inputs``: every input file with its SHA-256.
    """

    software: Mapping[str, str]
    command: str
    config_digest: str
    dictionary_digest: str
    dictionary_content_sha256: str
    inputs: tuple[InputFile, ...]


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, read in blocks of 1 MiB."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def content_sha256(paths: Iterable[str | Path]) -> str:
    """One SHA-256 over the bytes of every file of ``paths``, in order, each with its name: what a rule's
    params carry so that Snakemake reruns it when an input's content changes, whatever the file's time
    (``cp -p``, ``rsync -a`` and ``tar -x`` keep the old one)."""
    h = hashlib.sha256()
    for path in paths:
        h.update(f"{path}\0{file_sha256(path)}\0".encode())
    return h.hexdigest()


def json_sha256(data: Any) -> str:
    """SHA-256 of JSON-compatible ``data`` in canonical JSON (sorted keys, no spaces)."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


#: Top-level configuration keys that change no result (``cost``: the thresholds of the run's cost
#: warnings): left out of :func:`config_digest`, so that adding them changed no result's provenance.
NEUTRAL_KEYS = ("cost",)


def config_digest(raw: Mapping[str, Any]) -> str:
    """SHA-256 of a validated configuration (:attr:`stepedge.config.Config.raw`) in canonical JSON, without
    :data:`NEUTRAL_KEYS`."""
    return json_sha256({k: v for k, v in raw.items() if k not in NEUTRAL_KEYS})


def record_command(argv: Sequence[str]) -> str:
    """Record ``argv`` as the command that started the workflow, unless one is recorded already (a job
    re-reading the workflow, or ``snakemake`` started by ``stepedge run``); returns the recorded one.
    The program is named by its file name (``snakemake``, not the virtual environment's path)."""
    if COMMAND_ENV not in os.environ and argv:
        os.environ[COMMAND_ENV] = shlex.join([Path(argv[0]).name, *argv[1:]])
    return os.environ.get(COMMAND_ENV, "")


def workflow_command() -> str:
    """The command recorded by :func:`record_command`, or a note that none was."""
    return os.environ.get(COMMAND_ENV) or "not recorded (not run through snakemake or stepedge run)"


def input_files(files: Mapping[str, Sequence[str | Path]]) -> tuple[InputFile, ...]:
    """Every file of ``files`` (role -> paths) with its SHA-256, in the order given, each path once.

    Raises
    ------
    OSError
        Naming the file that cannot be read.
    """
    seen: set[str] = set()
    out = []
    for role, paths in files.items():
        for p in paths:
            key = str(p)
            if key in seen:
                continue
            seen.add(key)
            out.append(InputFile(role=role, path=key, sha256=file_sha256(p)))
    return tuple(out)
