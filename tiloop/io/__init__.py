"""Files: H5MD trajectories and the checkpoints that let a run resume.

Layer 2 (imports :mod:`tiloop.model`).

- :mod:`~tiloop.io.trajectory`: ``read`` (a ``Record`` of frames), ``TrajectoryWriter``.
- :mod:`~tiloop.io.checkpoint`: the solver state saved beside a trajectory, atomically.
"""
