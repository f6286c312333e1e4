"""Run the examples in the public docstrings (STYLE rule 4); Taichi starts first (``arch``)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "tiloop.hydro",
    "tiloop.hydro.models",
    "tiloop.forces",
    "tiloop.trajectory",
    "tiloop.hydro.multipole",
    "tiloop.hydro.lubrication",
    "tiloop.hydro.resistance",
    "tiloop.progress",
    "tiloop.methods",
    "tiloop.simulation",
    "tiloop.writers",
    "tiloop.viz.recorder",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name, arch):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0
