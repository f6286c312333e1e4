"""Bead forces: each answers energy, forces and Jacobian (docs/model.md, "Energies and forces").

Units: positions [d], forces [G/N], energies [(G/N) d]. The Jacobian is dF/dr with flat index
``3 * i + a`` (the ravel of an (N, 3) array), shape (3N, 3N).
"""

from __future__ import annotations

import abc
import functools
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any, ClassVar

import numpy as np

from tiloop.kernels import laws
from tiloop.model.fibre import Fibre
from tiloop.model.hydro import as_positions
from tiloop.model.schema import Key, positive


class FENERangeError(ValueError):
    """A FENE bond outside (d, 2 l0 - d): a numerical failure, never a state."""

    def __init__(self, bond: int, length: float, low: float, high: float) -> None:
        self.bond, self.length = bond, length
        super().__init__(
            f"FENE bond {bond} has length {length:.6g} d, outside its range ({low:.6g}, {high:.6g})"
        )


class Force(abc.ABC):
    """Base class of every bead force.

    A subclass must provide:

    1. ``name``: a short identifier stored in trajectory metadata.
    2. ``_terms(r, want_hess)``: energy per element (E,), gradient per element (E, V, 3) and,
       when ``want_hess``, Hessian per element (E, 3V, 3V), with respect to the V local vectors
       of elements of P beads listed in ``self.elements`` (E, P), int32; ``local`` (V, P) is
       the constant derivative of the local vectors by the bead positions; and the bead forces
       (N, 3), either as ``_section()``, the law and parameters with which the element-forces
       kernel adds the elements' terms in order (the right-hand side asks for forces most
       often: all such forces of a system in one launch, :func:`total`, nothing scattered in
       Python; their Hessians likewise, :func:`total_jacobian`), or as ``_forces(r)``.
       Subclasses without elements (gravity) override ``_energy``, ``_forces`` and
       ``_jacobian`` instead.
    3. ``settings()``: the parameters that define the force.
    4. For the registry (:data:`REGISTRY`, from which the scene's ``[effects]`` keys come):
       ``effect``, the ``[effects]`` key that selects it; ``choice``, the value of that key
       that does (None: the key is a switch, ``effect = true``); ``default``, whether it is
       selected when a scene leaves the key out; ``options``, the further ``[effects]`` keys
       it takes (allowed only when it is selected); ``from_scene(fibre, effects)``, the
       force a scene asks for.
    5. Where its law has a domain (diverges at its edge): ``_margins(r)``, each element's
       distance to that edge, shape (E,) [d] (the default, None, says it has none); and, where
       it keeps non-bonded beads from touching, ``contact_range``, the surface gap below which
       it does.

    The public methods validate positions, cast to float64, count evaluations and scatter the
    per-element terms onto beads in a fixed order (deterministic sums).

    Attributes
    ----------
    evaluations : dict
        Counts of ``energy``, ``forces`` and ``jacobian`` calls.
    contact_range : float [d]
        The surface gap below which the force holds non-bonded beads apart, with a force that
        diverges at contact: the floor of their gaps. 0 for a force that sets none.
    """

    name: ClassVar[str] = ""
    effect: ClassVar[str] = ""
    choice: ClassVar[str | None] = None
    default: ClassVar[bool] = False
    options: ClassVar[dict[str, Key]] = {}
    elements: np.ndarray
    local: ClassVar[np.ndarray] = np.zeros((0, 0))
    contact_range: float = 0.0

    def __init__(self, n_beads: int) -> None:
        self.n_beads = n_beads
        self.evaluations = {"energy": 0, "forces": 0, "jacobian": 0}

    @classmethod
    def from_scene(cls, fibre: Fibre, effects: Mapping[str, Any]) -> Force:
        """The force of this class that a scene's ``[fibre]`` and ``[effects]`` ask for."""
        raise NotImplementedError(f"{cls.__name__} is not a scene choice")

    def _check(self, positions: Any) -> np.ndarray:
        r = as_positions(positions)
        if len(r) != self.n_beads:
            raise ValueError(f"positions must have {self.n_beads} beads, got {len(r)}")
        return r

    def energy(self, positions: Any) -> float:
        """Potential energy; ``inf`` outside the force's domain.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]

        Returns
        -------
        float [(G/N) d]
        """
        self.evaluations["energy"] += 1
        return self._energy(self._check(positions))

    def forces(self, positions: Any) -> np.ndarray:
        """Forces ``-dU/dr`` on the beads.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]

        Returns
        -------
        ndarray, shape (N, 3), float64 [G/N]
        """
        self.evaluations["forces"] += 1
        return self._forces(self._check(positions))

    def jacobian(self, positions: Any) -> np.ndarray:
        """Force derivative ``dF/dr``, flat index ``3 i + a``.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]

        Returns
        -------
        ndarray, shape (3N, 3N), float64 [G/(N d)], symmetric
        """
        self.evaluations["jacobian"] += 1
        return self._jacobian(self._check(positions))

    def margins(self, positions: Any) -> np.ndarray | None:
        """Distance of each element to the edge of the law's domain, where the law diverges.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]

        Returns
        -------
        ndarray, shape (E,), float64 [d], or None
            Positive inside the domain; None for a force defined everywhere.
        """
        return self._margins(self._check(positions))

    def _margins(self, r: np.ndarray) -> np.ndarray | None:
        return None

    def settings(self) -> dict[str, Any]:
        return {"name": self.name}

    # Element-based forces: scatter per-element terms (subclasses implement _terms).

    def _terms(self, r: np.ndarray, want_hess: bool):
        raise NotImplementedError

    def _energy(self, r: np.ndarray) -> float:
        return float(np.sum(self._terms(r, False)[0]))

    def _outside(self, r: np.ndarray, element: int) -> Exception:
        """The error of element ``element`` out of its law's domain at ``r`` (N, 3) [d]."""
        beads = " and ".join(str(int(b)) for b in self.elements[element])
        return ValueError(f"{self.name}: beads {beads} are outside the law's domain")

    def _section(self) -> tuple[int, float, float, float] | None:
        """The law and its three parameters with which the element-forces kernel
        (:func:`tiloop.kernels.forces.element_forces`) sums this force's elements onto the
        beads, or None (the default) when ``_forces`` gives the bead forces."""
        return None

    def _forces(self, r: np.ndarray) -> np.ndarray:
        """Forces (N, 3) [G/N] on the beads at positions ``r`` (N, 3) [d]; by default this
        force's section of the element-forces kernel (:meth:`_section`)."""
        out, bad = _launch(((self, self._section()),), r)
        if bad is not None:
            raise self._outside(r, bad[1])
        return out[0]

    def _jacobian(self, r: np.ndarray) -> np.ndarray:
        return self._on_beads(self._terms(r, True)[2])

    def _on_beads(self, hess: np.ndarray) -> np.ndarray:
        """The per-element Hessians ``hess`` (E, 3V, 3V) mapped onto the beads, summed and
        negated: dF/dr (3N, 3N) [G/(N d)]."""
        e, v, p = len(self.elements), len(self.local), self.elements.shape[1]
        h = hess.reshape(e, v, 3, v, 3)
        # per bead pair (p, q): -sum_(v, w) local[v, p] local[w, q] h[:, v, :, w, :], the
        # terms in the order of v, then w, and added onto the beads element after element
        # (bincount adds its weights in order): the sums of einsum and np.add.at, bit for bit
        per_bead = np.empty((e, p, 3, p, 3))
        for (bp, bq), terms in _bead_pair_terms(self.local.tobytes(), v, p):
            acc = terms[0][2] * h[:, terms[0][0], :, terms[0][1], :]
            for tv, tw, coef in terms[1:]:
                acc += coef * h[:, tv, :, tw, :]
            np.negative(acc, out=per_bead[:, bp, :, bq, :])
        n3 = 3 * self.n_beads
        out = np.bincount(self._scatter, weights=per_bead.ravel(), minlength=n3 * n3)
        return out.reshape(n3, n3)

    @functools.cached_property
    def _scatter(self) -> np.ndarray:
        """Flat index ``3 N (3 i + a) + 3 j + b`` of every entry of the per-element Hessians on
        the beads, in the order of ``per_bead`` (E, P, 3, P, 3) of :meth:`_on_beads`, int64."""
        e, p = self.elements.shape
        idx = (3 * self.elements[:, :, None].astype(np.int64) + np.arange(3)).reshape(e, 3 * p)
        return (3 * self.n_beads * idx[:, :, None] + idx[:, None, :]).ravel()

    def _buffers(self, want_hess: bool):
        e, v = len(self.elements), len(self.local)
        hess_shape = (e, 3 * v, 3 * v) if want_hess else (1, 1, 1)
        return np.empty(e), np.empty((e, v, 3)), np.empty(hess_shape)


