"""A warm ProSim cycle on the worn surfaces of a run's checkpoint, in DC-FFT work units.

    python benchmarks/bench_checkpoint_cycle.py CHECKPOINT [--config FILE | --preset NAME]
        [--preconditioner truncated|distributive]

Where a cold start is expensive (10 min at 256²), a run's checkpoint already holds the worn
surfaces and the last cycle's per-step solutions. From them: a first cycle (warm-started from
the checkpoint's cycle; it factorises the stored preconditioners, as the first cycle of every
wear update does), then the same cycle again on surfaces 1 nm further apart, warm-started from
the first (the "warm cycle" of ``bench_ehl.py``). The scenario must be the run's own (the
checkpoint's mesh and gait).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hipwear.config import load_scenario, preset  # noqa: E402
from hipwear.elasticity import time_work_unit  # noqa: E402
from hipwear.lubrication.cycle import run_cycle  # noqa: E402
from hipwear.model import build_model, cycle_settings  # noqa: E402
from hipwear.simulation import Simulation, _WarmCycle, load_checkpoint  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--config", default=None)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--preconditioner", default="truncated")
    a = ap.parse_args()
    sc = load_scenario(a.config) if a.config else preset(a.preset)
    st = load_checkpoint(a.checkpoint)
    m = build_model(sc)
    if st.warm_p is None or st.warm_p.shape[1:] != m.grid.shape:
        raise SystemExit(f"{a.checkpoint}: no lubricated cycle on a {m.grid.shape} mesh")
    m.solver.settings = dataclasses.replace(m.solver.settings, preconditioner=a.preconditioner)
    s = m.samples
    cs = cycle_settings(sc)
    h_static = Simulation(m).h_static(st)
    nt, nph = m.grid.shape
    wu = time_work_unit(nt, nph, repeats=20)
    t0 = time.perf_counter()
    first = run_cycle(m.solver, s.load, s.omega, s.dt, h_static, m.cold,
                      _WarmCycle(st.warm_p, st.warm_e, st.warm_h), cs)
    t1 = time.perf_counter()
    warm = run_cycle(m.solver, s.load, s.omega, s.dt, h_static + 1e-9, m.cold, first, cs)
    t2 = time.perf_counter()
    newton = float(warm.iterations.sum())
    print(f"{nt}x{nph} {a.preconditioner}, state after update {st.updates_done}: "
          f"WU {wu * 1e3:.2f} ms; first cycle {t1 - t0:.1f} s "
          f"({first.matvecs.mean():.1f} products/step); warm cycle {t2 - t1:.1f} s = "
          f"{(t2 - t1) / warm.n_steps / wu:.0f} WU/step, Newton/step "
          f"{newton / warm.n_steps:.2f}, GMRES/Newton "
          f"{warm.linear_iterations.sum() / newton:.2f}, products/step "
          f"{warm.matvecs.mean():.1f}")


if __name__ == "__main__":
    main()
