"""Shared fixtures: tiny configurations that render in a second or two."""

from __future__ import annotations

import copy
import inspect
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from stepedge.config import Config, load_config

#: A grid of 2 x 1 x 2 x 2 = 8 records with few samples: fast, for plumbing tests only.
TINY: dict[str, Any] = {
    "samples": None,
    "calibration_sheet": None,
    "grid": {"mu_per_mm": [2.0, 8.0], "alpha": [0.5, 0.95], "g": [0.4], "t_mm": [0.5, 1.0]},
    "render": {"spp": 32, "spp_per_pass": 16, "max_depth": 64, "shard_size": 3, "seed": 7},
    "setup": {"record": {"pixels": 20}, "reflector": {"albedo_source": "config"}},
}


#: Fixtures that run the workflow (``slow`` by the marker's definition): a test that uses one is slow.
WORKFLOW_FIXTURES = {
    "mono_run": "test_raw_bands.py: monochrome raws to a material's fit (18 s)",
    "band_run": "test_raw_bands.py: one raw per band to Table 1 (22 s)",
}
#: Tests that compute for many seconds without a workflow (measured with ``--durations`` on two cores).
SLOW_TESTS = {
    "test_intervals.py::test_intervals_cover_off_grid_truth_at_their_confidence": "40 fits on the paper grid (29 s)",
}


@pytest.hookimpl(tryfirst=True)  # before the ``-m`` selection
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``slow`` the tests of :data:`SLOW_TESTS` and those using a :data:`WORKFLOW_FIXTURES`
    fixture; a name of :data:`SLOW_TESTS` that its collected file does not hold is an error."""
    modules = {}
    for item in items:
        name = f"{item.path.name}::{getattr(item, 'originalname', item.name)}"
        if name in SLOW_TESTS or WORKFLOW_FIXTURES.keys() & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
        if isinstance(item, pytest.Function):
            modules[item.path.name] = item.module
    stale = sorted(
        n
        for n in SLOW_TESTS
        if n.split("::")[0] in modules and not hasattr(modules[n.split("::")[0]], n.split("::")[1])
    )
    if stale:
        raise pytest.UsageError(f"tests/conftest.py: SLOW_TESTS names tests that do not exist: {stale}")
    if config.getoption("loadgroup", False) and hasattr(config, "workerinput"):  # a worker of --dist loadgroup
        items[:] = _schedule_groups(items, Path(config.workerinput[GROUPS_FILE]))


TESTS = Path(__file__).resolve().parent


def _shared_fixtures(item: pytest.Item) -> set[str]:
    """The fixtures of ``tests/`` that ``item`` uses, directly or through another fixture, and that
    outlive one test: ``file::name`` for a module-scoped one (made once per file), ``name`` for a
    session-scoped one."""
    info = getattr(item, "_fixtureinfo", None)
    shared = set()
    for name, defs in info.name2fixturedefs.items() if info else ():
        fixturedef = defs[-1]
        if fixturedef.scope == "function" or not callable(fixturedef.func):
            continue
        try:
            source = Path(inspect.getfile(fixturedef.func)).resolve()
        except TypeError:
            continue
        if TESTS in source.parents:
            shared.add(name if fixturedef.scope == "session" else f"{item.path.name}::{name}")
    return shared


def shared_fixture_groups(items: list[pytest.Item]) -> dict[pytest.Item, str]:
    """The group of each test that shares a fixture with another: tests linked by a shared fixture
    (:func:`_shared_fixtures`: a workflow run, a rendered dictionary, the Slurm cluster), directly or
    through a third test, form one group, so with ``--dist loadgroup`` one worker runs them all and builds
    each fixture once. A test sharing none is left to go wherever a worker is free."""
    parent: dict[str, str] = {}

    def root(key: str) -> str:
        while parent.setdefault(key, key) != key:
            key = parent[key]
        return key

    uses = {item: sorted(_shared_fixtures(item)) for item in items}
    for keys in uses.values():
        for key in keys:
            parent[root(key)] = root(keys[0])
    members: dict[str, set[str]] = {}
    for key in parent:
        members.setdefault(root(key), set()).add(key)
    return {item: "+".join(sorted(members[root(keys[0])])).replace("::", ":") for item, keys in uses.items() if keys}


#: The key of the xdist worker input naming the file in which the workers leave the groups.
GROUPS_FILE = "stepedge_groups_file"


def _schedule_groups(items: list[pytest.Item], path: Path) -> list[pytest.Item]:
    """``items`` in the order the controller hands them out, each group together (the groups of most
    ``slow`` tests first, then the larger ones; the longest work first keeps the workers' ends close),
    with the groups written to ``path`` for the controller's scheduler."""
    groups = shared_fixture_groups(items)
    units: dict[str, list[pytest.Item]] = {}
    for item in items:
        units.setdefault(groups.get(item, item.nodeid), []).append(item)
    order = sorted(
        units.values(), key=lambda unit: (-sum(i.get_closest_marker("slow") is not None for i in unit), -len(unit))
    )
    tmp = path.with_name(f"{path.name}.{os.getpid()}")
    tmp.write_text(json.dumps({item.nodeid: group for item, group in groups.items()}))
    os.replace(tmp, path)  # every worker writes the same groups
    return [item for unit in order for item in unit]


_groups_dir: list[str] = []


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node) -> None:
    """pytest-xdist, on the controller: tell each worker where to leave the groups."""
    if not _groups_dir:
        _groups_dir.append(tempfile.mkdtemp(prefix="stepedge-xdist-"))
    node.workerinput[GROUPS_FILE] = str(Path(_groups_dir[0]) / "groups.json")


