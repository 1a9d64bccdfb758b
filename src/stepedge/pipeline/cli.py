"""Command line: ``stepedge record`` renders one record for a quick look; ``stepedge check-config``;
``stepedge run`` runs the workflow (Snakemake) after checking the configuration files it is given.

Examples
--------
    stepedge record --config config/config.yaml --t-mm 0.5 --mu-per-mm 5 --alpha 0.9 --g 0.4 \\
        --spp 2048 --out results/quicklook/record.csv --plot results/quicklook/record.png
    stepedge run --cores 2 --configfile config/paper.yaml
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

__all__ = ["main", "check_workflow_config_file"]


def _record(args: argparse.Namespace) -> int:
    import numpy as np

    from stepedge.config import ConfigError, read_config_file
    from stepedge.medium import Medium
    from stepedge.plots.common import CHANNEL_COLOURS, save_figure
    from stepedge.render.volpath import render_record

    if not args.t_mm > 0:
        raise ConfigError(f"--t-mm: must be > 0, got {args.t_mm}")
    if not args.mu_per_mm > 0:
        raise ConfigError(f"--mu-per-mm: must be > 0, got {args.mu_per_mm}")
    if not 0 <= args.alpha <= 1:
        raise ConfigError(f"--alpha: must be in [0, 1], got {args.alpha}")
    if not -1 < args.g < 1:
        raise ConfigError(f"--g: must be in (-1, 1), got {args.g}")
    cfg = read_config_file(args.config)
    settings = cfg.render
    if args.spp is not None:
        settings = dataclasses.replace(settings, spp=args.spp, spp_per_pass=min(args.spp, settings.spp_per_pass))
        if settings.spp % settings.spp_per_pass:
            settings = dataclasses.replace(settings, spp_per_pass=settings.spp)
    res = render_record(
        cfg.setup,
        settings,
        t_mm=args.t_mm,
        medium=Medium(mu_per_mm=args.mu_per_mm, alpha=args.alpha, g=args.g),
        seed=args.seed,
    )
    x = np.array(cfg.setup.record.x_mm())
    table = np.column_stack([x, res.mean.T, res.stderr.T])
    header = "x_mm,R,G,B,R_stderr,G_stderr,B_stderr"
    if args.out:
        out = Path(args.out)
        if out.exists() and not args.force:
            print(f"stepedge: {out} exists; use --force to replace it", file=sys.stderr)
            return 2
        out.parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(out, table, delimiter=",", header=header, comments="", fmt="%.8g")
    else:
        np.savetxt(sys.stdout, table, delimiter=",", header=header, comments="", fmt="%.6g")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3))
        for c, colour in enumerate(CHANNEL_COLOURS):
            two_se = 2 * res.stderr[c]
            ax.fill_between(x, res.mean[c] - two_se, res.mean[c] + two_se, color=colour, alpha=0.2)
            ax.plot(x, res.mean[c], color=colour, lw=1)
        ax.axvline(0, color="k", lw=0.5)
        ax.set(
            xlabel="position across the edge [mm]",
            ylabel="reflectance factor",
            title=f"t={args.t_mm} mm, mu={args.mu_per_mm}/mm, alpha={args.alpha}, g={args.g}",
        )
        fig.tight_layout()
        save_figure(fig, args.plot)
    print(
        f"stepedge: {res.samples} samples per pixel, {res.nan_samples} NaN samples dropped, "
        f"median standard error {np.median(res.stderr):.2e}",
        file=sys.stderr,
    )
    return 0


#: The workflow's own configuration file (the Snakefile's ``configfile:``), which others given to it extend.
WORKFLOW_CONFIG = Path("config/config.yaml")


def _merged(base: dict, over: dict) -> dict:
    """``over`` laid over ``base`` key by key, as Snakemake lays a ``--configfile`` over ``configfile:``."""
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _check_config(args: argparse.Namespace) -> int:
    """The workflow's verdict on ``args.config`` run in this directory (``stepedge run --configfile
    CONFIG``): the Snakefile's own checks (:func:`stepedge.pipeline.workflow.check_plan`) on the file laid
    over ``config/config.yaml`` where there is one, its expected cost and its warnings."""
    from stepedge.pipeline.workflow import check_plan

    data = check_workflow_config_file(args.config)
    if WORKFLOW_CONFIG.is_file() and Path(args.config).resolve() != WORKFLOW_CONFIG.resolve():
        data = _merged(check_workflow_config_file(WORKFLOW_CONFIG), data)
    plan, lines = check_plan(data)
    for line in lines:
        print(f"stepedge: {line}", file=sys.stderr)
    print(f"{args.config}: valid for the workflow; {plan.config.grid.size} records")
    return 0


def configfile_arguments(argv: list[str]) -> list[str]:
    """The values of ``--configfile``/``--configfiles`` in a Snakemake command line: every argument up to
    the next option (``--configfile a.yaml b.yaml``), or the one after ``=``."""
    out: list[str] = []
    taking = False
    for arg in argv:
        if arg == "--":
            break
        if arg in ("--configfile", "--configfiles"):
            taking = True
            continue
        if arg.startswith(("--configfile=", "--configfiles=")):
            out.append(arg.split("=", 1)[1])
            taking = False
            continue
        if arg.startswith("-"):
            taking = False
        elif taking:
            out.append(arg)
    return out


def check_workflow_config_file(path: str | Path) -> dict:
    """A configuration file given to the workflow, read strictly (:func:`stepedge.config.check_config_file`)
    and refused when it holds no keys at all: Snakemake stops at an empty one with a WorkflowError that
    names no file. Returns its mapping."""
    from stepedge.config import ConfigError, check_config_file, load_yaml_file

    data = check_config_file(path)
    if not data and load_yaml_file(path, "configuration file") is None:
        raise ConfigError(
            f"{path}: empty configuration file (no keys): write the keys to change there, or leave the file out"
        )
    return data


def _run(argv: list[str]) -> int:
    """Check every configuration file named on the command line, then hand over to Snakemake (which
    would end in a traceback for a missing file, and takes a target after ``--configfile`` as one)."""
    from stepedge.config import ConfigError
    from stepedge.provenance import record_command

    if "--configfile" in argv[-1:] or "--configfiles" in argv[-1:]:
        raise ConfigError(f"{argv[-1]}: needs a configuration file")
    for path in configfile_arguments(argv):
        check_workflow_config_file(path)
    snakemake = Path(sys.executable).with_name("snakemake")
    if not snakemake.is_file():
        raise ConfigError(f"{snakemake}: Snakemake is not installed beside this Python (the 'workflow' extra)")
    record_command(["stepedge", "run", *argv])  # the results' provenance names this command
    os.execv(str(snakemake), [str(snakemake), *argv])
    return 0  # not reached


def _version() -> str:
    """The installed package's version (``stepedge.__version__``)."""
    import stepedge

    return stepedge.__version__


