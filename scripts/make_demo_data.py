"""Write the embedded demo data set (resources/demo/) and its sheets (config/samples.tsv,
config/calibration.yaml) from the virtual setup at the parameters of the paper's Table 1.

    .venv/bin/python scripts/make_demo_data.py [--table1 PATH] [--paths-per-set N] [--force]

Seeded: a rerun with the same arguments writes the same files. Refuses to overwrite an existing
resources/demo/ unless --force is given. See resources/demo/README.md.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    from stepedge.config import load_config
    from stepedge.studies.demo_data import (
        DemoSpec,
        read_table1,
        read_truth_profiles,
        truth_profiles,
        write_demo_dataset,
    )

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--table1",
        default=str(REPO.parent / "shared" / "reference" / "table1-vero.csv"),
        help="the paper's Table 1 as CSV (material, code, channel, mu_per_mm, alpha, g, ...)",
    )
    ap.add_argument("--paths-per-set", type=int, default=2_000_000)
    ap.add_argument("--seed", type=int, default=977)
    ap.add_argument("--threads", type=int, default=2, help="render threads (does not change the files)")
    ap.add_argument(
        "--truth-from", help="reuse the truth profiles of an earlier run (truth_profiles.csv) instead of rendering them"
    )
    ap.add_argument("--force", action="store_true", help="replace an existing resources/demo/")
    args = ap.parse_args()
    out = REPO / "resources" / "demo"
    if out.exists() and not args.force:
        print(f"{out} exists; pass --force to regenerate it", file=sys.stderr)
        return 2
    data = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    data.update({"samples": None, "calibration_sheet": None})
    data["setup"]["reflector"]["albedo_source"] = "config"
    data["render"]["integrator"] = "fast"
    data["render"]["threads"] = args.threads
    config = load_config(data, base_dir=REPO)
    materials = read_table1(args.table1)
    spec = DemoSpec()
    if args.truth_from:
        truth = read_truth_profiles(args.truth_from)
        # the earlier run's record of how its truth was rendered, when it sits beside the truth
        beside = Path(args.truth_from).with_name("truth_parameters.json")
        truth_render = json.loads(beside.read_text()).get("truth_render") if beside.exists() else None
        if truth_render is None:
            print(
                f"{beside}: no truth_render record; truth_parameters.json will not say how the truth was rendered",
                file=sys.stderr,
            )
    else:
        truth = truth_profiles(config, materials, spec.thicknesses_mm, args.paths_per_set, args.seed)
        truth_render = {"paths_per_set": args.paths_per_set, "seed": args.seed}
    tmp = out.with_name(".demo.partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    manifest = write_demo_dataset(tmp, config, materials, truth, spec, truth_render)
    if (out / "chart").exists():  # the colour chart is scripts/make_demo_chart.py's: kept
        (out / "chart").rename(tmp / "chart")
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    written = [str(out)]
    for name, key in (("samples.tsv", "samples"), ("calibration.yaml", "calibration")):
        sheet = REPO / "config" / name
        if sheet.exists() and "resources/demo/" not in sheet.read_text():
            # a sheet of the user's own: never overwritten; the demo's goes beside the demo data
            sheet = out / name
            print(
                f"config/{name} is not the demo's sheet: left as it is, the demo's written to {sheet}", file=sys.stderr
            )
        sheet.write_text(manifest[key])
        written.append(str(sheet.relative_to(REPO)))
    print(f"wrote {', '.join(written)} ({sum(p.stat().st_size for p in out.rglob('*') if p.is_file()) / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
