"""The embedded demo's colour chart: a raw capture of printed patches, made from the demo's truth.

The paper (Sect. 6) printed a chart of all equal combinations of its five CMYKW materials: 31 recipes
(every non-empty subset, in equal volume fractions). Each patch's reflectance factor per band is the
semi-infinite patch's R(alpha, g) (:mod:`stepedge.render.chart`, rendered for the truth with a seed
of its own) at the mixture of the truth media of the paper's Table 1 (:func:`stepedge.render.chart.mix_media`).
The chart is photographed by the demo's camera (:class:`stepedge.studies.demo_data.DemoSpec`: its
mosaic, noise, vignetting and defocus) as a grid of square patches on a grey surround
(:func:`stepedge.capture.synthetic.colour_checker_scene`'s layout), and the chart sheet gives every
patch's window in the developed image, inside the patch with a margin for the defocus.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from stepedge.capture.synthetic import capture_to_dng, colour_checker_scene, default_checker_corners
from stepedge.medium import Medium
from stepedge.render.chart import ChartTable, mix_media
from stepedge.studies.demo_data import DemoSpec, Material

__all__ = ["CHART_GRID", "CHART_SEED", "equal_recipes", "chart_truth", "write_demo_chart"]

#: Rows and columns of the demo chart's patches (31 recipes and one more pure white patch)
CHART_GRID = (4, 8)
#: Seed of the chart capture's camera noise (apart from the other captures')
CHART_SEED = 4242
#: The window's side as a fraction of the patch spacing (the patches cover 0.8 of it)
WINDOW_FRACTION = 0.5


def equal_recipes(names: Sequence[str]) -> list[dict[str, float]]:
    """Every non-empty subset of ``names`` in equal volume fractions, by subset size, then in order."""
    out = []
    for k in range(1, len(names) + 1):
        for subset in itertools.combinations(names, k):
            out.append({m: 1.0 / k for m in subset})
    return out


def chart_truth(materials: Sequence[Material], recipes: Sequence[dict[str, float]], table: ChartTable) -> np.ndarray:
    """The true reflectance factor (recipe, band) of every recipe: the table at the mixture of the truth media."""
    by_name = {m.name: m for m in materials}
    out = np.zeros((len(recipes), 3))
    for i, recipe in enumerate(recipes):
        for c in range(3):
            media = [
                Medium(mu_per_mm=by_name[m].mu_per_mm[c], alpha=by_name[m].alpha[c], g=by_name[m].g) for m in recipe
            ]
            mix = mix_media(media, list(recipe.values()))
            out[i, c] = float(table.reflectance(mix.alpha, mix.g))
    return out


def write_demo_chart(
    path: str | Path,
    materials: Sequence[Material],
    table: ChartTable,
    spec: DemoSpec | None = None,
    *,
    capture_in_sheet: str,
) -> tuple[str, np.ndarray]:
    """Write the chart's DNG to ``path``; return the chart sheet's text (the capture named as
    ``capture_in_sheet``) and the true reflectance factors (patch, band)."""
    spec = DemoSpec() if spec is None else spec
    recipes = equal_recipes([m.name for m in materials])
    rows, cols = CHART_GRID
    recipes = (recipes + [{materials[-1].name: 1.0}] * (rows * cols))[: rows * cols]
    truth = chart_truth(materials, recipes, table)
    corners = default_checker_corners(spec.capture_shape_px)
    scene = colour_checker_scene(spec.capture_shape_px, corners, truth, surround_rgb=(0.2, 0.2, 0.2), grid=CHART_GRID)
    capture_to_dng(path, scene, spec.camera, np.random.default_rng(CHART_SEED))
    (x0, y0), (x1, _), (_, y1) = corners[0], corners[1], corners[2]
    dx, dy = (x1 - x0) / (cols - 1), (y1 - y0) / (rows - 1)
    size = int(WINDOW_FRACTION * min(dx, dy))
    lines = ["patch\trecipe\tcapture\tx_px\ty_px\tsize_px"]
    for i, recipe in enumerate(recipes):
        r, c = divmod(i, cols)
        text = ",".join(f"{m}:{f:.6g}" for m, f in recipe.items())
        lines.append(f"P{i + 1:02d}\t{text}\t{capture_in_sheet}\t{x0 + c * dx:.2f}\t{y0 + r * dy:.2f}\t{size}")
    return "\n".join(lines) + "\n", truth
