"""Helpers shared by tests/test_faults.py and tests/test_slurm.py: workflow copies, runs, plans, stores."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[2]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
STORE = Path("results/dictionary/dictionary.zarr")
SHARDS = Path("results/dictionary/shards")
CONFIG = "run.yaml"

_reference: dict[str, dict[str, bytes]] = {}
_complete: dict[str, Path] = {}


def copy_workflow(dest: Path, data: Mapping[str, Any] | None = None) -> Path:
    """A runnable copy of the workflow in ``dest`` (with ``run.yaml`` holding ``data``, if given)."""
    from conftest import copy_workflow as copy_tree

    copy_tree(dest)
    if data is not None:
        (dest / CONFIG).write_text(yaml.safe_dump(dict(data)))
    return dest


def snakemake(
    workdir: Path, *args: str, timeout: float = 600, env: Mapping[str, str] | None = None
) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(
            [SNAKEMAKE, *args],
            cwd=workdir,
            capture_output=True,
            text=True,
            timeout=timeout,
            env=dict(env) if env is not None else None,
        )
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(
            f"snakemake {' '.join(args)} ran over {timeout:.0f} s:\n{_text(exc.stdout)}\n{_text(exc.stderr)}"
        ) from None


def _text(b: bytes | str | None) -> str:
    return b.decode(errors="replace") if isinstance(b, bytes) else (b or "")


def ok(res: subprocess.CompletedProcess) -> str:
    out = res.stdout + res.stderr
    assert res.returncode == 0, f"snakemake failed ({res.returncode}):\n{out[-6000:]}"
    return out


def planned(workdir: Path, env: Mapping[str, str] | None = None, *extra: str) -> dict[str, list[str]]:
    """Dry run: {rule: [outputs of each planned job]}, checked against the job table (``Job stats``)
    that the same dry run prints; a plan of no jobs must say that there is nothing to be done."""
    out = ok(snakemake(workdir, "-n", "--configfile", CONFIG, *extra, timeout=300, env=env))
    jobs: dict[str, list[str]] = {}
    rule = None
    for line in out.splitlines():
        m = re.match(r"^(?:local)?rule (\w+):$", line.strip())
        if m:
            rule = m.group(1)
            jobs.setdefault(rule, [])
        elif rule and line.strip().startswith("output:"):
            jobs[rule].append(line.split(":", 1)[1].strip())
            rule = None
    tables = job_tables(out)
    assert tables or "Nothing to be done" in out, (
        f"a dry run with neither a job table nor nothing to do:\n{out[-3000:]}"
    )
    assert all(t == tables[0] for t in tables), f"the dry run prints different job tables: {tables}"
    table = tables[0] if tables else {}
    assert {r: len(v) for r, v in jobs.items() if v} == {r: n for r, n in table.items() if r != "all"}, (
        f"dry run and job table disagree: {jobs} vs {table}\n{out[-3000:]}"
    )
    return jobs


def job_tables(out: str) -> list[dict[str, int]]:
    """Every ``Job stats:`` table in Snakemake's output, as {rule: count} (the total left out)."""
    tables = []
    lines = out.splitlines()
    for i, line in enumerate(lines):
        if line.strip() != "Job stats:":
            continue
        table: dict[str, int] = {}
        for row in lines[i + 1 :]:
            p = row.split()
            if not p or p[0] == "total":
                break
            if len(p) == 2 and p[1].isdigit():
                table[p[0]] = int(p[1])
        tables.append(table)
    return tables


def store_bytes(workdir: Path) -> dict[str, bytes]:
    store = workdir / STORE
    assert (store / "zarr.json").is_file(), f"no store at {store}"
    return {str(p.relative_to(store)): p.read_bytes() for p in sorted(store.rglob("*")) if p.is_file()}


def all_shards(workdir: Path, env: Mapping[str, str] | None = None) -> list[str]:
    """Every shard file of the config, as the workflow plans them (run before anything is rendered;
    the config is run.yaml merged over config/config.yaml, as Snakemake does)."""
    from_scratch = planned(workdir, env, "--forceall")
    return sorted(from_scratch["render_shard"])


def reference_store(base: Path, data: Mapping[str, Any]) -> dict[str, bytes]:
    """Bytes of the store of an uninterrupted local run (``--cores 2``), once per session and config."""
    key = yaml.safe_dump(dict(data))
    if key not in _reference:
        work = copy_workflow(base, data)
        ok(snakemake(work, STORE.as_posix(), "--cores", "2", "--configfile", CONFIG))
        _reference[key] = store_bytes(work)
    return _reference[key]


def complete_run(base: Path, data: Mapping[str, Any]) -> Path:
    """A workflow copy run to its default targets (``--cores 2``), once per session and config; a test
    damages a copy of it (:func:`copy_run`), never the run itself."""
    key = yaml.safe_dump(dict(data))
    if key not in _complete:
        work = copy_workflow(base, data)
        ok(snakemake(work, "--cores", "2", "--configfile", CONFIG))
        _complete[key] = work
    return _complete[key]


def copy_run(run: Path, dest: Path) -> Path:
    """A copy of a finished run in ``dest`` that Snakemake sees as up to date (its files' times and its
    ``.snakemake`` metadata kept)."""
    shutil.copytree(run, dest, symlinks=True)
    return dest


def assert_same_store(got: Mapping[str, bytes], want: Mapping[str, bytes]) -> None:
    assert sorted(got) == sorted(want), f"store files differ: {sorted(set(got) ^ set(want))}"
    differ = [k for k in want if got[k] != want[k]]
    assert not differ, f"store files with different bytes: {differ}"


def wait_for(cond: Callable[[], Any], timeout: float, what: str, interval: float = 0.05) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def processes_in(workdir: Path, needle: str) -> list[int]:
    """Pids of live processes working in ``workdir`` whose command line contains ``needle``."""
    out = []
    wd = str(workdir.resolve())
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            cwd = os.readlink(entry / "cwd")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if needle in cmd and cwd == wd and state != "Z":
            out.append(int(entry.name))
    return out


def kill_group(proc: subprocess.Popen, timeout: float = 30) -> None:
    """SIGKILL the whole process group of ``proc`` (started with start_new_session=True) and reap it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=timeout)


def open_files(pid: int) -> list[str]:
    """Paths a process has open (from /proc/PID/fd); empty when it is gone."""
    out = []
    try:
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                out.append(os.readlink(fd))
            except OSError:
                pass
    except OSError:
        pass
    return out
