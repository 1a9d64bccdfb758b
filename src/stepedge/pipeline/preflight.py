"""What a planned run checks before its first job besides the configuration: the machine (a CUDA variant
needs a GPU), the inputs other runs made (a previous ``table1.json``), what ``results/`` already holds
(another configuration's materials, a dictionary from another setup, a deleted store) and what the run
will cost.

The Snakefile (through :func:`stepedge.pipeline.workflow.plan_or_exit`) and ``stepedge check-config`` call
the same functions, so that both give the workflow's verdict. Nothing here imports Snakemake.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stepedge.config import Config, ConfigError, band_names
from stepedge.formats.results_json import read_results_json
from stepedge.formats.setup_stamp import read_setup_stamp, recorded_digest, write_setup_stamp
from stepedge.render.derivatives import difference_sides
from stepedge.render.fastpath import events_per_path
from stepedge.render.setup import stack_interfaces
from stepedge.render.volpath import band_groups

if TYPE_CHECKING:
    from stepedge.pipeline.workflow import Plan

__all__ = [
    "SETUP_STAMP",
    "STORE_CONSUMERS",
    "RunCost",
    "run_cost",
    "derivative_trace_factor",
    "cost_report",
    "check_profiles_show_a_step",
    "check_planning_table1",
    "cuda_problem",
    "check_results_belong",
    "check_dictionary_setup",
    "rebuild_missing_store",
]

SETUP_STAMP = "results/dictionary/setup.json"
STORE = "results/dictionary/dictionary.zarr"
#: One output of every rule that reads the dictionary store (globs under the workflow's directory).
STORE_CONSUMERS = (
    "results/dictionary/fig7_dictionary.png",
    "results/fit/measurement.json",
    "results/materials/*/fit.json",
    "results/table1.csv",
    "results/planning/plan.json",
)
#: Measured costs on this project's machine (docs/speed.md; the render jobs' runtime resources are
#: sized with wider margins in stepedge.pipeline.workflow): the fast renderer's path events
#: (:func:`stepedge.render.fastpath.events_per_path`) per CPU-second, from config/paper.yaml's 836 path
#: sets of 360,448 paths in 0.229 CPU-hours with single-scattering interfaces (0.216 and 0.242 in two
#: runs); the factor the energy-conserving rough interfaces add (0.280 and 0.311 CPU-hours in the same
#: runs, `bench_fastpath.py --sections dictionary [--interfaces single_scattering]`); a render job's
#: start on an empty kernel cache (CPU seconds); stock volpath's paths per second and thread (README,
#: "Speed").
FAST_EVENTS_PER_CPU_SECOND = 2.79e7
ROUGH_WALK_FACTOR = 1.29
JOB_START_SECONDS = 1.7
VOLPATH_PATHS_PER_SECOND = 54_494.0


# ------------------------------------------------------------------------------------------------ cost


@dataclass(frozen=True)
class RunCost:
    """A whole run's expected cost: its jobs (the render jobs among them) and the core-hours of rendering
    the dictionary, ``per_set_s`` the mean core-seconds of one path set (fast) or one record (volpath)."""

    jobs: int
    render_jobs: int
    core_hours: float
    per_set_s: float
    unit: str


def derivative_trace_factor(config: Config) -> float:
    """How many path sets' tracing one path set of the fast renderer costs with the record derivatives
    of ``setup.uncertainty`` (:mod:`stepedge.render.derivatives`): 1 for the records, plus, for every
    geometric parameter rendered, its difference's sides (two, one where it is one-sided) traced on
    ``derivative_passes`` of the ``render.passes``. The albedos' derivatives trace nothing."""
    setup, passes = config.setup, config.render.passes
    share = setup.uncertainty.geometric_passes(passes) / passes
    sides = sum(
        sum(1 for d in difference_sides(setup, name) if d != 0.0) for name in setup.uncertainty.rendered_geometric()
    )
    return 1.0 + sides * share


