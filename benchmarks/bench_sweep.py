"""Sweep scaling: the same 8 quick-ish cases on a LocalCluster of 1 worker and of 2 workers.

Each worker is a process with one thread and BLAS/OpenMP/numba pinned to one thread
(hipwear.sweep.WORKER_ENV), so two workers should take a little over half the time of one on a
machine with two free cores. Prints the wall times (cluster start-up included), the summed
compute time of the cases, the ratio t(2 workers) / t(1 worker) (target <= 0.65), the load
average before and after, and checks that both runs gave identical volumes.

    python benchmarks/bench_sweep.py                 # 8 cases, 32 x 32, 16 steps, 5 updates
    python benchmarks/bench_sweep.py --cases 4 --n 24
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def _spec(n_cases: int, n: int, steps: int, updates: int):
    from hipwear.sweep import sweep_spec_from_dict

    clearances = [round(20e-6 + 2e-6 * k, 12) for k in range(n_cases)]
    return sweep_spec_from_dict({
        "sweep": {"preset": "quick", "mode": "zip", "name": "bench"},
        "base": {"numerics.n_theta": n, "numerics.n_phi": n, "numerics.steps_per_cycle": steps,
                 "numerics.total_cycles": 2_000_000,
                 "numerics.cycles_per_update": 2_000_000 // updates},
        "parameters": {"bearing.radial_clearance": clearances},
    })


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "?"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=8)
    ap.add_argument("--n", type=int, default=32, help="mesh nodes in theta and phi")
    ap.add_argument("--steps", type=int, default=16, help="time steps per cycle")
    ap.add_argument("--updates", type=int, default=5, help="wear updates")
    args = ap.parse_args()

    from hipwear.sweep import run_sweep, sweep_client

    spec = _spec(args.cases, args.n, args.steps, args.updates)
    print(f"{spec.n_cases} cases, {args.n} x {args.n} mesh, {args.steps} steps per cycle, "
          f"{args.updates} wear updates; {os.cpu_count()} CPUs; load average before: {_load()}")
    results = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory(prefix=f"bench_sweep_{workers}_") as tmp:
            t0 = time.perf_counter()
            with sweep_client(workers=workers) as client:
                res = run_sweep(spec, Path(tmp), client)
            wall = time.perf_counter() - t0
        assert all(r["status"] == "ok" for r in res.records), [r["error"] for r in res.records]
        compute = sum(r["seconds"] for r in res.records)
        vols = [r["metrics"]["total_volume"] for r in res.records]
        results[workers] = {"wall_s": wall, "case_seconds_sum": compute, "volumes": vols}
        print(f"  {workers} worker(s): wall {wall:7.1f} s, sum of case times {compute:7.1f} s, "
              f"load average now {_load()}")
    ratio = results[2]["wall_s"] / results[1]["wall_s"]
    v1, v2 = results[1]["volumes"], results[2]["volumes"]
    same = v1 == v2
    rel = max(abs(a - b) / abs(a) for a, b in zip(v1, v2))
    # bit-identical unless the FFT plans differ between processes (FFTW_MEASURE picks plans by
    # timing them, so a loaded machine can change the rounding at the 1e-12 level)
    print(f"ratio t(2 workers) / t(1 worker) = {ratio:.3f} (target <= 0.65); "
          f"identical volumes: {same} (largest relative difference {rel:.1e})")
    print(json.dumps({"cases": spec.n_cases, "n": args.n, "steps": args.steps,
                      "updates": args.updates, "wall_1": results[1]["wall_s"],
                      "wall_2": results[2]["wall_s"], "ratio": ratio, "identical": same,
                      "max_rel_difference": rel}))


if __name__ == "__main__":
    main()
