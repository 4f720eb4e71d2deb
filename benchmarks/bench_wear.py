"""Cost of one cycle's wear (cup and head, Eq. 6–9) at 128² with 100 steps, in work units.

    python benchmarks/bench_wear.py
"""

from __future__ import annotations

import time

import numpy as np

from hipwear.elasticity import time_work_unit
from hipwear.gait import ProSimGait, sample_gait
from hipwear.grid import cup_grid, head_grid
from hipwear.wear import CupSampler, HeadSampler, WearLaw, cycle_wear


def main(n: int = 128, steps: int = 100) -> None:
    samples = sample_gait(ProSimGait(), steps, np.radians(45.0))
    cup, head = cup_grid(n, n, 0.018), head_grid(n, n, 0.018)
    t0 = time.perf_counter()
    hs = HeadSampler.build(cup, head, samples.rotation)
    cs = CupSampler.build(cup, head, samples.rotation)
    t_build = time.perf_counter() - t0
    # a Hertz-like contact moving with the load
    nrm = cup.normals()
    w = samples.load / np.linalg.norm(samples.load, axis=1)[:, None]
    cos = np.tensordot(w, nrm, axes=(1, 0))
    psi = np.arccos(np.clip(cos, -1, 1))
    p = 35e6 * np.sqrt(np.clip(1 - (psi / 0.35) ** 2, 0, None))
    h = 20e-9 + 200e-9 * (psi / 0.35) ** 2
    wu = time_work_unit(n, n, repeats=20)
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        cycle_wear(WearLaw(), cup, hs, p, h, samples.omega, samples.dt)
        best = min(best, time.perf_counter() - t)
    t = time.perf_counter()
    cs.seen(np.ones(head.shape))
    t_seen = time.perf_counter() - t
    print(f"{n}², {steps} steps: samplers built in {t_build:.2f} s; one cycle's wear "
          f"{best * 1e3:.1f} ms = {best / wu:.0f} WU; head wear seen by the cup mesh "
          f"{t_seen * 1e3:.1f} ms (WU {wu * 1e3:.3f} ms)")


if __name__ == "__main__":
    main()
