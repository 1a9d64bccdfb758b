"""Planning helpers for the Snakemake rules, kept here (not in the rule files) so they are tested.

Nothing here imports Snakemake: the rule files call :func:`plan_or_exit` on the loaded ``config``
and rule scripts call :func:`stepedge.pipeline.stage.run_stage` with the ``snakemake`` object they are given.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import stepedge
from stepedge.config import (
    DEFAULT_BANDS,
    Config,
    ConfigError,
    band_names,
    check_band_usage,
    load_config,
    uses_calibration,
)
from stepedge.formats.reflector_response import read_reflector_response
from stepedge.formats.sheets import load_calibration_sheet, load_profile_sheet, load_sample_sheet
from stepedge.formats.store import store_problem
from stepedge.io import import_closure, source_hash
from stepedge.pipeline.chart import check_chart_inputs
from stepedge.pipeline.preflight import (
    check_dictionary_setup,
    check_planning_table1,
    check_profiles_show_a_step,
    check_results_belong,
    cost_report,
    cuda_problem,
    rebuild_missing_store,
)
from stepedge.provenance import NEUTRAL_KEYS, content_sha256, record_command
from stepedge.render.bare_print import (
    InAirResponse,
    in_air_response,
    resolve_reflector,
    response_key,
)
from stepedge.render.dictionary import n_shards, setup_digest
from stepedge.render.fastpath import events_per_path
from stepedge.render.volpath import band_groups

__all__ = [
    "code_version",
    "CALIBRATION_JSON",
    "FLAT_FIELD_NPZ",
    "STORE",
    "REFLECTOR_RESPONSE",
    "CHART_TABLE",
    "CHART_FIT",
    "needs_reflector_response",
    "cached_reflector_response",
    "Plan",
    "make_plan",
    "check_plan",
    "plan_or_exit",
    "check_config_files",
    "check_config_files_or_exit",
    "mark_store_for_rebuild",
    "retire_stale_outputs",
    "PROVENANCE_ROLES",
    "PATHS_PER_SECOND_PER_THREAD",
    "FAST_EVENTS_PER_SECOND_PER_THREAD",
    "fast_events_per_path",
    "robustness_runtime_min",
]

#: Measured throughput of stock volpath on this kind of machine (paths/s per thread, moderate record);
#: used only to size the ``runtime`` resource of render jobs.
PATHS_PER_SECOND_PER_THREAD = 40_000.0

#: Measured throughput of the fast renderer (stepedge.render.fastpath, llvm_ad_rgb, this machine): path events
#: (scatterings plus surface interactions) per second and thread; sizes its render jobs' runtime.
FAST_EVENTS_PER_SECOND_PER_THREAD = 5.0e6


#: Mean events of one fast-renderer path for optical thickness mu*t (see stepedge.render.fastpath).
fast_events_per_path = events_per_path


def robustness_runtime_min(config: Config, t_mm: float) -> int:
    """Runtime resource (minutes, 3x margin) of the robustness study's render job of one thickness: one
    path set per mu for the base, the reflector-roughness row's own base and every perturbed stack."""
    st, render = config.robustness, config.render
    stacks = 1 + sum(
        2
        for q in st.perturbed
        if q in ("gel_thickness", "gel_ior", "sample_thickness", "sample_roughness", "reflector_roughness")
    )
    if "reflector_roughness" in st.perturbed and st.reflector_roughness_base is not None:
        stacks += 1
    seconds = 0.0
    for mu in st.mu_per_mm:
        ev = fast_events_per_path(mu * (t_mm + 0.05), render.max_depth)
        seconds += stacks * (st.paths_per_set * ev / FAST_EVENTS_PER_SECOND_PER_THREAD + 0.15 * st.passes)
    return max(5, math.ceil((3 * seconds / max(render.threads, 1) + 60) / 60))


#: The roles of the input files whose SHA-256 the results carry (:attr:`Plan.provenance_inputs`).
PROVENANCE_ROLES = (
    "sample_sheet",
    "captures",
    "profiles",
    "calibration_sheet",
    "colour_checker",
    "flat_field",
    "reflector",
    "chart",
)

CALIBRATION_JSON = "results/calibration/calibration.json"
FLAT_FIELD_NPZ = "results/calibration/flat_field.npz"
STORE = "results/dictionary/dictionary.zarr"
REFLECTOR_RESPONSE = "results/dictionary/reflector_response.json"
CHART_TABLE = "results/dictionary/chart_table.json"
CHART_FIT = "results/fit/chart.json"


