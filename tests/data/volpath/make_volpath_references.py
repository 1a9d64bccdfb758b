"""Render the stock volpath references of the statistical tests and store them here, with their keys.

``fastpath_equivalence``: the 14 volpath records of ``tests/test_fastpath.py``'s equivalence with the
fast renderer (about 2.5 CPU-minutes); ``chart_patches``: the 5 volpath patches of ``tests/test_chart.py``'s
check of the chart's patch table (about 1 CPU-minute). What a key holds, and how the tests use it:
``tests/volpath_reference.py``. From the repository root::

    PYTHONPATH=$PWD/src .venv/bin/python tests/data/volpath/make_volpath_references.py [NAME ...]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(TESTS))

import test_chart  # noqa: E402
import test_fastpath  # noqa: E402
import volpath_reference  # noqa: E402

REFERENCES = {
    "fastpath_equivalence": (test_fastpath.volpath_key, test_fastpath.render_volpath_reference),
    "chart_patches": (test_chart.volpath_key, test_chart.render_volpath_reference),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"references to render, of {', '.join(REFERENCES)} (default: all)")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.names) - set(REFERENCES))
    if unknown:
        parser.error(f"no such reference: {', '.join(unknown)} (expected one of {', '.join(REFERENCES)})")
    for name in args.names or REFERENCES:
        key, render = REFERENCES[name]
        start = time.process_time()
        arrays = render()
        cpu_s = time.process_time() - start
        volpath_reference.save(name, key(), arrays, cpu_s)
        print(f"{name}: {', '.join(f'{k} {v.shape}' for k, v in arrays.items())} in {cpu_s:.0f} CPU-s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
