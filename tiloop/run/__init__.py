"""Running a scene: initial shapes, the integrator, the simulation loop and its writers.

Layer 5 (imports the layers below).

- :mod:`~tiloop.run.initial`: initial bead positions of a scene.
- :mod:`~tiloop.run.integrate`: one driver over scipy's OdeSolver interface (``RunResult``).
- :mod:`~tiloop.run.simulation`: ``Simulation`` (system + integrator + times + writers).
- :mod:`~tiloop.run.writers`: ``Writer`` and the writers (memory, trajectory, checkpoint, rerun).
- :mod:`~tiloop.io.progress`: the progress line.
- :mod:`~tiloop.run.runner`: a scene file to a trajectory file, resumable (``tiloop run``).
"""