def run_cost(plan: Plan) -> RunCost:
    """The expected cost of ``plan`` run from nothing (:class:`RunCost`): the dictionary's rendering from
    the renderer's measured throughput (with the record derivatives' traces,
    :func:`derivative_trace_factor`), and the jobs of every rule of the default target."""
    config = plan.config
    g, r = config.grid, config.render
    if r.integrator == "fast":  # one path set per (t, g, mu) serves the whole alpha axis
        walk = any(itf.walk for itf in stack_interfaces(config.setup, 1.0))
        seconds = (
            (ROUGH_WALK_FACTOR if walk else 1.0)
            * derivative_trace_factor(config)
            * len(g.g)
            * sum(
                r.paths_per_set * events_per_path(mu * t, r.max_depth) / FAST_EVENTS_PER_CPU_SECOND
                for t in g.t_mm
                for mu in g.mu_per_mm
            )
        )
        units, unit = len(g.t_mm) * len(g.g) * len(g.mu_per_mm), "path set"
    else:
        per_record = r.spp * config.setup.record.pixels * len(band_groups(len(config.bands)))
        seconds = g.size * per_record / VOLPATH_PATHS_PER_SECOND
        units, unit = g.size, "record"
    seconds += JOB_START_SECONDS * len(plan.shard_paths)
    materials = len(plan.materials)
    jobs = (
        len(plan.shard_paths)
        + 2  # assembly, the dictionary's figure
        + (1 if plan.calibration_files else 0)
        + (3 * materials + 2 if materials else 0)  # profiles, fit, render-back each; global fit, tables
        + len(config.robustness.t_mm)
        + 2  # robustness analysis, all
    )
    return RunCost(
        jobs=jobs,
        render_jobs=len(plan.shard_paths),
        core_hours=seconds / 3600,
        per_set_s=seconds / max(units, 1),
        unit=unit,
    )


def _duration(hours: float) -> str:
    """``about 3 min``, ``about 2.5 h``."""
    if hours < 1:
        return f"about {max(hours * 60, 1):.0f} min"
    return f"about {hours:.2g} h" if hours < 10 else f"about {hours:,.0f} h"


def cost_report(plan: Plan) -> tuple[str, list[str]]:
    """The line saying what ``plan`` costs, and warnings when it is above ``cost.warn_core_hours`` or
    ``cost.warn_jobs``."""
    cost = run_cost(plan)
    cores = os.cpu_count() or 1
    limit = float(plan.config.raw["cost"]["warn_core_hours"])
    max_jobs = int(plan.config.raw["cost"]["warn_jobs"])
    line = (
        f"expected cost from nothing: {cost.jobs} jobs ({cost.render_jobs} render jobs), about "
        f"{cost.core_hours:.3g} core-hours of rendering ({plan.config.grid.size} records, "
        f"{cost.per_set_s:.3g} core-seconds per {cost.unit} with render.integrator {plan.config.render.integrator}), "
        f"{_duration(cost.core_hours / cores)} on this machine's {cores} cores"
    )
    warnings = []
    if cost.core_hours > limit:
        warnings.append(
            f"the dictionary takes about {cost.core_hours:.3g} core-hours ({cost.core_hours / cores:.3g} "
            f"hours on this machine's {cores} cores), above cost.warn_core_hours {limit:g}: check grid "
            "and render (paths_per_set, spp) first, run it on a cluster (docs/cluster.md), or raise "
            "cost.warn_core_hours"
        )
    if cost.jobs > max_jobs:
        warnings.append(
            f"the run has {cost.jobs} jobs ({cost.render_jobs} render jobs of render.shard_size "
            f"{plan.config.render.shard_size}), above cost.warn_jobs {max_jobs}: check grid first, raise "
            "render.shard_size (fewer, longer render jobs; the records do not change), or raise cost.warn_jobs"
        )
    return line, warnings


# ------------------------------------------------------------------------------------------- inputs


