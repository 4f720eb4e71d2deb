"""Where a wear update's cycle spends its time, round by round, and how a start film's error
decays along the cycle.

    python benchmarks/bench_rounds.py [--size 128] (--state FILE | --update 12) [--updates 2]
        [--serial] [--decay] [--json FILE]

Solves ``--updates`` wear updates of a ``paper``-preset run on a ``--size``² mesh, from the
state after update ``--update`` (solved here first) or from a checkpoint ``--state`` (a
``state.npz`` of ``bench_run.py --checkpoint``, or any ``save_checkpoint`` file of that
scenario). Each update's cycle goes through ``lubrication.cycle.run_segmented_cycle``: a first
round marches every segment from the start extrapolated from the two updates before, and later
rounds re-run the segments whose start was off, each joining its last solution where it can.
For every round this records the segments marched, the steps, the Newton iterations and the
seconds of each (summed over its steps, in whichever process solved it), the wall time of the
round, where each re-run joined, and the round's periodicity change; and, per update, what
those seconds would come to scheduled as rounds (as a run does), as marches that do not wait
for each other's rounds, and spread evenly (:func:`schedules`). The segments' processes
are used as in a run (``--serial``: one process, the segments one after the other, and then
each round also reports the calls and seconds of the global and local Newton solves, the
global factorisations and the deformation evaluations).

``--decay`` then measures how an error in a segment's start film decays: the cycle of the next
update is solved to a periodicity of 1e-4 (the reference), and from every tenth step a march of
``--decay-steps`` steps starts from the extrapolated start film at that instant (each step
warm-started from the extrapolated cycle, as a first round is). Printed per start: the start
film's error (max over cells of |h − h_ref| / h_ref), the same every fifth step of the march,
and the first step at which it is below the paper's periodicity tolerance (1e-3): how long a
re-run from that instant must march before it can join. The instrumentation (a wrapper round
the function that marches the rounds) does not change the solve.

The results of session 29 are in ``benchmarks/results/rounds_session29.txt``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import hipwear.simulation as simulation  # noqa: E402
from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.lubrication.cycle import _march, _PrevStep, run_periodic_cycle  # noqa: E402
from hipwear.lubrication.ehl import ConvergenceError  # noqa: E402
from hipwear.model import build_model, cycle_settings  # noqa: E402
from hipwear.simulation import Simulation, load_checkpoint  # noqa: E402

_PARTS = ("_global_solve", "_local_solve", "_build_preconditioner", "deform")


def _timers(solver) -> dict:
    """Calls and seconds of the solver's global and local Newton solves, its global
    factorisations and its deformation evaluations, kept in the returned dict (the methods
    are wrapped on this instance; what they compute is unchanged)."""
    acc = {name: [0, 0.0] for name in _PARTS}
    for name in _PARTS:
        f = getattr(solver, name)

        def timed(*a, _f=f, _acc=acc[name], **kw):
            t0 = time.perf_counter()
            try:
                return _f(*a, **kw)
            finally:
                _acc[0] += 1
                _acc[1] += time.perf_counter() - t0

        setattr(solver, name, timed)
    return acc


def _instrumented(inner, rounds: list[dict], acc: dict | None):
    """``inner`` (``run_segmented_cycle``) appending one record per round to ``rounds``
    (with ``acc`` from :func:`_timers`, what the round spent in each part)."""

    def run(execute, *args, **kw):
        def timed(tasks):
            before = {k: list(v) for k, v in (acc or {}).items()}
            t0 = time.perf_counter()
            runs = execute(tasks)
            rounds.append({
                "segments": [[t.k0, t.k1] for t in tasks],
                "steps": [r.steps.n_steps for r in runs],
                "newton": [int(np.sum(r.steps.iterations)) for r in runs],
                "seconds": [float(np.sum(r.steps.seconds)) for r in runs],
                "joined_at": [r.joined_at for r in runs],
                "wall_s": time.perf_counter() - t0,
                "parts": {k: [v[0] - before[k][0], v[1] - before[k][1]]
                          for k, v in (acc or {}).items()},
            })
            return runs

        cyc = inner(timed, *args, **kw)
        # the change after each round, in order (the last one passed)
        for rec, change in zip(rounds[len(rounds) - len(cyc.history):], cyc.history):
            rec["change"] = float(change)
        return cyc

    return run


def schedules(rounds: list[dict]) -> dict:
    """What an update's rounds would take on as many processes as segments under three
    schedules, from the seconds each segment's march took in each round (its own process's
    seconds, summed over its steps): ``rounds`` as now (every round waits for its slowest
    segment), ``marches`` (each process follows one march round the cycle: its segment, then
    the re-run of the next one from its own end, and so on, without waiting for the others'
    rounds: the longest march) and ``balanced`` (all the work spread evenly: the floor of any
    schedule). The marches schedule is a bound, not a measurement: it leaves out what such a
    process would pay for the steps of instants whose preconditioners another process
    holds."""
    starts = [k0 for k0, _ in rounds[0]["segments"]]
    S = len(starts)
    march = [0.0] * S
    total = 0.0
    for i, r in enumerate(rounds):
        for (k0, _), sec in zip(r["segments"], r["seconds"]):
            # round i + 1 re-runs segment s from the end of segment s − 1: march (s − i) mod S
            march[(starts.index(k0) - i) % S] += sec
            total += sec
    return {"rounds": sum(max(r["seconds"]) for r in rounds), "marches": max(march),
            "balanced": total / S}


def _decay(sim: Simulation, state, steps: int) -> list[dict]:
    """The start-film error decay of the update after ``state`` (module docstring)."""
    m = sim.model
    s = m.samples
    n = s.n_steps
    settings = cycle_settings(m.scenario)
    start = sim._warm_start(state)
    hs = sim.h_static(state)
    ref_settings = replace(settings, periodicity_tolerance=1e-4, max_cycles=20)
    sim.prepare(state)
    ref = run_periodic_cycle(m.solver, s.load, s.omega, s.dt, hs, m.cold, start, ref_settings)
    h_ref = ref.h
    rows = []
    for k0 in range(0, n, 10):
        h_in = start.h[(k0 - 1) % n]
        err = [float(np.max(np.abs(h_in - h_ref[(k0 - 1) % n]) / h_ref[(k0 - 1) % n]))]
        pieces = [(k0, min(n, k0 + steps))] + ([(0, k0 + steps - n)] if k0 + steps > n else [])
        h_prev = h_in
        for a, b in pieces:  # the march wraps round the end of the cycle
            warm = _PrevStep(start.p[a:b], start.e[a:b], start.h[a:b])
            sols, _, _ = _march(m.solver, s.load, s.omega, s.dt, hs, a, b, h_prev, warm,
                                settings, m.cold)
            err += [float(np.max(np.abs(x.h - h_ref[a + i]) / h_ref[a + i]))
                    for i, x in enumerate(sols)]
            h_prev = sols[-1].h
        e = np.array(err)
        below = np.flatnonzero(e < settings.periodicity_tolerance)
        rows.append({"k0": k0, "errors": err,
                     "steps_to_tolerance": int(below[0]) if below.size else None})
    return [{"reference_cycles": int(ref.cycles)}] + rows


def bench(n: int, update: int | None, state_file: str | None, updates: int, serial: bool,
          decay_steps: int | None) -> dict:
    sc = override_scenario(preset("paper"), {"numerics.n_theta": n, "numerics.n_phi": n})
    sim = Simulation(build_model(sc), processes=not serial)
    try:
        if state_file:
            st = load_checkpoint(state_file)
        else:
            st = sim.initial_state()
            while st.updates_done < update:
                st = sim.step(st)
        out = {"n": n, "from_update": st.updates_done, "serial": serial, "updates": []}
        # in one process every solve is this solver's: time its parts too
        acc = _timers(sim.model.solver) if serial else None
        original = simulation.run_segmented_cycle
        try:
            for _ in range(updates):
                rounds: list[dict] = []
                simulation.run_segmented_cycle = _instrumented(original, rounds, acc)
                t0 = time.perf_counter()
                st = sim.step(st)
                rec = st.records[-1]
                out["updates"].append({"update": st.updates_done,
                                       "seconds": time.perf_counter() - t0,
                                       "steps_solved": rec["steps_solved"],
                                       "cup_volume": rec["cup_volume"], "rounds": rounds,
                                       "schedules": schedules(rounds)})
        finally:
            simulation.run_segmented_cycle = original
        if decay_steps:
            out["decay"] = _decay(sim, st, decay_steps)
    finally:
        sim.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--update", type=int, default=None,
                    help="solve the run here up to this update (≥ 2), then measure")
    ap.add_argument("--state", default=None, help="start from this checkpoint instead")
    ap.add_argument("--updates", type=int, default=2)
    ap.add_argument("--serial", action="store_true")
    ap.add_argument("--decay", action="store_true")
    ap.add_argument("--decay-steps", type=int, default=60)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    if (a.update is None) == (a.state is None):
        raise SystemExit("give one of --update N (N ≥ 2) and --state FILE")
    if a.update is not None and a.update < 2:
        raise SystemExit(f"--update = {a.update}; must be ≥ 2 (an update after the first "
                         f"two is marched from an extrapolated start)")
    if a.updates < 1:
        raise SystemExit(f"--updates = {a.updates}; must be ≥ 1")
    x = bench(a.size, a.update, a.state, a.updates, a.serial,
              a.decay_steps if a.decay else None)
    print(f"{a.size}², from the state after update {x['from_update']}"
          f"{' (one process)' if a.serial else ''}")
    for u in x["updates"]:
        sch = u["schedules"]
        print(f"update {u['update']}: {u['seconds']:.1f} s, {u['steps_solved']} steps, "
              f"{len(u['rounds'])} rounds; segments' seconds scheduled as rounds "
              f"{sch['rounds']:.2f} s, as marches {sch['marches']:.2f} s, balanced "
              f"{sch['balanced']:.2f} s")
        for i, r in enumerate(u["rounds"], 1):
            segs = ", ".join(
                f"[{k0},{k1}) {st} steps {nw} Newton {sec:.2f} s"
                + (f" joined after {j}" if j is not None else "")
                for (k0, k1), st, nw, sec, j in zip(r["segments"], r["steps"], r["newton"],
                                                    r["seconds"], r["joined_at"]))
            print(f"  round {i}: wall {r['wall_s']:.2f} s, change {r.get('change', np.nan):.2e}"
                  f"; {segs}")
            if r["parts"]:
                print("    " + ", ".join(f"{k.strip('_')} {c} calls {sec:.2f} s"
                                         for k, (c, sec) in r["parts"].items()))
    if "decay" in x:
        head, *rows = x["decay"]
        print(f"start-film error along the march (reference: {head['reference_cycles']} "
              f"cycles to 1e-4); every fifth step:")
        for r in rows:
            e = r["errors"]
            print(f"  from step {r['k0']:3d}: start {e[0]:.1e}, below 1e-3 after "
                  f"{r['steps_to_tolerance']} steps; "
                  + " ".join(f"{v:.1e}" for v in e[5::5]))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(x, fh, indent=1)


if __name__ == "__main__":
    try:
        main()
    except ConvergenceError as exc:
        raise SystemExit(f"bench_rounds: {exc}") from exc