def needs_reflector_response(config: Config) -> bool:
    """Whether the dictionary's base albedos are solved from measured ones through the bare print's
    response in air: a glossy print (roughness > 0) whose albedos mean the measured reflectance factor."""
    refl = config.setup.reflector
    return refl.glossy and refl.albedo_meaning == "measured"


def cached_reflector_response(config: Config, path: str | Path = REFLECTOR_RESPONSE) -> InAirResponse:
    """The bare print's response in air for this setup: the ``reflector_response`` rule's file when it is
    this setup's (same key), else rendered here (a few seconds)."""
    p = Path(path)
    if p.is_file():
        try:
            response = read_reflector_response(p)
        except ValueError:
            response = None
        if response is not None and response.key == response_key(config.setup, config.render):
            return response
    return in_air_response(config.setup, config.render)


@dataclass(frozen=True)
class Plan:
    config: Config
    digest: str
    shard_paths: tuple[str, ...]
    render_threads: int
    render_mem_mb: int
    render_runtime_min: int
    assemble_mem_mb: int
    calibration_files: dict[str, str | list[str]]
    material_files: dict[str, tuple[str, ...]]
    warnings: tuple[str, ...] = ()
    #: the colour chart's sheet and captures (none without ``chart_sheet``)
    chart_files: tuple[str, ...] = ()

    @property
    def materials(self) -> tuple[str, ...]:
        """Materials the sample sheet has rows for, in config order."""
        return tuple(m for m in self.config.materials if m in self.material_files)

    def params(self, *sections: str) -> dict[str, Any]:
        """The configuration a rule needs: only ``sections``, so that a change elsewhere in the config does
        not rerun the rule. The sheets are left out unless listed (``"samples"``, ``"calibration_sheet"``),
        except that the calibration sheet goes with the setup when the reflector albedos come from the
        calibration (``albedo_source: calibration``): only then does it determine the records."""
        raw = self.config.raw
        sheet = raw["calibration_sheet"]
        own_bands = band_names(self.config.bands) != DEFAULT_BANDS
        # the reflector section, which other bands take everywhere, names the calibration its albedos come from
        needs_sheet = "calibration_sheet" in sections or (
            self.config.albedo_source == "calibration"
            and (own_bands or any(k.split(".")[0] == "setup" for k in sections))
        )
        out: dict[str, Any] = {"samples": None, "calibration_sheet": sheet if needs_sheet else None}
        if own_bands:  # the bands, and one reflector albedo per band, go
            out["bands"] = raw["bands"]  # everywhere (they set the channels of every file)
            out["setup"] = {"reflector": raw["setup"]["reflector"]}
        for key in sections:
            if key == "calibration_sheet":
                continue
            if "." in key:
                top, sub = key.split(".", 1)
                out.setdefault(top, {})[sub] = raw[top][sub]
            else:
                out[key] = raw.get(key)  # chart_sheet is absent without a chart
        return out

    @property
    def provenance_config(self) -> dict[str, Any]:
        """The configuration the results' provenance records: all of it but the keys that change no result
        (:data:`stepedge.provenance.NEUTRAL_KEYS`), so that changing them reruns nothing."""
        return {k: v for k, v in self.config.raw.items() if k not in NEUTRAL_KEYS}

    @property
    def default_targets(self) -> list[str]:
        """What `snakemake` builds by default: the dictionary, and the measurement when there are samples."""
        targets = [
            "results/dictionary/dictionary.zarr",
            "results/dictionary/fig7_dictionary.png",
            "results/robustness/fig11_robustness.png",
            "results/robustness/ranking.md",
            "results/robustness/advice.md",
        ]
        if self.calibration_files:
            targets += ["results/calibration/calibration.json"]
        if self.config.chart_sheet_path is not None:
            targets += [CHART_TABLE]
        if self.materials:
            targets += ["results/table1.csv"]
            targets += [
                f"results/materials/{m}/{name}"
                for m in self.materials
                for name in ("fig9_best_fit.png", "fig10_distance_maps.png", "fig4_render_back.png")
            ]
        return targets

    @property
    def spectral_outputs(self) -> dict[str, str]:
        """The tables rule's spectral exports: ``media_spectral_xml`` when every band has its
        ``wavelength_nm``, else none."""
        if all(b.wavelength_nm is not None for b in self.config.bands):
            return {"media_spectral_xml": "results/mitsuba/media_spectral.xml"}
        return {}

    @property
    def provenance_inputs(self) -> dict[str, Any]:
        """Every input file a measurement is made from, by role (:data:`PROVENANCE_ROLES`): the sample
        sheet, its captures (raw input) or profile files, and the calibration sheet and its raw files where
        the measurement uses the calibration (raw captures, or ``albedo_source: calibration``)."""
        out: dict[str, Any] = {}
        if self.material_files:
            out["sample_sheet"] = sorted({files[0] for files in self.material_files.values()})
            role = "profiles" if self.config.sample_input == "profiles" else "captures"
            out[role] = [p for m in self.materials for p in self.material_files[m][1:]]
        if self.calibration_files and uses_calibration(self.config):
            out.update({("calibration_sheet" if k == "sheet" else k): v for k, v in self.calibration_files.items()})
        if self.chart_files and self.material_files:
            out["chart"] = list(self.chart_files)
        return out

    @property
    def fit_mem_mb(self) -> int:
        """The fit holds the dictionary and its gradients in float64, plus a few products of that size."""
        values = self.config.grid.size * len(self.config.bands) * self.config.setup.record.pixels
        return int(1000 + 6 * values * 8 / 1e6)

    @property
    def dictionary_calibration(self) -> list[str]:
        """The calibration the dictionary depends on (empty when its albedos come from the config)."""
        return [CALIBRATION_JSON] if self.config.albedo_source == "calibration" else []

    @property
    def blur_calibration(self) -> list[str]:
        """The calibration whose measured line spread the fit blurs the records with (``fit.blur.mode:
        measured`` with raw captures); empty otherwise (profile input has no capture to measure it on)."""
        measured = self.config.fit.blur.mode == "measured" and self.config.sample_input == "raw"
        return [CALIBRATION_JSON] if measured and self.config.calibration_sheet_path is not None else []

    @property
    def dictionary_reflector(self) -> list[str]:
        """The bare print's response in air the dictionary's base albedos are solved through (empty for a
        Lambertian print or a base given: then the base is the value given)."""
        return [REFLECTOR_RESPONSE] if needs_reflector_response(self.config) else []

    @property
    def calibration_reflector(self) -> dict[str, Any] | None:
        """Params of the calibration rule: the reflector section when the dictionary takes its albedos from
        the calibration (which then records the base albedos solved from them too), else None."""
        if self.config.albedo_source != "calibration":
            return None
        return dict(self.config.raw["setup"]["reflector"])

    @property
    def calibration_response(self) -> list[str]:
        """The calibration rule's response input: the bare print's response in air when it solves the base
        albedos from the calibrated ones (and refuses one beyond the model's reach, before any render)."""
        return self.dictionary_reflector if self.config.albedo_source == "calibration" else []

    @property
    def profile_calibration(self) -> dict[str, str]:
        if self.config.sample_input == "raw":
            return {"calibration": CALIBRATION_JSON, "flat_field": FLAT_FIELD_NPZ}
        return {}

    def material_content(self, wildcards: Any) -> str:
        """Params function of the per-material profile rule: the SHA-256 of its sheet's and captures' (or
        profile files') bytes, so that a file replaced by other content reruns the rule whatever its time."""
        return content_sha256(self.material_files[wildcards.material])

    @property
    def calibration_content(self) -> str:
        """The calibration rule's counterpart of :meth:`material_content`: its sheet's and raw files' bytes."""
        files = [p for v in self.calibration_files.values() for p in ([v] if isinstance(v, str) else v)]
        return content_sha256(files)

    def chart_fit_inputs(self, wildcards: Any = None) -> dict[str, Any]:
        """Input function of the chart fit: the chart's sheet and captures, and for raw captures the edges'
        calibration and flat field (``chart_calibration``, ``flat_field``)."""
        out: dict[str, Any] = {"chart_files": list(self.chart_files)}
        if self.config.sample_input == "raw" and self.calibration_files:
            out["chart_calibration"] = CALIBRATION_JSON
            if "flat_field" in self.calibration_files:
                out["flat_field"] = FLAT_FIELD_NPZ
        return out

    @property
    def chart_tables_input(self) -> dict[str, str]:
        """The tables rule's chart fit: ``chart_fit`` when a chart is configured and there are materials."""
        return {"chart_fit": CHART_FIT} if self.chart_files and self.materials else {}

    def material_inputs(self, wildcards: Any) -> dict[str, Any]:
        """Input function of the per-material profile rule: its captures and the calibration."""
        return {"captures": list(self.material_files[wildcards.material]), **self.profile_calibration}

    def planning_inputs(self, wildcards: Any = None) -> dict[str, Any]:
        """Input function of the planning rule: the calibration the setup's albedos come from, the
        dictionary store (``planning.records: dictionary``), the previous results (``planning.source:
        table1``) and the robustness study's advice (``planning.robustness``)."""
        st = self.config.planning
        out: dict[str, Any] = {"calibration": self.dictionary_calibration, "reflector": self.dictionary_reflector}
        if st.records == "dictionary":
            out["store"] = [STORE]
        if st.source == "table1":
            out["table1"] = [st.table1]
        if st.robustness:
            out["advice"] = ["results/robustness/advice.json"]
        return out

    @property
    def robustness_thicknesses(self) -> list[str]:
        """The labels of the robustness study's thicknesses (the render rule's wildcard values)."""
        st = self.config.robustness
        return [st.thickness_label(t) for t in st.t_mm]

    def robustness_runtime(self, wildcards: Any) -> int:
        """Resource function of the robustness render rule: its runtime in minutes."""
        return robustness_runtime_min(self.config, self.config.robustness.thickness_of(wildcards.thickness))


