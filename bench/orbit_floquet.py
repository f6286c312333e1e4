"""Periodic orbit and Floquet multipliers of a study state (default: flapping, B = 40000).

Shooting from the state file's frame with a period guess (:func:`tiloop.dynamics.orbit.shoot`:
the period corrected along the flow, then Newton's method with the flow map's exact Jacobian
from the variational equations), then the leading Floquet multipliers from the converged
orbit's monodromy matrix (:func:`tiloop.dynamics.floquet.monodromy`). The flow maps are the
package's integrator at rtol 1e-7, atol 1e-9 [d].

Usage (from the repository root)::

    python bench/orbit_floquet.py [--state flat_B040000] [--period 160.9]
        [--out bench/results/orbit_floquet.md]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

for _name in ("TILOOP_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # one core

import numpy as np  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--state", default="flat_B040000")
    parser.add_argument("--period", type=float, default=160.9, help="period guess [tau_b]")
    parser.add_argument("--out", default="bench/results/orbit_floquet.md")
    args = parser.parse_args()

    from tiloop.bench.ladder import machine
    from tiloop.dynamics import orbit
    from tiloop.dynamics.floquet import floquet
    from tiloop.dynamics.flow import FlowMap
    from tiloop.io import sources
    from tiloop.model.system import build

    path = Path("studies/paper/state/flat") / f"{args.state}.json"
    src = sources.load(path)
    system = build(src.scene)
    flow = FlowMap(system, 1e-7, 1e-9)
    lines: list[str] = []
    cpu = time.process_time()
    orb = orbit.shoot(system, src.positions, args.period, flow=flow, accept=1e-2, log=lines.append)
    fl = floquet(system, orb, count=8, flow=flow)  # the variational equations' monodromy
    cpu = time.process_time() - cpu
    rows = [
        f"| {abs(m):.4f} | {np.angle(m):+.4f} | {p or '-'} |"
        for m, p in zip(fl.multipliers, fl.parities, strict=True)
    ]
    text = "\n".join(
        [
            f"# Periodic orbit and Floquet multipliers: `{path}`",
            "",
            f"Machine: {machine()}; one core.",
            "",
            f"Orbit: period {orb.period:.4f} tau_b, drift per period "
            f"({orb.drift[0]:+.3e}, {orb.drift[1]:+.3e}, {orb.drift[2]:+.4f}) d, turn "
            f"{orb.turn:+.2e} rad, closure {orb.residual:.2e} d after {orb.iterations} Newton "
            f"iterations (guess {args.period:g}). Floquet: the variational equations' "
            f"monodromy per parity block, rigid and phase multipliers removed. "
            f"{orb.flows + fl.flows} flow maps, {cpu:.0f} CPU s.",
            "",
            "| abs | arg [rad] | parity |",
            "| --- | --- | --- |",
            *rows,
            "",
            "Shooting:",
            "",
            "```",
            *lines,
            "```",
            "",
        ]
    )
    print(text)
    Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
