"""Rule robustness_analyse (paper Sect. 6.1, Fig. 11): distances, ranking, advice and the figure."""

from __future__ import annotations

from typing import TYPE_CHECKING

from stepedge.formats.robustness_files import load_records, write_study
from stepedge.io import atomic_output
from stepedge.pipeline.common import effective_config
from stepedge.plots.common import save_figure
from stepedge.plots.robustness import figure_robustness
from stepedge.studies.robustness_analysis import analyse

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["robustness_analyse_stage"]


def robustness_analyse_stage(rule: Rule) -> None:
    """Fig. 11 (``output["figure"]``), the distance table (``distances``), the ranking (``ranking_csv``,
    ``ranking_md``) and the calibration advice (``advice_md``, ``advice_json``) of every thickness's records
    (``input["records"]``)."""
    config = effective_config(rule.params["config"], rule.path("calibration"), rule.path("reflector"))
    recs = sorted((load_records(p) for p in rule.paths("records")), key=lambda r: r.t_mm)
    study = analyse(recs, config.robustness, config.fit)
    out = rule.output
    with atomic_output(out["figure"]) as fig_tmp:  # the figure and the tables appear together or not at all
        save_figure(figure_robustness(recs, study.distances), fig_tmp)
        write_study(
            study,
            distances_csv=out["distances"],
            ranking_csv=out["ranking_csv"],
            ranking_md=out["ranking_md"],
            advice_md=out["advice_md"],
            advice_json=out["advice_json"],
        )