def check_sheet_covers(sheet: Path, rows: Sequence[Any], materials: Sequence[str]) -> None:
    """Every configured material has rows in the sample sheet (one without would vanish from Table 1 without
    a word), and no file is given twice for one sample (two captures that are one file agree by
    construction, and the agreement check would pass them)."""
    missing = [m for m in materials if not any(r.material == m for r in rows)]
    if missing:
        raise ConfigError(
            f"{sheet}: no rows for {missing} of materials {list(materials)}: add their captures "
            "to the sheet, or remove them from materials"
        )
    first: dict[tuple[Any, ...], Any] = {}
    for row in rows:
        key = (row.material, row.thickness_mm, row.band, Path(row.path).resolve())
        if key in first:
            raise ConfigError(
                f"{sheet}: row {row.line}: {row.path} is also capture {first[key].capture!r} of "
                f"{row.material} at {row.thickness_mm:g} mm (row {first[key].line}): each capture "
                "needs its own file"
            )
        first[key] = row


def make_plan(data: Mapping[str, Any]) -> Plan:
    """Validate the configuration and derive what the rules need (raises ConfigError). A glossy print's
    measured albedos from the config are solved for the base here, which refuses one beyond the model's
    reach before any job (:class:`stepedge.render.bare_print.ReflectorAlbedoError`); calibrated ones are
    solved by the calibration job, before any render job."""
    config = load_config(data)
    if not config.grid.t_mm:
        raise ConfigError(
            "grid.t_mm: not given, and there is no sample sheet (samples: null) to take the thicknesses "
            "from; give the dictionary's thicknesses in mm"
        )
    check_band_usage(config)
    if needs_reflector_response(config) and config.albedo_source == "config":
        config = resolve_reflector(config, cached_reflector_response(config))
    check_planning_table1(config)
    shards = tuple(f"results/dictionary/shards/shard-{i:05d}.npz" for i in range(n_shards(config)))
    r = config.render
    if r.integrator == "fast":
        # one pass of paths_per_set/passes lanes: loop state, hit buffer and the k-histograms
        lanes = r.paths_per_set // r.passes
        render_mem_mb = int(1000 + lanes * 600 / 1e6)
        worst = fast_events_per_path(max(config.grid.mu_per_mm) * max(config.grid.t_mm), r.max_depth)
        seconds = r.shard_size * r.paths_per_set * worst / (FAST_EVENTS_PER_SECOND_PER_THREAD * r.threads)
        runtime_min = max(5, math.ceil((3 * seconds + 60) / 60))
    else:
        lanes = config.setup.record.pixels * r.spp_per_pass
        # Dr.Jit keeps a few dozen 4-byte values per lane alive during a volpath pass.
        render_mem_mb = int(1000 + lanes * 400 / 1e6)
        # a render of every pixel's spp per group of three bands (stepedge.render.volpath.band_groups)
        paths = r.shard_size * r.spp * config.setup.record.pixels * len(band_groups(len(config.bands)))
        runtime_min = max(5, math.ceil(3 * paths / (PATHS_PER_SECOND_PER_THREAD * r.threads) / 60))
    store_mb = config.grid.size * len(config.bands) * config.setup.record.pixels * 4 * 2 / 1e6
    calibration_files: dict[str, str | list[str]] = {}
    # a calibration in bands other than R, G, B is made only when the measurement uses it
    if config.calibration_sheet_path is not None and (
        band_names(config.bands) == DEFAULT_BANDS or uses_calibration(config)
    ):
        sheet = load_calibration_sheet(config.calibration_sheet_path, bands=band_names(config.bands))
        calibration_files = {"sheet": str(sheet.path)}
        for key in ("colour_checker", "flat_field", "reflector"):  # one file, or one per band
            files = [str(f) for f in sheet.files(key)]
            calibration_files[key] = files[0] if len(files) == 1 else files
    material_files: dict[str, tuple[str, ...]] = {}
    notes: list[str] = []
    if config.samples_path is not None:
        if config.sample_input == "raw" and config.calibration_sheet_path is None:
            raise ConfigError("samples: raw captures need a calibration_sheet")
        if config.sample_input == "profiles":  # every profile file read and checked before any job
            samples, profiles = load_profile_sheet(
                config.samples_path,
                config.materials,
                record=config.setup.record,
                thicknesses_mm=config.grid.t_mm,
                channels=band_names(config.bands),
            )
            notes += [w for p in profiles for w in p.warnings]
            notes += check_profiles_show_a_step(samples.path, samples.rows, profiles)
        else:
            samples = load_sample_sheet(
                config.samples_path, config.materials, thicknesses_mm=config.grid.t_mm, bands=band_names(config.bands)
            )
        check_sheet_covers(samples.path, samples.rows, config.materials)
        for row in samples.rows:
            material_files.setdefault(row.material, ())
            material_files[row.material] += (str(row.path),)
        for m in material_files:
            material_files[m] = (str(samples.path), *material_files[m])
    return Plan(
        config=config,
        digest=setup_digest(config),
        shard_paths=shards,
        render_threads=r.threads,
        render_mem_mb=render_mem_mb,
        render_runtime_min=runtime_min,
        assemble_mem_mb=int(1000 + 3 * store_mb),
        calibration_files=calibration_files,
        material_files=material_files,
        warnings=tuple(notes),
        chart_files=check_chart_inputs(config),
    )


