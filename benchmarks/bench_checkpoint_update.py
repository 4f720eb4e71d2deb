"""Whole wear updates from a run's checkpoint, for solver variants side by side, in seconds and
DC-FFT work units.

    python benchmarks/bench_checkpoint_update.py CHECKPOINT --config SCENARIO.toml
        [--variants ";carry=false"] [--repeat 2] [--updates 1] [--json FILE]

Each variant (``;``-separated; each a ``,``-separated list of ``SolverSettings`` fields, e.g.
``truncation_shape=diamond,gmres_forcing=0.1``, or ``carry=false`` for
``Simulation(keep_preconditioners=False)``; an empty one is the default) runs the wear update
that follows the checkpoint (``Simulation.step`` on the loaded state, exactly what ``hipwear
resume`` does next). The preconditioners the checkpoint carries are factorised first, outside
the timing (``Simulation.prepare``), as a running process has them; a checkpoint written
before session 8 carries none, and its update factorises them all, as every update did then.
``--repeat`` runs the list that many times, interleaved, to show the noise; ``--updates N``
runs N consecutive updates per variant (a refresh rule shows over several updates: what one
update refactorises, the next reuses). The scenario must
be the run's own (its ``scenario.toml``): the checkpoint's mesh, gait and cup.
Reported per update: wall time, deformation evaluations, the factorisations and the time spent
building them, steps solved, and the cup volume after it (the variants must agree to the
solver's tolerance).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from _instrument import count_deformations, solver_fields  # noqa: E402

from hipwear.config import load_scenario  # noqa: E402
from hipwear.elasticity import time_work_unit  # noqa: E402
from hipwear.lubrication import ehl  # noqa: E402
from hipwear.model import build_model  # noqa: E402
from hipwear.simulation import Simulation, load_checkpoint  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--config", required=True, help="the run's scenario.toml")
    ap.add_argument("--variants", default=";carry=false")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--updates", type=int, default=1, help="consecutive updates per variant")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    sc = load_scenario(a.config)
    m = build_model(sc)
    sim = Simulation(m)
    st0 = load_checkpoint(a.checkpoint)
    if st0.finished:
        raise SystemExit(f"{a.checkpoint}: the run is finished; no update follows it")
    nt, nph = m.grid.shape
    wu = time_work_unit(nt, nph, repeats=20)

    # instrumentation only: count deformations and time the factorisations
    count = count_deformations(m.solver)
    lu_s = [0.0]
    init = ehl._Preconditioner.__init__

    def timed(self, *args, **kw):
        t = time.perf_counter()
        init(self, *args, **kw)
        lu_s[0] += time.perf_counter() - t

    ehl._Preconditioner.__init__ = timed
    default = m.solver.settings

    def settings(variant: str):
        kw, flags = solver_fields(variant, "--variants", extra=("carry",))
        return dataclasses.replace(default, **kw), flags.get("carry", True)

    variants = [v.strip() for v in a.variants.split(";")]
    plan = [(v, settings(v)) for v in variants] * max(a.repeat, 1)
    rows = []
    for name, (chosen, carry) in plan:
        label = name or "default"
        m.solver.settings = chosen
        sim.keep_preconditioners = carry
        sim.prepare(st0)  # the checkpoint's preconditioners, factorised outside the timing
        st = st0
        for _ in range(max(a.updates, 1)):
            if st.finished:
                break
            c0, l0, f0 = count[0], lu_s[0], m.solver.factorizations
            t0 = time.perf_counter()
            st = sim.step(st)
            dt = time.perf_counter() - t0
            r = st.records[-1]
            row = {"variant": label, "update": r["update"], "seconds": dt, "wu": dt / wu,
                   "deformations": count[0] - c0, "factorizations": m.solver.factorizations - f0,
                   "lu_seconds": lu_s[0] - l0, "steps_solved": r["steps_solved"],
                   "cycles": r["cycles_to_periodic"], "cup_volume": r["cup_volume"],
                   "total_rate": r["cup_rate"] + r["head_rate"]}
            rows.append(row)
            print(f"{nt}x{nph} {label}: update {r['update'] + 1}: {dt:.1f} s = {dt / wu:.3g} "
                  f"WU (WU {wu * 1e3:.2f} ms); {row['deformations']} deformations; "
                  f"{row['factorizations']} factorisations, {row['lu_seconds']:.1f} s; "
                  f"{r['steps_solved']} steps solved; cup volume {r['cup_volume']:.7e} m³",
                  flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"work_unit_s": wu, "updates": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
