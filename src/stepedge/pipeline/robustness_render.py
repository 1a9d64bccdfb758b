"""Rule robustness_render (paper Sect. 6.1, Fig. 11): base and differential profiles of one thickness."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from stepedge.formats.robustness_files import save_records
from stepedge.pipeline.common import effective_config
from stepedge.studies.robustness import render_thickness

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["robustness_render_stage"]

log = logging.getLogger(__name__)


def robustness_render_stage(rule: Rule) -> None:
    """Render the study's records at the thickness labelled ``wildcards["thickness"]`` (with the calibrated
    reflector albedos of ``input["calibration"]`` where the setup takes them from there) and write them
    atomically to ``output["records"]``."""
    config = effective_config(rule.params["config"], rule.path("calibration"), rule.path("reflector"))
    settings = config.robustness
    t = settings.thickness_of(rule.wildcards["thickness"])
    log.info(
        "robustness: t = %g mm, %d mu x %d alpha, %d paths per set, parameters %s",
        t,
        len(settings.mu_per_mm),
        len(settings.alpha),
        settings.paths_per_set,
        ", ".join(settings.perturbed),
    )
    rec = render_thickness(config.setup, config.render, settings, t)
    log.info(
        "robustness: t = %g mm rendered in %.1f s (methods: %s)", t, rec.seconds, dict(zip(rec.parameters, rec.methods))
    )
    save_records(rec, rule.output["records"])