def code_version(module: str) -> str:
    """``stepedge.__version__`` plus a hash of the source of ``module`` (the module a rule's script calls,
    e.g. ``stepedge.pipeline.fit``) and of every ``stepedge`` module it imports, directly or not. A rule
    carries this in its params, so that changing that code (and only that code) reruns it; the list
    of modules comes from the import graph, never from a hand-kept list."""
    return f"{stepedge.__version__}+{source_hash(*import_closure(module))[:12]}"


def check_config_files(default: str | Path | None, given: Sequence[str | Path] = ()) -> None:
    """The workflow's configuration files read strictly (:func:`stepedge.pipeline.cli.check_workflow_config_file`):
    ``default`` (the Snakefile's ``configfile:``; it may be absent when ``given`` names others) and the
    files ``given`` with ``--configfile``. Raises ConfigError naming the file and line."""
    from stepedge.pipeline.cli import check_workflow_config_file

    if default is not None and (Path(default).exists() or not given):
        check_workflow_config_file(default)
    for path in given:
        check_workflow_config_file(path)


def check_config_files_or_exit(default: str | Path | None, given: Sequence[str | Path] = ()) -> None:
    """:func:`check_config_files`, or stop the workflow before anything else with the error."""
    try:
        check_config_files(default, given)
    except ConfigError as exc:
        print(f"stepedge: configuration error: {exc}", file=sys.stderr)
        raise SystemExit(1) from None