@functools.cache
def _bead_pair_terms(
    local: bytes, v: int, p: int
) -> tuple[tuple[tuple[int, int], tuple[tuple[int, int, float], ...]], ...]:
    """The nonzero terms ``(v, w, local[v, p] local[w, q])`` of each bead pair ``(p, q)`` of an
    element, in the order of v, then w, for ``local`` (V, P) given as its float64 bytes."""
    matrix = np.frombuffer(local, dtype=np.float64).reshape(v, p)
    pairs = []
    for bp in range(p):
        for bq in range(p):
            terms = tuple(
                (tv, tw, float(matrix[tv, bp] * matrix[tw, bq]))
                for tv in range(v)
                for tw in range(v)
                if matrix[tv, bp] * matrix[tw, bq] != 0.0
            )
            if terms:
                pairs.append(((bp, bq), terms))
    return tuple(pairs)


def total(forces: Sequence[Force], positions: Any) -> np.ndarray:
    """The sum of the bead forces of ``forces``, added in list order.

    Every force counts one evaluation, as with :meth:`Force.forces`; the forces that have a
    kernel section (:meth:`Force._section`) are evaluated together, in one launch of the
    element-forces kernel, the others one by one.

    Parameters
    ----------
    forces : sequence of Force
    positions : array_like, shape (N, 3), float64 [d]

    Returns
    -------
    ndarray, shape (N, 3), float64 [G/N]

    Raises
    ------
    ValueError
        For positions of a shape the forces do not take, or the error of the first force (in
        list order) met outside its domain (:class:`FENERangeError`,
        :class:`ContactOverlapError`).

    Examples
    --------
    >>> r = [[0.0, 0.0, 0.0], [1.01, 0.0, 0.0], [0.505, 0.874685, 0.0]]
    >>> out = total([FENE(3, True, k=100.0, l0=1.01), Gravity(3)], r)
    >>> out.shape, bool(abs(out[:, 2] + 1.0).max() < 1e-4)
    ((3, 3), True)
    """
    return _summed(forces, positions, jacobian=False)