def pytest_unconfigure(config: pytest.Config) -> None:
    while _groups_dir:
        shutil.rmtree(_groups_dir.pop(), ignore_errors=True)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config: pytest.Config, log):
    """pytest-xdist's ``--dist loadgroup``, with the groups of :func:`shared_fixture_groups`: a group goes
    to one worker as one unit, every other test on its own, in the order the workers collected them
    (:func:`_schedule_groups`). (pytest-xdist 3.8 marks a group in the test's node id, which pytest 9
    no longer lets a plugin change, so its own ``xdist_group`` marks would not group anything.)"""
    if config.getoption("dist") != "loadgroup":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class SharedFixtureScheduling(LoadScopeScheduling):
        groups: dict[str, str] | None = None

        def _split_scope(self, nodeid: str) -> str:
            if self.groups is None:
                path = Path(_groups_dir[0]) / "groups.json" if _groups_dir else None
                self.groups = json.loads(path.read_text()) if path and path.is_file() else {}
            return self.groups.get(nodeid, nodeid)

    config.option.loadscopereorder = False  # keep the workers' order
    return SharedFixtureScheduling(config, log)


def render_shard_file(cfg: Config, index: int, path: Path) -> Path:
    """Render shard ``index`` of ``cfg`` and write it where the workflow would."""
    from stepedge.formats.store import write_shard
    from stepedge.render.dictionary import render_shard, setup_digest

    write_shard(path, render_shard(cfg, index), digest=setup_digest(cfg))
    return path


def render_all_shards(cfg: Config, directory: Path) -> list[Path]:
    """Every shard of ``cfg`` written into ``directory``, in order."""
    from stepedge.render.dictionary import n_shards

    return [render_shard_file(cfg, i, directory / f"shard-{i:05d}.npz") for i in range(n_shards(cfg))]


def tiny_data(**render: Any) -> dict[str, Any]:
    data = copy.deepcopy(TINY)
    data["render"].update(render)
    return data


@pytest.fixture
def tiny_config() -> Config:
    return load_config(tiny_data())


REPO = Path(__file__).resolve().parents[1]
#: What a runnable copy of the workflow needs besides the installed package.
WORKFLOW_ITEMS = ("Snakefile", "workflow", "scripts", "config", "profiles", "envs")


