"""The package's benchmarks (``tiloop bench``): what accuracy costs in time on this machine.

Layer 7 (imports the layers below).

- :mod:`~tiloop.bench.ladder`: the mobility ladder, integrators and scaling tables.
- :mod:`~tiloop.bench.modes`: the integrator ladder in the oscillating and rotating modes.
"""
