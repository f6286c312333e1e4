"""Special points of branches: test functions, the first Lyapunov coefficient, branch switching.

The detectors (:class:`tiloop.dynamics.continuation.Detector`) read a point of a branch:

- steady states: :class:`Fold` (the ``p`` component of the tangent changes sign), :class:`Hopf`
  (a complex pair of eigenvalues crosses the imaginary axis), :class:`Pitchfork` (a real
  eigenvalue of the antisymmetric block crosses zero: the mirror breaks);
- periodic orbits, from their Floquet multipliers: :class:`UnitCircle` (a multiplier through
  ``|mu| = 1``, named by the crossing one: a complex pair a torus (Neimark-Sacker), a real one
  through -1 a period doubling, through +1 a fold of cycles, or in the antisymmetric block the
  symmetry breaking of a mirror-symmetric orbit). The trivial multiplier 1 of the flow
  direction is excluded by the caller, or by ``trivial``: that many multipliers nearest 1 are
  dropped before testing.

Each reads the eigenvalues of one block of the point's stability (``block``), or of all of
them pooled (``block=None``): the caller's stability callable decides what they are (the
eigenvalues of ``G_u``, or of a co-moving operator with its rigid modes removed).

At a Hopf point, :func:`first_lyapunov` is Kuznetsov's first Lyapunov coefficient from the
caller's exact multilinear forms, and :func:`fit_amplitude` the estimate from an orbit branch
alone (squared amplitude linear in ``p - p_c``). Branch switching: :func:`hopf_orbit_guess`
(the small orbit ``u_c + eps (q e^(i omega t) + c.c.)``, for the caller's shooting) and
:func:`branch_point_guess`, :func:`switch_branch` (along the new null direction at a pitchfork
of steady states or a symmetry breaking of orbits). Everything is dimensionless.

Examples
--------
>>> from tiloop.dynamics.continuation import Point
>>> point = Point(np.zeros(2), 0.0, np.array([0.0, 0.0, 1.0]),
...               stability={"all": np.array([0.1 + 1j, 0.1 - 1j])})
>>> Hopf().evaluate(point)
Reading(value=0.1, count=1, eigenvalue=(0.1+1j))
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from tiloop.dynamics.continuation import (
    Branch,
    Detector,
    Options,
    Point,
    Problem,
    SpecialPoint,
    start,
)

IMAG_TOL = 1e-8
"""``|Im|`` below which an eigenvalue or multiplier counts as real."""


@dataclass(frozen=True)
class Fold(Detector):
    """A fold of the branch in ``p``: the ``p`` component of the unit tangent through zero
    (its count is 1 while ``p`` increases along the branch).

    Examples
    --------
    >>> from tiloop.dynamics.continuation import Point
    >>> Fold().evaluate(Point(np.zeros(1), 0.0, np.array([0.6, -0.8]))).count
    0
    """

    kind = "fold"

    def _candidates(self, point: Point) -> tuple[np.ndarray, np.ndarray]:
        return np.array([point.tangent[-1]]), np.array([complex(math.nan, math.nan)])


@dataclass(frozen=True)
class _Spectral(Detector):
    """A detector on the eigenvalues (or multipliers) of one block of a point's stability.

    Parameters
    ----------
    block : str or None
        The block read; None pools every block.
    imag_tol : float
        ``|Im|`` below which a value counts as real.
    """

    block: str | None = None
    imag_tol: float = IMAG_TOL

    def _values(self, point: Point) -> np.ndarray:
        if not point.stability:
            raise ValueError(f"{type(self).__name__} needs the problem's stability callable")
        if self.block is None:
            return np.concatenate([point.stability[k] for k in sorted(point.stability)])
        return point.stability.get(self.block, np.zeros(0, dtype=np.complex128))


@dataclass(frozen=True)
class _Multipliers(_Spectral):
    """A detector on Floquet multipliers.

    Parameters
    ----------
    trivial : int
        How many multipliers nearest 1 are dropped (the flow direction's, where the caller
        keeps it).
    """

    trivial: int = 0

    def _values(self, point: Point) -> np.ndarray:
        values = super()._values(point)
        if self.trivial < 0:
            raise ValueError(f"trivial must be non-negative, got {self.trivial}")
        kept = np.sort(np.argsort(np.abs(values - 1.0), kind="stable")[self.trivial :])
        return values[kept]

    def _describe(self, eigenvalue: complex) -> dict[str, float | complex]:
        return {"multiplier": eigenvalue}


@dataclass(frozen=True)
class Hopf(_Spectral):
    """A complex pair of eigenvalues (``Im > imag_tol``) crossing the imaginary axis; its
    coordinate is ``Re lambda``, its frequency ``Im lambda``.

    Examples
    --------
    >>> Hopf(block="symmetric").label
    'hopf[symmetric]'
    """

    kind = "hopf"

    def _candidates(self, point: Point) -> tuple[np.ndarray, np.ndarray]:
        values = self._values(point)
        pairs = values[values.imag > self.imag_tol]
        return pairs.real, pairs

    def _describe(self, eigenvalue: complex) -> dict[str, float | complex]:
        return {"frequency": abs(eigenvalue.imag)}


@dataclass(frozen=True)
class Pitchfork(_Spectral):
    """A real eigenvalue of the antisymmetric block (``block``) crossing zero: a symmetric
    steady state loses its mirror.

    Examples
    --------
    >>> Pitchfork().label
    'pitchfork[antisymmetric]'
    """

    kind = "pitchfork"
    block: str | None = "antisymmetric"

    def _candidates(self, point: Point) -> tuple[np.ndarray, np.ndarray]:
        values = self._values(point)
        real = values[np.abs(values.imag) <= self.imag_tol]
        return real.real, real


@dataclass(frozen=True)
class UnitCircle(_Multipliers):
    """Floquet multipliers through the unit circle; the crossing one names the point.

    Every multiplier is a candidate, each of a complex pair on its own, with the coordinate
    ``|mu| - 1``: the count (multipliers outside the circle) changes only where one crosses
    it, not where a complex pair meets the real axis and goes on as two real multipliers (a
    test by type would see a pair vanish there and two real ones appear, already outside the
    circle where the pair left it just before). The kind is read off the crossing multiplier:
    a complex pair (``|Im| > imag_tol``) is a torus (Neimark-Sacker) bifurcation, a real
    negative one a period doubling, a real positive one a fold of cycles, or in the
    antisymmetric block of a mirror-symmetric orbit its symmetry breaking (``positive``).
    A real multiplier through +1 meets the flow direction's trivial one there: the two split
    as ``1 +- sqrt(delta)`` or ``1 +- i sqrt(delta)`` for a perturbation ``delta`` of the
    monodromy, so the value jumps across zero by about 1e-3 at the crossing (the loop's
    orbits, rtol 1e-9), or a pair crosses close to 1, while the count locates it in ``p`` to
    the bracket's width (or to the width in ``p`` of the split).

    Parameters
    ----------
    positive : str
        The kind of a real positive multiplier through +1: ``fold_of_cycles`` or
        ``symmetry_breaking``.
    resonance_tol : float
        ``|mu - 1|`` below which a crossing multiplier is named as a real one through +1
        even where it comes as a complex pair: the split pair ``1 +- i sqrt(delta)`` of a
        real multiplier meeting the trivial one (the loop's rocking orbits cross as
        ``1 +- 6.8e-4 i``), whose torus would have a second period of 1e4 periods.

    Examples
    --------
    >>> UnitCircle(block="antisymmetric", positive="symmetry_breaking").label
    'multiplier[antisymmetric]'
    >>> UnitCircle().kind_of(-1.0 + 0j), UnitCircle().kind_of(0.8 + 0.6j)
    ('period_doubling', 'torus')
    """

    kind = "multiplier"
    counts_crossings = True
    positive: str = "fold_of_cycles"
    resonance_tol: float = 1e-2

    def __post_init__(self) -> None:
        if self.positive not in ("fold_of_cycles", "symmetry_breaking"):
            raise ValueError(
                f"positive must be 'fold_of_cycles' or 'symmetry_breaking', got {self.positive!r}"
            )

    def _candidates(self, point: Point) -> tuple[np.ndarray, np.ndarray]:
        values = self._values(point)
        return np.abs(values) - 1.0, values

    def kind_of(self, eigenvalue: complex) -> str:
        """``torus``, ``period_doubling`` or :attr:`positive` for the crossing multiplier."""
        if abs(eigenvalue.imag) > self.imag_tol and abs(eigenvalue - 1.0) >= self.resonance_tol:
            return "torus"
        return self.positive if eigenvalue.real > 0.0 else "period_doubling"


DETECTORS: dict[str, type[Detector]] = {
    cls.kind: cls for cls in (Fold, Hopf, Pitchfork, UnitCircle)
}
"""Every detector, by the kind of special point it detects."""


def hopf_vectors(matrix: np.ndarray, frequency: float) -> tuple[np.ndarray, np.ndarray]:
    """The critical eigenvector and adjoint vector at a Hopf point, in Kuznetsov's
    normalization.

    Parameters
    ----------
    matrix : ndarray, shape (n, n), float64
        The linearization ``A`` at the Hopf point, dimensionless.
    frequency : float
        ``omega > 0``: ``A`` has the eigenvalue ``i omega`` (the nearest one is taken).

    Returns
    -------
    q : ndarray, shape (n,), complex128
        ``A q = i omega q``, ``conj(q) . q = 1``, its largest component real and positive.
    adjoint : ndarray, shape (n,), complex128
        ``A^T p = -i omega p``, ``conj(p) . q = 1``.
    """
    a = np.asarray(matrix, dtype=np.float64)
    values, vectors = np.linalg.eig(a)
    q = vectors[:, np.argmin(np.abs(values - 1j * frequency))]
    q = q / np.linalg.norm(q)
    top = q[np.argmax(np.abs(q))]
    q = q * (abs(top) / top)
    values, vectors = np.linalg.eig(a.T)
    adjoint = vectors[:, np.argmin(np.abs(values + 1j * frequency))]
    adjoint = adjoint / np.conj(np.vdot(adjoint, q))
    return q, adjoint


def first_lyapunov(
    matrix: np.ndarray,
    frequency: float,
    quadratic: Callable[[np.ndarray, np.ndarray], np.ndarray],
    cubic: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
) -> float:
    """The first Lyapunov coefficient at a Hopf point (Kuznetsov, *Elements of Applied
    Bifurcation Theory*, eq. 3.20):

    ``l1 = Re[<p, C(q,q,qb)> - 2 <p, B(q, A^-1 B(q,qb))> + <p, B(qb, (2i omega - A)^-1
    B(q,q))>] / (2 omega)``

    with ``q``, ``p`` of :func:`hopf_vectors` (``<p, q> = conj(p) . q = 1``,
    ``conj(q) . q = 1``), ``qb = conj(q)``, and ``f(u_c + x) = A x + B(x, x)/2 +
    C(x, x, x)/6 + ...``. Negative: supercritical (stable orbits are born on the side where
    the steady state is unstable); positive: subcritical. For ``z' = (p + i omega) z +
    c |z|^2 z`` written in ``x = Re z``, ``y = Im z``, ``l1 = 2 Re(c) / omega`` (the factor 2
    from ``|q| = 1``).

    Parameters
    ----------
    matrix : ndarray, shape (n, n), float64
        ``A``, dimensionless.
    frequency : float
        ``omega``, the Hopf point's ``Im lambda``.
    quadratic : callable
        ``B(x, y)``, symmetric bilinear, complex arrays of shape (n,) in and out.
    cubic : callable
        ``C(x, y, z)``, symmetric trilinear, complex arrays of shape (n,) in and out.

    Returns
    -------
    float
    """
    a = np.asarray(matrix, dtype=np.float64)
    q, p = hopf_vectors(a, frequency)
    qb = np.conj(q)
    n = len(q)
    h11 = np.linalg.solve(a.astype(np.complex128), np.asarray(quadratic(q, qb)))
    h20 = np.linalg.solve(2j * frequency * np.eye(n) - a, np.asarray(quadratic(q, q)))
    total = (
        np.vdot(p, cubic(q, q, qb))
        - 2.0 * np.vdot(p, quadratic(q, h11))
        + np.vdot(p, quadratic(qb, h20))
    )
    return float(total.real / (2.0 * frequency))


def hopf_amplitude(states: np.ndarray, center: np.ndarray, adjoint: np.ndarray) -> float:
    """Squared amplitude of an orbit near a Hopf point in the critical coordinate
    ``z = <p, x - u_c>``: the mean of ``|z|^2`` over the samples.

    Parameters
    ----------
    states : ndarray, shape (m, n), float64
        Samples of the orbit, evenly spaced in time over one period.
    center : ndarray, shape (n,), float64
        The steady state ``u_c`` at the Hopf point.
    adjoint : ndarray, shape (n,), complex128
        ``p`` of :func:`hopf_vectors`.

    Returns
    -------
    float
        Near the Hopf point ``-growth_slope (p - p_c) / (omega l1)`` to first order.
    """
    x = np.asarray(states, dtype=np.float64) - np.asarray(center, dtype=np.float64)
    return float(np.mean(np.abs(x @ np.conj(adjoint)) ** 2))


@dataclass(frozen=True)
class AmplitudeFit:
    """Least-squares fit ``a^2 = slope (p - p_c) + curvature (p - p_c)^2`` of an orbit
    branch's squared amplitude near its Hopf point.

    Attributes
    ----------
    p_critical : float
        ``p_c``.
    slope : float
        ``d a^2 / dp`` at ``p_c``.
    curvature : float
        The quadratic coefficient (0 for a fit of degree 1).
    residual : float
        Root-mean-square misfit of ``a^2``.

    Examples
    --------
    >>> fit = fit_amplitude(np.array([0.01, 0.02, 0.03]), np.array([0.01, 0.02, 0.03]), 0.0)
    >>> round(fit.slope, 12), fit.criticality(growth_slope=1.0)
    (1.0, 'supercritical')
    """

    p_critical: float
    slope: float
    curvature: float
    residual: float

    def criticality(self, growth_slope: float) -> str:
        """``supercritical`` where the orbits lie on the side where the steady state is
        unstable, ``subcritical`` otherwise.

        Parameters
        ----------
        growth_slope : float
            ``d Re lambda / dp`` of the critical pair at ``p_c`` (its sign is enough).
        """
        return "supercritical" if self.slope * growth_slope > 0.0 else "subcritical"

    def lyapunov(self, growth_slope: float, frequency: float) -> float:
        """The first Lyapunov coefficient ``-growth_slope / (omega slope)`` the fit implies,
        where the amplitude is that of :func:`hopf_amplitude` (Kuznetsov's normalization of
        :func:`first_lyapunov`).

        Parameters
        ----------
        growth_slope : float
            ``d Re lambda / dp`` at ``p_c``.
        frequency : float
            ``omega``.
        """
        return -growth_slope / (frequency * self.slope)


def fit_amplitude(
    p: np.ndarray, amplitude2: np.ndarray, p_critical: float, degree: int = 2
) -> AmplitudeFit:
    """Fit an orbit branch's squared amplitude against ``p - p_c`` (zero at ``p_c``).

    Parameters
    ----------
    p : ndarray, shape (m,), float64
        The orbits' parameters, near ``p_critical``.
    amplitude2 : ndarray, shape (m,), float64
        Their squared amplitudes (:func:`hopf_amplitude`).
    p_critical : float
    degree : {1, 2}
        Linear, or with a quadratic term.

    Returns
    -------
    AmplitudeFit
    """
    if degree not in (1, 2):
        raise ValueError(f"degree must be 1 or 2, got {degree}")
    dp = np.asarray(p, dtype=np.float64) - p_critical
    a2 = np.asarray(amplitude2, dtype=np.float64)
    if dp.shape != a2.shape or len(dp) < degree:
        raise ValueError(f"p and amplitude2: need {degree} or more of the same shape")
    design = np.column_stack([dp**k for k in range(1, degree + 1)])
    coefficients = np.linalg.lstsq(design, a2, rcond=None)[0]
    misfit = float(np.sqrt(np.mean((design @ coefficients - a2) ** 2)))
    curvature = float(coefficients[1]) if degree == 2 else 0.0
    return AmplitudeFit(float(p_critical), float(coefficients[0]), curvature, misfit)


@dataclass(frozen=True, eq=False)
class OrbitGuess:
    """The small orbit born at a Hopf point, ``u_c + eps (q e^(i omega t) + c.c.)``.

    Attributes
    ----------
    p : float
        The Hopf point's parameter.
    center : ndarray, shape (n,), float64
        ``u_c``.
    eigenvector : ndarray, shape (n,), complex128
        ``q`` of :func:`hopf_vectors`.
    frequency : float
        ``omega``.
    amplitude : float
        ``eps``.

    Examples
    --------
    >>> guess = OrbitGuess(0.0, np.zeros(2), np.array([1, -1j]) / np.sqrt(2), 1.0, 0.1)
    >>> times, states = guess.samples(4)
    >>> round(guess.period, 6), states.shape
    (6.283185, (4, 2))
    """

    p: float
    center: np.ndarray
    eigenvector: np.ndarray
    frequency: float
    amplitude: float

    @property
    def period(self) -> float:
        """``2 pi / omega``."""
        return 2.0 * math.pi / self.frequency

    def direction(self, times: np.ndarray) -> np.ndarray:
        """``d x / d eps = 2 Re(q e^(i omega t))``, shape (m, n), float64, at ``times``
        (ndarray, shape (m,), float64)."""
        phase = np.exp(1j * self.frequency * np.asarray(times, dtype=np.float64))
        return 2.0 * (phase[:, None] * self.eigenvector[None, :]).real

    def states(self, times: np.ndarray) -> np.ndarray:
        """The guessed orbit, shape (m, n), float64, at ``times`` (ndarray, shape (m,),
        float64)."""
        return self.center[None, :] + self.amplitude * self.direction(times)

    def samples(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """``count`` samples evenly spaced over one period: times, shape (count,), and
        states, shape (count, n)."""
        times = np.arange(count) * (self.period / count)
        return times, self.states(times)


def hopf_orbit_guess(special: SpecialPoint, matrix: np.ndarray, amplitude: float) -> OrbitGuess:
    """The orbit guess at a located Hopf point, for the caller's shooting.

    Parameters
    ----------
    special : SpecialPoint
        Of kind ``hopf``, with its frequency.
    matrix : ndarray, shape (n, n), float64
        The linearization there (``G_u``, or the caller's stability operator in the same
        coordinates as ``special.u``).
    amplitude : float
        ``eps``; the orbit's size is ``2 eps`` in the critical plane.

    Returns
    -------
    OrbitGuess
    """
    if special.frequency is None or not special.frequency > 0.0:
        raise ValueError(f"special: a Hopf point with a frequency, got kind {special.kind!r}")
    q, _ = hopf_vectors(matrix, special.frequency)
    return OrbitGuess(special.p, special.u.copy(), q, special.frequency, float(amplitude))


@dataclass(frozen=True, eq=False)
class Guess:
    """A start of a new branch.

    Attributes
    ----------
    u : ndarray, shape (n,), float64
    p : float
    tangent : ndarray, shape (n + 1,), float64
        Unit direction of the new branch in ``(u, p)``, away from the branch point.

    Examples
    --------
    >>> Guess(np.zeros(1), 0.0, np.array([1.0, 0.0])).p
    0.0
    """

    u: np.ndarray
    p: float
    tangent: np.ndarray


def branch_point_guess(problem: Problem, special: SpecialPoint, amplitude: float) -> Guess:
    """A start on the other branch through a branch point: a pitchfork of steady states, or
    a symmetry breaking of orbits (whose problem's ``G_u`` is singular there too).

    The kernel of ``[G_u G_p]`` at the point is two-dimensional (its two smallest right
    singular vectors); the new branch's direction ``w`` is the one in it orthogonal to the
    old branch's tangent (for a symmetric branch, the antisymmetric null vector of ``G_u``).

    Parameters
    ----------
    problem : Problem
    special : SpecialPoint
    amplitude : float
        ``eps``: the start is ``(u_c, p_c) + eps w``, its tangent ``sign(eps) w``; the sign
        picks the side (``w``'s largest component is positive).

    Returns
    -------
    Guess
    """
    u, p = special.u, special.p
    n = len(u)
    augmented = np.column_stack(
        [
            np.asarray(problem.jacobian(u.copy(), p), dtype=np.float64).reshape(n, n),
            np.asarray(problem.parameter_derivative(u.copy(), p), dtype=np.float64),
        ]
    )
    kernel = sla.svd(augmented, full_matrices=True)[2][-2:].T
    along = kernel.T @ special.tangent
    w = kernel @ np.array([-along[1], along[0]])
    w = w / np.linalg.norm(w)
    w = w * np.sign(w[np.argmax(np.abs(w))])
    return Guess(
        u + amplitude * w[:-1], float(p + amplitude * w[-1]), math.copysign(1.0, amplitude) * w
    )


def switch_branch(
    problem: Problem,
    special: SpecialPoint,
    amplitude: float,
    options: Options | None = None,
    detectors: Sequence[Detector] = (),
    name: str | None = None,
) -> Branch:
    """The new branch through a branch point, started from :func:`branch_point_guess`.

    Parameters
    ----------
    problem : Problem
    special : SpecialPoint
    amplitude : float
    options : Options, optional
    detectors : sequence of Detector
    name : str, optional
        Default ``<branch>.<kind><index>``.

    Returns
    -------
    Branch
        With its first point (:func:`tiloop.dynamics.continuation.start`).
    """
    guess = branch_point_guess(problem, special, amplitude)
    return start(
        problem,
        guess.u,
        guess.p,
        options,
        detectors=detectors,
        tangent=guess.tangent,
        name=name if name is not None else f"{special.branch}.{special.kind}{special.index}",
    )
