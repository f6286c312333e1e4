"""The bifurcation diagram of a scene in B: every branch of relative equilibria through the
given starts, and those switched onto at their branch points, continued and saved so that a
second call resumes.

Each start is refined by Newton's method (:func:`tiloop.dynamics.equilibrium.solve`) at the
scene's B and continued both ways in ``p = ln B`` (:mod:`tiloop.dynamics.branches`,
:func:`tiloop.dynamics.continuation.extend`) within ``[B_lo, B_hi]``; along the way the
detectors of :mod:`tiloop.dynamics.bifurcation` find and locate folds, Hopf points (per parity
block) and pitchforks (a real eigenvalue antisymmetric about the mirror plane through zero: a
symmetric state loses its mirror, the tilted or rotating branch is born). At each pitchfork the
new branch is started (:func:`tiloop.dynamics.bifurcation.switch_branch`) and continued in
turn, up to :data:`MAX_BRANCHES` branches in all. Every branch is written to
``DIR/branches/NAME.npz`` after each point, so an interrupted computation goes on from its last
point (:meth:`tiloop.dynamics.continuation.Branch.load`), point for point as an uninterrupted
one.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tiloop.dynamics import bifurcation as bf
from tiloop.dynamics import continuation as ct
from tiloop.dynamics import equilibrium
from tiloop.dynamics.branches import ROTATING, SteadyStates, elasto_gravitation, parameter
from tiloop.dynamics.orbit import OrbitError, shoot
from tiloop.dynamics.orbit_branches import PeriodicOrbits, hopf_start
from tiloop.model.scene import Scene

MAX_BRANCHES = 16
"""Most branches of one diagram, the starts' and the switched ones together."""

MAX_POINTS = 200
"""Most points of one branch."""

SWITCH_AMPLITUDE = 0.05
"""Arclength of the first step onto a new branch at a branch point [d, in ``(u, ln B)``]."""

OPTIONS = ct.Options(
    step=0.05, min_step=1e-6, max_step=1.0, max_points=MAX_POINTS, tol=1e-9, locate_tol=1e-10
)
"""Continuation settings (arclength in ``(u, ln B)``: bead positions [d], velocities
[d / tau_b], rotation rate [1 / tau_b]); residual tolerance 1e-9 d / tau_b; a special point is
located where its eigenvalue's real part is below 1e-10 / tau_b (a crossing eigenvalue moves by
about 1e-6 / tau_b per unit of B: 1e-4 in B), or its bracket below 1e-10 in arclength."""

ORBIT_POINTS = 16
"""Most points of one branch of periodic orbits (each a few variational integrations: about
a CPU-minute at L = 2 + lubrication)."""

ORBIT_OPTIONS = ct.Options(
    step=0.05,
    min_step=1e-4,
    max_step=0.5,
    max_points=ORBIT_POINTS,
    tol=1e-8,
    max_iterations=6,
    locate_tol=1e-6,
)
"""Continuation settings of orbit branches (arclength in ``(x0, T / 100, v, omega, sigma,
ln B)``); closure tolerance 1e-8 d, a multiplier located where ``|mu| - 1`` is below 1e-6.
The flow maps behind a multiplier hold it to about 1e-7 (their global error at rtol 1e-9):
with 1e-8 the location of the study's rocking orbits bisected on, a variational integration
and the multipliers a trial, for over 40 CPU-minutes."""

SWITCHED = ("pitchfork",)

UNSTABLE = 1e-9
"""Real part [1 / tau_b] above which an eigenvalue counts as unstable at a Hopf point (the
crossing pair's is below 1e-10 there)."""

ORBIT_START_ACCEPT = 1e-2
"""Largest closure [d] of a run's frame, its period corrected along the flow, that shooting
goes on from to start a branch of orbits."""

ORBIT_START_CLOSURE = 1e-6
"""Largest closure [d] of a shot orbit that a branch of orbits starts from (the branch's own
Newton corrections close it to :data:`ORBIT_OPTIONS`' tolerance)."""

JOIN_TOL = 1e-6
"""Largest ``|ln B|`` distance between a branch's fold and another branch's branch point taken
as the same point (both located to about 1e-9)."""
"""Kinds of special points a new branch is started from."""


