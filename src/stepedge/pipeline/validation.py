"""Rule render_back (paper Sect. 6.1, the thin-material validation): the fitted parameters rendered back
in the virtual setup, with fresh paths, over the measured profiles scaled by gamma."""

from __future__ import annotations

import logging
import time

import numpy as np

from stepedge.fit.blur import blur_records
from stepedge.formats.profiles_csv import read_profiles_csv
from stepedge.formats.rendered_back import agreement_frame, write_agreement_csv, write_rendered_back_csv
from stepedge.formats.results_json import read_material_fit_json
from stepedge.io import atomic_output
from stepedge.medium import GridPoint
from stepedge.pipeline.common import effective_config
from stepedge.pipeline.stage import Rule
from stepedge.plots.common import save_figure
from stepedge.plots.validation import figure_render_back
from stepedge.progress import Progress
from stepedge.render.fastpath import FastRenderer
from stepedge.render.scene import KernelCensus
from stepedge.render.volpath import RecordRenderer
from stepedge.seeds import record_seed, set_seed

__all__ = ["render_back_stage"]

log = logging.getLogger(__name__)


def render_back_stage(rule: Rule) -> None:
    """Render each channel's fit at every measured thickness with the renderer that made the dictionary
    (``render.integrator``: fast or volpath, any reflector and sample roughness), with seeds from
    ``render.seed + 1`` (independent of the dictionary's paths), and write the profiles and the figure.

    The renderings are blurred by the camera's line spread the fit used (``fit.json``'s
    ``at.blur_sigma_mm``, :func:`stepedge.fit.blur.blur_records`), so that they are compared with the
    measurement as the fit compared its records; their stderr is the unblurred one (blurring averages
    neighbouring pixels' noise down, so it is an upper bound), and the agreement per channel
    (chi-square per degree of freedom) is logged and written.

    ``rule``: input ``calibration`` (optional), ``fit``, ``profiles``; output ``rendered``,
    ``agreement``, ``figure``; params ``config``; wildcard ``material``."""
    material = rule.wildcards["material"]
    config = effective_config(rule.params["config"], rule.path("calibration"), rule.path("reflector"))
    fit_json = rule.input["fit"]
    res = read_material_fit_json(fit_json)
    meas = read_profiles_csv(rule.input["profiles"], material)
    fits = [f for f in res.constrained if f.material == material]
    if len(fits) != len(meas.bands):
        raise ValueError(f"{fit_json}: expected {len(meas.bands)} channel fits of {material}, got {len(fits)}")
    seed = config.render.seed + 1
    rendered = np.empty_like(meas.values)
    stderr = np.empty_like(meas.values)
    r = config.render
    fast = r.integrator == "fast"
    census = KernelCensus().start(r.variant)
    volpath = None if fast else RecordRenderer(config.setup, r)
    progress = Progress("set" if fast else "record", [1.0] * (len(fits) * len(meas.thickness_mm)), "paths", log)
    for c, fit in enumerate(fits):
        m = fit.medium
        renderer = FastRenderer(config.setup, r, [m.alpha]) if fast else None
        for k, t in enumerate(meas.thickness_mm):
            t0 = time.perf_counter()
            if renderer is not None:
                out = renderer.render_set(
                    t_mm=t, g=m.g, mu_per_mm=m.mu_per_mm, seed=set_seed(seed, t_mm=t, g=m.g, mu_per_mm=m.mu_per_mm)
                )
                mean, se, paths = out.mean[0], out.stderr[0], out.paths
            else:
                point = GridPoint(t_mm=t, g=m.g, mu_per_mm=m.mu_per_mm, alpha=m.alpha)
                rec = volpath.render(t_mm=t, medium=m, seed=record_seed(seed, point))
                mean, se, paths = rec.mean, rec.stderr, rec.samples * config.setup.record.pixels
            rendered[k, c] = mean[c]
            stderr[k, c] = se[c]
            progress.step(
                f"({material} {fit.channel}, t {t:g} mm, mu {m.mu_per_mm:g}/mm, alpha {m.alpha:g}, g {m.g:g})",
                paths,
                time.perf_counter() - t0,
            )
    log.info("%s rendered back; %s", material, census.take().summary())
    blur_mm = res.at.blur_sigma_mm
    rendered = blur_records(rendered, blur_mm, float(meas.x_mm[1] - meas.x_mm[0]))
    agreement = agreement_frame(meas, rendered, stderr, res.at.gamma, blur_mm)
    for row in agreement.itertuples():
        log.info(
            "%s %s: rendered back, chi-square per dof %.3g (blur sd %g mm)",
            material,
            row.channel,
            row.chi2_per_dof,
            blur_mm,
        )
    with atomic_output(rule.output["rendered"]) as tmp, atomic_output(rule.output["agreement"]) as tmp_agreement:
        write_rendered_back_csv(tmp, meas, rendered, stderr, res.at.gamma)
        write_agreement_csv(tmp_agreement, agreement)
        save_figure(figure_render_back(meas, rendered, res.at.gamma, fits), rule.output["figure"])