def total_jacobian(forces: Sequence[Force], positions: Any) -> np.ndarray:
    """The sum of the force Jacobians of ``forces``, added in list order.

    Every force counts one evaluation, as with :meth:`Force.jacobian`; the per-element
    Hessians of the forces that have a kernel section come from one kernel launch.

    Parameters
    ----------
    forces : sequence of Force
    positions : array_like, shape (N, 3), float64 [d]

    Returns
    -------
    ndarray, shape (3N, 3N), float64 [G/(N d)]

    Raises
    ------
    ValueError
        As :func:`total`.
    """
    return _summed(forces, positions, jacobian=True)


def _summed(forces: Sequence[Force], positions: Any, jacobian: bool) -> np.ndarray:
    """:func:`total`, or with ``jacobian`` :func:`total_jacobian`."""
    r = as_positions(positions)
    for force in forces:
        if force.n_beads != len(r):
            raise ValueError(f"positions must have {force.n_beads} beads, got {len(r)}")
    plan = tuple((force, force._section()) for force in forces)
    terms, bad = _launch(tuple(item for item in plan if item[1] is not None), r, jacobian)
    size = 3 * len(r) if jacobian else len(r)
    out = np.zeros((size, size) if jacobian else (size, 3))
    k = 0
    for force, section in plan:
        force.evaluations["jacobian" if jacobian else "forces"] += 1
        if section is None:
            out += force._jacobian(r) if jacobian else force._forces(r)
            continue
        if bad is not None and bad[0] == k:
            raise force._outside(r, bad[1])
        out += force._on_beads(terms[k]) if jacobian else terms[k]
        k += 1
    return out


