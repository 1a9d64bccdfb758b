"""Rule planning (paper Sect. 6, before the samples are printed): which thicknesses to print, what each
adds, and the calibrations that matter most there; ``results/planning/plan.{md,json}`` and its figure."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stepedge.formats.plan_files import write_plan
from stepedge.formats.results_json import read_results_json
from stepedge.formats.robustness_files import read_advice_json
from stepedge.formats.store import open_dictionary
from stepedge.io import atomic_output
from stepedge.pipeline.common import effective_config
from stepedge.pipeline.fit import prepare
from stepedge.plots.common import save_figure
from stepedge.plots.planning import figure_discriminability
from stepedge.studies.planning import (
    SamplePlan,
    plan_samples,
    planning_config,
    render_planning_dictionary,
    targets_from_ranges,
    targets_from_result,
)

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["planning_stage", "make_plan"]

log = logging.getLogger(__name__)


def _existing(path: str | Path | None, key: str, *, directory: bool = False) -> Path:
    """``path`` as a Path, checked to be a file (``directory``: a directory, such as the Zarr store)."""
    if path is None:
        raise ValueError(f"{key}: no file given")
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{key}: {p} does not exist")
    if p.is_dir() != directory:
        raise ValueError(
            f"{key}: {p} is {'a file' if directory else 'a directory'}, expected "
            f"{'a directory' if directory else 'a file'}"
        )
    return p


def make_plan(
    config_data: Mapping[str, Any],
    calibration_json: str | Path | None = None,
    store: str | Path | None = None,
    table1_json: str | Path | None = None,
    advice_json: str | Path | None = None,
    reflector_response_json: str | Path | None = None,
) -> SamplePlan:
    """The plan of ``config_data``'s ``planning`` section: targets from its ranges or from a previous
    ``table1.json``, records rendered for the plan (``records: fast``) or read from ``store``, the
    calibrations from the robustness study's ``advice.json`` when given."""
    config = effective_config(config_data, calibration_json, reflector_response_json)
    st = config.planning
    if st.source == "table1":
        path = _existing(table1_json if table1_json is not None else st.table1, "planning.table1")
        targets = targets_from_result(read_results_json(path), source=str(path))
    else:
        targets = targets_from_ranges(st.ranges)
    if st.records == "fast":
        pc = planning_config(config, st, targets)
        log.info(
            "rendering the plan's records: %d thicknesses x %d mu x %d alpha, %d paths per set",
            len(pc.grid.t_mm),
            len(pc.grid.mu_per_mm),
            len(pc.grid.alpha),
            st.paths_per_set,
        )
        prepared = render_planning_dictionary(pc)
    else:
        prepared = prepare(
            config, open_dictionary(_existing(store, "planning.records 'dictionary' (the store)", directory=True))
        )
    advice = None
    if advice_json is not None:
        advice = read_advice_json(_existing(advice_json, "planning.robustness (the study's advice)"))
    return plan_samples(prepared, targets, st, config.fit.flat, config.fit.lambda_, records=st.records, advice=advice)


def planning_stage(rule: Rule) -> None:
    """Write the plan (``output["md"]``, ``output["json"]``) and its figure (``output["figure"]``), together
    or not at all, from the optional inputs ``calibration``, ``store``, ``table1``, ``advice`` and
    ``reflector`` (the bare print's response in air)."""
    plan = make_plan(
        rule.params["config"],
        rule.path("calibration"),
        rule.path("store"),
        rule.path("table1"),
        rule.path("advice"),
        rule.path("reflector"),
    )
    log.info(
        "recommended thicknesses %s mm: %d of %d expected points discriminable",
        plan.recommended.thicknesses_mm,
        plan.recommended.n_discriminable,
        plan.recommended.n_points,
    )
    with atomic_output(rule.output["figure"]) as fig_tmp:
        save_figure(figure_discriminability(plan), fig_tmp)
        write_plan(plan, rule.output["json"], rule.output["md"])
