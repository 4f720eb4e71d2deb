"""Wall time of a 2 Mc wear run (paper numerics: 100 steps, 25 000 cycles per update, 80 updates)
at a given mesh, measured over the first updates and extrapolated, in seconds and in work units.

    python benchmarks/bench_run.py [--sizes 64,128] [--updates 3] [--json FILE]

The first update includes the cold start-up (several cycles to periodicity); later updates are
warm-started. The extrapolation is first update + (80 − 1) × mean of the later ones, so it
assumes later updates keep costing what the measured ones did. Goal (issue 4): under 4 minutes
at 128² and under 15 minutes at 256² on this 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hipwear.config import override_scenario, preset  # noqa: E402
from hipwear.elasticity import time_work_unit  # noqa: E402
from hipwear.model import build_model  # noqa: E402
from hipwear.simulation import Simulation  # noqa: E402


def bench(n: int, updates: int) -> dict:
    sc = override_scenario(preset("paper"), {"numerics.n_theta": n, "numerics.n_phi": n})
    wu = time_work_unit(n, n, repeats=30)
    t0 = time.perf_counter()
    sim = Simulation(build_model(sc))
    t_build = time.perf_counter() - t0
    st = sim.initial_state()
    times = []
    for _ in range(updates):
        t = time.perf_counter()
        st = sim.step(st)
        times.append(time.perf_counter() - t)
    later = times[1:] or times
    total = t_build + times[0] + (sim.n_updates - 1) * sum(later) / len(later)
    return {"n": n, "work_unit_s": wu, "build_s": t_build, "update_s": times,
            "cycles_to_periodic": [r["cycles_to_periodic"] for r in st.records],
            "extrapolated_run_s": total, "extrapolated_run_wu": total / wu,
            "n_updates": sim.n_updates}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="64,128")
    ap.add_argument("--updates", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rows = []
    for n in (int(x) for x in a.sizes.split(",")):
        r = bench(n, a.updates)
        rows.append(r)
        ups = ", ".join(f"{t:.1f}" for t in r["update_s"])
        print(f"{n}²: WU {r['work_unit_s'] * 1e3:.3f} ms; updates [{ups}] s "
              f"(cycles {r['cycles_to_periodic']}); 2 Mc run ≈ {r['extrapolated_run_s'] / 60:.1f} "
              f"min = {r['extrapolated_run_wu']:.3g} WU", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