def _launch(
    sections: tuple[tuple[Force, tuple[int, float, float, float]], ...],
    r: np.ndarray,
    hessians: bool = False,
) -> tuple[list[np.ndarray], tuple[int, int] | None]:
    """One launch of the element-forces kernel (or, with ``hessians``, the element-Hessians
    kernel) for the ``(force, its kernel section)`` pairs at ``r`` (N, 3) [d].

    Returns
    -------
    list of ndarray
        Per section, the bead forces (N, 3), float64 [G/N], or the per-element Hessians
        (E, 3V, 3V), float64 [G/(N d)].
    tuple of int, or None
        The first (section, element) out of its law's domain, or None.
    """
    ints, params, counts, shapes = _packed(len(r), sections)
    if not hessians:
        shapes = ((len(r), 3),) * len(sections)
    sizes = [int(np.prod(shape)) for shape in shapes]
    flags = int(counts[-1]) if hessians else 1  # per element, or the first bad element
    data = np.zeros(len(params) + r.size + sum(sizes) + flags)
    data[: len(params)] = params
    data[len(params) : len(params) + r.size] = r.ravel()
    ends = len(params) + r.size + np.cumsum([0, *sizes])
    out = [data[a:b].reshape(s) for a, b, s in zip(ends[:-1], ends[1:], shapes, strict=True)]
    if not counts[-1]:
        return out, None
    from tiloop.kernels import forces as kern  # Taichi: compiled on first use

    if hessians:
        kern.element_hessians(ints, data)
        bad = np.flatnonzero(data[len(data) - flags :])
        first_bad = int(bad[0]) if len(bad) else -1
    else:
        kern.element_forces(ints, data)
        first_bad = int(data[-1])
    if first_bad < 0:
        return out, None
    section = int(np.searchsorted(counts, first_bad, side="right")) - 1
    return out, (section, first_bad - int(counts[section]))


