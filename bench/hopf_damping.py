"""How the default integrator damps a slow oscillatory instability: growth rate of a seeded
eigenvector against its eigenvalue, by perturbation size against atol and by rtol.

The reference is the linearization (:mod:`tiloop.dynamics`): the tilted relative equilibrium
of the paper study's B = 15000 state (L = 2 + lubrication, N = 36) has a mirror-antisymmetric
complex pair ``lambda = +1.8e-4 +- 0.0199 i`` (unstable, Hopf). The state plus ``eps`` times the
real part of that eigenvector (scaled so that the largest bead displacement is ``eps`` [d]) is
integrated with the scene's default method (``run.method = "auto"``) for ``--t-end`` time units
at each rtol, atol fixed (default 1e-6, the scene default); the amplitude of the mode is read
from every frame as its modal coordinate (rigid modes removed), and the growth rate is the
slope of a least-squares line through ``ln |c(t)|`` over the second half of the window (the
first half lets the integrator's start transients pass).

Usage (from the repository root)::

    python bench/hopf_damping.py [--t-end 3000] [--rtol 1e-5 1e-6 1e-7 1e-8]
        [--eps 1e-8 1e-6 1e-4] [--out bench/results/hopf_damping.md]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

for _name in ("TILOOP_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # one core

import numpy as np  # noqa: E402

STATE = Path("studies/paper/state/flat/flat_B015000.json")


def reference():
    """The equilibrium, its spectrum and the index of the unstable pair's member with Im > 0."""
    from tiloop.dynamics import equilibrium, sources, spectrum
    from tiloop.model.system import build

    src = sources.load(STATE)
    system = build(src.scene)
    state = equilibrium.solve(system, src.positions)
    spec = spectrum.of_equilibrium(state)
    k = spec.leading_index()
    if spec.eigenvalues[k].imag < 0:
        k += 1
    return src.scene, state, spec, k


def growth(scene, state, spec, k, eps, rtol, atol, t_end, every):
    """Integrate the seeded state; return the fitted growth rate [1 / tau_b], the amplitude
    series and the cost counters."""
    import dataclasses

    from tiloop.model.methods import Integrator
    from tiloop.model.system import build
    from tiloop.run.integrate import State, frame_times, integrate

    vector = spec.vectors[:, k].real.reshape(-1, 3)
    vector /= np.abs(vector).max()
    start = state.positions + eps * vector
    run = dataclasses.replace(scene.run, rtol=rtol, atol=atol, t_end=t_end, output_every=every)
    scene = dataclasses.replace(scene, run=run)
    system = build(scene)
    integrator = Integrator(scene.run.method, rtol, atol, scene.run.block)
    times = frame_times(t_end, every)
    frames: list[np.ndarray] = [start]
    stamps: list[float] = [0.0]

    def on_block(t, positions, _state):
        stamps.extend(np.asarray(t).tolist())
        frames.extend(np.asarray(positions))

    cpu = time.process_time()
    first = State(0.0, start.ravel(), None, 1, {})  # frame 0 (the start) counts as written
    result = integrate(system, integrator, first, times, on_block)
    cpu = time.process_time() - cpu
    t = np.asarray(stamps)
    amp = np.array([abs(spec.coordinates(r - r.mean(axis=0) - state.positions)[k]) for r in frames])
    late = t >= 0.5 * t_end
    slope = float(np.polyfit(t[late], np.log(amp[late]), 1)[0])
    return slope, t, amp, result, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-end", type=float, default=3000.0)
    parser.add_argument("--every", type=float, default=10.0)
    parser.add_argument("--rtol", type=float, nargs="+", default=[1e-5, 1e-6, 1e-7, 1e-8])
    parser.add_argument("--eps", type=float, nargs="+", default=[1e-8, 1e-6, 1e-4])
    parser.add_argument("--atol", type=float, default=1e-6)
    parser.add_argument("--out", default="bench/results/hopf_damping.md")
    args = parser.parse_args()

    from tiloop.bench.ladder import machine

    scene, state, spec, k = reference()
    lam = spec.eigenvalues[k]
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def write() -> str:
        text = "\n".join(
            [
                "# Damping of a slow oscillatory instability by the default integrator",
                "",
                f"Machine: {machine()}; one core.",
                "",
                f"Reference: tilted state of `{STATE}` (L = 2 + lubrication, N = 36, B = "
                f"{scene.fibre.B:g}), Newton residual {state.residual:.1e}; unstable "
                f"mirror-antisymmetric pair lambda = {lam.real:+.4e} +- {abs(lam.imag):.5f} i "
                "(`tiloop stability`). Seed: eps times the real part of its eigenvector (largest "
                f"bead displacement eps [d]); method `{scene.run.method}`, atol = {args.atol:g} "
                f"[d]; {args.t_end:g} time units, growth fitted over the second half.",
                "",
                "| rtol | eps [d] | eps / atol | growth rate [1/tau_b] | growth / Re lambda "
                "| mobility evaluations | CPU s |",
                "| --- | --- | --- | --- | --- | --- | --- |",
                *rows,
                "",
            ]
        )
        out.write_text(text)
        return text

    for rtol in args.rtol:
        for eps in args.eps:
            slope, _, _, result, cpu = growth(
                scene, state, spec, k, eps, rtol, args.atol, args.t_end, args.every
            )
            evaluations = result.statistics.get("mobility_evaluations", "?")
            rows.append(
                f"| {rtol:g} | {eps:g} | {eps / args.atol:g} | {slope:+.4e} | "
                f"{slope / lam.real:.3f} | {evaluations} | {cpu:.0f} |"
            )
            print(rows[-1], flush=True)
            write()
    print(write())


if __name__ == "__main__":
    main()
