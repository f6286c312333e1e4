"""The model: what a scene describes and the equation of motion it defines.

Layer 1 of the package (it imports nothing else of tiloop's but ``tiloop.kernels``).

- :mod:`~tiloop.model.schema`: declarative validation of TOML tables (``Key``, ``SceneError``).
- :mod:`~tiloop.model.scene`: ``Scene`` and ``load``/``loads``, derived from the registries.
- :mod:`~tiloop.model.methods`: the integration methods a scene may name.
- :mod:`~tiloop.model.geometry`: bonds, bending angles, non-bonded pairs (one definition).
- :mod:`~tiloop.model.forces`: ``Force`` and its registry (FENE, bending, gravity, contact...).
- :mod:`~tiloop.model.hydro`: ``Mobility`` and its registry (free-draining, RPY, multipole).
- :mod:`~tiloop.model.system`: ``System`` (forces + one mobility) and ``build(scene)``.
"""
