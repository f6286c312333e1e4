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

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tiloop.dynamics import bifurcation as bf
from tiloop.dynamics import continuation as ct
from tiloop.dynamics import equilibrium
from tiloop.dynamics.branches import ROTATING, SteadyStates, elasto_gravitation, parameter
from tiloop.model.scene import Scene

MAX_BRANCHES = 8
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

SWITCHED = ("pitchfork",)

JOIN_TOL = 1e-6
"""Largest ``|ln B|`` distance between a branch's fold and another branch's branch point taken
as the same point (both located to about 1e-9)."""
"""Kinds of special points a new branch is started from."""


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
    """

    scene: Scene
    folder: Path
    b_range: tuple[float, float]
    log: Callable[[str], None] | None = None
    branches: dict[str, ct.Branch] = field(default_factory=dict)
    parents: dict[str, dict] = field(default_factory=dict)
    _problems: dict[str, SteadyStates] = field(default_factory=dict, repr=False)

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
                self.branches[name] = ct.Branch.load(path)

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

    def options(self) -> ct.Options:
        lo, hi = self.b_range
        return ct.Options(**{**OPTIONS.__dict__, "p_min": parameter(lo), "p_max": parameter(hi)})

    def problem(self, name: str) -> SteadyStates:
        """The continuation problem of branch ``name`` (its phase condition's reference)."""
        if name not in self._problems:
            reference = np.array(self.parents[name]["reference"], dtype=np.float64)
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
        for name, direction in zip(names, (1, -1), strict=True):
            self.parents[name] = {
                "start": label,
                "parent": None,
                "reference": state.positions.tolist(),
            }
            symmetric = state.kind == "translating"
            branch = ct.start(
                self.problem(name).problem(),
                u,
                parameter(b),
                self.options(),
                detectors=detectors(symmetric),
                direction=direction,
                name=name,
            )
            self.branches[name] = branch
            branch.save(self._path(name))
        self._save_index()
        return names

    def _switch(self, branch: ct.Branch) -> None:
        """Start the new branch at each of ``branch``'s branch points (once)."""
        for k, special in enumerate(branch.specials):
            if special.kind not in SWITCHED or not special.located:
                continue
            name = f"{branch.name}.{special.kind}{k}"
            if name in self.parents or len(self.parents) >= MAX_BRANCHES:
                continue
            states = self.problem(branch.name)
            r = states.unpack(special.u)[0]
            self.parents[name] = {
                "start": self.parents[branch.name]["start"],
                "parent": branch.name,
                "reference": r.tolist(),
            }
            guess = bf.branch_point_guess(self.problem(name).problem(), special, SWITCH_AMPLITUDE)
            blocks = self.problem(name).stability(guess.u, guess.p)
            child = ct.start(
                self.problem(name).problem(),
                guess.u,
                guess.p,
                self.options(),
                detectors=detectors(symmetric=ct.POOLED not in blocks),
                tangent=guess.tangent,
                name=name,
            )
            b = elasto_gravitation(special.p)
            self._say(
                f"{name}: switched at the {special.kind} B = {b:.6g} ({child.message or 'started'})"
            )
            self.branches[name] = child
            child.save(self._path(name))
        self._save_index()

    def run(self, points: int | None = None) -> None:
        """Continue every branch that can go on, switching at branch points, until none can
        (or ``points`` more points are computed: the folder then resumes from there)."""
        while points is None or points > 0:
            if points is not None:
                points -= 1
            open_ = [n for n, b in self.branches.items() if b.status == ct.RUNNING and b.points]
            if not open_:
                break
            name = open_[0]
            branch = self.branches[name]
            problem = self.problem(name).problem()
            before = len(branch.specials)
            ct.extend(problem, branch, steps=1)
            branch.save(self._path(name))
            if branch.points:
                self._say(_line(branch))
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
                self._switch(branch)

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
            for point in branch.points:
                out.append(point_row(name, point))
        return out

    def points(self) -> list[dict]:
        """One row per special point of every branch, as ``points.csv`` has them."""
        return [
            special_row(special) for branch in self.branches.values() for special in branch.specials
        ]


def leading(point: ct.Point) -> complex:
    """The eigenvalue of largest real part at ``point`` [1 / tau_b] (NaN without any)."""
    values = [v for block in point.stability.values() for v in block]
    if not values:
        return complex(math.nan, math.nan)
    return complex(max(values, key=lambda v: (v.real, abs(v.imag))))


def point_row(name: str, point: ct.Point) -> dict:
    """A point of branch ``name`` as a row: B, branch, kind, stable, theta [degrees], v_z,
    v_h [d / tau_b], omega [1 / tau_b], period [tau_b], leading eigenvalue [1 / tau_b]."""
    o = point.observables
    lead = leading(point)
    return {
        "B": o["B"],
        "branch": name,
        "kind": "rotating" if abs(o["omega"]) > ROTATING else "translating",
        "stable": bool(lead.real < 0.0),
        "theta": o["theta"],
        "v_z": o["v_z"],
        "v_h": o["v_h"],
        "omega": o["omega"],
        "period": o["period"],
        "leading_re": lead.real,
        "leading_im": abs(lead.imag),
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
        "lyapunov": math.nan,
        "located": special.located,
    }


def _line(branch: ct.Branch) -> str:
    row = point_row(branch.name, branch.points[-1])
    return (
        f"{branch.name}: B = {row['B']:.6g}, {row['kind']}, theta {row['theta']:.3f}, v_z "
        f"{row['v_z']:.6f}, leading {row['leading_re']:+.3e}{row['leading_im']:+.3e}i"
    )


def _special_line(special: ct.SpecialPoint) -> str:
    extra = f", frequency {special.frequency:.6g}" if special.frequency is not None else ""
    return f"{special.kind} ({special.label}) at B = {elasto_gravitation(special.p):.6g}{extra}"
