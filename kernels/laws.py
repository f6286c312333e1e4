"""The force laws the kernels of :mod:`tiloop.kernels.forces` know, by number.

Importing this module does not start Taichi, so that :mod:`tiloop.model.forces` can name the law of
each Force class without compiling anything.
"""

FENE, HARMONIC, SOFT, CONTACT = 0, 1, 2, 3
"""Laws of ``pair_terms``: FENE and harmonic bonds, soft repulsion, rough contact."""

BEND_HARMONIC, BEND_KRATKY_POROD = 0, 1
"""Bending laws of ``angle_terms``."""
