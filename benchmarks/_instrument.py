"""Helpers the benchmarks share: counting deformation evaluations and reading solver variants.

Instrumentation only; the benchmarks import it as a sibling module (``python benchmarks/...``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from hipwear.lubrication import ehl


def count_deformations(solver: ehl.EHLSolver) -> list[int]:
    """Wrap ``solver.deform`` so that every evaluation adds one to the returned counter
    (``counter[0]``)."""
    count = [0]
    deform = solver.deform

    def counted(x):
        count[0] += 1
        return deform(x)

    solver.deform = counted
    return count


def time_calls(owner, name: str, add: Callable[[float], None]) -> None:
    """Wrap ``owner.name`` (a class's method, or a module's function called from Python) so
    that each call's wall seconds are passed to ``add``, also when the call raises."""
    f0 = getattr(owner, name)

    def timed(*args, **kw):
        t0 = time.perf_counter()
        try:
            return f0(*args, **kw)
        finally:
            add(time.perf_counter() - t0)

    setattr(owner, name, timed)


def solver_fields(text: str, option: str, extra: tuple[str, ...] = ()) -> tuple[dict, dict]:
    """``"a=1,b=x"`` → (``SolverSettings`` fields, each value typed as its field; the keys in
    ``extra``, as booleans). An unknown key is refused with ``option`` and the allowed names."""
    types = {f.name: type(f.default) for f in dataclasses.fields(ehl.SolverSettings)}
    fields, flags = {}, {}
    for item in filter(None, (x.strip() for x in text.split(","))):
        key, _, val = item.partition("=")
        if key in extra:
            flags[key] = val.lower() in ("1", "true", "yes")
        elif key in types:
            kind = types[key]
            fields[key] = (val.lower() in ("1", "true", "yes")) if kind is bool else kind(val)
        else:
            raise SystemExit(f"{option}: {key!r} is not a SolverSettings field; "
                             f"allowed: {', '.join((*types, *extra))}")
    return fields, flags


def host() -> dict:
    """The CPU these figures were measured on: its model, cores, the SIMD sets numpy and FFTW
    may pick code by (another set gives other last bits, and so other counts along a wear
    run: NOTES.md, Sensitivity of the wear path) and its cache, from ``/proc/cpuinfo``
    (Linux; elsewhere the platform's processor string). The host moves a run's minutes by
    up to ≈ 2× (docs/performance.md), so every benchmark record names it."""
    import os
    import platform

    info = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as fh:
            text = fh.read()
    except OSError:
        return info
    fields: dict[str, str] = {}
    for line in text.splitlines():
        key, _, val = line.partition(":")
        fields.setdefault(key.strip(), val.strip())
    flags = set(fields.get("flags", "").split())
    info.update(cpu=fields.get("model name", info["cpu"]), cache=fields.get("cache size"),
                simd=[f for f in ("avx2", "fma", "avx512f", "avx512vl") if f in flags])
    return info


def host_line(info: dict) -> str:
    """:func:`host` as the line a benchmark prints first."""
    return (f"host: {info['cpu']}, {info['cores']} cores, "
            f"{', '.join(info.get('simd', [])) or 'no'} SIMD flags of note, "
            f"cache {info.get('cache')}")
