"""Analysis of trajectories: observables, fits and the dynamical mode.

Layer 3 (imports :mod:`tiloop.model` and :mod:`tiloop.io`).

- :mod:`~tiloop.analysis.observables`: centre of mass, gyration tensor, normal, angles, curvature.
- :mod:`~tiloop.analysis.fitting`: least-squares fits with their uncertainty and quality.
- :mod:`~tiloop.analysis.modes`: the modes' names, parameters and decision (``classify``).
- :mod:`~tiloop.analysis.report`: what ``tiloop analyze`` prints (``analyze``).
"""
