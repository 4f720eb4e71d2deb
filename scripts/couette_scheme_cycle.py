"""The two Couette schemes on the transient ProSim cycle under mesh refinement.

    python scripts/couette_scheme_cycle.py [--grid 48,64,96,128,192,256] [--schemes 1,2]
                                           [-o examples/reference/couette-scheme]

One periodic cycle of the `quick` preset's scenario (the paper's physics: layered cup, Cross
fluid, h_b = 20 nm; 32 steps per cycle) on the unworn spherical cup, per mesh and scheme,
started as a first wear update is (`Simulation`'s coarse-to-fine start). Writes
``cycle_films.csv`` (the per-step minimum film, one column per mesh and scheme) and
``summary.csv`` (per mesh and scheme: the mean per-step minimum film, the steps on the
boundary film, the cycle's Newton iterations and Krylov products); the seconds go to
stdout only (they depend on the machine's load). NOTES.md and
docs/theory.md read it. The 256² cycles take ≈ 5–10 min each on this machine.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from hipwear.config import override_scenario, preset
from hipwear.model import build_model
from hipwear.simulation import first_cycle


def cycle(n: int, scheme: int):
    sc = override_scenario(preset("quick"), {"numerics.n_theta": n, "numerics.n_phi": n,
                                             "numerics.couette_scheme": scheme})
    m = build_model(sc)
    t0 = time.perf_counter()
    cyc = first_cycle(m)
    return cyc, time.perf_counter() - t0, sc.wear.boundary_film


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="48,64,96,128,192,256")
    ap.add_argument("--schemes", default="1,2")
    ap.add_argument("-o", "--out", default="examples/reference/couette-scheme")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    grids = [int(x) for x in a.grid.split(",")]
    schemes = [int(x) for x in a.schemes.split(",")]
    films, rows, time_s = {}, [], None
    for n in grids:
        for s in schemes:
            cyc, sec, h_b = cycle(n, s)
            time_s = cyc.time
            films[f"h_min_nm_{n}_s{s}"] = cyc.h_min * 1e9
            rows.append(dict(mesh=n, scheme=s, mean_h_min_nm=f"{cyc.h_min.mean() * 1e9:.3f}",
                             steps_on_boundary_film=int(np.sum(cyc.h_min <= h_b * (1 + 1e-4))),
                             steps=cyc.n_steps, cycles=cyc.cycles,
                             newton_iterations=int(cyc.iterations.sum()),
                             krylov_products=int(cyc.matvecs.sum())))
            print(rows[-1], f"{sec:.1f} s", flush=True)
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with open(out / "cycle_films.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", *films])
        for k, t in enumerate(time_s):
            w.writerow([f"{t:.6g}", *(f"{v[k]:.4f}" for v in films.values())])


if __name__ == "__main__":
    main()