def main(argv: list[str] | None = None) -> int:
    from stepedge.config import ConfigError

    parser = argparse.ArgumentParser(prog="stepedge", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"stepedge {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="render a single record of the virtual setup")
    rec.add_argument("--config", default="config/config.yaml")
    rec.add_argument("--t-mm", type=float, required=True, help="sample thickness in mm")
    rec.add_argument("--mu-per-mm", type=float, required=True, help="extinction coefficient in 1/mm")
    rec.add_argument("--alpha", type=float, required=True, help="single-scattering albedo")
    rec.add_argument("--g", type=float, required=True, help="Henyey-Greenstein anisotropy")
    rec.add_argument("--spp", type=int, help="samples per pixel (default: the config's)")
    rec.add_argument("--seed", type=int, help="seed (default: the one the dictionary would use)")
    rec.add_argument("--out", help="CSV file to write (default: standard output)")
    rec.add_argument("--plot", help="PNG file with the profile per channel")
    rec.add_argument("--force", action="store_true", help="replace an existing --out file")
    rec.set_defaults(func=_record)
    chk = sub.add_parser(
        "check-config",
        help="the workflow's verdict on a configuration file (laid over config/config.yaml here), and its cost",
    )
    chk.add_argument("config")
    chk.set_defaults(func=_check_config)
    run = sub.add_parser(
        "run",
        add_help=False,
        help="run the workflow: snakemake with these arguments, configuration files checked first",
    )
    run.set_defaults(func=None)
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["run"]:
        try:
            return _run(argv[1:])
        except ConfigError as exc:
            print(f"stepedge: configuration error: {exc}", file=sys.stderr)
            return 2
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"stepedge: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
