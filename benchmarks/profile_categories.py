"""Where a wear update's time goes: a py-spy profile of a run, summed by solver category
(py-spy is not a dependency: `pip install py-spy`).

    py-spy record --subprocesses -r 100 -f raw -o PROF -- \
        python benchmarks/bench_run.py --sizes 256 --updates 12 --checkpoint DIR
    python benchmarks/profile_categories.py PROF

The profile holds every process of the run (the owner and the segments' processes). Each
sample goes to the first category of ``RULES`` that one of its stack's frames names, so a
DC-FFT inside a GMRES product counts as a deformation, not as GMRES. Start-up, the restore of
a checkpoint (with its refactorised preconditioners) and imports are reported apart, and the
shares are of the rest: the updates themselves. Session 35 (NOTES.md, speed) used it on
updates 11–12 at 256² resumed from a run's own checkpoint.
"""

from __future__ import annotations

import argparse
import collections

_SETUP = {"Simulation.__init__", "EHLSolver.restore", "Simulation.prepare", "build_model",
          "load_checkpoint"}
_LOCAL = "EHLSolver._local_solve"
_STARTUP = "start-up and restore"



def _startup(stack: str, names: list[str]) -> bool:
    """A sample of the run's start, a checkpoint's restore or an import (in any process)."""
    return ("(<frozen importlib" in stack or ";prepare (multiprocessing" in stack
            or any(f in _SETUP for f in names))


# (category, test on the stack's function names, outermost first), after _startup
RULES = [
    ("checkpoint write", lambda s: any("save_checkpoint" in f or "_savez" in f for f in s)),
    ("deformations (DC-FFT)", lambda s: "DeformationOperator.__call__" in s),
    ("global factorisations", lambda s: "EHLSolver._build_preconditioner" in s
     or ("_Preconditioner.__init__" in s and _LOCAL not in s)),
    ("local factorisations", lambda s: "_Preconditioner.__init__" in s or "_ILU0.__init__" in s),
    ("global triangular solves", lambda s: "_Preconditioner.solve" in s and _LOCAL not in s),
    ("local triangular solves", lambda s: "_Preconditioner.solve" in s),
    ("Jacobian rows of a product", lambda s: "_Jacobian.rows" in s),
    ("local matrices", lambda s: "EHLSolver._local_matrix" in s),
    ("GMRES itself (Arnoldi)", lambda s: any(f in ("gmres", "_grown") for f in s[-3:])),
    ("residual, film, scales", lambda s: any(f in ("EHLSolver._evaluate", "EHLSolver._scales",
                                                   "EHLSolver.film", "residual") for f in s)),
    ("waiting and exchange", lambda s: any("recv" in f.lower() or "send" in f.lower()
                                           for f in s)),
    ("wear", lambda s: any("wear" in f.lower() or "Sampler" in f for f in s)),
]


def categories(path: str) -> collections.Counter:
    """Samples by category of a py-spy raw (folded) profile: ``frame;frame;… count`` lines."""
    out: collections.Counter = collections.Counter()
    with open(path) as f:
        for line in f:
            stack, _, n = line.rstrip().rpartition(" ")
            if not stack:
                continue
            names = [fr.split(" (")[0] for fr in stack.split(";")]
            if _startup(stack, names):
                out[_STARTUP] += int(n)
                continue
            for cat, test in RULES:
                if test(names):
                    out[cat] += int(n)
                    break
            else:
                out["other"] += int(n)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("profile", help="py-spy record -f raw output")
    counts = categories(ap.parse_args().profile)
    total = sum(counts.values())
    setup = counts.pop(_STARTUP, 0)
    updates = total - setup
    print(f"{total} samples: {setup} start-up and restore, {updates} in the updates")
    for cat, n in counts.most_common():
        print(f"  {cat:28s} {n:6d}  {100 * n / updates:5.1f} % of the updates")


if __name__ == "__main__":
    main()
