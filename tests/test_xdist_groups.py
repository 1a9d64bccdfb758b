"""The groups tests/conftest.py hands pytest-xdist (``--dist loadgroup``): every test that uses a fixture
outliving one test runs on the worker that builds it, so no such fixture is built twice."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from conftest import REPO

#: Files with module- and session-scoped fixtures: a workflow run, a complete run two files share, the
#: Slurm cluster.
FILES = ("tests/test_demo.py", "tests/test_bad_inputs.py", "tests/test_bad_runs.py", "tests/test_slurm.py")

PLUGIN = """
import json, pytest
import conftest

@pytest.hookimpl(trylast=True)
def pytest_collection_finish(session):
    groups = conftest.shared_fixture_groups(session.items)
    rows = [[i.nodeid, sorted(conftest._shared_fixtures(i)), groups.get(i)] for i in session.items]
    print("GROUPS " + json.dumps(rows))
"""


def test_every_user_of_a_shared_fixture_is_in_the_one_group_of_that_fixture(tmp_path):
    (tmp_path / "groups_plugin.py").write_text(PLUGIN)
    env = {k: v for k, v in os.environ.items() if k != "PYTEST_ADDOPTS"}
    env["PYTHONPATH"] = f"{tmp_path}:{REPO / 'tests'}:{REPO / 'src'}"
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:xdist", "-p", "groups_plugin", *FILES],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    line = next((ln for ln in res.stdout.splitlines() if ln.startswith("GROUPS ")), None)
    assert res.returncode == 0 and line, res.stdout[-3000:] + res.stderr[-3000:]
    rows = json.loads(line[len("GROUPS ") :])
    by_fixture: dict[str, set] = {}
    for _, fixtures, group in rows:
        for name in fixtures:
            by_fixture.setdefault(name, set()).add(group)
    expected = {"test_demo.py::demo_run", "test_demo.py::demo_report", "test_slurm.py::cluster", "complete_profile_run"}
    assert expected <= by_fixture.keys(), sorted(by_fixture)
    split = {name: groups for name, groups in by_fixture.items() if len(groups) != 1 or None in groups}
    assert not split, split
    # the two files' complete runs are one run, so one group; a test sharing nothing is in none
    assert by_fixture["test_bad_inputs.py::complete"] == by_fixture["test_bad_runs.py::complete"]
    assert any(group is None for _, _, group in rows)
