"""CPU cost of the bifurcation diagram (``tiloop bifurcation``) on one core.

Two measurements of one model (default the study's, multipole L = 2 + lubrication), each in
this process, from the flat runs' states of ``studies/paper/state/flat``:

- **steady branches**: every steady branch through the vertical (B = 5000), tilted (13501) and
  frozen rotating (22497) states and those switched onto at their pitchforks, over
  B = 1000 .. 40000 (``--steady-only``): CPU, points, CPU a point;
- **orbit points**: the first ``--orbit-points`` points of the rocking orbits born at the
  tilted branch's Hopf point: CPU a point (each a few integrations of the variational
  equations), and its share in the flow maps' integrations.

Writes ``bench/results/bifurcation_cost.md``.

    python bench/bifurcation_cost.py [--set hydrodynamics.lubrication=false] [--orbit-points 3]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

for _name in ("TILOOP_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # one core

ROOT = Path(__file__).resolve().parents[1]
STATES = ROOT / "studies" / "paper" / "state" / "flat"
STARTS = ("flat_B005000.json", "flat_B013501.json", "flat_B022497.json")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    parser.add_argument("--orbit-points", type=int, default=3)
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "bifurcation_cost.md"))
    args = parser.parse_args()

    from tiloop.bench.ladder import machine
    from tiloop.dynamics import flow
    from tiloop.dynamics.bifurcation_diagram import Diagram
    from tiloop.io import sources

    loaded = [sources.load(STATES / name, assignments=args.set) for name in STARTS]
    scene = loaded[0].scene
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        diagram = Diagram(scene, Path(tmp) / "d", (1000.0, 40000.0), orbits=False)
        cpu = time.process_time()
        for k, src in enumerate(loaded):
            diagram.add_start(f"s{k}", src.positions, src.scene.fibre.B)
        diagram.run()
        steady = time.process_time() - cpu
        points = sum(len(b.points) for b in diagram.branches.values())
        rows.append(("steady branches, B = 1000 .. 40000", steady, points, ""))

        hopf = next(
            (k, s)
            for k, s in enumerate(diagram.branches["s1+"].specials)
            if s.kind == "hopf" and "antisym" in s.label
        )
        diagram.orbits = True
        name = f"s1+.hopf{hopf[0]}"
        spent = {"cpu": 0.0}
        integrate = flow.integrate

        def timed(*a, **kw):
            start = time.process_time()
            try:
                return integrate(*a, **kw)
            finally:
                spent["cpu"] += time.process_time() - start

        flow.integrate = timed  # the flow maps' share
        cpu = time.process_time()
        diagram.run(points=args.orbit_points - 1)  # the switches' first points, then these
        branch = diagram.branches[name]
        orbit = time.process_time() - cpu
        others = [n for n, b in diagram.branches.items() if n != name and "hopf" in n]
        orbit_points = len(branch.points) + sum(len(diagram.branches[n].points) for n in others)
        flow.integrate = integrate
        share = f"{spent['cpu'] / orbit:.0%} in flow maps"
        rows.append((f"orbits from the Hopf points ({name} first)", orbit, orbit_points, share))

    lines = [
        "# Cost of the bifurcation diagram",
        "",
        f"`python bench/bifurcation_cost.py {' '.join('--set ' + s for s in args.set)}` on "
        f"{machine()}; one core. Model: {scene.title or 'the study scene'}"
        f" {'with ' + ', '.join(args.set) if args.set else ''}.",
        "",
        "| what | CPU s | points | CPU s a point | note |",
        "| --- | --- | --- | --- | --- |",
    ]
    for what, cpu_s, n, note in rows:
        lines.append(f"| {what} | {cpu_s:.0f} | {n} | {cpu_s / max(n, 1):.1f} | {note} |")
    text = "\n".join(lines) + "\n"
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