def check_profiles_show_a_step(sheet: Path, rows: Sequence[Any], profiles: Sequence[Any]) -> list[str]:
    """User-given profiles without a usable step (:attr:`stepedge.capture.profile.CheckedProfile.no_step`):
    a material none of whose profiles shows one is refused (there is nothing to fit); otherwise each such
    profile gets a warning (a thick, opaque sample may be flat). Returns the warnings."""
    by_material: dict[str, list[tuple[Any, Any]]] = {}
    for row, profile in zip(rows, profiles):
        by_material.setdefault(row.material, []).append((row, profile))
    notes = []
    for material, pairs in by_material.items():
        flat = [(row, p) for row, p in pairs if p.no_step]
        if flat and len(flat) == len(pairs):
            row, p = flat[0]
            lines = ", ".join(str(r.line) for r, _ in flat)
            raise ConfigError(
                f"{sheet}: {material}: no profile shows a step (rows {lines}): row {row.line}: {row.path}: "
                f"{p.no_step}; check the files, or remove {material} from materials"
            )
        notes += [f"{sheet}: row {row.line}: {row.path}: {p.no_step}; it adds nothing to the fit" for row, p in flat]
    return notes


def check_planning_table1(config: Config) -> None:
    """``planning.source: table1``: the previous results, when they exist already, are a results JSON
    (``results/table1.json``, not the CSV) of this configuration's bands. A missing one may be this
    workflow's own Table 1, made before the plan."""
    st = config.planning
    if st.source != "table1":
        return
    path = Path(st.table1)
    if not path.exists():
        return
    if path.is_dir():
        raise ConfigError(f"planning.table1: {path} is a directory; give the table1.json of a previous run")
    try:
        result = read_results_json(path)
    except ValueError as exc:
        csv = path.suffix.lower() in (".csv", ".tsv", ".md")
        raise ConfigError(
            f"planning.table1: {path} is not the results JSON of a run"
            f"{' (a table: the plan needs the intervals of table1.json)' if csv else ''}: "
            f"{str(exc).splitlines()[0]}; give results/table1.json of a previous run"
        ) from None
    have = sorted({f.channel for f in result.constrained})
    other = [c for c in have if c not in band_names(config.bands)]
    if other:
        raise ConfigError(
            f"planning.table1: {path} holds channels {have}, of which {other} are not bands of this "
            f"configuration (bands: {list(band_names(config.bands))}): plan with the bands the results were "
            "measured in, or with planning.source: ranges"
        )


def cuda_problem(variant: str) -> str | None:
    """Why a CUDA ``variant`` cannot run on this machine (no driver, or no GPU), or None (any other
    variant, or a visible GPU). Asks the CUDA driver itself, as Dr.Jit does, without loading Mitsuba."""
    if not variant.startswith("cuda"):
        return None
    try:
        lib = ctypes.CDLL("libcuda.so.1")
    except OSError:
        return "no CUDA driver (libcuda.so.1) on this machine"
    count = ctypes.c_int(0)
    if lib.cuInit(0) != 0 or lib.cuDeviceGetCount(ctypes.byref(count)) != 0 or count.value < 1:
        return "the CUDA driver finds no GPU on this machine"
    return None


# ------------------------------------------------------------------------------------------ results/


def check_results_belong(plan: Plan, root: str | Path = ".") -> None:
    """Refuse a measurement whose ``results/materials/`` holds materials this configuration does not
    measure: another configuration's results would stand beside its own (and its Table 1 would look
    like theirs)."""
    if not plan.materials:
        return
    base = Path(root) / "results" / "materials"
    if not base.is_dir():
        return
    foreign = sorted(
        d.name
        for d in base.iterdir()
        if d.is_dir() and d.name not in plan.materials and any((d / f).exists() for f in ("fit.json", "profiles.csv"))
    )
    if foreign:
        listed = " ".join(f"results/materials/{m}" for m in foreign)
        raise ConfigError(
            f"results/materials/ holds results of {foreign}, which this configuration does not measure "
            f"(materials: {list(plan.materials)}): they come from another configuration, and this run would "
            f"mix the two in one results/. Run this configuration in a directory of its own (snakemake "
            f"--directory DIR), or remove them (rm -r {listed})"
        )