def orbit_detectors(symmetric: bool) -> tuple[ct.Detector, ...]:
    """The test functions of a branch of periodic orbits: the multipliers through the unit
    circle per parity block for an orbit through a mirror-symmetric point (a real one of the
    antisymmetric block through +1 its symmetry breaking), pooled otherwise."""
    if symmetric:
        return (
            bf.Fold(),
            bf.UnitCircle(block="symmetric"),
            bf.UnitCircle(block="antisymmetric", positive="symmetry_breaking"),
        )
    return (bf.Fold(), bf.UnitCircle(block=ct.POOLED))


def detectors(symmetric: bool) -> tuple[ct.Detector, ...]:
    """The test functions of a branch: a mirror-symmetric one per parity block (a real
    eigenvalue of the symmetric block through zero is a fold, read off the tangent; of the
    antisymmetric block a pitchfork), another on its pooled spectrum."""
    if symmetric:
        return (
            bf.Fold(),
            bf.Hopf(block="symmetric"),
            bf.Hopf(block="antisymmetric"),
            bf.Pitchfork(block="antisymmetric"),
        )
    return (bf.Fold(), bf.Hopf(block=ct.POOLED), bf.Pitchfork(block=ct.POOLED))


@dataclass
class Diagram:
    """The branches of one scene, kept in ``folder``.

    Parameters
    ----------
    scene : Scene
    folder : Path
        Holds ``branches/*.npz`` and ``diagram.json`` (the starts, the branches' parents).
    b_range : (float, float)
        ``(B_lo, B_hi)``, dimensionless, ``0 < B_lo < B_hi``.
    log : callable, optional
        Called with one line per point and per event.
    orbits : bool
        Also the branches of periodic orbits born at Hopf points.
    """

    scene: Scene
    folder: Path
    b_range: tuple[float, float]
    log: Callable[[str], None] | None = None
    orbits: bool = True
    branches: dict[str, ct.Branch] = field(default_factory=dict)
    parents: dict[str, dict] = field(default_factory=dict)
    _problems: dict[str, SteadyStates | PeriodicOrbits] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        lo, hi = (float(b) for b in self.b_range)
        if not 0 < lo < hi:
            raise ValueError(f"--B {lo:g} {hi:g}: need 0 < B_LO < B_HI")
        self.b_range = (lo, hi)
        self.folder = Path(self.folder)
        (self.folder / "branches").mkdir(parents=True, exist_ok=True)
        index = self.folder / "diagram.json"
        if index.exists():
            self.parents = json.loads(index.read_text())["branches"]
        for name in self.parents:
            path = self._path(name)
            if path.exists():
                branch = ct.Branch.load(path)
                # the location tolerance is the diagram's, as it is now, not the branch's past
                periodic = self.parents[name].get("kind") == "periodic"
                tol = self.options(periodic).locate_tol
                branch.options = dataclasses.replace(branch.options, locate_tol=tol)
                self.branches[name] = branch

    def _say(self, line: str) -> None:
        if self.log is not None:
            self.log(line)

    def _path(self, name: str) -> Path:
        return self.folder / "branches" / f"{name}.npz"

    def _save_index(self) -> None:
        index = self.folder / "diagram.json"
        tmp = index.with_name(index.name + ".tmp")
        tmp.write_text(json.dumps({"branches": self.parents}, indent=1) + "\n")
        os.replace(tmp, index)

    def options(self, periodic: bool = False) -> ct.Options:
        """The continuation settings of a steady (or, ``periodic``, an orbit) branch."""
        lo, hi = self.b_range
        base = ORBIT_OPTIONS if periodic else OPTIONS
        return ct.Options(**{**base.__dict__, "p_min": parameter(lo), "p_max": parameter(hi)})

    def problem(self, name: str) -> SteadyStates | PeriodicOrbits:
        """The continuation problem of branch ``name`` (its phase conditions' reference)."""
        if name not in self._problems:
            info = self.parents[name]
            reference = np.array(info["reference"], dtype=np.float64)
            if info.get("kind") == "periodic":
                self._problems[name] = PeriodicOrbits(self.scene, reference, info["b"])
            else:
                self._problems[name] = SteadyStates(self.scene, reference)
        return self._problems[name]

    def add_start(self, label: str, positions: np.ndarray, b: float) -> list[str]:
        """Branches ``label+`` and ``label-`` (increasing and decreasing B) through the
        relative equilibrium Newton finds from ``positions`` (N, 3) [d] at ``B = b``; nothing
        is computed for a start already in the folder. Returns their names.

        Raises
        ------
        NewtonError
            Where Newton's method finds no relative equilibrium there.
        """
        names = [f"{label}+", f"{label}-"]
        if all(name in self.parents for name in names):
            return names
        states = SteadyStates(self.scene, positions)
        state = equilibrium.solve(states.system(parameter(b)), positions)
        self._say(
            f"start {label}: {state.kind} at B = {b:g}, residual {state.residual:.2g}, "
            f"{state.iterations} Newton iterations"
        )
        u = states.pack(state.positions, state.velocity, state.omega)
        info = {"reference": state.positions.tolist()}
        watched = detectors(symmetric=state.kind == "translating")
        return self._both_ways(label, u, parameter(b), info, watched)

    def add_orbit_start(
        self, label: str, positions: np.ndarray, b: float, period: float
    ) -> list[str]:
        """Branches ``label+`` and ``label-`` of periodic orbits through the orbit that
        shooting finds from ``positions`` (N, 3) [d] at ``B = b`` with the period guess
        ``period`` [tau_b] (:func:`tiloop.dynamics.orbit.shoot`: a swinging or flapping
        run's frame); nothing is computed for a start already in the folder.

        Raises
        ------
        OrbitError
            Where the frame closes worse than :data:`ORBIT_START_ACCEPT`, or shooting does not
            close the orbit to :data:`ORBIT_START_CLOSURE`.
        """
        names = [f"{label}+", f"{label}-"]
        if all(name in self.parents for name in names):
            return names
        orbits = PeriodicOrbits(self.scene, positions, b)
        p = parameter(b)
        system = orbits.system(p)
        found = shoot(system, positions, period, accept=ORBIT_START_ACCEPT)
        if not found.residual < ORBIT_START_CLOSURE:
            raise OrbitError(
                f"start {label}: shooting closed the orbit to {found.residual:.3g} d only"
            )
        self._say(
            f"start {label}: periodic orbit at B = {b:g}, period {found.period:.9g}, closure "
            f"{found.residual:.2g} d, {found.iterations} Newton iterations"
        )
        u = orbits.pack(
            found.positions, found.period, found.drift / found.period, found.turn / found.period
        )
        info = {"kind": "periodic", "reference": orbits.reference.tolist(), "b": b}
        watched = orbit_detectors(symmetric=ct.POOLED not in orbits.stability(u, p))
        return self._both_ways(label, u, p, info, watched)

    def _both_ways(
        self, label: str, u: np.ndarray, p: float, info: dict, watched: tuple[ct.Detector, ...]
    ) -> list[str]:
        """Branches ``label+`` and ``label-`` through the point ``u`` at ``p`` (increasing and
        decreasing B), with the detectors ``watched``; ``info`` their entry in ``diagram.json``
        (``kind`` ``periodic`` for orbits) besides their start."""
        names = [f"{label}+", f"{label}-"]
        periodic = info.get("kind") == "periodic"
        for name, direction in zip(names, (1, -1), strict=True):
            self.parents[name] = {"start": label, "parent": None, **info}
            branch = ct.start(
                self.problem(name).problem(),
                u,
                p,
                self.options(periodic=periodic),
                detectors=watched,
                direction=direction,
                name=name,
            )
            self.branches[name] = branch
            branch.save(self._path(name))
        self._save_index()
        return names

    def _covered(self, special: ct.SpecialPoint) -> bool:
        """Whether another branch already passes through ``special`` (its own fold or
        branch point lies there: the branch that would be switched onto is known)."""
        for name, branch in self.branches.items():
            if name == special.branch:
                continue
            if any(abs(known.p - special.p) < JOIN_TOL for known in branch.specials):
                return True
        return False

    def _switch(self, branch: ct.Branch) -> int:
        """Start the new branch at each of ``branch``'s branch points and first Hopf points
        (once each, those another branch covers left out); the number started."""
        started = 0
        for k, special in enumerate(branch.specials):
            name = f"{branch.name}.{special.kind}{k}"
            if name in self.parents or not special.located:
                continue
            if len(self.parents) >= MAX_BRANCHES:
                break
            if special.kind in SWITCHED and not self._covered(special):
                child = self._branch_from(branch, special, name)
            elif (
                self.orbits and special.kind == "hopf" and self._first_instability(branch, special)
            ):
                child = self._orbits_from(branch, special, name)
            else:
                continue
            b = elasto_gravitation(special.p)
            self._say(
                f"{name}: switched at the {special.kind} B = {b:.6g} ({child.message or 'started'})"
            )
            self.branches[name] = child
            child.save(self._path(name))
            started += 1
        self._save_index()
        return started

    def _branch_from(self, branch: ct.Branch, special: ct.SpecialPoint, name: str) -> ct.Branch:
        """The steady branch through the branch point ``special`` of ``branch``."""
        states = self.problem(branch.name)
        self.parents[name] = {
            "start": self.parents[branch.name]["start"],
            "parent": branch.name,
            "kind": "steady",
            "reference": states.unpack(special.u)[0].tolist(),
        }
        problem = self.problem(name)
        guess = bf.branch_point_guess(problem.problem(), special, SWITCH_AMPLITUDE)
        blocks = problem.stability(guess.u, guess.p)
        child = ct.start(
            problem.problem(),
            guess.u,
            guess.p,
            self.options(),
            detectors=detectors(symmetric=ct.POOLED not in blocks),
            tangent=guess.tangent,
            name=name,
        )
        if child.points:  # a pitchfork's new branch has lost a mirror plane of the old one
            mirrors = len(states.spectrum(special.u, special.p).mirrors)
            first = child.points[0]
            if len(problem.spectrum(first.u, first.p).mirrors) >= mirrors:
                child.status = ct.JOINED
                child.message = f"the switch fell back onto {branch.name}"
        return child

    def _first_instability(self, branch: ct.Branch, special: ct.SpecialPoint) -> bool:
        """Whether the Hopf point ``special`` is where ``branch`` loses its stability (no
        eigenvalue but the crossing pair has a positive real part there: the orbit born there
        can be an attractor), not a further pair crossing on an unstable branch."""
        blocks = self.problem(branch.name).stability(special.u, special.p)
        values = np.concatenate(list(blocks.values()))
        nearest = np.argsort(np.abs(values.real))[:2]  # the pair on the imaginary axis
        others = np.delete(values, nearest)
        return not bool(np.any(others.real > UNSTABLE))

    def _orbits_from(self, branch: ct.Branch, special: ct.SpecialPoint, name: str) -> ct.Branch:
        """The branch of periodic orbits born at the Hopf point ``special`` of ``branch``
        (:func:`tiloop.dynamics.orbit_branches.hopf_start`)."""
        states = self.problem(branch.name)
        orbits, u, tangent = hopf_start(states, special.u, special.p, special.frequency)
        self.parents[name] = {
            "start": self.parents[branch.name]["start"],
            "parent": branch.name,
            "kind": "periodic",
            "reference": orbits.reference.tolist(),
            "b": orbits.b,
        }
        self._problems[name] = orbits
        blocks = orbits.stability(u, special.p)
        return ct.start(
            orbits.problem(),
            u,
            special.p,
            self.options(periodic=True),
            detectors=orbit_detectors(symmetric=ct.POOLED not in blocks),
            tangent=tangent,
            name=name,
        )

    def run(self, points: int | None = None) -> None:
        """Continue every branch that can go on, then switch at the branch points and first
        Hopf points found and continue the new branches, until none can go on (or ``points``
        more points are computed: the folder then resumes from there)."""
        self._watch_as_now()
        while points is None or points > 0:
            open_ = [n for n, b in self.branches.items() if b.status == ct.RUNNING and b.points]
            if not open_:
                if not sum(self._switch(b) for b in list(self.branches.values())):
                    break
                continue
            if points is not None:
                points -= 1
            name = open_[0]
            branch = self.branches[name]
            problem = self.problem(name).problem()
            before = len(branch.specials)
            cpu = time.process_time()
            ct.extend(problem, branch, steps=1)
            branch.save(self._path(name))
            self._spent(name, time.process_time() - cpu)
            if branch.points:
                self._say(_line(branch, self.parents[name].get("kind") == "periodic"))
            for special in branch.specials[before:]:
                self._say(f"{name}: {_special_line(special)}")
                met = self._branch_point_at(special, name)
                if met is not None:
                    branch.status = ct.JOINED
                    branch.message = (
                        f"its fold at B = {elasto_gravitation(special.p):.6g} is the "
                        f"{met.kind} of {met.branch}: beyond it the branch is its mirror image"
                    )
                    branch.save(self._path(name))
            if branch.status != ct.RUNNING:
                self._say(f"{name}: ended ({branch.message})")

    def _watch_as_now(self) -> None:
        """Give every loaded branch of orbits the test functions :func:`orbit_detectors`
        gives it now (:func:`tiloop.dynamics.continuation.redetect`: the crossings of those
        it did not have located between its points; a folder written by an older version)."""
        for name, branch in self.branches.items():
            if self.parents[name].get("kind") != "periodic" or not branch.points:
                continue
            watched = orbit_detectors(symmetric=ct.POOLED not in branch.points[0].stability)
            if [d.spec() for d in watched] == [d.spec() for d in branch.detectors]:
                continue
            cpu = time.process_time()
            ct.redetect(self.problem(name).problem(), branch, watched)
            branch.save(self._path(name))
            self._spent(name, time.process_time() - cpu, points=0)
            self._say(f"{name}: watched by {', '.join(d.label for d in watched)}")
            for special in branch.specials:
                self._say(f"{name}: {_special_line(special)}")

    def _spent(self, name: str, seconds: float, points: int = 1) -> None:
        """Add ``seconds`` of CPU to branch ``name``'s account in ``diagram.json``
        (``cpu_seconds``, with ``cpu_points`` the points they computed, special points'
        locations included in the point they end)."""
        info = self.parents[name]
        info["cpu_seconds"] = info.get("cpu_seconds", 0.0) + seconds
        info["cpu_points"] = info.get("cpu_points", 0) + points
        self._save_index()

    def cost(self) -> dict[str, tuple[float, int]]:
        """CPU seconds and points computed of each branch, as far as they were counted (a
        folder computed before the count began counts only what came after)."""
        return {
            name: (info["cpu_seconds"], info["cpu_points"])
            for name, info in self.parents.items()
            if "cpu_seconds" in info
        }

    def _branch_point_at(self, special: ct.SpecialPoint, name: str) -> ct.SpecialPoint | None:
        """The branch point of another branch where ``special`` (a fold of branch ``name``)
        lies, if any: a symmetric branch that turns back in B where it meets the branch of
        higher symmetry it bifurcated from (the tilted branch meeting the vertical one) goes
        on as its own mirror image."""
        if special.kind != "fold":
            return None
        for other, branch in self.branches.items():
            if other == name:
                continue
            for known in branch.specials:
                if known.kind in SWITCHED and abs(known.p - special.p) < JOIN_TOL:
                    return known
        return None

    def rows(self) -> list[dict]:
        """One row per point of every branch, as ``branches.csv`` has them."""
        out = []
        for name, branch in self.branches.items():
            periodic = self.parents.get(name, {}).get("kind") == "periodic"
            for point in branch.points:
                out.append(point_row(name, point, periodic))
        return out

    def write(self) -> None:
        """``branches.csv`` and ``points.csv`` in the folder, from the points computed so far
        (each written to a temporary file and renamed)."""
        for name, columns, rows in (
            ("branches.csv", BRANCH_COLUMNS, self.rows()),
            ("points.csv", POINT_COLUMNS, self.points()),
        ):
            path = self.folder / name
            tmp = path.with_name(path.name + ".tmp")
            with open(tmp, "w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
                writer.writeheader()
                for row in rows:
                    writer.writerow({k: ("" if missing(row[k]) else row[k]) for k in columns})
            os.replace(tmp, path)

    def points(self) -> list[dict]:
        """One row per special point of every branch, as ``points.csv`` has them; a Hopf point
        with its orbit branch also with the orbits' criticality and amplitude slope
        (:func:`criticality`)."""
        out = []
        for branch in self.branches.values():
            for k, special in enumerate(branch.specials):
                row = special_row(special)
                orbits = self.branches.get(f"{branch.name}.{special.kind}{k}")
                if special.kind == "hopf" and orbits is not None:
                    row.update(criticality(special, orbits))
                out.append(row)
        return out


BRANCH_COLUMNS = (
    "B",
    "branch",
    "kind",
    "stable",
    "theta",
    "v_z",
    "v_h",
    "omega",
    "period",
    "amplitude",
    "leading_re",
    "leading_im",
)
"""Columns of ``branches.csv``: one row a point (:func:`point_row`)."""

POINT_COLUMNS = (
    "B",
    "kind",
    "branch",
    "block",
    "frequency",
    "multiplier",
    "criticality",
    "amplitude_slope",
    "lyapunov",
    "located",
)
"""Columns of ``points.csv``: one row a special point (:func:`special_row`,
:func:`criticality`)."""

CRITICALITY_POINTS = 3
"""Orbits nearest a Hopf point whose squared amplitude gives its slope in B."""


def criticality(special: ct.SpecialPoint, orbits: ct.Branch) -> dict:
    """How the orbits born at the Hopf point ``special`` grow: ``supercritical`` where they
    are stable (born on the side where the steady state is unstable: the first Lyapunov
    coefficient negative), ``subcritical`` where unstable, and ``amplitude_slope``, the median
    of ``a^2 / (B - B_c)`` [d^2] over the first :data:`CRITICALITY_POINTS` orbits (``a`` their
    root-mean-square bead amplitude; linear in ``B - B_c`` near the Hopf point). Kuznetsov's
    normalised coefficient needs the second and third derivatives of the velocities, which the
    package does not compute exactly: its column is left empty."""
    b_c = elasto_gravitation(special.p)
    rows = [point_row(orbits.name, point, periodic=True) for point in orbits.points]
    near = [r for r in rows if abs(r["B"] - b_c) > 0][:CRITICALITY_POINTS]
    if not near:
        return {}
    slope = float(np.median([r["amplitude"] ** 2 / (r["B"] - b_c) for r in near]))
    stable = all(r["stable"] for r in near)
    return {"criticality": "supercritical" if stable else "subcritical", "amplitude_slope": slope}


def missing(value: object) -> bool:
    """Whether a table cell is NaN (written empty in the CSV files, null in JSON)."""
    return isinstance(value, float) and math.isnan(value)


def leading(point: ct.Point) -> complex:
    """The eigenvalue of largest real part at ``point`` [1 / tau_b] (NaN without any)."""
    values = [v for block in point.stability.values() for v in block]
    if not values:
        return complex(math.nan, math.nan)
    return complex(max(values, key=lambda v: (v.real, abs(v.imag))))


def point_row(name: str, point: ct.Point, periodic: bool = False) -> dict:
    """A point of branch ``name`` as a row: B, branch, kind, stable, theta [degrees], v_z,
    v_h [d / tau_b], omega [1 / tau_b], period [tau_b], an orbit's amplitude [d], and the
    leading eigenvalue [1 / tau_b] or (``periodic``) Floquet multiplier."""
    o = point.observables
    if periodic:
        values = [v for block in point.stability.values() for v in block]
        lead = complex(max(values, key=abs)) if values else complex(math.nan, math.nan)
        stable = bool(abs(lead) < 1.0)
        kind = "periodic"
    else:
        lead = leading(point)
        stable = bool(lead.real < 0.0)
        kind = "rotating" if abs(o["omega"]) > ROTATING else "translating"
    return {
        "B": o["B"],
        "branch": name,
        "kind": kind,
        "stable": stable,
        "theta": o["theta"],
        "v_z": o["v_z"],
        "v_h": o["v_h"],
        "omega": o["omega"],
        "period": o["period"],
        "amplitude": o.get("amplitude", math.nan),
        "leading_re": lead.real,
        "leading_im": lead.imag if periodic else abs(lead.imag),
    }


def special_row(special: ct.SpecialPoint) -> dict:
    """A special point as a row: B, kind, branch, frequency [1 / tau_b], multiplier, the first
    Lyapunov coefficient (NaN where not computed), whether it was located."""
    return {
        "B": elasto_gravitation(special.p),
        "kind": special.kind,
        "branch": special.branch,
        "block": special.label,
        "frequency": special.frequency if special.frequency is not None else math.nan,
        "multiplier": abs(special.multiplier) if special.multiplier is not None else math.nan,
        "criticality": "",
        "amplitude_slope": math.nan,
        "lyapunov": math.nan,
        "located": special.located,
    }


def _line(branch: ct.Branch, periodic: bool) -> str:
    row = point_row(branch.name, branch.points[-1], periodic)
    what = (
        f"period {row['period']:.6g}, amplitude {row['amplitude']:.4g} d, multiplier "
        f"|{abs(complex(row['leading_re'], row['leading_im'])):.6f}|"
        if periodic
        else f"leading {row['leading_re']:+.3e}{row['leading_im']:+.3e}i"
    )
    return (
        f"{branch.name}: B = {row['B']:.6g}, {row['kind']}, theta {row['theta']:.3f}, v_z "
        f"{row['v_z']:.6f}, {what}"
    )


def _special_line(special: ct.SpecialPoint) -> str:
    extra = f", frequency {special.frequency:.6g}" if special.frequency is not None else ""
    return f"{special.kind} ({special.label}) at B = {elasto_gravitation(special.p):.6g}{extra}"
