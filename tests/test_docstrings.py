"""STYLE rule 4: every public ndarray parameter or return value states its shape."""

from __future__ import annotations

import importlib
import inspect
import re

import pytest

MODULES = [
    "tiloop.model.hydro.models",
    "tiloop.run.simulation",
    "tiloop.run.writers",
    "tiloop.model.forces",
    "tiloop.model.hydro.multipole",
    "tiloop.model.hydro.lubrication",
    "tiloop.model.hydro.resistance",
    "tiloop.analysis.observables",
    "tiloop.io.trajectory",
    "tiloop.dynamics.integrate",
    "tiloop.dynamics.variational",
    "tiloop.dynamics.continuation",
    "tiloop.dynamics.bifurcation",
    "tiloop.dynamics.branches",
    "tiloop.dynamics.orbit_branches",
    "tiloop.dynamics.orbit",
    "tiloop.analysis.modes.geometry",
    "tiloop.analysis.modes.evolution",
    "tiloop.analysis.fitting",
    "tiloop.viz.frames",
    "tiloop.viz.recorder",
]
ENTRY = re.compile(r"^\s*([\w, ]+) : (.*(?:ndarray|array_like).*)$")


def public_callables(module):
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isfunction(obj):
            yield name, obj
        elif inspect.isclass(obj):
            yield name, obj
            for attr, member in vars(obj).items():
                if not attr.startswith("_") and inspect.isfunction(member):
                    yield f"{name}.{attr}", member


@pytest.mark.parametrize("module_name", MODULES)
def test_array_entries_state_their_shape(module_name):
    module = importlib.import_module(module_name)
    checked, missing = 0, []
    for name, obj in public_callables(module):
        for line in (inspect.getdoc(obj) or "").splitlines():
            match = ENTRY.match(line)
            if match:
                checked += 1
                if "shape" not in match.group(2):
                    missing.append(f"{name}: {line.strip()}")
    assert checked > 0, f"{module_name}: no array entries found (is the pattern stale?)"
    assert not missing, "\n".join(missing)


def test_pattern_catches_a_missing_shape():
    assert ENTRY.match("    r : ndarray, float64 [d]") and not ENTRY.match("    n : int")
