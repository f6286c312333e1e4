"""Run the examples in the public docstrings (STYLE rule 4); Taichi starts first (``arch``)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "tiloop.model.hydro",
    "tiloop.model.hydro.models",
    "tiloop.model.forces",
    "tiloop.io.trajectory",
    "tiloop.model.hydro.multipole",
    "tiloop.model.hydro.lubrication",
    "tiloop.model.hydro.resistance",
    "tiloop.io.progress",
    "tiloop.model.methods",
    "tiloop.run.simulation",
    "tiloop.run.writers",
    "tiloop.viz.recorder",
    "tiloop.analysis.modes.parameters",
    "tiloop.analysis.modes.evolution",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name, arch):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0