def mark_store_for_rebuild(store: str | Path = STORE) -> str | None:
    """A dictionary store that fails its integrity check (:func:`stepedge.formats.store.verify_store`) is
    dated back to the epoch, so that Snakemake finds it older than the shards it is assembled from and
    the run (a plain rerun, no ``--forcerun``) assembles it again, and reruns what depends on it. Nothing
    is deleted (a dry run sees the same). Returns the problem, or None for a sound or absent store."""
    problem = store_problem(store)
    if problem is None:
        return None
    store = Path(store)
    stamp = store / ".snakemake_timestamp"  # where Snakemake keeps a directory output's time
    for p in (stamp, store):
        if p.exists():
            os.utime(p, (0, 0), follow_symlinks=False)
    return problem


def check_plan(data: Mapping[str, Any], *, local: bool = True, root: str | Path = ".") -> tuple[Plan, list[str]]:
    """The workflow's verdict on a configuration, before any job: :func:`make_plan`, the machine (a CUDA
    variant where ``local`` jobs find no GPU) and what ``root``'s ``results/`` holds (another
    configuration's materials). Returns the plan and the lines to print (its summary, its expected cost
    and its warnings, prefixed ``warning: ``). ``stepedge check-config`` calls it as the Snakefile does.

    Raises
    ------
    ConfigError
        Naming the file, row, key or value and what to do.
    """
    try:
        plan = make_plan(data)
    except (ValueError, FileNotFoundError) as exc:
        raise ConfigError(str(exc)) from None
    problem = cuda_problem(plan.config.render.variant) if local else None
    if problem is not None:
        raise ConfigError(
            f"render.variant: {plan.config.render.variant!r} needs a GPU, and {problem}: use llvm_ad_rgb (the "
            "CPU), or run where a GPU is visible"
        )
    check_results_belong(plan, root)
    g = plan.config.grid
    lines = [
        f"dictionary of {g.size} records (t {len(g.t_mm)} x g {len(g.g)} x mu {len(g.mu_per_mm)} "
        f"x alpha {len(g.alpha)}) in {len(plan.shard_paths)} shards, setup digest {plan.digest[:12]}"
    ]
    cost, too_much = cost_report(plan)
    lines.append(cost)
    lines += [f"warning: {note}" for note in (*plan.warnings, *too_much)]
    return plan, lines


