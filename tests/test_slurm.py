"""The workflow through a real (single-node, localhost) Slurm with ``--profile profiles/slurm``.

The cluster is started by tests/slurm/cluster.py (installing Debian's slurm-wlm and munge with apt-get
when missing and running as root; skipped with the reason otherwise) and stopped, by its pid files,
whatever happens. Runs the tiny 8-record config (tests/conftest.py) and compares the store bytes
with an uninterrupted local ``--cores 2`` run.
"""

from __future__ import annotations

import re
import subprocess

import pytest

from conftest import tiny_data
from slurm.cluster import Cluster, ClusterError, ClusterUnavailable
from slurm.harness import (CONFIG, SNAKEMAKE, STORE, all_shards, assert_same_store, copy_workflow, ok, planned,
                           reference_store, snakemake, store_bytes, wait_for)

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
    return snakemake(work, "--profile", "profiles/slurm", "--configfile", CONFIG, *FAST, *args,
                     timeout=timeout, env=cluster.env)


def test_slurm_run_matches_local_run(tmp_path, cluster, reference):
    work = copy_workflow(tmp_path / "work", tiny_data())
    out = ok(_profile_run(work, cluster))
    submitted = re.findall(r"submitted with SLURM jobid (\d+)", out)
    assert len(submitted) >= 3, out  # shards, assembly, plot: every job went through sbatch
    assert "Falling back to 'sacct'" not in out, out
    assert_same_store(store_bytes(work), reference)
    cluster.wait_queue_empty(timeout=60)


def test_scancelled_render_job_rerun_renders_only_missing(tmp_path, cluster, reference):
    work = copy_workflow(tmp_path / "work", tiny_data())
    shards = all_shards(work, cluster.env)
    log = (work / "first-run.log").open("w")
    proc = subprocess.Popen([SNAKEMAKE, "--profile", "profiles/slurm", "--configfile", CONFIG, *FAST], cwd=work,
                            env=cluster.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        def running_render_job():
            res = cluster.run("squeue", "-h", "-t", "RUNNING", "-o", "%i|%k", check=False)
            for line in res.stdout.splitlines():
                jobid, _, comment = line.partition("|")
                m = re.match(r"rule_render_shard_wildcards_(\d{5})", comment.strip())
                if m:
                    return jobid.strip(), m.group(1)
            return proc.poll() is not None and ("", "")

        jobid, shard = wait_for(running_render_job, 240, "a RUNNING render_shard job in squeue", interval=0.2)
        assert jobid, "the run ended before a render job could be cancelled:\n" + (work / "first-run.log").read_text()
        cluster.run("scancel", jobid)
        rc = proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        log.close()
    first = (work / "first-run.log").read_text()
    assert rc != 0 and "CANCELLED" in first, first[-4000:]
    cancelled = f"results/dictionary/shards/shard-{shard}.npz"
    assert not (work / cancelled).exists()
    assert not (work / STORE).exists()
    missing = {s for s in shards if not (work / s).exists()}
    again = set(planned(work, cluster.env).get("render_shard", []))
    assert again == missing and cancelled in again, (again, missing)

    ok(_profile_run(work, cluster))
    assert_same_store(store_bytes(work), reference)
    cluster.wait_queue_empty(timeout=60)