def _expected_digest(plan: Plan, root: Path) -> str | None:
    """The setup digest this plan's shards and store must record; None when it depends on a calibration
    not made yet."""
    if plan.config.albedo_source != "calibration":
        return plan.digest
    from stepedge.pipeline.common import effective_config
    from stepedge.render.dictionary import setup_digest

    calibration = root / "results" / "calibration" / "calibration.json"
    if not calibration.is_file():
        return None
    try:
        return setup_digest(effective_config(plan.params("setup", "grid", "render"), calibration))
    except (ValueError, OSError, KeyError):
        return None  # the calibration is remade, and the shards with it


def check_dictionary_setup(plan: Plan, root: str | Path = ".") -> list[str]:
    """Have a dictionary rendered for another setup (shards or store recording another setup digest, e.g.
    another seed or gel, or copied from elsewhere) rendered again. The setup stamp (:data:`SETUP_STAMP`) is
    an input of every render job that no rule makes: this process writes it. For shards of another setup
    it is written anew, newer than every shard, so that every shard, the store and what uses them are
    redone; a store alone of another setup is dated back and assembled again. A stamp that is missing
    (a new workflow, or one from before the stamp), or of another setup while the shards are this one's,
    is written as old as the oldest shard, so that nothing reruns. Returns the messages to print."""
    root = Path(root)
    stamp = root / SETUP_STAMP
    expected = _expected_digest(plan, root)
    present = [p for p in (root / s for s in (*plan.shard_paths, STORE)) if p.exists()]
    foreign = []
    if expected is not None:
        foreign = [(p, d) for p in present if (d := recorded_digest(p)) is not None and d != expected]
    stamped = read_setup_stamp(stamp) if stamp.exists() else None
    if foreign and all(p.name == Path(STORE).name for p, _ in foreign):  # the shards are sound
        for p in (root / STORE / ".snakemake_timestamp", root / STORE):
            if p.exists():
                os.utime(p, (0, 0), follow_symlinks=False)
        return [
            f"{STORE} was assembled for another setup (setup digest {foreign[0][1][:12]}, this configuration's "
            f"{str(expected)[:12]}): it is assembled again from the shards, and everything made from it redone"
        ]
    if foreign:
        p, d = foreign[0]
        more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
        write_setup_stamp(stamp, plan.digest)  # newer than every shard: all are rendered again
        return [
            f"{p.relative_to(root)}{more} was rendered for another setup (setup digest {d[:12]}, this "
            f"configuration's {str(expected)[:12]}): the dictionary is rendered again, and everything made "
            "from it redone"
        ]
    if stamped == plan.digest:
        return []
    redo = stamp.exists() and expected is None  # of another setup, and the shards cannot be judged yet
    write_setup_stamp(stamp, plan.digest)
    if present and not redo:  # the shards are this setup's: the stamp reruns nothing
        oldest = min(p.stat().st_mtime_ns for p in present)
        os.utime(stamp, ns=(oldest, oldest))
    return []


def rebuild_missing_store(root: str | Path = ".") -> list[str]:
    """A dictionary store that is missing while results made from it remain is assembled again: Snakemake
    makes a missing intermediate only for a job that has to run, so the outputs of the rules that read
    the store (:data:`STORE_CONSUMERS`) are dated back to the epoch, and are redone after it. Returns
    the dated files."""
    root = Path(root)
    if (root / STORE).exists():
        return []
    dated = sorted(str(p.relative_to(root)) for pattern in STORE_CONSUMERS for p in root.glob(pattern) if p.is_file())
    for rel in dated:
        os.utime(root / rel, (0, 0))
    return dated