@functools.lru_cache(maxsize=16)
def _packed(
    n_beads: int, sections: tuple[tuple[Force, tuple[int, float, float, float]], ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[tuple[int, int, int], ...]]:
    """The kernels' view of ``(force, section)`` pairs: the int32 table and elements (see
    :func:`tiloop.kernels.forces.element_forces`), the float64 parameters (three per
    section), the elements before each section (S + 1,), and the shape of each section's
    per-element Hessians (E, 3V, 3V)."""
    sizes = [len(force.elements) for force, _ in sections]
    counts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    shapes = tuple((len(f.elements), 3 * len(f.local), 3 * len(f.local)) for f, _ in sections)
    entries = [e * width * width for e, width, _ in shapes]
    table = [len(sections), n_beads, int(counts[-1]), sum(entries)]
    first, hessians = 4 + 6 * len(sections), 0
    for (force, (law, *_)), size, offset, entry in zip(
        sections, sizes, counts[:-1], entries, strict=True
    ):
        beads = force.elements.shape[1]
        table += [beads, law, first, size, int(offset), hessians]
        first += beads * size
        hessians += entry
    elements = [np.ravel(force.elements) for force, _ in sections]
    ints = np.concatenate([np.array(table), *elements]).astype(np.int32)
    params = np.array([section[1:] for _, section in sections], dtype=np.float64).ravel()
    for array in (ints, params, counts):
        array.flags.writeable = False
    return ints, params, counts, shapes


def bonds(n_beads: int, closed: bool) -> np.ndarray:
    """Bonds (i, i+1), and (N-1, 0) for a loop; shape (M, 2), int32."""
    i = np.arange(n_beads if closed else n_beads - 1)
    return np.stack([i, (i + 1) % n_beads], axis=1).astype(np.int32)


def angles(n_beads: int, closed: bool) -> np.ndarray:
    """Bead triples (i-1, i, i+1) at which the fibre bends; shape (M, 3), int32.

    A loop bends at every bead (cyclic neighbours); an open fibre has no angle at its ends.
    """
    middle = np.arange(n_beads) if closed else np.arange(1, n_beads - 1)
    return np.stack([(middle - 1) % n_beads, middle, (middle + 1) % n_beads], axis=1).astype(
        np.int32
    )


def non_bonded(n_beads: int, closed: bool) -> np.ndarray:
    """Bead pairs (i, j), i < j, not joined by a bond; shape (M, 2), int32."""
    i, j = np.triu_indices(n_beads, k=1)
    bonded = (j - i == 1) | (closed & (i == 0) & (j == n_beads - 1))
    return np.stack([i[~bonded], j[~bonded]], axis=1).astype(np.int32)


_PAIR_LOCAL = np.array([[-1.0, 1.0]])  # x = r_j - r_i
_ANGLE_LOCAL = np.array(
    [[-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]]
)  # a = r_i - r_{i-1}, b = r_{i+1} - r_i


class _PairForce(Force):
    """A radial law of the distance of each pair in ``elements``
    (:func:`tiloop.kernels.forces.pair_terms`).

    A subclass gives ``_law()``, the law's number and its three parameters, and, where the law
    has a domain, ``_outside(r, pair)``, the error that names a pair outside it.
    """

    local = _PAIR_LOCAL

    @abc.abstractmethod
    def _law(self) -> tuple[int, float, float, float]: ...

    def _terms(self, r: np.ndarray, want_hess: bool):
        from tiloop.kernels import forces as kern  # Taichi: compiled on first use

        energy, grad, hess = self._buffers(want_hess)
        status = np.zeros(len(self.elements), dtype=np.int32)
        if len(self.elements):
            kern.pair_terms(
                r, self.elements, *self._law(), int(want_hess), energy, grad, hess, status
            )
        if status.any():
            raise self._outside(r, int(np.flatnonzero(status)[0]))
        return energy, grad, hess

    def _section(self) -> tuple[int, float, float, float]:
        return self._law()


class _Stretching(_PairForce):
    law: ClassVar[int]
    effect = "stretching"

    def __init__(self, n_beads: int, closed: bool, k: float, l0: float) -> None:
        super().__init__(n_beads)
        self.elements = bonds(n_beads, closed)
        self.k, self.l0 = float(k), float(l0)

    @classmethod
    def from_scene(cls, fibre: Fibre, effects: Mapping[str, Any]) -> Force:
        return cls(fibre.beads, fibre.closed, fibre.spring_constant, fibre.bond_length)

    def settings(self) -> dict[str, Any]:
        return {"name": self.name, "k": self.k, "l0": self.l0}

    def _law(self) -> tuple[int, float, float, float]:
        return self.law, self.k, self.l0, 1.0

    def _outside(self, r: np.ndarray, pair: int) -> Exception:
        i, j = self.elements[pair]
        length = float(np.linalg.norm(r[j] - r[i]))
        return FENERangeError(pair, length, 1.0, 2.0 * self.l0 - 1.0)


class FENE(_Stretching):
    """FENE bonds, ``U_S = -k (l0 - d)^2 / 2 sum_i ln(1 - ((l0 - l_i)/(l0 - d))^2)``.

    Diverges at ``l = d`` and ``l = 2 l0 - d``; a configuration outside raises
    :class:`FENERangeError` from ``forces``/``jacobian`` (``energy`` returns ``inf``).

    Parameters
    ----------
    n_beads : int
    closed : bool
    k : float
        Spring constant [G/(N d)]; the scene uses ``k = 16 A / l0``.
    l0 : float
        Rest length [d], > 1.

    Examples
    --------
    >>> f = FENE(3, True, k=100.0, l0=1.01)
    >>> r = [[0.0, 0.0, 0.0], [1.01, 0.0, 0.0], [0.505, 0.874685, 0.0]]
    >>> bool(abs(f.forces(r)).max() < 1e-4)
    True
    """

    name = "fene"
    law = laws.FENE
    choice = "fene"
    default = True

    def _energy(self, r: np.ndarray) -> float:
        try:
            return super()._energy(r)
        except FENERangeError:
            return float("inf")

    def _margins(self, r: np.ndarray) -> np.ndarray:
        """Distance of each bond length to the nearer end of (d, 2 l0 - d), shape (E,) [d]."""
        length = np.linalg.norm(r[self.elements[:, 1]] - r[self.elements[:, 0]], axis=1)
        return np.minimum(length - 1.0, 2.0 * self.l0 - 1.0 - length)


class HarmonicStretching(_Stretching):
    """Harmonic bonds ``U = k/2 sum_i (l_i - l0)^2`` (the small-strain limit of FENE)."""

    name = "harmonic"
    law = laws.HARMONIC
    choice = "harmonic"


class _Bending(Force):
    law: ClassVar[int]
    effect = "bending"
    local = _ANGLE_LOCAL

    def __init__(self, n_beads: int, closed: bool, A: float, l0: float) -> None:
        super().__init__(n_beads)
        self.elements = angles(n_beads, closed)
        self.A, self.l0 = float(A), float(l0)

    @classmethod
    def from_scene(cls, fibre: Fibre, effects: Mapping[str, Any]) -> Force:
        return cls(fibre.beads, fibre.closed, fibre.bending_stiffness, fibre.bond_length)

    def settings(self) -> dict[str, Any]:
        return {"name": self.name, "A": self.A, "l0": self.l0}

    def _terms(self, r: np.ndarray, want_hess: bool):
        from tiloop.kernels import forces as kern  # Taichi: compiled on first use

        energy, grad, hess = self._buffers(want_hess)
        if len(self.elements):
            kern.angle_terms(
                r, self.elements, self.law, self.A / self.l0, int(want_hess), energy, grad, hess
            )
        return energy, grad, hess

    def _section(self) -> tuple[int, float, float, float] | None:
        return self.law, self.A / self.l0, 0.0, 0.0


class HarmonicBending(_Bending):
    """Bending harmonic in the angle, ``U_B = sum_j A / (2 l0) beta_j^2`` (the paper's law).

    Parameters
    ----------
    n_beads : int
    closed : bool
    A : float
        Bending stiffness [(G/N) d^2]; the scene uses ``A = N^3 / B``.
    l0 : float
        Rest bond length [d].
    """

    name = "harmonic-bending"
    law = laws.BEND_HARMONIC
    choice = "harmonic"
    default = True


class KratkyPorod(_Bending):
    """Kratky-Porod bending ``U = sum_j A / l0 (1 - cos beta_j)`` (same small-angle limit)."""

    name = "kratky-porod"
    law = laws.BEND_KRATKY_POROD
    choice = "kratky-porod"


class HarmonicLocalBending(_Bending):
    """Bending harmonic in the angle with the prefactor from the actual bond lengths,
    ``U_B = sum_j A / (2 m_j) beta_j^2`` with ``m_j = (l_{j-1} + l_j) / 2`` the mean of the two
    bonds that meet at bead j (the arc length a bead stands for), instead of the rest length
    ``l0`` of the paper's law; the same at rest. A model variant, not the paper's.

    Parameters
    ----------
    n_beads : int
    closed : bool
    A : float
        Bending stiffness [(G/N) d^2].
    l0 : float
        Rest bond length [d] (kept in the settings; the law does not use it).
    """

    name = "harmonic-local-bending"
    law = laws.BEND_HARMONIC
    choice = "harmonic-local"

    def _terms(self, r: np.ndarray, want_hess: bool):
        from tiloop.kernels import forces as kern  # Taichi: compiled only when a force is used

        energy, grad, hess = self._buffers(want_hess)
        if not len(self.elements):
            return energy, grad, hess
        # the angle's part g = A beta^2 / 2 from the harmonic kernel, then U = g / m
        kern.angle_terms(r, self.elements, self.law, self.A, int(want_hess), energy, grad, hess)
        i0, i1, i2 = self.elements.T
        vec = np.stack([r[i1] - r[i0], r[i2] - r[i1]], axis=1)  # (E, 2, 3): a, b
        length = np.linalg.norm(vec, axis=2)  # (E, 2)
        unit = vec / length[:, :, None]
        m = 0.5 * length.sum(axis=1)  # (E,)
        dm = 0.5 * unit  # dm / d(a, b), (E, 2, 3)
        g, dg = energy.copy(), grad.copy()
        energy[:] = g / m
        grad[:] = dg / m[:, None, None] - (g / m**2)[:, None, None] * dm
        if want_hess:
            e = len(m)
            dg6, dm6 = dg.reshape(e, 6), dm.reshape(e, 6)
            eye = np.eye(3)
            d2m = np.zeros((e, 6, 6))
            for v in range(2):
                block = (eye - unit[:, v, :, None] * unit[:, v, None, :]) / (
                    2.0 * length[:, v, None, None]
                )
                d2m[:, 3 * v : 3 * v + 3, 3 * v : 3 * v + 3] = block
            cross = dg6[:, :, None] * dm6[:, None, :]
            hess[:] = (
                hess / m[:, None, None]
                - (cross + cross.transpose(0, 2, 1)) / (m**2)[:, None, None]
                + (2.0 * g / m**3)[:, None, None] * dm6[:, :, None] * dm6[:, None, :]
                - (g / m**2)[:, None, None] * d2m
            )
        return energy, grad, hess

    def _section(self) -> None:
        return None  # the prefactor depends on the bond lengths: summed here, not in the kernel

    def _forces(self, r: np.ndarray) -> np.ndarray:
        _, grad, _ = self._terms(r, False)
        per_bead = np.einsum("vp,eva->epa", self.local, grad)  # (E, 3, 3)
        out = np.zeros((self.n_beads, 3))
        np.add.at(out, self.elements, -per_bead)  # elements in order: a deterministic sum
        return out


class _NonBondedPair(_PairForce):
    """A pair law of the non-bonded beads with a strength and a range, the scene options
    ``<effect>_strength`` and ``<effect>_range``."""

    @classmethod
    def from_scene(cls, fibre: Fibre, effects: Mapping[str, Any]) -> Force:
        strength, reach = effects[f"{cls.effect}_strength"], effects[f"{cls.effect}_range"]
        return cls(fibre.beads, fibre.closed, strength, reach)

    def __init__(self, n_beads: int, closed: bool, strength: float, reach: float) -> None:
        super().__init__(n_beads)
        self.elements = non_bonded(n_beads, closed)
        self.strength, self.reach = float(strength), float(reach)

    def settings(self) -> dict[str, Any]:
        return {"name": self.name, "strength": self.strength, "reach": self.reach}


class SoftRepulsion(_NonBondedPair):
    """Soft repulsion ``U = strength (1 - r/reach)^2`` for non-bonded pairs closer than reach.

    Its force stays finite at contact (``2 strength (reach - 1) / reach^2`` at ``r = d``), so it
    keeps overlapping beads of a free-draining or RPY model apart but sets no floor to the gap
    of lubricated spheres pressed harder than that; :class:`Contact` does.

    Parameters
    ----------
    n_beads : int
    closed : bool
    strength : float [(G/N) d]
    reach : float [d]
    """

    name = "repulsion"
    effect = "repulsion"
    options = {
        "repulsion_strength": Key(
            float, default=100.0, check=positive, rule="a positive energy [G d / N]"
        ),
        "repulsion_range": Key(float, default=1.0, check=positive, rule="a positive distance [d]"),
    }

    def _law(self) -> tuple[int, float, float, float]:
        return laws.SOFT, self.strength, self.reach, 0.0


class ContactOverlapError(ValueError):
    """Two non-bonded beads touch or overlap under the contact model: never a state."""


class Contact(_NonBondedPair):
    """Contact of rough spheres, for non-bonded pairs whose surface gap ``h`` is below ``delta``.

    Asperities of height ``delta`` keep the surfaces apart: the pair repels with
    ``F0 (delta / h - 1)^2``, zero with zero slope at ``h = delta`` and divergent at contact,
    from the energy ``U = F0 (delta^2 / h - 2 delta ln(delta / h) - h)``. Under lubrication a
    pair pressed with a force ``P`` then settles at the gap ``delta / (1 + sqrt(P / F0))``
    instead of closing exponentially. Not part of the paper's model (off by default).

    Parameters
    ----------
    n_beads : int
    closed : bool
    strength : float
        ``F0`` [G/N]: the force at ``h = delta / 2``.
    reach : float
        ``delta`` [d], the asperity height.

    Examples
    --------
    >>> f = Contact(4, False, strength=1.0, reach=0.01)
    >>> r = [[0.0, 0.0, 0.0], [1.01, 0.0, 0.0], [2.0, 1.0, 0.0], [0.0, 1.005, 0.0]]
    >>> round(float(f.forces(r)[3, 1]), 12)  # beads 0 and 3 at h = delta / 2: F0 (2 - 1)^2
    1.0
    """

    name = "contact"
    effect = "contact"
    options = {
        "contact_strength": Key(
            float,
            default=1.0,
            check=positive,
            rule="a positive force [G/N] (at half the range)",
        ),
        "contact_range": Key(
            float,
            default=1e-3,
            check=lambda x: 0.0 < x < 0.5,
            rule="a surface gap in (0, 0.5) [d]",
        ),
    }

    def __init__(self, n_beads: int, closed: bool, strength: float, reach: float) -> None:
        super().__init__(n_beads, closed, strength, reach)
        self.contact_range = self.reach

    def _law(self) -> tuple[int, float, float, float]:
        return laws.CONTACT, self.strength, self.reach, 1.0

    def _margins(self, r: np.ndarray) -> np.ndarray:
        """Surface gap of each non-bonded pair, shape (E,) [d]."""
        return np.linalg.norm(r[self.elements[:, 1]] - r[self.elements[:, 0]], axis=1) - 1.0

    def _outside(self, r: np.ndarray, pair: int) -> Exception:
        i, j = self.elements[pair]
        dist = float(np.linalg.norm(r[j] - r[i]))
        return ContactOverlapError(
            f"beads {i} and {j} touch or overlap (distance {dist:.6g} d <= 1)"
        )

    def _energy(self, r: np.ndarray) -> float:
        try:
            return super()._energy(r)
        except ContactOverlapError:
            return float("inf")


class Gravity(Force):
    """Buoyancy-corrected gravity, ``-G/N e_z = (0, 0, -1)`` on every bead; ``U = sum_i z_i``."""

    name = "gravity"
    effect = "gravity"
    default = True

    @classmethod
    def from_scene(cls, fibre: Fibre, effects: Mapping[str, Any]) -> Force:
        return cls(fibre.beads)

    def _energy(self, r: np.ndarray) -> float:
        return float(np.sum(r[:, 2]))

    def _forces(self, r: np.ndarray) -> np.ndarray:
        out = np.zeros_like(r)
        out[:, 2] = -1.0
        return out

    def _jacobian(self, r: np.ndarray) -> np.ndarray:
        return np.zeros((3 * len(r), 3 * len(r)))


REGISTRY: tuple[type[Force], ...] = (
    FENE,
    HarmonicStretching,
    HarmonicBending,
    KratkyPorod,
    HarmonicLocalBending,
    Gravity,
    SoftRepulsion,
    Contact,
)
"""The forces a scene may ask for, in the order a system sums them."""


def effects_schema() -> dict[str, Key]:
    """The scene's ``[effects]`` keys, from :data:`REGISTRY`.

    A key selected by value (``stretching``) allows the ``choice`` of its classes and
    ``"none"``; a switch (``gravity``) is true or false. The options of a class follow its key
    and are allowed only when it is selected.
    """
    keys: dict[str, Key] = {}
    for effect in dict.fromkeys(cls.effect for cls in REGISTRY):
        group = [cls for cls in REGISTRY if cls.effect == effect]
        if group[0].choice is None:
            keys[effect] = Key(bool, default=group[0].default)
        else:
            choices = tuple(cls.choice for cls in group)
            default = next((cls.choice for cls in group if cls.default), "none")
            keys[effect] = Key(str, default=default, choices=(*choices, "none"))
        for cls in group:
            if cls.choice is None:
                when, rule = (lambda s, e=effect: s[e]), f"{effect} = true"
            else:
                when, rule = (
                    (lambda s, e=effect, c=cls.choice: s[e] == c),
                    f'{effect} = "{cls.choice}"',
                )
            for key, spec in cls.options.items():
                keys[key] = replace(spec, when=when, when_rule=rule)
    return keys


def selected(effects: Mapping[str, Any]) -> list[type[Force]]:
    """The classes of :data:`REGISTRY` that a scene's ``[effects]`` values select, in order."""
    return [
        cls
        for cls in REGISTRY
        if (
            effects[cls.effect] is True if cls.choice is None else effects[cls.effect] == cls.choice
        )
    ]
