"""The laws and layouts the kernels know, by number and by position.

Importing this module does not start Taichi, so that :mod:`tiloop.model.forces` can name the law
of each Force class, and :mod:`tiloop.model.hydro.resistance` the order of the two-sphere
functions, without compiling anything.
"""

FENE, HARMONIC, SOFT, CONTACT = 0, 1, 2, 3
"""Laws of ``pair_terms``: FENE and harmonic bonds, soft repulsion, rough contact."""

BEND_HARMONIC, BEND_KRATKY_POROD = 0, 1
"""Bending laws of ``angle_terms``."""

TWO_SPHERE_FUNCTIONS = (
    "XA11",
    "XA12",
    "YA11",
    "YA12",
    "YB11",
    "YB12",
    "XC11",
    "XC12",
    "YC11",
    "YC12",
)
"""The ten scalar two-sphere friction functions (Jeffrey-Onishi), in the order of the
lubrication kernel's arrays and of :func:`tiloop.model.hydro.resistance.scalars`."""

TWO_SPHERE_PARITY = {
    name: (0 if name in ("XA11", "YA11", "YB12", "XC11", "YC11") else 1)
    for name in TWO_SPHERE_FUNCTIONS
}
"""0 where a function's series in t = d / r has only even powers, 1 where only odd."""
