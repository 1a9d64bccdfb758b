"""Faults of a local workflow run: killed jobs, corrupt shards, interrupted assembly.

Each test runs the tiny 8-record workflow (tests/conftest.py) in a copy of one complete run of it
(``--cores 2``, made once), with the outputs the fault concerns removed or damaged, and compares the
final store bytes with those of that uninterrupted run (whose store a test's rerun makes again).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import tiny_data
from slurm.harness import (
    CONFIG,
    SHARDS,
    SNAKEMAKE,
    STORE,
    all_shards,
    assert_same_store,
    complete_run,
    copy_run,
    kill_group,
    ok,
    open_files,
    planned,
    processes_in,
    snakemake,
    store_bytes,
    wait_for,
)

from stepedge.formats.store import DictionaryError, open_dictionary

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def complete(tmp_path_factory) -> Path:
    """The tiny workflow run once to its default targets (``--cores 2``): tests damage copies of it."""
    return complete_run(tmp_path_factory.mktemp("complete"), tiny_data())


@pytest.fixture(scope="module")
def reference(complete) -> dict[str, bytes]:
    """The store's bytes of :func:`complete`, an uninterrupted local run: what every rerun after a fault
    must reproduce (the dictionary a test renders again is rendered by another run than this one)."""
    return store_bytes(complete)


#: The dictionary's outputs and logs (its shards, store and figure): removed from a copy of the complete
#: run, they are made again as in a first run; the robustness study, which does not depend on them,
#: stays done.
DICTIONARY = (
    Path("results/dictionary"),
    Path("results/logs/render_shard"),
    Path("results/logs/assemble_dictionary.log"),
    Path("results/logs/plot_dictionary.log"),
)
#: The same, the shards and their logs kept.
ASSEMBLY = (STORE, Path("results/dictionary/fig7_dictionary.png")) + DICTIONARY[2:]


def _without(work: Path, *paths: Path) -> Path:
    """``work`` with ``paths`` (files or folders) removed; each must be there."""
    for p in paths:
        target = work / p
        assert target.exists(), f"the complete run has no {p}"
        if target.is_dir():
            shutil.rmtree(target)
        else:
            target.unlink()
    return work


def _start(work: Path, *args: str) -> subprocess.Popen:
    # own session: the whole run (snakemake and its job processes) is one process group to kill
    return subprocess.Popen(
        [SNAKEMAKE, *args], cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )


def _existing(work: Path, shards: list[str]) -> set[str]:
    return {s for s in shards if (work / s).is_file()}


def _kill_when(work: Path, proc: subprocess.Popen, needle: str, extra=lambda: True, timeout: float = 240):
    """SIGKILL the run's process group as soon as a job whose command line holds ``needle`` runs and
    ``extra()`` is true; return what ``extra()`` returned."""
    seen = {}

    def ready():
        if proc.poll() is not None:
            return True
        if processes_in(work, needle):
            seen["extra"] = extra()
            return seen["extra"]
        return False

    try:
        wait_for(ready, timeout, f"a running {needle} job")
        assert proc.poll() is None, f"the run ended (rc {proc.returncode}) before a {needle} job could be killed"
    finally:
        kill_group(proc)
    wait_for(lambda: not processes_in(work, needle), 30, f"the killed {needle} job to go away")
    return seen.get("extra")


def _rendering(work: Path) -> set[str]:
    """Shards being rendered now: the rule log each render job holds open names its shard."""
    out = set()
    for pid in processes_in(work, "render_shard"):
        for f in open_files(pid):
            name = Path(f).name
            if f.startswith(str(work)) and name.startswith("shard-") and name.endswith(".log"):
                out.add(str(SHARDS / name.replace(".log", ".npz")))
    return out


def _rerun_after_kill(work: Path) -> str:
    # a SIGKILLed snakemake leaves its lock behind (as after a power cut or a killed login session)
    ok(snakemake(work, "--unlock", "--configfile", CONFIG))
    return ok(snakemake(work, "--cores", "2", "--configfile", CONFIG))


def test_killed_render_job_rerun_renders_only_missing_shards(tmp_path, reference, complete):
    work = _without(copy_run(complete, tmp_path / "work"), *DICTIONARY)  # the dictionary from scratch
    shards = all_shards(work)
    assert len(shards) >= 2, f"the kill test needs at least two shards, the tiny config has {shards}"
    proc = _start(work, "--cores", "1", "--configfile", CONFIG)

    def halfway():  # at least one shard written, and a render job busy with a missing one
        busy = {s for s in _rendering(work) if not (work / s).exists()}
        return busy if busy and _existing(work, shards) else set()

    busy = _kill_when(work, proc, "render_shard", extra=halfway)
    done = _existing(work, shards)
    missing = sorted(set(shards) - done)
    assert done and missing, (done, missing)
    for p in done:  # what is there is complete (written atomically)
        with open(work / p, "rb") as fh:
            assert fh.read(2) == b"PK"
    assert not (work / STORE).exists()

    ok(snakemake(work, "--unlock", "--configfile", CONFIG))
    plan = planned(work)
    # the missing shards; plus the one being rendered if it was written in the instant before the kill,
    # which Snakemake then still has marked incomplete (--rerun-incomplete from profiles/default)
    again = set(plan.get("render_shard", []))
    assert set(missing) <= again <= set(missing) | busy, (plan, missing, busy)
    assert len(plan.get("assemble_dictionary", [])) == 1, plan

    _rerun_after_kill(work)
    assert_same_store(store_bytes(work), reference)
    assert planned(work) == {}, "a second rerun should have nothing to do"


@pytest.mark.parametrize("damage", ["truncate", "garble"])
def test_corrupt_shard_is_detected_and_rerendered_never_assembled(tmp_path, reference, complete, damage):
    work = copy_run(complete, tmp_path / "work")
    assert planned(work) == {}, "the copy of a complete run should have nothing to do"
    bad = work / all_shards(work)[1]
    raw = bad.read_bytes()
    if damage == "truncate":
        bad.write_bytes(raw[: len(raw) // 2])
    else:  # same size, but not a zip any more (bit rot, a half-copied file...)
        bad.write_bytes(bytes(b ^ 0x5A for b in raw))
    # the changed shard is newer than the store: snakemake re-assembles, and the assembly refuses it
    plan = planned(work)
    assert "render_shard" not in plan and len(plan["assemble_dictionary"]) == 1, plan
    res = snakemake(work, "--cores", "2", "--configfile", CONFIG)
    out = res.stdout + res.stderr
    assert res.returncode != 0, out
    assert bad.name in out and "truncated or corrupt" in out, out
    # no store built from it (snakemake removed the old output before the job; the job wrote none)
    assert not (work / STORE).exists()
    assert not bad.exists(), "the bad shard should have been removed so that a rerun re-renders it"
    # the next run renders exactly that shard and ends with the store of an uninterrupted run
    plan = planned(work)
    assert plan["render_shard"] == [str(bad.relative_to(work))], plan
    ok(snakemake(work, "--cores", "2", "--configfile", CONFIG))
    assert_same_store(store_bytes(work), reference)


def test_killed_assembly_leaves_no_store_the_fit_accepts(tmp_path, reference, complete):
    work = _without(copy_run(complete, tmp_path / "work"), *ASSEMBLY)  # the dictionary's shards only
    proc = _start(work, "--cores", "1", "--configfile", CONFIG)
    _kill_when(work, proc, "assemble_dictionary")
    store = work / STORE
    with pytest.raises(DictionaryError):
        open_dictionary(store)
    for partial in store.parent.glob(f".{store.stem}.partial-*"):  # a temporary store, left by the kill
        with pytest.raises(DictionaryError):
            open_dictionary(partial)
    ok(snakemake(work, "--unlock", "--configfile", CONFIG))
    plan = planned(work)
    assert "render_shard" not in plan and len(plan["assemble_dictionary"]) == 1, plan
    ok(snakemake(work, "--cores", "2", "--configfile", CONFIG))
    assert_same_store(store_bytes(work), reference)
    assert open_dictionary(store).attrs["complete"] is True


def test_incomplete_store_is_refused_and_a_plain_rerun_rebuilds_it(tmp_path, reference, complete):
    """A store with complete=false at the final path (e.g. copied while being written, or left by a
    writer that is not atomic) is refused by open_dictionary; the workflow finds it before any job
    and a plain rerun (no --forcerun) assembles it again from the shards."""
    import zarr

    work = copy_run(complete, tmp_path / "work")
    assert planned(work) == {}, "the copy of a complete run should have nothing to do"
    store = work / STORE
    zarr.open_group(str(store), mode="r+").attrs["complete"] = False
    with pytest.raises(DictionaryError, match="incomplete"):
        open_dictionary(store)
    shutil.rmtree(store / "records")  # and half of it missing, as after an interrupted copy
    with pytest.raises(DictionaryError, match="incomplete"):
        open_dictionary(store)
    plan = planned(work)
    assert "render_shard" not in plan and len(plan["assemble_dictionary"]) == 1, plan
    out = ok(snakemake(work, "--cores", "2", "--configfile", CONFIG))
    assert "fails its integrity check" in out
    assert_same_store(store_bytes(work), reference)
    assert planned(work) == {}
