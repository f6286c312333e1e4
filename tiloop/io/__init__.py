"""Files: H5MD trajectories and the checkpoints that let a run resume.

Layer 2 (imports :mod:`tiloop.model`).

- :mod:`~tiloop.io.trajectory`: ``read`` (a ``Record`` of frames), ``TrajectoryWriter``.
- :mod:`~tiloop.io.checkpoint`: the state a run resumes from, saved beside a trajectory
  atomically, and a finished run's inside it.
- :mod:`~tiloop.io.files`: what both share: ``TrajectoryError``, ``StorageError``, opening a
  file another process may be writing just now.
"""
