"""Planning helpers for the Snakemake rules, kept here (not in the rule files) so they are tested.

Nothing here imports Snakemake: the rule files call :func:`plan_or_exit` on the loaded ``config``
and rule scripts call :func:`run_logged` with the ``snakemake`` object they are given.
"""

from __future__ import annotations

import contextlib
import logging
import math
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from stepedge.config import Config, ConfigError, load_config
from stepedge.dictionary import n_shards, setup_digest

__all__ = ["Plan", "make_plan", "plan_or_exit", "run_logged", "PATHS_PER_SECOND_PER_THREAD"]

#: Measured throughput of stock volpath on this kind of machine (paths/s per thread, moderate record);
#: used only to size the ``runtime`` resource of render jobs.
PATHS_PER_SECOND_PER_THREAD = 40_000.0


@dataclass(frozen=True)
class Plan:
    config: Config
    digest: str
    shard_paths: tuple[str, ...]
    render_threads: int
    render_mem_mb: int
    render_runtime_min: int
    assemble_mem_mb: int


def make_plan(data: Mapping[str, Any]) -> Plan:
    """Validate the configuration and derive what the rules need (raises ConfigError)."""
    config = load_config(data)
    shards = tuple(f"results/dictionary/shards/shard-{i:05d}.npz" for i in range(n_shards(config)))
    r = config.render
    lanes = config.setup.record.pixels * r.spp_per_pass
    # Dr.Jit keeps a few dozen 4-byte values per lane alive during a volpath pass.
    render_mem_mb = int(1000 + lanes * 400 / 1e6)
    paths = r.shard_size * r.spp * config.setup.record.pixels
    runtime_min = max(5, math.ceil(3 * paths / (PATHS_PER_SECOND_PER_THREAD * r.threads) / 60))
    store_mb = config.grid.size * 3 * config.setup.record.pixels * 4 * 2 / 1e6
    return Plan(config=config, digest=setup_digest(config), shard_paths=shards, render_threads=r.threads,
                render_mem_mb=render_mem_mb, render_runtime_min=runtime_min,
                assemble_mem_mb=int(1000 + 3 * store_mb))


def plan_or_exit(data: Mapping[str, Any]) -> Plan:
    """:func:`make_plan`, or stop the workflow before any job with the configuration error."""
    try:
        plan = make_plan(data)
    except ConfigError as exc:
        print(f"stepedge: configuration error: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
    g = plan.config.grid
    print(f"stepedge: dictionary of {g.size} records (t {len(g.t_mm)} x g {len(g.g)} x mu {len(g.mu_per_mm)} "
          f"x alpha {len(g.alpha)}) in {len(plan.shard_paths)} shards, setup digest {plan.digest[:12]}",
          file=sys.stderr)
    return plan


def run_logged(snakemake: Any, func: Callable[[], None]) -> None:
    """Run a rule's library call with Python logging and any traceback going to the rule's log."""
    log_path = Path(str(snakemake.log[0]))
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "w") as fh, contextlib.redirect_stdout(fh):
        handler = logging.StreamHandler(fh)
        logging.basicConfig(level=logging.INFO, handlers=[handler], force=True)
        try:
            func()
        except Exception:
            traceback.print_exc(file=fh)
            fh.flush()
            exc = sys.exc_info()[1]
            print(f"stepedge: {type(exc).__name__}: {exc} (log: {log_path})", file=sys.stderr)
            raise