def copy_workflow(dest: Path, extra: tuple[str, ...] = ()) -> Path:
    """A runnable copy of the workflow in ``dest`` (plus ``extra`` top-level items, e.g. resources)."""
    dest.mkdir(parents=True, exist_ok=True)
    for item in WORKFLOW_ITEMS + tuple(extra):
        src = REPO / item
        if src.is_dir():
            shutil.copytree(src, dest / item, symlinks=True)
        else:
            shutil.copy2(src, dest / item)
    link = dest / "workflow" / "schemas" / "config.schema.yaml"  # points into the package: resolve it
    if link.is_symlink() or link.exists():
        link.unlink()
    shutil.copy2(REPO / "src" / "stepedge" / "config.schema.yaml", link)
    return dest


#: The user-given profiles of :func:`profile_workflow`: two materials (dark and bright plateau), each at
#: both tiny thicknesses, two captures each.
PROFILE_MATERIALS = {"Cyan": (0.05, 0.5), "Magenta": (0.1, 0.7)}
PROFILE_SHEET = "config/profiles.tsv"


def step_profile(x_mm: np.ndarray, t_mm: float, dark: float, bright: float) -> np.ndarray:
    """A smooth step as a translucent sample shows it (pixel, channel), each channel a little wider."""
    return np.stack([dark + (bright - dark) / (1 + np.exp(-x_mm / (s * t_mm))) for s in (0.3, 0.4, 0.5)], axis=1)


def write_profile_csv(path: Path, x_mm: np.ndarray, rgb: np.ndarray, header: str = "x_mm,R,G,B") -> None:
    np.savetxt(path, np.column_stack([x_mm, rgb]), delimiter=",", header=header, comments="", fmt="%.8g")


def true_quantities(mu_per_mm: float, alpha: float, g: float) -> dict[str, float]:
    """Every reported quantity of a true medium (mu, alpha, g), written out independently of the fit's own
    conversion, for coverage tests."""
    return {
        "mu_per_mm": mu_per_mm,
        "alpha": alpha,
        "g": g,
        "mu_a_per_mm": mu_per_mm * (1 - alpha),
        "mu_s_per_mm": mu_per_mm * alpha,
        "mu_s_reduced_per_mm": mu_per_mm * alpha * (1 - g),
    }


def merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def profile_workflow(
    dest: Path, data: dict[str, Any] | None = None, config: str = "run.yaml", extra: tuple[str, ...] = ()
) -> Path:
    """A runnable copy of the workflow with the tiny config merged with ``data`` in ``config`` and
    user-given profiles (``sample_input: profiles``, :data:`PROFILE_SHEET`)."""
    work = copy_workflow(dest, extra)
    rng = np.random.default_rng(0)
    x = np.linspace(-6, 6, 481)
    rows = []
    (work / "user_profiles").mkdir()
    for m, (dark, bright) in PROFILE_MATERIALS.items():
        for t in (0.5, 1.0):
            for k in (1, 2):
                p = work / "user_profiles" / f"{m}_t{t:g}mm_{k}.csv"
                write_profile_csv(p, x, step_profile(x, t, dark, bright) + rng.normal(0, 0.001, (x.size, 3)))
                rows.append(f"{m}\t{t:g}\t{k}\t../user_profiles/{p.name}")
    (work / PROFILE_SHEET).write_text("material\tthickness_mm\tcapture\tpath\n" + "\n".join(rows) + "\n")
    base = tiny_data()
    base.update({"samples": PROFILE_SHEET, "sample_input": "profiles", "materials": list(PROFILE_MATERIALS)})
    (work / config).write_text(yaml.safe_dump(merged(base, data or {})))
    return work


@pytest.fixture(scope="session")
def complete_profile_run(tmp_path_factory) -> Path:
    """:func:`profile_workflow` run once to Table 1 (``--cores 2``), shared by every file whose tests
    start from a complete run: each works on a copy of it (``shutil.copytree(..., symlinks=True)``)."""
    import subprocess
    import sys

    work = profile_workflow(tmp_path_factory.mktemp("complete") / "w")
    snakemake = Path(sys.executable).parent / "snakemake"
    res = subprocess.run(
        [str(snakemake), "results/table1.csv", "--cores", "2", "--configfile", "run.yaml"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    return work