def plan_or_exit(data: Mapping[str, Any], *, main: bool = True, local: bool = True) -> Plan:
    """:func:`check_plan`, or stop the workflow before any job with the configuration error. ``main``: this
    is the Snakemake process that schedules the jobs (not a job re-reading the workflow on a cluster node),
    which checks the dictionary store and has a failed one rebuilt (:func:`mark_store_for_rebuild`), one
    rendered for another setup rendered again and a missing one assembled again
    (:mod:`stepedge.pipeline.preflight`). ``local``: the jobs run on this machine."""
    try:
        plan, lines = check_plan(data, local=local and main)
    except ConfigError as exc:
        print(f"stepedge: configuration error: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
    for line in lines:
        print(f"stepedge: {line}", file=sys.stderr)
    if main:
        record_command(sys.argv)  # for the results' provenance; the jobs inherit it
        for note in check_dictionary_setup(plan):
            print(f"stepedge: {note}", file=sys.stderr)
        dated = rebuild_missing_store()
        if dated:
            print(
                f"stepedge: {STORE} is missing while results made from it remain ({', '.join(dated)}): it is "
                "assembled again, and they are redone",
                file=sys.stderr,
            )
        problem = mark_store_for_rebuild(STORE)
        if problem is not None:
            print(f"stepedge: {problem.splitlines()[0]}", file=sys.stderr)
            print(
                f"stepedge: {STORE} fails its integrity check: it is assembled again from the shards, and "
                "everything that uses it is redone",
                file=sys.stderr,
            )
    return plan


def retire_stale_outputs(jobs: Iterable[tuple[str, Sequence[str]]], root: str | Path = ".") -> list[str]:
    """After a failed run: remove the outputs, left by earlier runs, of every job that this run had to
    redo but did not finish (the failed jobs and everything downstream of them), so that no result that
    is now out of date looks current. ``jobs`` are (rule, outputs) pairs; the next plain run remakes
    them. Outputs are the workflow's own files under ``results/``; anything else is left alone. Returns
    the removed paths."""
    removed = []
    base = Path(root).resolve()
    results = base / "results"
    for _rule, outputs in jobs:
        for out in outputs:
            p = (base / out).resolve() if not Path(out).is_absolute() else Path(out).resolve()
            if results not in p.parents or not (p.exists() or p.is_symlink()):
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            removed.append(str(out))
    if removed:
        print(
            f"stepedge: the run failed; removed {len(removed)} output(s) of earlier runs that it would have "
            "redone, so that none looks current: " + ", ".join(sorted(removed)),
            file=sys.stderr,
        )
    return sorted(removed)
