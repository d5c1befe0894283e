"""Suite-wide settings: the tests listed in ``tests/slow_tests.txt`` are ``slow`` too.

The list names tests (node ids, relative to the repository) that took 6 s or more in
a cold-cache run of the whole suite on the 2-core CI machine; they run with
``python -m pytest -m slow``, as the big cases marked in code do.  An entry without its
closing ``]`` matches every parameter id it begins (ids with newlines in them)."""
import os
from pathlib import Path

import pytest

# ``tibrick run`` draws its time series in a second process (tibrick.plot.worker); the
# suite runs the CLI hundreds of times, so it draws in-process, except where a test asks
os.environ.setdefault("TIBRICK_PLOT_WORKER", "0")

_LIST = Path(__file__).with_name("slow_tests.txt")


def _entries() -> tuple[set[str], tuple[str, ...]]:
    lines = [ln.strip() for ln in _LIST.read_text().splitlines()]
    ids = [ln for ln in lines if ln and not ln.startswith("#")]
    exact = {i for i in ids if "[" not in i or i.endswith("]")}
    return exact, tuple(i for i in ids if i not in exact)


def pytest_collection_modifyitems(config, items):
    exact, prefixes = _entries()
    for item in items:
        nid = item.nodeid
        if nid in exact or (prefixes and nid.startswith(prefixes)):
            item.add_marker(pytest.mark.slow)
