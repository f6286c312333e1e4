"""Pseudo-arclength continuation of a square system ``G(u, p) = 0`` in one parameter.

A :class:`Problem` is the system and its exact derivatives, nothing else: the residual
``G (n,)``, the Jacobian ``G_u (n, n)``, the parameter derivative ``G_p (n,)``, and optionally
the stability of a point (eigenvalues of a steady state, multipliers of an orbit, either
pooled or per parity block) and scalar observables to record. A system with a continuous
symmetry is made square by the caller (a phase condition among its equations). The engine
knows nothing of what ``u`` and ``p`` stand for: every quantity here is dimensionless.

The algorithm (:func:`start`, :func:`extend`) follows the branch as a curve
``x(s) = (u(s), p(s))`` in ``R^(n+1)``, ``s`` its arclength:

- tangent ``t``: the solution of ``[G_u G_p; t_prev^T] t = e_(n+1)``, normalised, so that it
  keeps the orientation of the previous one (at the first point the null vector of
  ``[G_u G_p]``, oriented by ``direction``); a fold in ``p`` is passed: the curve turns back;
- predictor ``x + ds t``, corrector Newton's method on ``G = 0``, ``t^T (x - x_prev) = ds``
  (the bordered matrix ``[G_u G_p; t^T]``);
- step control: ``ds`` halves where Newton fails or the tangent turns by more than
  ``max_angle``, grows by ``grow`` where Newton converged in ``fast_iterations`` or fewer,
  within ``[min_step, max_step]``; the branch ends where ``p`` leaves ``[p_min, p_max]``, at
  ``max_points`` points, or where the step falls below ``min_step`` (a result, status < 0).

Detection of special points is test functions evaluated at every point (:class:`Detector`,
subclassed in :mod:`tiloop.dynamics.bifurcation`): where a detector's count of unstable
directions changes between two consecutive points, its value's zero is located along the
arclength between them (bisection on the count until the value changes sign, then regula
falsi, Illinois), each trial point corrected onto the branch by Newton, and kept as a
:class:`SpecialPoint`. A :class:`Branch` holds its points, its special points and the state
the next step starts from; :meth:`Branch.save` writes it atomically to an ``.npz`` and
:meth:`Branch.load` reads it back, so an extension continues bit for bit as an uninterrupted
run would.

Examples
--------
The branch of ``u^2 = p`` from ``(u, p) = (-1, 1)`` towards lower ``p`` turns at its fold and
comes back on the other side:

>>> problem = Problem(
...     residual=lambda u, p: np.array([u[0] ** 2 - p]),
...     jacobian=lambda u, p: np.array([[2.0 * u[0]]]),
...     parameter_derivative=lambda u, p: np.array([-1.0]),
... )
>>> branch = start(problem, np.array([-1.0]), 1.0, Options(step=0.1, p_max=1.0), direction=-1)
>>> branch = extend(problem, branch)
>>> branch.status, bool(branch.points[-1].u[0] > 0.9)
(1, True)
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, NamedTuple

import numpy as np

POOLED = "all"
"""Name of the one block of a stability callable that returns an array rather than a dict."""

RUNNING = 0
"""Status of a branch that can be extended: the steps asked for were taken."""

AT_BOUND = 1
"""Status of a branch whose next point left ``[p_min, p_max]`` (that point is not kept)."""

AT_MAX_POINTS = 2
"""Status of a branch that holds ``max_points`` points."""

JOINED = 3
"""Status of a branch its caller ended where it met another branch (a branch point beyond
which it repeats what is known, such as its own mirror image)."""

STEP_TOO_SMALL = -1
"""Status of a branch whose step fell below ``min_step`` (Newton failed, or the tangent turned
too fast: a singular point, or no branch)."""

NOT_STARTED = -2
"""Status of a branch whose first point did not converge (it has no point)."""

JUMP = 1e-3
"""Where the bracket of a location closes with the test function still above this fraction
of its values at the bracket's ends, the value jumped there (another eigenvalue became the
nearest candidate) and no special point is kept."""

FORMAT = "tiloop.continuation/1"
"""Format tag of a saved branch."""

Stability = Callable[[np.ndarray, float], "np.ndarray | dict[str, np.ndarray]"]
"""``(u, p) -> eigenvalues or multipliers``: an array, shape (K,), complex, or a dict of
such arrays per parity block (``{"symmetric": ..., "antisymmetric": ...}``)."""


@dataclass(frozen=True)
class Problem:
    """A square system ``G(u, p) = 0`` and its exact derivatives.

    Parameters
    ----------
    residual : callable
        ``(u, p) -> G``: ``u`` ndarray, shape (n,), float64; ``p`` float; ``G`` ndarray,
        shape (n,), float64. All dimensionless.
    jacobian : callable
        ``(u, p) -> G_u``, ndarray, shape (n, n), float64: ``dG_i / du_j``, exact.
    parameter_derivative : callable
        ``(u, p) -> G_p``, ndarray, shape (n,), float64: ``dG / dp``, exact.
    stability : callable, optional
        ``(u, p) ->`` eigenvalues (of ``G_u`` or of the caller's own stability operator) or
        Floquet multipliers: an array, shape (K,), complex, or a dict ``{block: array}`` per
        parity block. Needed by the detectors that read eigenvalues.
    observables : callable, optional
        ``(u, p) -> {name: float}``, recorded at every point (an orbit's amplitude, a norm).

    Examples
    --------
    >>> circle = Problem(
    ...     residual=lambda u, p: np.array([u[0] ** 2 + p**2 - 1.0]),
    ...     jacobian=lambda u, p: np.array([[2.0 * u[0]]]),
    ...     parameter_derivative=lambda u, p: np.array([2.0 * p]),
    ... )
    >>> circle.residual(np.array([0.6]), 0.8)
    array([0.])
    """

    residual: Callable[[np.ndarray, float], np.ndarray]
    jacobian: Callable[[np.ndarray, float], np.ndarray]
    parameter_derivative: Callable[[np.ndarray, float], np.ndarray]
    stability: Stability | None = None
    observables: Callable[[np.ndarray, float], dict[str, float]] | None = None

    @classmethod
    def of(cls, system: object) -> Problem:
        """The problem whose callables are ``system``'s methods of the same names
        (``stability`` and ``observables`` where it has them)."""
        return cls(
            residual=system.residual,
            jacobian=system.jacobian,
            parameter_derivative=system.parameter_derivative,
            stability=getattr(system, "stability", None),
            observables=getattr(system, "observables", None),
        )


@dataclass(frozen=True)
class Options:
    """Settings of the continuation, all dimensionless.

    Parameters
    ----------
    step : float
        First arclength step.
    min_step, max_step : float
        Range of the arclength step.
    p_min, p_max : float
        Range of the parameter; the branch ends at the first point outside it.
    max_points : int
        Most points of the branch, its first included.
    tol : float
        Newton's method has converged where ``max |G| <= tol``.
    max_iterations : int
        Most Newton iterations per point.
    fast_iterations : int
        The step grows after a point that took at most this many iterations.
    grow, shrink : float
        Factors of the step after a fast point and after a rejected one.
    max_angle : float
        Largest angle [rad] between consecutive tangents; a step turning more is retried
        shorter.
    locate_tol : float
        Location of a special point stops where the test function is below ``locate_tol`` in
        absolute value, or the bracket in arclength (which bounds the error in ``p``) is below
        ``locate_tol * max(1, |p|)``.
    max_locate : int
        Most trial points per phase of a location (bisection, then regula falsi).

    Examples
    --------
    >>> Options(step=0.05, p_max=2.0).max_step
    0.1
    """

    step: float = 0.01
    min_step: float = 1e-8
    max_step: float = 0.1
    p_min: float = -math.inf
    p_max: float = math.inf
    max_points: int = 1000
    tol: float = 1e-10
    max_iterations: int = 8
    fast_iterations: int = 3
    grow: float = 1.5
    shrink: float = 0.5
    max_angle: float = 0.3
    locate_tol: float = 1e-6
    max_locate: int = 60

    def __post_init__(self) -> None:
        if not 0.0 < self.min_step <= self.step <= self.max_step:
            raise ValueError(
                f"need 0 < min_step <= step <= max_step, got min_step={self.min_step}, "
                f"step={self.step}, max_step={self.max_step}"
            )
        if not self.p_min < self.p_max:
            raise ValueError(f"need p_min < p_max, got p_min={self.p_min}, p_max={self.p_max}")
        for name in ("tol", "locate_tol", "max_angle"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("max_points", "max_iterations", "max_locate"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not (self.grow >= 1.0 and 0.0 < self.shrink < 1.0):
            raise ValueError(f"need grow >= 1 and 0 < shrink < 1, got {self.grow}, {self.shrink}")


@dataclass(frozen=True, eq=False)
class Point:
    """One point of a branch.

    Attributes
    ----------
    u : ndarray, shape (n,), float64
        The state, dimensionless.
    p : float
        The parameter, dimensionless.
    tangent : ndarray, shape (n + 1,), float64
        Unit tangent ``d(u, p)/ds`` along the branch's orientation.
    iterations : int
        Newton iterations that corrected it.
    stability : dict of str to ndarray, shape (K,), complex128
        Eigenvalues or multipliers per block (:data:`POOLED` for an undivided array); empty
        without a stability callable.
    tests : dict of str to float
        Each detector's value, by its label.
    counts : dict of str to int
        Each detector's count of unstable directions, by its label.
    observables : dict of str to float
        The problem's observables.
    """

    u: np.ndarray
    p: float
    tangent: np.ndarray
    iterations: int = 0
    stability: dict[str, np.ndarray] = field(default_factory=dict)
    tests: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    observables: dict[str, float] = field(default_factory=dict)

    @property
    def x(self) -> np.ndarray:
        """``(u, p)``, shape (n + 1,), float64."""
        return np.append(self.u, self.p)


class Reading(NamedTuple):
    """A detector's reading at one point: ``value`` (zero at the special point, NaN without
    candidates), ``count`` (of unstable directions) and the ``eigenvalue`` (or multiplier)
    whose crossing coordinate is ``value`` (NaN for one read off the tangent)."""

    value: float
    count: int
    eigenvalue: complex


@dataclass(frozen=True)
class Detector(ABC):
    """A test function evaluated along a branch, detecting one kind of special point.

    What a subclass provides:

    1. ``kind``, a class attribute: the kind of special point (``fold``, ``hopf``, ...), or
       with ``kind_of(eigenvalue)`` the name of a family whose crossing value tells the kind.
    2. ``_candidates(point) -> (coordinates, values)``: for every eigenvalue (or multiplier,
       or the tangent) that can cross, its crossing coordinate (ndarray, shape (K,), float64:
       positive on the unstable side, zero at the special point, continuous along the branch)
       and the complex value it belongs to (ndarray, shape (K,), complex128; NaN where none).
    3. Optionally ``_describe(eigenvalue) -> dict`` with ``frequency`` and/or ``multiplier``
       of the located point.
    4. Dataclass fields only (numbers, strings, None), so a saved branch can rebuild it.

    The public methods do the shared work: :meth:`evaluate` reads the count (how many
    coordinates are positive) and the value (the coordinate nearest zero).
    """

    kind: ClassVar[str] = ""
    counts_crossings: ClassVar[bool] = False
    """Whether the count changes only where a candidate crosses (no candidate appears or
    vanishes along a branch): a location whose bracket closes on a jump of the value is then
    still the crossing, the jump that of the candidates' own numerics there."""

    @property
    def label(self) -> str:
        """The detector's key in :attr:`Point.tests`: its kind, and its block if it has one."""
        block = getattr(self, "block", None)
        return self.kind if block is None else f"{self.kind}[{block}]"

    @abstractmethod
    def _candidates(self, point: Point) -> tuple[np.ndarray, np.ndarray]: ...

    def _describe(self, eigenvalue: complex) -> dict[str, float | complex]:
        return {}

    def kind_of(self, eigenvalue: complex) -> str:
        """The kind of the special point whose crossing value is ``eigenvalue`` (the
        detector's ``kind``, unless the detector names several)."""
        return self.kind

    def evaluate(self, point: Point) -> Reading:
        """The detector's reading at ``point``.

        Parameters
        ----------
        point : Point
        """
        coordinates, values = self._candidates(point)
        coordinates = np.asarray(coordinates, dtype=np.float64).reshape(-1)
        values = np.asarray(values, dtype=np.complex128).reshape(-1)
        if coordinates.shape != values.shape:
            raise ValueError(
                f"{type(self).__name__}: {len(coordinates)} coordinates for {len(values)} values"
            )
        if not len(coordinates):
            return Reading(math.nan, 0, complex(math.nan, math.nan))
        nearest = int(np.argmin(np.abs(coordinates)))
        count = int(np.count_nonzero(coordinates > 0.0))
        return Reading(float(coordinates[nearest]), count, complex(values[nearest]))

    def describe(self, point: Point) -> dict[str, float | complex]:
        """``frequency`` and/or ``multiplier`` of the special point at ``point``.

        Parameters
        ----------
        point : Point
        """
        return self._describe(self.evaluate(point).eigenvalue)

    def spec(self) -> dict:
        """The detector as JSON data: its class's dotted path and its fields."""
        cls = type(self)
        return {"class": f"{cls.__module__}.{cls.__qualname__}", **dataclasses.asdict(self)}


def detector_from_spec(spec: dict) -> Detector:
    """The detector that :meth:`Detector.spec` wrote.

    Raises
    ------
    ValueError
        Where the class is not a :class:`Detector`.
    """
    data = dict(spec)
    module, _, name = data.pop("class").rpartition(".")
    cls = getattr(importlib.import_module(module), name, None)
    if not (isinstance(cls, type) and issubclass(cls, Detector)):
        raise ValueError(f"{module}.{name} is not a Detector")
    return cls(**data)


@dataclass(frozen=True, eq=False)
class SpecialPoint:
    """A located special point of a branch.

    Attributes
    ----------
    kind : str
        ``fold``, ``hopf``, ``pitchfork``, ``fold_of_cycles``, ``period_doubling``,
        ``torus`` or ``symmetry_breaking`` (the detector's kind).
    label : str
        The detector's label.
    p : float
        The parameter, dimensionless.
    u : ndarray, shape (n,), float64
        The state, dimensionless.
    tangent : ndarray, shape (n + 1,), float64
        The branch's unit tangent there.
    value : float
        The test function there (zero to ``locate_tol``).
    eigenvalue : complex
        The crossing eigenvalue or multiplier (NaN for a fold read off the tangent).
    branch : str
        Name of the branch.
    index : int
        The special point lies between the branch's points ``index`` and ``index + 1``.
    located : bool
        False where a trial point did not converge: the point is then the bracket's end
        nearest zero.
    frequency : float or None
        ``|Im lambda|`` at a Hopf point (angular frequency, dimensionless).
    multiplier : complex or None
        The crossing multiplier at a bifurcation of periodic orbits.
    """

    kind: str
    label: str
    p: float
    u: np.ndarray
    tangent: np.ndarray
    value: float
    eigenvalue: complex
    branch: str
    index: int
    located: bool = True
    frequency: float | None = None
    multiplier: complex | None = None


@dataclass(eq=False)
class Branch:
    """A branch being continued: its points, special points and the state of the next step.

    Attributes
    ----------
    name : str
        Its identifier (in the special points).
    options : Options
    detectors : tuple of Detector
        The test functions evaluated at every point.
    points : list of Point
        In the order of the arclength.
    specials : list of SpecialPoint
        In the order found.
    step : float
        The arclength step the next point is tried with.
    status : int
        :data:`RUNNING`, :data:`AT_BOUND`, :data:`AT_MAX_POINTS`, :data:`STEP_TOO_SMALL` or
        :data:`NOT_STARTED`.
    message : str
        Why it stopped.
    counters : dict of str to int
        Calls of the problem's ``residual``, ``jacobian`` (with ``parameter_derivative``),
        ``stability`` and of Newton iterations.

    Examples
    --------
    >>> branch = Branch("0", Options())
    >>> branch.parameters().shape
    (0,)
    """

    name: str
    options: Options
    detectors: tuple[Detector, ...] = ()
    points: list[Point] = field(default_factory=list)
    specials: list[SpecialPoint] = field(default_factory=list)
    step: float = math.nan
    status: int = RUNNING
    message: str = ""
    counters: dict[str, int] = field(
        default_factory=lambda: {"residual": 0, "jacobian": 0, "stability": 0, "newton": 0}
    )

    def parameters(self) -> np.ndarray:
        """The parameter at every point, shape (m,), float64."""
        return np.array([pt.p for pt in self.points], dtype=np.float64)

    def states(self) -> np.ndarray:
        """The state at every point, shape (m, n), float64."""
        return np.array([pt.u for pt in self.points], dtype=np.float64)

    def save(self, path: str | os.PathLike) -> None:
        """Write the branch to ``path`` (an ``.npz``): to a temporary file, synced, then
        renamed over ``path``, so that a kill never leaves half a file.

        Parameters
        ----------
        path : str or PathLike
        """
        target = Path(path)
        tmp = target.with_name(target.name + ".tmp")
        try:
            with open(tmp, "wb") as fh:
                np.savez(fh, **_arrays(self))
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Branch:
        """The branch :meth:`save` wrote to ``path``.

        Parameters
        ----------
        path : str or PathLike

        Raises
        ------
        ValueError
            Where ``path`` is not a saved branch.
        """
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
        if "meta" not in arrays:
            raise ValueError(f"{path}: not a saved branch (no meta)")
        meta = json.loads(str(arrays["meta"]))
        if meta.get("format") != FORMAT:
            raise ValueError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
        return _from_arrays(meta, arrays)


class _Calls:
    """The problem's callables with their outputs cast, shape-checked and counted."""

    def __init__(self, problem: Problem, counters: dict[str, int]) -> None:
        self.problem = problem
        self.counters = counters

    def residual(self, x: np.ndarray) -> np.ndarray:
        self.counters["residual"] += 1
        n = len(x) - 1
        g = np.asarray(self.problem.residual(x[:-1].copy(), float(x[-1])), dtype=np.float64)
        if g.shape != (n,):
            raise ValueError(f"residual returned shape {g.shape}, expected ({n},)")
        return g

    def augmented(self, x: np.ndarray) -> np.ndarray:
        """``[G_u G_p]``, shape (n, n + 1)."""
        self.counters["jacobian"] += 1
        n = len(x) - 1
        u, p = x[:-1].copy(), float(x[-1])
        g_u = np.asarray(self.problem.jacobian(u, p), dtype=np.float64)
        g_p = np.asarray(self.problem.parameter_derivative(u, p), dtype=np.float64)
        if g_u.shape != (n, n):
            raise ValueError(f"jacobian returned shape {g_u.shape}, expected ({n}, {n})")
        if g_p.shape != (n,):
            raise ValueError(f"parameter_derivative returned shape {g_p.shape}, expected ({n},)")
        return np.column_stack([g_u, g_p])

    def stability(self, x: np.ndarray) -> dict[str, np.ndarray]:
        if self.problem.stability is None:
            return {}
        self.counters["stability"] += 1
        found = self.problem.stability(x[:-1].copy(), float(x[-1]))
        blocks = found if isinstance(found, dict) else {POOLED: found}
        return {str(k): np.asarray(v, dtype=np.complex128).reshape(-1) for k, v in blocks.items()}

    def observables(self, x: np.ndarray) -> dict[str, float]:
        if self.problem.observables is None:
            return {}
        found = self.problem.observables(x[:-1].copy(), float(x[-1]))
        return {str(k): float(v) for k, v in found.items()}


def _correct(
    calls: _Calls, guess: np.ndarray, border: np.ndarray, level: float, options: Options
) -> tuple[np.ndarray, int] | None:
    """Newton's method on ``G(x) = 0``, ``border . x = level`` from ``guess``: the point and
    its iterations, None where it does not converge."""
    x = guess.copy()
    for iteration in range(options.max_iterations + 1):
        g = calls.residual(x)
        if not np.all(np.isfinite(g)):
            return None
        if np.max(np.abs(g), initial=0.0) <= options.tol:
            return x, iteration
        if iteration == options.max_iterations:
            return None
        matrix = np.vstack([calls.augmented(x), border])
        rhs = np.append(g, border @ x - level)
        calls.counters["newton"] += 1
        try:
            x = x - np.linalg.solve(matrix, rhs)
        except np.linalg.LinAlgError:
            return None
    return None


def _tangent(augmented: np.ndarray, border: np.ndarray) -> np.ndarray | None:
    """The unit tangent with ``border . t > 0``: ``[G_u G_p; border] t = e_(n+1)``."""
    rhs = np.zeros(len(border))
    rhs[-1] = 1.0
    try:
        t = np.linalg.solve(np.vstack([augmented, border]), rhs)
    except np.linalg.LinAlgError:
        return None
    norm = np.linalg.norm(t)
    return t / norm if np.isfinite(norm) and norm > 0.0 else None


def _point(
    calls: _Calls, x: np.ndarray, tangent: np.ndarray, iterations: int, detectors: Sequence
) -> tuple[Point, dict[str, Reading]]:
    point = Point(
        u=x[:-1].copy(),
        p=float(x[-1]),
        tangent=tangent,
        iterations=iterations,
        stability=calls.stability(x),
        observables=calls.observables(x),
    )
    readings = {d.label: d.evaluate(point) for d in detectors}
    point = dataclasses.replace(
        point,
        tests={k: r.value for k, r in readings.items()},
        counts={k: r.count for k, r in readings.items()},
    )
    return point, readings


def _check_labels(detectors: Sequence[Detector]) -> tuple[Detector, ...]:
    labels = [d.label for d in detectors]
    if len(set(labels)) != len(labels):
        raise ValueError(f"detectors: two share a label ({labels})")
    if not all(isinstance(d, Detector) for d in detectors):
        raise TypeError("detectors: every one must be a Detector")
    return tuple(detectors)


def start(
    problem: Problem,
    u: np.ndarray,
    p: float,
    options: Options | None = None,
    *,
    detectors: Sequence[Detector] = (),
    tangent: np.ndarray | None = None,
    direction: int = 1,
    name: str = "0",
) -> Branch:
    """A branch with its first point: ``(u, p)`` corrected onto ``G = 0``.

    Without ``tangent`` Newton's method keeps ``p`` fixed, and the tangent is the null vector
    of ``[G_u G_p]`` with the sign of ``direction`` in its ``p`` component. With one (a
    branch switch) Newton corrects in the hyperplane through ``(u, p)`` normal to it, and the
    branch follows its orientation.

    Parameters
    ----------
    problem : Problem
    u : ndarray, shape (n,), float64
        The guess of the state, dimensionless.
    p : float
        The parameter (or its guess, with ``tangent``), dimensionless.
    options : Options, optional
    detectors : sequence of Detector
    tangent : ndarray, shape (n + 1,), float64, optional
        Guess of the branch's direction in ``(u, p)``.
    direction : {1, -1}
        Towards increasing or decreasing ``p`` (without ``tangent``).
    name : str
        The branch's identifier.

    Returns
    -------
    Branch
        With one point, or none and status :data:`NOT_STARTED` where Newton did not converge.
    """
    options = Options() if options is None else options
    if direction not in (1, -1):
        raise ValueError(f"direction must be 1 or -1, got {direction}")
    branch = Branch(str(name), options, _check_labels(detectors), step=options.step)
    calls = _Calls(problem, branch.counters)
    guess = np.append(np.asarray(u, dtype=np.float64).reshape(-1), float(p))
    if tangent is None:
        border = np.zeros(len(guess))
        border[-1] = 1.0
    else:
        border = np.asarray(tangent, dtype=np.float64).reshape(-1)
        if border.shape != guess.shape or not np.linalg.norm(border) > 0.0:
            raise ValueError(f"tangent must be a nonzero array of shape {guess.shape}")
        border = border / np.linalg.norm(border)
    corrected = _correct(calls, guess, border, float(border @ guess), options)
    if corrected is None:
        branch.status = NOT_STARTED
        branch.message = "Newton's method did not converge from the start"
        return branch
    x, iterations = corrected
    augmented = calls.augmented(x)
    if tangent is None:
        t = np.linalg.svd(augmented)[2][-1]
        t = t * (direction if t[-1] >= 0.0 else -direction)
    else:
        t = _tangent(augmented, border)
        if t is None:
            branch.status = NOT_STARTED
            branch.message = "the bordered matrix is singular at the start"
            return branch
    branch.points.append(_point(calls, x, t, iterations, branch.detectors)[0])
    return branch


def extend(problem: Problem, branch: Branch, steps: int | None = None) -> Branch:
    """Continue ``branch`` (in place) by up to ``steps`` points (until it ends without).

    Parameters
    ----------
    problem : Problem
        The problem the branch was started on.
    branch : Branch
    steps : int, optional

    Returns
    -------
    Branch
        ``branch``, with its new points and special points, ``status`` and ``message``.
    """
    if not branch.points:
        raise ValueError(f"branch {branch.name!r} has no point to continue from")
    options = branch.options
    calls = _Calls(problem, branch.counters)
    branch.status, branch.message = RUNNING, ""
    taken = 0
    while steps is None or taken < steps:
        if len(branch.points) >= options.max_points:
            branch.status = AT_MAX_POINTS
            branch.message = f"{len(branch.points)} points"
            break
        last = branch.points[-1]
        ds = branch.step
        found = _advance(calls, last, ds, branch.detectors, options)
        if found is None:
            ds *= options.shrink
            if ds < options.min_step:
                branch.status = STEP_TOO_SMALL
                branch.message = f"step below {options.min_step:g} after p = {last.p:.10g}"
                break
            branch.step = ds
            continue
        point, readings = found
        if not options.p_min <= point.p <= options.p_max:
            branch.status = AT_BOUND
            branch.message = f"p = {point.p:.10g} outside [{options.p_min}, {options.p_max}]"
            break
        index = len(branch.points) - 1
        for detector in branch.detectors:
            branch.specials.extend(_crossings(calls, branch, detector, last, point, ds, index))
        branch.points.append(point)
        taken += 1
        if point.iterations <= options.fast_iterations:
            ds = min(ds * options.grow, options.max_step)
        branch.step = ds
    return branch


def redetect(problem: Problem, branch: Branch, detectors: Sequence[Detector]) -> Branch:
    """Watch ``branch`` (in place) with ``detectors`` instead of its own.

    Every point's readings are recomputed from its stored stability and tangent (no call of
    the problem); the special points of detectors no longer watched are dropped, and those of
    the new ones located between consecutive points where their counts change (the problem's
    calls, as :func:`extend` makes them). A branch already watched by ``detectors`` keeps its
    special points.

    Parameters
    ----------
    problem : Problem
        The problem the branch was started on.
    branch : Branch
    detectors : sequence of Detector

    Returns
    -------
    Branch
        ``branch``.
    """
    detectors = _check_labels(detectors)
    old = {d.label: d.spec() for d in branch.detectors}
    new = [d for d in detectors if old.get(d.label) != d.spec()]
    kept = {d.label for d in detectors} - {d.label for d in new}
    points = []
    for point in branch.points:
        readings = {d.label: d.evaluate(point) for d in detectors}
        points.append(
            dataclasses.replace(
                point,
                tests={k: r.value for k, r in readings.items()},
                counts={k: r.count for k, r in readings.items()},
            )
        )
    branch.points, branch.detectors = points, detectors
    specials = [s for s in branch.specials if s.label in kept]
    calls = _Calls(problem, branch.counters)
    for k, (before, after) in enumerate(zip(points[:-1], points[1:], strict=True)):
        ds = float(before.tangent @ (after.x - before.x))  # the hyperplane through `after`
        for detector in new:
            specials.extend(_crossings(calls, branch, detector, before, after, ds, k))
    branch.specials = sorted(specials, key=lambda s: s.index)
    return branch


def _advance(
    calls: _Calls, last: Point, ds: float, detectors: Sequence[Detector], options: Options
) -> tuple[Point, dict[str, Reading]] | None:
    """The next point at arclength ``ds`` from ``last``, None where the step is rejected."""
    x0, t0 = last.x, last.tangent
    corrected = _correct(calls, x0 + ds * t0, t0, float(t0 @ x0) + ds, options)
    if corrected is None:
        return None
    x, iterations = corrected
    t = _tangent(calls.augmented(x), t0)
    if t is None or math.acos(min(1.0, float(t @ t0))) > options.max_angle:
        return None
    return _point(calls, x, t, iterations, detectors)


class _Trial(NamedTuple):
    sigma: float
    point: Point
    reading: Reading


CROSSINGS_PER_STEP = 4
"""Most special points of one detector located between two consecutive points."""


def _crossings(
    calls: _Calls,
    branch: Branch,
    detector: Detector,
    before: Point,
    after: Point,
    ds: float,
    index: int,
) -> list[SpecialPoint]:
    """The special points of ``detector`` between consecutive points ``before`` and
    ``after`` (at arclength ``ds`` along ``before``'s tangent), where its count differs at the
    two. Where a located crossing leaves a count that still differs from ``after``'s (two
    crossings in one step: a complex pair leaving the circle and one of the two real
    multipliers it becomes coming back), the rest of the step is searched again."""
    found: list[SpecialPoint] = []
    count = before.counts.get(detector.label)
    target = after.counts.get(detector.label)
    for _ in range(CROSSINGS_PER_STEP):
        if count is None or count == target or not ds > 0.0:
            break
        special, rest = _locate(calls, branch, detector, before, after, ds, index)
        if special is not None:
            found.append(special)
        if rest is None:
            break
        before, ds, count = rest.point, ds - rest.sigma, rest.reading.count
    return found


def _locate(
    calls: _Calls,
    branch: Branch,
    detector: Detector,
    before: Point,
    after: Point,
    ds: float,
    index: int,
) -> tuple[SpecialPoint | None, _Trial | None]:
    """The zero of ``detector``'s value between consecutive points ``before`` and ``after``
    (at arclength ``ds`` along ``before``'s tangent), None where the value does not change
    sign there (its count changed otherwise: two eigenvalues meeting on the real axis); and
    the trial at the far side of the crossing where its count is not yet ``after``'s (a
    further crossing lies beyond it), else None."""
    options = branch.options
    x0, t0 = before.x, before.tangent

    def trial(sigma: float) -> _Trial | None:
        corrected = _correct(calls, x0 + sigma * t0, t0, float(t0 @ x0) + sigma, options)
        if corrected is None:
            return None
        x, iterations = corrected
        t = _tangent(calls.augmented(x), t0)
        if t is None:  # on the branch point itself: no tangent of its own
            t = t0
        point, readings = _point(calls, x, t, iterations, (detector,))
        return _Trial(sigma, point, readings[detector.label])

    def found(end: _Trial, located: bool) -> SpecialPoint:
        return SpecialPoint(
            kind=detector.kind_of(end.reading.eigenvalue),
            label=detector.label,
            p=end.point.p,
            u=end.point.u,
            tangent=end.point.tangent,
            value=end.reading.value,
            eigenvalue=end.reading.eigenvalue,
            branch=branch.name,
            index=index,
            located=located,
            **detector.describe(end.point),
        )

    lo = _Trial(0.0, before, detector.evaluate(before))
    hi = _Trial(ds, after, detector.evaluate(after))
    final = hi.reading.count
    width = options.locate_tol * max(1.0, abs(before.p))

    def changes_sign(a: _Trial, b: _Trial) -> bool:
        return bool(a.reading.value * b.reading.value <= 0.0)  # False with a NaN

    def one_kind(a: _Trial, b: _Trial) -> bool:  # the nearest candidates of one kind
        return detector.kind_of(a.reading.eigenvalue) == detector.kind_of(b.reading.eigenvalue)

    for _ in range(options.max_locate):  # bisection on the count until the value changes sign
        if (changes_sign(lo, hi) and one_kind(lo, hi)) or hi.sigma - lo.sigma <= width:
            break
        mid = trial(0.5 * (lo.sigma + hi.sigma))
        if mid is None:
            return found(min(lo, hi, key=lambda e: abs(e.reading.value)), located=False), None
        if mid.reading.count != lo.reading.count:
            hi = mid
        else:
            lo = mid
    rest = hi if hi.sigma < ds and hi.reading.count != final else None
    if not changes_sign(lo, hi):
        return None, rest
    scale = max(abs(lo.reading.value), abs(hi.reading.value))
    a, b = lo, hi  # regula falsi, Illinois: f(a) f(b) <= 0
    fa, fb = a.reading.value, b.reading.value
    for _ in range(options.max_locate):
        best = min(a, b, key=lambda e: abs(e.reading.value))
        if abs(best.reading.value) <= options.locate_tol:
            return found(best, located=True), rest
        if abs(b.sigma - a.sigma) <= width:
            # a bracket closed on a jump of the value, not on a zero: the nearest candidate
            # changed (a complex pair turned into two real eigenvalues), nothing crossed
            if abs(best.reading.value) > JUMP * scale and not detector.counts_crossings:
                return None, rest
            return found(best, located=True), rest
        sigma = (a.sigma * fb - b.sigma * fa) / (fb - fa)
        c = trial(sigma)
        if c is None:
            return found(best, located=False), None
        fc = c.reading.value
        if fc * fb < 0.0:
            a, fa = b, fb
        else:
            fa *= 0.5
        b, fb = c, fc
    return found(min(a, b, key=lambda e: abs(e.reading.value)), located=False), None


def _arrays(branch: Branch) -> dict[str, np.ndarray]:
    """The branch as named arrays, its metadata as JSON under ``meta``."""
    points = branch.points
    labels = sorted({k for pt in points for k in pt.tests})
    names = sorted({k for pt in points for k in pt.observables})
    blocks = sorted({k for pt in points for k in pt.stability})
    n = len(points[0].u) if points else 0
    out: dict[str, np.ndarray] = {
        "u": np.array([pt.u for pt in points], dtype=np.float64).reshape(len(points), n),
        "p": branch.parameters(),
        "tangent": np.array([pt.tangent for pt in points], dtype=np.float64).reshape(
            len(points), n + 1
        ),
        "iterations": np.array([pt.iterations for pt in points], dtype=np.int64),
        "tests": np.array(
            [[pt.tests.get(k, math.nan) for k in labels] for pt in points], dtype=np.float64
        ).reshape(len(points), len(labels)),
        "counts": np.array(
            [[pt.counts.get(k, -1) for k in labels] for pt in points], dtype=np.int64
        ).reshape(len(points), len(labels)),
        "observables": np.array(
            [[pt.observables.get(k, math.nan) for k in names] for pt in points], dtype=np.float64
        ).reshape(len(points), len(names)),
        "observables_present": np.array(
            [[k in pt.observables for k in names] for pt in points], dtype=bool
        ).reshape(len(points), len(names)),
    }
    for i, block in enumerate(blocks):
        values = [pt.stability[block] for pt in points if block in pt.stability]
        out[f"stability_{i}"] = np.concatenate(values).astype(np.complex128)
        out[f"stability_{i}_sizes"] = np.array(
            [len(pt.stability[block]) if block in pt.stability else -1 for pt in points],
            dtype=np.int64,
        )
    specials = branch.specials
    out["special_u"] = np.array([s.u for s in specials], dtype=np.float64).reshape(len(specials), n)
    out["special_tangent"] = np.array([s.tangent for s in specials], dtype=np.float64).reshape(
        len(specials), n + 1
    )
    out["special_numbers"] = np.array(
        [[s.p, s.value, math.nan if s.frequency is None else s.frequency] for s in specials],
        dtype=np.float64,
    ).reshape(len(specials), 3)
    out["special_complex"] = np.array(
        [[s.eigenvalue, complex(math.nan) if s.multiplier is None else s.multiplier]
         for s in specials],
        dtype=np.complex128,
    ).reshape(len(specials), 2)  # fmt: skip
    meta = {
        "format": FORMAT,
        "name": branch.name,
        "options": dataclasses.asdict(branch.options),
        "detectors": [d.spec() for d in branch.detectors],
        "step": branch.step,
        "status": branch.status,
        "message": branch.message,
        "counters": branch.counters,
        "labels": labels,
        "observables": names,
        "blocks": blocks,
        "specials": [
            {
                "kind": s.kind,
                "label": s.label,
                "branch": s.branch,
                "index": s.index,
                "located": s.located,
                "frequency": s.frequency is not None,
                "multiplier": s.multiplier is not None,
            }
            for s in specials
        ],
    }
    out["meta"] = np.array(json.dumps(meta))
    return out


def _from_arrays(meta: dict, arrays: dict[str, np.ndarray]) -> Branch:
    labels, names, blocks = meta["labels"], meta["observables"], meta["blocks"]
    stability: list[dict[str, np.ndarray]] = [{} for _ in range(len(arrays["p"]))]
    for i, block in enumerate(blocks):
        values, sizes = arrays[f"stability_{i}"], arrays[f"stability_{i}_sizes"]
        offset = 0
        for k, size in enumerate(sizes):
            if size >= 0:
                stability[k][block] = values[offset : offset + size].copy()
                offset += size
    points = [
        Point(
            u=arrays["u"][k].copy(),
            p=float(arrays["p"][k]),
            tangent=arrays["tangent"][k].copy(),
            iterations=int(arrays["iterations"][k]),
            stability=stability[k],
            tests={
                label: float(arrays["tests"][k, j])
                for j, label in enumerate(labels)
                if arrays["counts"][k, j] >= 0
            },
            counts={
                label: int(arrays["counts"][k, j])
                for j, label in enumerate(labels)
                if arrays["counts"][k, j] >= 0
            },
            observables={
                name: float(arrays["observables"][k, j])
                for j, name in enumerate(names)
                if arrays["observables_present"][k, j]
            },
        )
        for k in range(len(arrays["p"]))
    ]
    specials = []
    for k, s in enumerate(meta["specials"]):
        numbers, values = arrays["special_numbers"][k], arrays["special_complex"][k]
        specials.append(
            SpecialPoint(
                kind=s["kind"],
                label=s["label"],
                p=float(numbers[0]),
                u=arrays["special_u"][k].copy(),
                tangent=arrays["special_tangent"][k].copy(),
                value=float(numbers[1]),
                eigenvalue=complex(values[0]),
                branch=s["branch"],
                index=int(s["index"]),
                located=bool(s["located"]),
                frequency=float(numbers[2]) if s["frequency"] else None,
                multiplier=complex(values[1]) if s["multiplier"] else None,
            )
        )
    return Branch(
        name=meta["name"],
        options=Options(**meta["options"]),
        detectors=tuple(detector_from_spec(d) for d in meta["detectors"]),
        points=points,
        specials=specials,
        step=float(meta["step"]),
        status=int(meta["status"]),
        message=str(meta["message"]),
        counters={k: int(v) for k, v in meta["counters"].items()},
    )
