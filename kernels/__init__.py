"""Taichi kernels of tiloop: pure functions that take arrays and fill arrays.

Only :mod:`tiloop.kernels.backend` initialises Taichi. Every other module here is imported
lazily, by the physics object that needs it, so that a scene compiles only the kernels it uses.
"""

# the backend first: it quiets Taichi's start-up banner before a kernel module imports Taichi
from tiloop.kernels import backend as _backend  # noqa: F401
