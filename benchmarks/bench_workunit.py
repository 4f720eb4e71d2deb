"""The work unit (WU): one DC-FFT deformation evaluation (DESIGN.md §7).

Times ``DeformationOperator.__call__`` (row rfft of the non-padded rows, column FFT, product
with the cached real spectrum, inverse column FFT, inverse row FFT of the kept rows) at
64², 128², 256² and 512² for every available FFT backend and 1 or 2 threads, after a
warm-up, as the median (and the minimum, steadier on a shared machine) of repeated
evaluations. Other benchmarks express their costs as
ratios to it: import :func:`hipwear.elasticity.time_work_unit` (or :func:`measure_work_unit`
here) and measure it in the same run.

Usage::

    python benchmarks/bench_workunit.py [--sizes 64 128 256 512] [--repeats N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hipwear.elasticity import available_backends, time_work_unit  # noqa: E402


def measure_work_unit(n: int, repeats: int | None = None, backend: str = "auto",
                      threads: int | None = None) -> float:
    """Seconds per WU on an n × n grid (median), with the operator's default threads."""
    if repeats is None:
        repeats = _default_repeats(n)
    return time_work_unit(n, n, repeats=repeats, warmup=max(3, repeats // 10),
                          backend=backend, threads=threads)


def _default_repeats(n: int) -> int:
    return max(20, int(200 * (128 / n) ** 2)) if n <= 256 else 30


def run(sizes: list[int], repeats: int | None = None) -> list[dict]:
    rows = []
    n_cpu = os.cpu_count() or 1
    cases = [(b, t) for b in available_backends() for t in sorted({1, min(2, n_cpu)})]
    cases.append(("default", None))  # the operator's own choice: what the solver gets
    for n in sizes:
        reps = repeats or _default_repeats(n)
        for backend, threads in cases:
            kw = {} if backend == "default" else {"backend": backend, "threads": threads}
            times = [time_work_unit(n, n, repeats=reps, warmup=max(3, reps // 10),
                                    statistic=stat, **kw) for stat in ("median", "min")]
            rows.append({"n_theta": n, "n_phi": n, "backend": backend, "threads": threads,
                         "repeats": reps, "ms": times[0] * 1e3, "min_ms": times[1] * 1e3})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256, 512],
                    help="grid sizes n (n × n cells)")
    ap.add_argument("--repeats", type=int, default=None, help="timed evaluations per case")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    rows = run(args.sizes, args.repeats)
    if args.json:
        print(json.dumps({"benchmark": "work_unit", "python": sys.version.split()[0],
                          "machine": platform.machine(), "cpus": os.cpu_count(),
                          "results": rows}, indent=2))
        return 0
    print(f"{'size':>9}  {'backend':<8} {'threads':>7}  {'ms / WU':>9}  {'(min)':>8}")
    for r in rows:
        thr = "auto" if r["threads"] is None else str(r["threads"])
        print(f"{r['n_theta']:>4}x{r['n_phi']:<4}  {r['backend']:<8} {thr:>7}  {r['ms']:9.3f}"
              f"  {r['min_ms']:8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
