"""The workflow through a real (single-node, localhost) Slurm with ``--profile profiles/slurm``.

The cluster is started by tests/slurm/cluster.py (installing Debian's slurm-wlm and munge with apt-get
when missing and running as root; skipped with the reason otherwise) and stopped, by its pid files,
whatever happens. Runs the tiny 8-record config (tests/conftest.py; 2 render shards, which the
profile submits as one Slurm array job) and compares the store bytes with an uninterrupted local
``--cores 2`` run; in a run to the store alone, cancels one task of a 4-shard array (not its first:
see docs/cluster.md) and checks that the rerun renders only what is missing.
"""

from __future__ import annotations

import re
import subprocess

import pytest
from conftest import tiny_data
from slurm.cluster import Cluster, ClusterError, ClusterUnavailable
from slurm.harness import (
    CONFIG,
    SNAKEMAKE,
    STORE,
    all_shards,
    assert_same_store,
    copy_workflow,
    ok,
    planned,
    reference_store,
    snakemake,
    store_bytes,
    wait_for,
)

pytestmark = [pytest.mark.slurm, pytest.mark.slow]

#: the profile's 10 s before the first status check, shortened for a quick test (MinJobAge is 300 s)
FAST = ("--slurm-init-seconds-before-status-checks", "2")


@pytest.fixture(scope="module")
def cluster():
    c = Cluster()
    try:
        c.start()
    except ClusterUnavailable as exc:
        pytest.skip(str(exc))
    except ClusterError as exc:
        pytest.fail(f"could not start the single-node Slurm cluster: {exc}", pytrace=False)
    try:
        yield c
    finally:
        c.stop()


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, bytes]:
    return reference_store(tmp_path_factory.mktemp("reference"), tiny_data())


def _profile_run(work, cluster, *args, timeout=300):
    return snakemake(
        work, "--profile", "profiles/slurm", "--configfile", CONFIG, *FAST, *args, timeout=timeout, env=cluster.env
    )


def _arrays(out: str) -> list[tuple[str, int]]:
    """(Slurm job id, number of tasks) of every array job the plugin reports having submitted."""
    return [
        (m.group(1), int(m.group(3)) - int(m.group(2)) + 1)
        for m in re.finditer(
            r"Submitted array job with Snakemake IDs [\d,]+ and SLURM job ID (\d+)\. The individual task IDs are "
            r"(\d+)-(\d+)",
            out,
        )
    ]


def test_slurm_run_matches_local_run(tmp_path, cluster, reference):
    work = copy_workflow(tmp_path / "work", tiny_data())
    shards = all_shards(work, cluster.env)
    out = ok(_profile_run(work, cluster))
    arrays = _arrays(out)
    assert len(shards) >= 2 and len(arrays) == 1 and arrays[0][1] == len(shards), out  # one array, a task a shard
    submitted = re.findall(r"submitted with SLURM jobid (\d+)", out)
    assert len(submitted) >= 2, out  # the assembly and the plot went through sbatch as single jobs
    assert "Falling back to 'sacct'" not in out, out
    assert_same_store(store_bytes(work), reference)
    cluster.wait_queue_empty(timeout=60)


def _array_shards(out: str) -> list[str]:
    """The shard of every task of the first array job the run submitted, in task order (task 1 first),
    from the jobs Snakemake printed and the array's Snakemake IDs."""
    outputs = {
        int(m.group(2)): m.group(1)
        for m in re.finditer(
            r"rule render_shard:\n(?:    input: .*\n)?    output: (\S+)\n(?:    .*\n)*?    jobid: (\d+)\n", out
        )
    }
    ids = re.search(r"Submitted array job with Snakemake IDs ([\d,]+)", out).group(1).split(",")
    return [outputs[int(i)] for i in ids]


def test_scancelled_array_task_rerun_renders_only_missing(tmp_path, cluster, reference):
    # one path set a shard (4 shards): a cancelled task may take the first task's shard with it (plugin
    # issue #447: every task's Snakemake removes the first job's output when it fails), so only with
    # more than two shards does a shard that must survive remain; the store's bytes do not depend on
    # the shard size. Both runs make the store only: what runs after it (the plot, the robustness study)
    # goes through Slurm in test_slurm_run_matches_local_run
    work = copy_workflow(tmp_path / "work", tiny_data(shard_size=1))
    shards = all_shards(work, cluster.env)
    log = (work / "first-run.log").open("w")
    proc = subprocess.Popen(
        [SNAKEMAKE, STORE.as_posix(), "--profile", "profiles/slurm", "--configfile", CONFIG, *FAST],
        cwd=work,
        env=cluster.env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:

        def running_render_task():
            res = cluster.run("squeue", "-h", "-t", "RUNNING", "-o", "%i|%k", check=False)
            for line in res.stdout.splitlines():
                jobid, _, comment = line.partition("|")
                m = re.fullmatch(r"(\d+)_(\d+)", jobid.strip())
                # not the array's first task: every task's Snakemake also waits for the first task's
                # shard (snakemake-executor-plugin-slurm issue #447), so cancelling that one fails them all
                if m and int(m.group(2)) > 1 and comment.strip().startswith("rule_render_shard"):
                    return jobid.strip()
            return proc.poll() is not None and ""

        jobid = wait_for(
            running_render_task, 240, "a RUNNING render_shard array task (not the first) in squeue", interval=0.1
        )
        assert jobid, "the run ended before a render task could be cancelled:\n" + (work / "first-run.log").read_text()
        cluster.run("scancel", jobid)
        rc = proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        log.close()
    first = (work / "first-run.log").read_text()
    assert _arrays(first), first[-4000:]  # the shards went in as an array job
    assert rc != 0 and "CANCELLED" in first, first[-4000:]
    task_shards = _array_shards(first)
    cancelled, first_task = task_shards[int(jobid.split("_")[1]) - 1], task_shards[0]
    assert not (work / cancelled).exists()
    assert not (work / STORE).exists()
    missing = {s for s in shards if not (work / s).exists()}
    again = set(planned(work, cluster.env).get("render_shard", []))
    assert len(shards) >= 4, shards
    # the cancelled task's shard is gone, and at most the first task's with it (#447)
    assert cancelled in missing and missing <= {cancelled, first_task}, (cancelled, first_task, missing)
    assert again == missing, (again, missing)

    out = ok(_profile_run(work, cluster, STORE.as_posix()))
    # only the missing shards were rendered again: as one array of that many tasks, or a single job
    arrays = _arrays(out)
    singles = len(re.findall(r"rule_render_shard", out)) if not arrays else 0
    assert sum(n for _, n in arrays) == len(missing) or (len(missing) == 1 and singles), out
    assert_same_store(store_bytes(work), reference)
    cluster.wait_queue_empty(timeout=60)
