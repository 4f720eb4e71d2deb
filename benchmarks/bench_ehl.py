"""Cost of the coupled EHL step and of a ProSim cycle, in DC-FFT work units (DESIGN §7).

    python benchmarks/bench_ehl.py [--sizes 64,128] [--steps 100] [--couette-scheme 1|2]
                                   [--start coarse|scratch] [--numerics KEY=VALUE,...]
                                   [--settle TOL] [--json FILE]

For each mesh size: the work unit (one DC-FFT deformation evaluation, measured here, in this
run), a cold steady solve at the first load peak, a warm-started step (the same instant after a
1 nm change of the surfaces, as after a wear update), and a periodic ProSim cycle of the paper's
joint (layered cup, Cross fluid) from a cold start and again warm-started from itself after a
1 nm surface change. The cold cycle starts as ``hipwear cycle`` and a wear run's first update
start it (``--start coarse``, the default: ``simulation.first_cycle``, from the periodic cycle
of the halved mesh on meshes of 96² and more, the coarse cycles' time included) or from
scratch on its own mesh (``--start scratch``: a cold steady solve and the start-up march, the
only start before session 15). Times are printed in seconds and in work units; targets: a
warm-started step ≤ 50 WU on average, a cycle at 256² ≤ 5× one at 128². ``--numerics``
overrides ``[numerics]`` keys of the ``paper`` preset (e.g. ``local_newton=false``, the solver
before session 19).

The warm cycle re-runs a periodic cycle, so what it measures depends on how periodic the cycle
before it is. A cold cycle passes the scenario's periodicity test (1e-3) anywhere under the
tolerance, and one that stops just under it leaves the warm re-run to finish the march to
periodicity: a cold start's work booked as the warm cycle's (seen at 256² in sessions 19 and
23, where the warm re-run took 12.3 Krylov products per step). So before the warm cycle the
cold cycle is re-run on its own surfaces, untimed, until its periodicity change is ≤
``--settle`` (default 1e-4, a tenth of the paper's tolerance; ``--settle 0`` skips it, the
benchmark of sessions 15–23). The cold cycle's own figures are unchanged by it. The 1 nm shift
by itself moves the film by more than 1e-3 at 128² and 256² (session 24: 1.4e-3 and 1.5e-3
after settling), so the warm cycle there still ends in a short joined re-run (9 and 1 steps).

The work unit is sampled through the warm cycle, which is timed ``--repeats`` times (default
3, session 27). Each repeat restores the solver's per-instant preconditioners to what they were
after settling (``EHLSolver.restore``, untimed; ≈ 20 s a repeat at 256², which refactorises
its 100 instants), so every repeat solves the same steps with the same counts (checked).
The repeats run after all the cold parts, the meshes alternating (64², 128², 256², 64², …),
so the cycle ratio between meshes compares cycles timed one after the
other; it is reported repeat by repeat, with the median. A repeat's work unit is the median
of 30 evaluations before it, 10 after every 5th step (between steps: the step times do not
hold them, and the cycle's time is its wall time less theirs) and 30 after it, on one
:class:`hipwear.elasticity.WorkUnitTimer`. A repeat's warm-cycle step is its mean step time
over that work unit; the figure reported is the median over the repeats, with their range,
and the cycle's time is the repeats' median. Before session 27 the work unit was timed once,
30 evaluations before the model was built, minutes before the warm cycle, and each mesh was
done before the next began. The steps are steady from repeat to repeat while such a timing
moves up to 2× within a minute (session 27, 64²: 0.055–0.151 ms), which alone moved the 128²
step 30–58 WU with the same counts in session 26. ``--repeats 0`` gives that older protocol.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _instrument import host, host_line  # noqa: E402
from bench_run import numerics_fields  # noqa: E402

from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.elasticity import WorkUnitTimer, time_work_unit  # noqa: E402
from hipwear.lubrication.cycle import run_periodic_cycle  # noqa: E402
from hipwear.lubrication.ehl import StepInput  # noqa: E402
from hipwear.model import build_model, cycle_settings  # noqa: E402
from hipwear.results import load_peaks  # noqa: E402
from hipwear.simulation import COARSE_START, first_cycle  # noqa: E402


def _wu(n: int) -> float:
    return time_work_unit(n, n, repeats=30)


def bench(n: int, steps: int, scheme: int | None = None, start: str = "coarse",
          numerics: dict | None = None, settle: float = 1e-4,
          repeats: int = 3) -> tuple[dict, dict]:
    """The cold parts at mesh ``n`` (and, with ``repeats = 0``, the warm cycle): the row so
    far and the context :func:`warm_repeat` times the warm cycle from."""
    over = {**(numerics or {}), "numerics.n_theta": n, "numerics.n_phi": n,
            "numerics.steps_per_cycle": steps}
    if scheme is not None:
        over["numerics.couette_scheme"] = scheme
    sc = override_scenario(preset("paper"), over)
    wu = _wu(n)
    m = build_model(sc)
    s = m.samples
    k = load_peaks(s.load)[0]
    inp = StepInput(load=s.load[k], omega=s.omega[k], h_static=m.h_static())
    t0 = time.perf_counter()
    cold = m.solver.solve_cold(inp, *m.cold)
    t_cold = time.perf_counter() - t0
    warm_inp = StepInput(load=s.load[k], omega=s.omega[k], h_static=m.h_static() + 1e-9)
    t0 = time.perf_counter()
    warm = m.solver.solve(warm_inp, cold.p, cold.e)
    t_warm = time.perf_counter() - t0
    cs = cycle_settings(sc)
    t0 = time.perf_counter()
    cyc = first_cycle(m, settings=cs, coarsest=0 if start == "scratch" else COARSE_START)
    t_cycle = time.perf_counter() - t0
    settled, settle_cycles = cyc, 0
    if settle > 0 and cyc.periodicity_change > settle:
        # untimed: the cold cycle marched on to a tighter periodicity (module docstring)
        settled = run_periodic_cycle(
            m.solver, s.load, s.omega, s.dt, m.h_static(), m.cold, previous=cyc,
            settings=dataclasses.replace(cs, periodicity_tolerance=settle))
        settle_cycles = settled.cycles
    ctx = dict(m=m, s=s, cs=cs, settled=settled, timer=WorkUnitTimer(n), reps=[])
    if repeats > 0:  # what every repeat restores (warm_repeat)
        ctx["stored"] = copy.deepcopy(m.solver.stored_preconditioners())
    if repeats == 0:
        cyc2, t_cycle2 = _warm_cycle(ctx)
        per_step = float(np.mean(cyc2.seconds))
        ctx.update(cyc2=cyc2)
        row_warm = dict(cycle_warm_s=t_cycle2, warm_cycle_mean_step_s=per_step,
                        warm_cycle_mean_step_wu=per_step / wu, work_unit_s=wu,
                        repeats_same_counts=True)
    else:
        row_warm = {}
    row = {
        "n": n, "steps": steps, "couette_scheme": sc.numerics.couette_scheme,
        "work_unit_first_s": wu,
        "cold_step_s": t_cold, "cold_step_wu": t_cold / wu, "cold_newton": cold.iterations,
        "warm_step_s": t_warm, "warm_step_wu": t_warm / wu, "warm_newton": warm.iterations,
        "cycle_cold_s": t_cycle, "cycle_cold_cycles": cyc.cycles, "cycle_cold_start": start,
        "cycle_cold_change": float(cyc.periodicity_change), "settle": settle,
        "settle_cycles": settle_cycles, "settled_change": float(settled.periodicity_change),
        "h_min_min_nm": float(cyc.h_min.min() * 1e9),
        "numerics": numerics or {}, **row_warm,
    }
    return row, ctx


def _warm_cycle(ctx, samples=None):
    """The warm cycle of ``ctx`` (from its settled cycle, surfaces 1 nm up); with ``samples``
    the work unit is timed 10 times after every 5th step into it, and the cycle's time is its
    wall time less those timings."""
    m, s, timer = ctx["m"], ctx["s"], ctx["timer"]
    spent = [0.0]

    def sample(k, _n):
        if samples is not None and k % 5 == 0:
            t = time.perf_counter()
            samples.extend(timer(10))
            spent[0] += time.perf_counter() - t

    t0 = time.perf_counter()
    c = run_periodic_cycle(m.solver, s.load, s.omega, s.dt, m.h_static() + 1e-9, m.cold,
                           previous=ctx["settled"], settings=ctx["cs"], progress=sample)
    return c, time.perf_counter() - t0 - spent[0]


def warm_repeat(ctx) -> None:
    """One timed repeat of the warm cycle of ``ctx``, from the preconditioners it had after
    settling, between work-unit timings (module docstring); appended to ``ctx["reps"]``."""
    m, timer = ctx["m"], ctx["timer"]
    m.solver.restore(ctx["stored"])  # untimed: every repeat solves the same steps
    samples = list(timer(30))
    cyc2, t_cycle2 = _warm_cycle(ctx, samples)
    samples.extend(timer(30))
    rep_wu = float(np.median(samples))
    step = float(np.mean(cyc2.seconds))
    ctx["cyc2"] = cyc2
    ctx["reps"].append(dict(
        wu_s=rep_wu, wu_samples=len(samples),
        wu_quartiles_s=[float(q) for q in np.percentile(samples, [25, 75])],
        cycle_s=t_cycle2, step_s=step, step_wu=step / rep_wu,
        matvecs=int(np.sum(cyc2.matvecs)), steps_solved=int(cyc2.steps_solved)))


def finish(row: dict, ctx) -> dict:
    """The warm-cycle figures of ``row`` from the repeats of ``ctx``."""
    reps = ctx["reps"]
    cyc2 = ctx["cyc2"]
    if reps:
        row.update(
            cycle_warm_s=float(np.median([r["cycle_s"] for r in reps])),
            warm_cycle_mean_step_s=float(np.median([r["step_s"] for r in reps])),
            warm_cycle_mean_step_wu=float(np.median([r["step_wu"] for r in reps])),
            work_unit_s=float(np.median([r["wu_s"] for r in reps])),
            repeats_same_counts=len({(r["matvecs"], r["steps_solved"]) for r in reps}) == 1)
    row.update({
        "repeats": reps,
        "cycle_warm_cycles": cyc2.cycles,
        "cycle_warm_history": [float(x) for x in cyc2.history],
        "cycle_warm_steps_solved": int(cyc2.steps_solved),
        "warm_cycle_matvecs_per_step": float(np.mean(cyc2.matvecs)),
        "warm_cycle_newton_per_step": float(np.mean(cyc2.iterations)),
        "warm_cycle_gmres_per_newton": float(np.sum(cyc2.linear_iterations)
                                             / max(np.sum(cyc2.iterations), 1)),
    })
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="64,128")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--json", default=None)
    ap.add_argument("--start", choices=("coarse", "scratch"), default="coarse",
                    help="the cold cycle's start (default: coarse-to-fine, as hipwear cycle)")
    ap.add_argument("--couette-scheme", type=int, default=None,
                    help="1 or 2 (default: the paper preset's, 2)")
    ap.add_argument("--numerics", default="",
                    help="scenario [numerics] keys, e.g. local_newton=false")
    ap.add_argument("--settle", type=float, default=1e-4,
                    help="periodicity the cold cycle is re-run to (untimed) before the warm "
                         "cycle (default 1e-4; 0: not re-run)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="warm cycles timed, each between two work-unit timings (default 3; "
                         "0: the work unit timed once, before the model is built)")
    a = ap.parse_args()
    if a.repeats < 0:
        ap.error(f"--repeats = {a.repeats}; must be ≥ 0")
    if not (a.settle >= 0):
        ap.error(f"--settle = {a.settle!r}; must be a number ≥ 0 (0: no settling)")
    numerics = numerics_fields(a.numerics)
    rows = []
    where = host()
    print(host_line(where))
    print(f"couette_scheme = {a.couette_scheme or preset('paper').numerics.couette_scheme}; "
          "cold cycle from " + ("the coarse-to-fine start" if a.start == "coarse"
                                else "scratch on its own mesh")
          + (f"; numerics {a.numerics}" if a.numerics else "")
          + (f"; the cold cycle settled to {a.settle:g} before the warm one (untimed)"
             if a.settle > 0 else "; no settling"))
    print(f"{'n':>5} {'WU ms':>7} {'cold step':>16} {'warm step':>16} {'cycle cold':>16} "
          f"{'cycle warm':>16} {'warm-cycle step':>16}")
    sizes = [int(x) for x in a.sizes.split(",")]
    done = []
    for n in sizes:  # the cold parts, mesh by mesh
        done.append(bench(n, a.steps, a.couette_scheme, a.start, numerics, a.settle,
                          a.repeats))
        print(f"{n:>5}: cold step, cold cycle and settling done", flush=True)
    for _ in range(a.repeats):  # the warm cycles' repeats, the meshes alternating
        for _row, ctx in done:
            warm_repeat(ctx)
    for row, ctx in done:
        r = finish(row, ctx)
        rows.append(r)
        print(f"{r['n']:>5} {r['work_unit_s'] * 1e3:7.3f} "
              f"{r['cold_step_s']:7.2f}s {r['cold_step_wu']:6.0f}WU "
              f"{r['warm_step_s']:7.3f}s {r['warm_step_wu']:6.0f}WU "
              f"{r['cycle_cold_s']:7.1f}s ({r['cycle_cold_cycles']}c) "
              f"{r['cycle_warm_s']:7.1f}s ({r['cycle_warm_cycles']}c) "
              f"{r['warm_cycle_mean_step_wu']:8.0f}WU", flush=True)
        if r["repeats"]:
            ws = [x["step_wu"] for x in r["repeats"]]
            wus = [x["wu_s"] * 1e3 for x in r["repeats"]]
            print(f"      warm cycle ×{len(ws)}: step {min(ws):.0f}–{max(ws):.0f} WU "
                  f"(median {np.median(ws):.0f}), cycle "
                  + "/".join(f"{x['cycle_s']:.1f}" for x in r["repeats"])
                  + " s, work units " + "/".join(f"{w:.3f}" for w in wus) + " ms, "
                  + ("the same counts" if r["repeats_same_counts"] else "COUNTS DIFFER"),
                  flush=True)
    if len(rows) > 1:
        for a_, b_ in zip(rows, rows[1:]):
            pair = ""
            if a_["repeats"]:
                # repeat by repeat: the two meshes' warm cycles were timed one after the other
                q = [y["cycle_s"] / x["cycle_s"] for x, y in zip(a_["repeats"], b_["repeats"])]
                pair = (" (repeat by repeat " + "/".join(f"{v:.2f}" for v in q)
                        + f", median {np.median(q):.2f}×)")
                b_[f"cycle_warm_ratio_to_{a_['n']}"] = q
            print(f"cycle {b_['n']}² / {a_['n']}²: cold "
                  f"{b_['cycle_cold_s'] / a_['cycle_cold_s']:.2f}×, warm "
                  f"{b_['cycle_warm_s'] / a_['cycle_warm_s']:.2f}×{pair}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump([{**r, "host": where} for r in rows], fh, indent=1)


if __name__ == "__main__":
    main()
