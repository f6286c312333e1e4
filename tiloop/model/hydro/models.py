"""The mobility base class and the two cheap models, free-draining and RPY, in paper units.

Units (docs/model.md): bead diameter ``d = 1``, ``pi * eta = 1``; an isolated bead under unit
force moves at exactly ``1/3``.
"""

from __future__ import annotations

import abc
import functools
from typing import Any, ClassVar

import numpy as np

from tiloop.model.schema import Key

SELF_MOBILITY = 1.0 / 3.0
"""Translational mobility of an isolated bead, 1 / (3 pi eta d), in paper units."""

RADIUS = 0.5
"""Bead (sphere) radius ``a = d / 2`` [d]."""


def as_positions(positions: Any, name: str = "positions") -> np.ndarray:
    """Return ``positions`` as a C-contiguous float64 array of shape (N, 3), or raise ValueError."""
    r = np.ascontiguousarray(positions, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3 or r.shape[0] < 1:
        raise ValueError(f"{name} must have shape (N, 3) with N >= 1, got {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return r


def as_positions_and_forces(positions: Any, forces: Any) -> tuple[np.ndarray, np.ndarray]:
    """``positions`` (:func:`as_positions`) and ``forces`` as float64 arrays of the same shape
    (N, 3), or raise ValueError naming the mismatch."""
    r = as_positions(positions)
    f = np.ascontiguousarray(forces, dtype=np.float64)
    if f.shape != r.shape:
        raise ValueError(f"forces must have shape {r.shape} like positions, got {f.shape}")
    return r, f


class Linearization(abc.ABC):
    """A mobility's first-order change about one configuration, the forces held there.

    About positions ``r`` with forces ``F``, the velocities ``v = mu(r) F`` change to first
    order by ``dv = mu dF + C dr`` for a displacement ``dr`` and a change of the forces ``dF``,
    with ``C = (d mu / d r) . F`` the configuration derivative. Built by
    :meth:`Mobility.linearization`, which evaluates the mobility at ``r`` once and keeps here
    what that evaluation computed, so that ``C`` and each directional derivative cost a
    fraction of another evaluation.

    A model's subclass must provide:

    1. ``_derivative()``: ``C``, shape (3N, 3N), float64 [1 / tau_b], flat index ``3 i + a``
       (row: velocity, column: position), exact to rounding.
    2. ``_derivative_product(dr)``: for a validated displacement ``dr`` of shape (N, 3),
       float64 [d], the product ``C dr`` of shape (3N,), float64 [d / tau_b], computed without
       forming ``C``.

    Parameters
    ----------
    positions : ndarray, shape (N, 3), float64 [d]
    forces : ndarray, shape (N, 3), float64 [G/N]
    matrix : ndarray, shape (3N, 3N), float64 [1 / (pi eta d)]
        ``mu(r)``, as :meth:`Mobility.matrix` gives it.

    Attributes
    ----------
    positions, forces, matrix
        As given.

    Examples
    --------
    >>> r, f = [[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]], [[0.0, 0.0, -1.0]] * 2
    >>> lin = FreeDraining().linearization(r, f)
    >>> lin.jvp(np.ones((2, 3)), [[0.0, 0.0, 3.0], [0.0, 0.0, 0.0]])[0]  # mu dF: C is zero
    array([0., 0., 1.])
    """

    def __init__(self, positions: np.ndarray, forces: np.ndarray, matrix: np.ndarray) -> None:
        self.positions = positions
        self.forces = forces
        self.matrix = matrix

    def derivative(self) -> np.ndarray:
        """The configuration derivative ``C = (d mu / d r) . F``.

        Returns
        -------
        ndarray, shape (3N, 3N), float64 [1 / tau_b]
            ``C[3 i + a, 3 k + b] = sum_j,c d mu_ij,ac / d r_kb F_jc``.
        """
        return self._derivative()

    def jvp(self, displacement: Any, force_change: Any) -> np.ndarray:
        """The directional derivative of the velocities, ``dv = mu dF + C dr``, without
        forming ``C``.

        Parameters
        ----------
        displacement : array_like, shape (N, 3), float64 [d]
            ``dr``.
        force_change : array_like, shape (N, 3), float64 [G/N]
            ``dF``, the forces' change along ``dr`` (zero for the mobility's own part alone).

        Returns
        -------
        ndarray, shape (N, 3), float64 [d / tau_b]
        """
        shape = self.positions.shape
        dr = np.ascontiguousarray(displacement, dtype=np.float64)
        df = np.ascontiguousarray(force_change, dtype=np.float64)
        for name, value in (("displacement", dr), ("force_change", df)):
            if value.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {value.shape}")
        out = self._derivative_product(dr)
        out += self.matrix @ df.ravel()
        return out.reshape(shape)

    @abc.abstractmethod
    def _derivative(self) -> np.ndarray: ...

    @abc.abstractmethod
    def _derivative_product(self, dr: np.ndarray) -> np.ndarray: ...


class Mobility(abc.ABC):
    """Base class of every hydrodynamic model; its public methods are the only entry points.

    A subclass must provide:

    1. ``name``: the class attribute under which :func:`mobility` knows it.
    2. ``_matrix(r)``: for ``r`` of shape (N, 3), float64 [d], already validated, the symmetric
       positive definite torque-free translational mobility of shape (3N, 3N), float64
       [1 / (pi eta d)], flat index ``3 * i + a``.
    3. optionally ``_velocities(r, f)`` when a matrix-free product is cheaper than the matrix.
    4. ``settings()``: a dict of the options that define the model (stored in trajectories).
    5. ``options``: the class attribute declaring, as :class:`~tiloop.model.schema.Key` by name, the
       keyword options its constructor takes (the scene's ``[hydrodynamics]`` keys besides
       ``model``); none by default.
    6. optionally ``_close_pair_derivative(r, f)``: for validated ``r`` and ``f`` of shape (N, 3),
       the configuration derivative of the velocities at fixed forces, ``(d mu / d r) . f``, of
       shape (3N, 3N), float64 [1 / tau_b], flat index ``3 * i + a`` (row: velocity, column:
       position), restricted to the terms the model says matter; or None when they are
       negligible at ``r`` (the default: free-draining has none, RPY's is smooth on the scale
       of d). A hook that evaluates the mobility at ``r`` on the way hands its translational
       block to ``_remember(r, mu)``, which counts the evaluation and caches it for
       ``matrix(r)``.
    7. optionally ``_linearization(r, f)``: the model's :class:`Linearization` at validated
       ``r`` and ``f`` (the mobility there, its configuration derivative ``(d mu / d r) . f``
       and the directional derivative along any displacement, exact to rounding: closed forms,
       no difference step), having handed the mobility at ``r`` to ``_remember``; None (the
       default) where the model has none, and the Jacobian of the motion then takes
       differences of the mobility (:func:`tiloop.dynamics.jacobian.mobility_derivative`).

    The base class validates shapes, casts to float64, counts evaluations and keeps the matrix of
    the last configuration, so the Jacobian of an implicit step reuses the right-hand side's
    evaluation at the same positions.

    Attributes
    ----------
    evaluations : int
        Number of distinct mobility evaluations (cache hits are not counted).
    """

    name: ClassVar[str] = ""
    options: ClassVar[dict[str, Key]] = {}

    def __init__(self) -> None:
        self.evaluations = 0
        self._cached_r: np.ndarray | None = None
        self._cached_mu: np.ndarray | None = None

    def matrix(self, positions: Any) -> np.ndarray:
        """Torque-free translational mobility.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]

        Returns
        -------
        ndarray, shape (3N, 3N), float64 [1 / (pi eta d)]
        """
        r = as_positions(positions)
        if self._cached_r is not None and np.array_equal(r, self._cached_r):
            return self._cached_mu
        mu = self._matrix(r)
        self._remember(r, mu)
        return mu

    def velocities(self, positions: Any, forces: Any) -> np.ndarray:
        """Bead velocities for given external forces, torque-free beads.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]
        forces : array_like, shape (N, 3), float64 [G/N]

        Returns
        -------
        ndarray, shape (N, 3), float64 [d / tau_b]
        """
        r, f = as_positions_and_forces(positions, forces)
        return (self.matrix(r) @ f.ravel()).reshape(r.shape)

    def close_pair_derivative(
        self, positions: Any, forces: Any, pairs: Any = None
    ) -> np.ndarray | None:
        """Configuration derivative of the velocities at fixed forces, ``(d mu / d r) . F``.

        The full Jacobian of the right-hand side ``mu(r) F(r)`` is ``mu dF/dr`` plus this term.
        Models return only the part that matters (the lubrication of close pairs for the
        multipole method) and None where it is negligible, so a caller adds it only when it is
        not None. When it is not None, the mobility at ``positions`` was evaluated on the way
        and ``matrix(positions)`` is then a cache hit.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]
        forces : array_like, shape (N, 3), float64 [G/N]
        pairs : array_like, shape (M, 2), int, optional
            Only these pairs of beads may contribute (default: every pair).

        Returns
        -------
        ndarray, shape (3N, 3N), float64 [1 / tau_b], or None
            ``C[3 i + a, 3 k + b] = sum_j,c d mu_ij,ac / d r_kb F_jc``.

        Examples
        --------
        >>> r, f = [[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]], [[0.0, 0.0, -1.0]] * 2
        >>> print(RPY().close_pair_derivative(r, f))
        None
        """
        r, f = as_positions_and_forces(positions, forces)
        if pairs is not None:
            pairs = np.asarray(pairs)
            if pairs.ndim != 2 or pairs.shape[1] != 2 or not np.issubdtype(pairs.dtype, np.integer):
                raise ValueError(
                    f"pairs must be integer bead pairs of shape (M, 2), got {pairs.shape}"
                )
            if pairs.size and (pairs.min() < 0 or pairs.max() >= len(r)):
                raise ValueError(f"pairs must name beads 0 .. {len(r) - 1}")
        return self._close_pair_derivative(r, f, pairs)

    def linearization(self, positions: Any, forces: Any) -> Linearization | None:
        """The mobility at ``positions`` with what its first-order change needs, for the forces
        ``forces`` held there: its matrix, the configuration derivative ``C = (d mu / d r) . F``
        and the directional derivative along any displacement (:class:`Linearization`); None
        where the model has no closed form of ``C``.

        The mobility at ``positions`` is evaluated once (counted, and cached for
        ``matrix(positions)``) and what its evaluation computed is kept, so that the derivative
        and each directional derivative cost a fraction of another evaluation.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]
        forces : array_like, shape (N, 3), float64 [G/N]

        Returns
        -------
        Linearization or None

        Examples
        --------
        >>> r, f = [[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]], [[0.0, 0.0, -1.0]] * 2
        >>> lin = RPY().linearization(r, f)
        >>> dr = [[0.0, 0.0, 0.0], [0.0, 0.0, 1e-3]]
        >>> round(float(lin.jvp(dr, np.zeros((2, 3)))[0, 2]), 12)  # 1e-3 d(mu_12,zz f)/dz
        5.46875e-05
        """
        r, f = as_positions_and_forces(positions, forces)
        return self._linearization(r, f)

    def configuration_derivative(self, positions: Any, forces: Any) -> np.ndarray | None:
        """The whole configuration derivative ``C = (d mu / d r) . F`` at fixed forces, exact
        to rounding; None where the model has no closed form of it
        (``linearization(positions, forces).derivative()``).

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]
        forces : array_like, shape (N, 3), float64 [G/N]

        Returns
        -------
        ndarray, shape (3N, 3N), float64 [1 / tau_b], or None
            ``C[3 i + a, 3 k + b] = sum_j,c d mu_ij,ac / d r_kb F_jc``, every pair included.

        Examples
        --------
        >>> r, f = [[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]], [[0.0, 0.0, -1.0]] * 2
        >>> c = RPY().configuration_derivative(r, f)
        >>> round(float(c[2, 5]), 12)  # -d(mu_12,zz)/dz = 1/(4 z^2) - 1/(8 z^4) at z = 2
        0.0546875
        """
        linear = self.linearization(positions, forces)
        return None if linear is None else linear.derivative()

    @property
    def exact_derivative(self) -> bool:
        """Whether :meth:`linearization` has a closed form here (its hook is provided),
        without computing it."""
        return type(self)._linearization is not Mobility._linearization

    def settings(self) -> dict[str, Any]:
        """Options that define this model, for the trajectory metadata."""
        return {"model": self.name}

    def _remember(self, r: np.ndarray, mu: np.ndarray) -> None:
        """Count one evaluation of the mobility ``mu`` (3N, 3N) at ``r`` and cache it."""
        self.evaluations += 1
        self._cached_r, self._cached_mu = r.copy(), mu

    def _close_pair_derivative(
        self, r: np.ndarray, f: np.ndarray, pairs: np.ndarray | None
    ) -> np.ndarray | None:
        return None

    def _linearization(self, r: np.ndarray, f: np.ndarray) -> Linearization | None:
        return None

    @abc.abstractmethod
    def _matrix(self, r: np.ndarray) -> np.ndarray: ...


class FreeDraining(Mobility):
    """No hydrodynamic interactions: ``mu_ij = delta_ij / (3 pi eta d)``.

    Examples
    --------
    >>> FreeDraining().velocities([[0.0, 0.0, 0.0]], [[0.0, 0.0, -1.0]])
    array([[ 0.        ,  0.        , -0.33333333]])
    """

    name = "free-draining"

    def _matrix(self, r: np.ndarray) -> np.ndarray:
        return SELF_MOBILITY * np.eye(3 * len(r))

    def _linearization(self, r: np.ndarray, f: np.ndarray) -> Linearization:
        return _Constant(r, f, self.matrix(r))


class _Constant(Linearization):
    """The linearization of a mobility that does not depend on the positions: ``C = 0``."""

    def _derivative(self) -> np.ndarray:
        return np.zeros((self.positions.size, self.positions.size))

    def _derivative_product(self, dr: np.ndarray) -> np.ndarray:
        return np.zeros(dr.size)


class RPY(Mobility):
    """Rotne-Prager-Yamakawa mobility with the overlapping-sphere form of Zuk et al. (2014).

    For centre distance ``r >= d``: ``mu_ij = 1/(8 pi eta r) [(1 + d^2/(6 r^2)) I +
    (1 - d^2/(2 r^2)) rr/r^2]``; for ``r < d``: ``mu_ij = 1/(3 pi eta d) [(1 - 9 r/(16 d)) I +
    3 r/(16 d) rr/r^2]``. Evaluated in a Taichi kernel (:mod:`tiloop.kernels.rpy`).

    Examples
    --------
    >>> mu = RPY().matrix([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    >>> round(float(mu[2, 5]), 12)  # 1/(8 r) (2 - 1/(3 r^2)) at r = 2
    0.119791666667
    """

    name = "rpy"

    def _matrix(self, r: np.ndarray) -> np.ndarray:
        from tiloop.kernels import rpy  # Taichi: compiled on first use

        return rpy.matrix(r)

    def _linearization(self, r: np.ndarray, f: np.ndarray) -> Linearization:
        return _RPYLinearization(r, f, self.matrix(r))


class _RPYLinearization(Linearization):
    """RPY's closed forms: ``C`` from a Taichi kernel (:func:`tiloop.kernels.rpy.derivative`),
    its product with a displacement from the pair terms in numpy.

    The pair block ``mu_ij = a(s) I + b(s) u u^T`` of ``R = r_j - r_i`` (``s = |R|``,
    ``u = R / s``) times ``F_j`` changes along ``dr_j`` by ``G_ij dr_j`` with ``G_ij = A_ij
    u^T + gamma_ij I + (b / s) u F_j^T``, ``A_ij = a' F_j + (b' - 2 b / s) (u . F_j) u``,
    ``gamma_ij = (b / s) (u . F_j)``, so that ``(C dr)_i = sum_j G_ij (dr_j - dr_i)``. The
    terms that do not depend on ``dr`` are computed once, at the first product.
    """

    def _derivative(self) -> np.ndarray:
        from tiloop.kernels import rpy  # Taichi: compiled on first use

        return rpy.derivative(self.positions, self.forces)

    @functools.cached_property
    def _pair_terms(self) -> tuple[np.ndarray, ...]:
        """``u``, ``A`` and ``(b / s) u`` of every pair as planes ``[c, i, j]`` (3, N, N),
        ``gamma`` (N, N), all zero on the diagonal, and ``sum_j G_ij`` (N, 3, 3)."""
        r, f = self.positions, self.forces
        columns = np.ascontiguousarray(r.T)
        big_r = columns[:, None, :] - columns[:, :, None]  # [c, i, j] = (r_j - r_i)_c
        s = np.sqrt(np.einsum("cij,cij->ij", big_r, big_r))
        np.fill_diagonal(s, 1.0)  # the diagonal's terms are zeroed below
        u = big_r / s
        far = s >= 1.0
        s2 = s * s
        da = np.where(far, -1.0 / (8.0 * s2) - 1.0 / (16.0 * s2 * s2), -3.0 / 16.0)
        db = np.where(far, -1.0 / (8.0 * s2) + 3.0 / (16.0 * s2 * s2), 1.0 / 16.0)
        b_over_s = np.where(far, (1.0 - 1.0 / (2.0 * s2)) / (8.0 * s2), 1.0 / 16.0)
        for coefficient in (da, db, b_over_s):
            np.fill_diagonal(coefficient, 0.0)
        uf = np.einsum("cij,jc->ij", u, f)
        a = da * np.ascontiguousarray(f.T)[:, None, :] + (db - 2.0 * b_over_s) * uf * u
        bu = b_over_s * u
        gamma = b_over_s * uf
        total = np.einsum("aij,bij->iab", a, u) + np.einsum("aij,jb->iab", bu, f)
        total += gamma.sum(axis=1)[:, None, None] * np.eye(3)
        return u, a, bu, gamma, total

    def _derivative_product(self, dr: np.ndarray) -> np.ndarray:
        u, a, bu, gamma, total = self._pair_terms
        along = np.einsum("cij,cj->ij", u, np.ascontiguousarray(dr.T))  # u_ij . dr_j
        out = np.einsum("cij,ij->ci", a, along)
        out += bu @ np.einsum("jc,jc->j", self.forces, dr)
        out = out.T + gamma @ dr
        out -= np.einsum("iab,ib->ia", total, dr)
        return out.ravel()
