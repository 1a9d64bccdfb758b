"""Write the embedded demo's colour chart (resources/demo/chart/chart.dng) and its sheet (config/chart.tsv)
from the demo's truth (the paper's Table 1) and a patch table rendered for the truth.

    .venv/bin/python scripts/make_demo_chart.py [--table1 PATH] [--paths N] [--force]

Seeded: a rerun writes the same files. The demo uses the chart with
``--config chart_sheet=config/chart.tsv`` (stepedge.studies.demo_chart).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    from stepedge.config import load_config
    from stepedge.render.chart import CHART_PASSES, render_chart_table
    from stepedge.studies.demo_chart import write_demo_chart
    from stepedge.studies.demo_data import read_table1

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table1", default=str(REPO.parent / "shared" / "reference" / "table1-vero.csv"))
    ap.add_argument("--paths", type=int, default=1 << 22, help="paths of the truth's patch table")
    ap.add_argument("--seed", type=int, default=31, help="render seed of the truth's patch table")
    ap.add_argument("--threads", type=int, default=2, help="render threads (does not change the files)")
    ap.add_argument("--force", action="store_true", help="replace an existing chart")
    args = ap.parse_args()
    out = REPO / "resources" / "demo" / "chart"
    if out.exists() and not args.force:
        print(f"{out} exists; pass --force to regenerate it", file=sys.stderr)
        return 2
    data = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    data.update({"samples": None, "calibration_sheet": None})
    data["setup"]["reflector"]["albedo_source"] = "config"
    data["render"].update({"integrator": "fast", "threads": args.threads, "seed": args.seed})
    config = load_config(data, base_dir=REPO)
    materials = read_table1(args.table1)
    gs = sorted({m.g for m in materials})
    table = render_chart_table(
        config.setup, dataclasses.replace(config.render), gs, paths=args.paths, passes=CHART_PASSES
    )
    out.mkdir(parents=True, exist_ok=True)
    sheet, truth = write_demo_chart(
        out / "chart.dng", materials, table, capture_in_sheet="../resources/demo/chart/chart.dng"
    )
    (REPO / "config" / "chart.tsv").write_text(
        "# The embedded demo's colour chart (written by scripts/make_demo_chart.py): every equal combination\n"
        "# of the five materials, windows in developed pixels of resources/demo/chart/chart.dng\n" + sheet
    )
    (out / "truth.json").write_text(
        json.dumps({"g": gs, "paths": args.paths, "seed": args.seed, "reflectance": truth.tolist()}, indent=1) + "\n"
    )
    print(f"wrote {out / 'chart.dng'}, {out / 'truth.json'} and config/chart.tsv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
