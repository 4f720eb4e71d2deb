"""Wall time of a 2 Mc wear run (paper numerics: 100 steps, 25 000 cycles per update, 80 updates)
at a given mesh, in seconds and in work units.

    python benchmarks/bench_run.py [--sizes 64,128] [--updates 6] [--fresh]
        [--solver FIELD=VALUE,...] [--numerics FIELD=VALUE,...] [--json FILE] [--progress]
        [--checkpoint DIR] [--serial]

``--updates 0`` runs all 80 updates and reports the measured wall time. With fewer, the run is
extrapolated as build + measured updates + the remaining updates × the mean of the last three
measured ones (the first updates include the cold start-up and the extra cycles before the
warm start can be extrapolated, so they are not representative; later updates of the steady
phase are often cheaper still, so the extrapolation errs high). Goal (issue 4): under 4 minutes
at 128² and under 15 minutes at 256² on this 2-core machine. ``--fresh`` runs as up to session 7
(``Simulation(keep_preconditioners=False, coarse_start=0)``: every update factorises its
preconditioners afresh, and the first starts cold on its own mesh), for a baseline measured
in the same conditions. ``--solver`` sets ``SolverSettings`` fields (e.g. ``refresh_growth=0``)
for a variant; ``--numerics`` overrides ``[numerics]`` keys of the scenario (e.g.
``periodicity_tolerance=1e-2``), checked as a configuration file's are. The work unit is
timed before and after the run (contention shows as a difference) and sampled after every
update (ten evaluations while the segments' processes wait); the run in work units divides
each update by the sample after it, because the host's speed drifts within a run by up to 2×
(session 30: 0.657 ms before a run, 0.385 ms after it); the deformation
evaluations and factorisations per update are counted, as the part of the cost that
contention does not change. ``--json`` also keeps every update's rates, volumes and depths
(``records``), by which a variant's accuracy is judged.

A wear update's cycle is marched in ``numerics.cycle_segments`` ranges of steps at once (2 in
the paper's numerics), segment 1.. in processes of their own, as ``hipwear run`` does; their
deformation evaluations and factorisations are counted with this process's. ``--serial``
marches the segments one after the other in this process (the same result, bit for bit);
``--numerics cycle_segments=1`` is one march of the whole cycle (the runs up to session 24).

``--checkpoint DIR`` makes a run longer than one sitting measurable (a 2 Mc run at 256² takes
hours): after every update the state goes to ``DIR/<n>/state.npz`` (``save_checkpoint``,
atomic) and the figures of every update so far to ``DIR/<n>/updates.json``; started again
with the same arguments, the run continues from the last checkpoint. Each update is timed as
it ran, so a whole run measured in pieces is the sum of its updates. What the pieces add is
reported beside it and not counted: per piece, the restore (``Simulation.prepare``
refactorises the carried preconditioners), the work unit and the commit; per update, the
checkpoint write. An update that was running when the run was killed is lost and solved
again (the resumed run is bit-equal to an uninterrupted one, ``tests/test_simulation.py``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _instrument import count_deformations, host, host_line, solver_fields  # noqa: E402

from hipwear.config import (  # noqa: E402
    override_scenario,
    parse_overrides,
    preset,
    scenario_hash,
)
from hipwear.elasticity import WorkUnitTimer, time_work_unit  # noqa: E402
from hipwear.model import build_model  # noqa: E402
from hipwear.results import atomic_write  # noqa: E402
from hipwear.simulation import Simulation, load_checkpoint, save_checkpoint  # noqa: E402


def _commit() -> str:
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                              text=True, cwd=Path(__file__).parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _resume(where: Path, key: dict, sim: Simulation, sc):
    """(state, per-update figures, pieces) of a checkpointed run in ``where`` (or a new one)."""
    log, ck = where / "updates.json", where / "state.npz"
    if not ck.is_file():
        return sim.initial_state(), [], []
    done = json.loads(log.read_text())
    if done["key"] != key:
        raise SystemExit(f"--checkpoint: {where} holds a run of {done['key']}, not {key}")
    st = load_checkpoint(ck, scenario_hash(sc))
    # the log is written before the checkpoint: an update past the checkpoint is solved again
    return st, done["updates"][: st.updates_done], done["pieces"]


def numerics_fields(text: str) -> dict:
    """``"a=1e-2,b=3"`` → ``{"numerics.a": 0.01, "numerics.b": 3}``, read as the command line's
    overrides are (``config.parse_overrides``); the scenario's validation names a bad key or
    value."""
    return parse_overrides(f"numerics.{x.strip()}" for x in text.split(",") if x.strip())


def bench(n: int, updates: int, fresh: bool = False, solver: dict | None = None,
          progress: bool = False, checkpoint: str | None = None,
          numerics: dict | None = None, serial: bool = False) -> dict:
    sc = override_scenario(preset("paper"), {**(numerics or {}), "numerics.n_theta": n,
                                             "numerics.n_phi": n})
    wu = time_work_unit(n, n, repeats=30)
    t0 = time.perf_counter()
    kw = dict(keep_preconditioners=False, coarse_start=0) if fresh else {}
    model = build_model(sc)
    if solver:
        model.solver.settings = dataclasses.replace(model.solver.settings, **solver)
    sim = Simulation(model, processes=not serial, **kw)
    t_build = time.perf_counter() - t0
    count = count_deformations(model.solver)  # instrumentation only
    todo = sim.n_updates if updates <= 0 else min(updates, sim.n_updates)
    key = {"n": n, "fresh": fresh, "solver": solver or {}, **({"numerics": numerics}
                                                            if numerics else {})}
    where = Path(checkpoint) / str(n) if checkpoint else None
    if where is not None:
        where.mkdir(parents=True, exist_ok=True)
        st, done, pieces = _resume(where, key, sim, sc)
    else:
        st, done, pieces = sim.initial_state(), [], []
    # the work unit sampled after every update too (10 evaluations, milliseconds), while the
    # segments' processes wait: the host's speed drifts within a run by up to 2× (session 30),
    # so one timing before the run misstates the run in work units
    timer = WorkUnitTimer(n)
    t = time.perf_counter()
    if st.updates_done:
        sim.prepare(st)  # the carried preconditioners, refactorised
    pieces.append({"commit": _commit(), "from_update": st.updates_done, "work_unit_s": wu,
                   "restore_s": time.perf_counter() - t, "build_s": t_build})
    while st.updates_done < todo:
        t = time.perf_counter()
        w0 = sim.worker_counts()
        c0, f0 = count[0] + w0["deformations"], model.solver.factorizations + w0["factorizations"]
        l0 = model.solver.local_factorizations + w0["local_factorizations"]
        st = sim.step(st)
        s_update = time.perf_counter() - t
        w1 = sim.worker_counts()
        row = {"s": s_update, "deformations": count[0] + w1["deformations"] - c0,
               "factorizations": model.solver.factorizations + w1["factorizations"] - f0,
               "local_factorizations": model.solver.local_factorizations
               + w1["local_factorizations"] - l0,
               "piece": len(pieces) - 1, "work_unit_s": float(np.median(timer(10)))}
        done.append(row)
        if where is not None:
            t = time.perf_counter()
            doc = json.dumps({"key": key, "updates": done, "pieces": pieces}, indent=1)
            atomic_write(where / "updates.json", lambda tmp, d=doc: Path(tmp).write_text(d))
            save_checkpoint(st, where / "state.npz", scenario_hash(sc))
            row["checkpoint_s"] = time.perf_counter() - t
        if progress:  # one line per update, so that a run cut short still leaves its figures
            print(f"{n}² update {len(done)}/{todo}: {row['s']:.1f} s, "
                  f"{row['deformations']} deformations, {row['factorizations']} "
                  f"factorisations ({row['local_factorizations']} local), "
                  f"{st.records[-1].get('steps_solved')} steps"
                  + (f" (and {st.records[-1]['coarse_steps']} on the halved meshes)"
                     if st.records[-1].get("coarse_steps") else "")
                  + "; updates so far "
                  f"{sum(r['s'] for r in done):.0f} s", file=sys.stderr, flush=True)
    sim.close()  # the segments' processes (the work unit after is timed alone)
    times = [r["s"] for r in done]
    deformations = [r["deformations"] for r in done]
    factorizations = [r["factorizations"] for r in done]
    local_factorizations = [r.get("local_factorizations", 0) for r in done]
    wu_after = time_work_unit(n, n, repeats=30)
    tail = times[-3:]
    measured = todo == sim.n_updates
    total = t_build + sum(times) + (sim.n_updates - todo) * sum(tail) / len(tail)
    # the same in work units, each update by the work unit sampled after it (the build by the
    # one before the run, the extrapolated rest by the last sample)
    wus = [r.get("work_unit_s", wu) for r in done]
    total_wu = (t_build / wu + sum(t / w for t, w in zip(times, wus))
                + (sim.n_updates - todo) * sum(tail) / len(tail) / wus[-1])
    steps = [r.get("steps_solved") for r in st.records]
    # the cost of a solved step in the last three updates, their factorisations included: the
    # warm-started step of a real run (bench_ehl's warm cycle is a 1 nm shift, an easier case)
    tail_steps = [k for k in steps[-3:] if k]
    step_wu = (sum(t / w for t, w in zip(tail, wus[-3:])) / sum(tail_steps)
               if len(tail_steps) == len(tail) else float("nan"))
    return {"n": n, "host": host(), "fresh": fresh, "work_unit_s": wu,
            "work_unit_after_s": wu_after,
            "solver": solver or {}, "build_s": t_build, "update_s": times,
            "deformations": deformations, "factorizations": factorizations,
            "local_factorizations": local_factorizations,
            "cycles_to_periodic": [r["cycles_to_periodic"] for r in st.records],
            "steps_solved": steps, "late_step_wu": step_wu,
            # the steps of the pre-cycles on the halved meshes (simulation.coarse_worn_cycle;
            # their deformations are not counted above: another mesh's work unit)
            "coarse_steps": [r.get("coarse_steps", 0) for r in st.records],
            "measured": measured, "run_s": total, "run_wu_before": total / wu,
            "run_wu": total_wu, "work_unit_samples_s": wus,
            "n_updates": sim.n_updates, "updates_run": todo, "pieces": pieces,
            "numerics": numerics or {}, "segments": len(sim.bounds),
            "processes": sim.processes,
            "cup_volume": st.records[-1]["cup_volume"],
            "head_volume": st.records[-1]["head_volume"],
            # the wear path, update by update (what a variant's accuracy is judged by)
            "records": [{k: r[k] for k in ("cup_rate", "head_rate", "cup_volume", "head_volume",
                                           "cup_max_depth", "head_max_depth", "h_min_mean",
                                           "cycles_to_periodic") if k in r}
                        for r in st.records]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="64,128")
    ap.add_argument("--updates", type=int, default=6, help="updates to run; 0 = all")
    ap.add_argument("--fresh", action="store_true",
                    help="no carried preconditioners, no coarse start (up to session 7)")
    ap.add_argument("--solver", default="", help="SolverSettings fields, e.g. refresh_growth=0")
    ap.add_argument("--numerics", default="",
                    help="scenario [numerics] keys, e.g. periodicity_tolerance=1e-2")
    ap.add_argument("--json", default=None)
    ap.add_argument("--progress", action="store_true", help="a line per update on stderr")
    ap.add_argument("--checkpoint", default=None, metavar="DIR",
                    help="checkpoint after every update; continue the run found there")
    ap.add_argument("--serial", action="store_true",
                    help="march the cycle's segments one after the other in this process")
    a = ap.parse_args()
    solver, _ = solver_fields(a.solver, "--solver")
    rows = []
    print(host_line(host()), flush=True)
    for n in (int(x) for x in a.sizes.split(",")):
        r = bench(n, a.updates, a.fresh, solver, a.progress, a.checkpoint,
                  numerics_fields(a.numerics), a.serial)
        rows.append(r)
        ups = ", ".join(f"{t:.1f}" for t in r["update_s"][:8])
        more = ", …" if len(r["update_s"]) > 8 else ""
        cyc = r["cycles_to_periodic"]
        how = "measured" if r["measured"] else f"extrapolated from {r['updates_run']} updates"
        if len(r["pieces"]) > 1:
            how += (f", in {len(r['pieces'])} sittings; their restores, "
                    f"{sum(p['restore_s'] for p in r['pieces']):.0f} s, not counted")
        steps = r["steps_solved"]
        dfm, fac = r["deformations"], r["factorizations"]
        label = ((" (fresh)" if a.fresh else "") + (" (serial)" if a.serial else "")
                 + (f" ({a.solver})" if a.solver else "")
                 + (f" ({a.numerics})" if a.numerics else ""))
        print(f"{n}²{label}: WU {r['work_unit_s'] * 1e3:.3f} ms "
              f"(after: {r['work_unit_after_s'] * 1e3:.3f} ms); updates [{ups}{more}] s; "
              f"cycles per update: mean {sum(cyc) / len(cyc):.2f} (first {cyc[:6]}); "
              f"steps solved per update: first {steps[:6]}; pre-cycles on the halved meshes "
              f"in {sum(1 for c in r['coarse_steps'] if c)} updates "
              f"({sum(r['coarse_steps'])} steps); deformations "
              f"{sum(dfm)} ({sum(dfm[-10:]) / len(dfm[-10:]):.0f} per update in the last "
              f"{len(dfm[-10:])}), factorisations {sum(fac)} (and "
              f"{sum(r['local_factorizations'])} local); a solved step of the last "
              f"three updates {r['late_step_wu']:.0f} WU; 2 Mc run "
              f"{r['run_s'] / 60:.1f} min = {r['run_wu']:.3g} WU by the work unit sampled after "
              f"every update (median {np.median(r['work_unit_samples_s']) * 1e3:.3f} ms, "
              f"{min(r['work_unit_samples_s']) * 1e3:.3f}–{max(r['work_unit_samples_s']) * 1e3:.3f}"
              f"; {r['run_wu_before']:.3g} WU by the one before) ({how}); volumes after it: cup "
              f"{r['cup_volume']:.7e}, head {r['head_volume']:.7e} m³", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
