"""The transient gait cycle (DESIGN §3.7): start-up, backward-Euler march, periodicity, warm starts.

Step ``k`` of a cycle ends at ``t_k = k T/n`` (k = 0..n−1): it uses the load and motion at
``t_k`` and the film of step ``k−1`` for the squeeze term (backward Euler); step 0 of a cycle uses
the last step of the cycle before, which makes the converged cycle periodic.

* The first cycle starts from the steady solution at ``t_0`` (cold Hertz → dry → EHL), then
  marches; each step starts from the step before.
* Later cycles (and every cycle after a wear update) start each step from the solution of the
  same instant of the previous cycle: the geometry moved by nanometres, so Newton needs few
  iterations; the solver also keeps the preconditioner factorised at each instant
  (``slot = k``) and starts step k from it, not from the one of another load and active set.
  With ``CycleSettings.predictor`` (the default) step k starts from that instant's solution
  plus the correction step k−1 of this cycle needed against its own warm start,
  ``(p, e)_k^prev + ((p, e)_{k−1} − (p, e)_{k−1}^prev)``: what moved the solution at the step
  before (a surface change seen as an eccentricity shift, a start-film change still decaying)
  mostly moves it at this one too (the pressure is clipped at 0 by the solver). Measured
  (session 6, paper numerics, 64²): deformation evaluations per wear update −1 to −30 % over
  the first six updates; the benchmark's warm cycle on surfaces shifted by 1 nm 2.11 → 1.01
  Newton iterations per step. The converged films differ by the solver's tolerance (5e-6).
* A cycle is periodic when it ends in the state it started from: the film of its last step
  (the backward-Euler state carried into the next cycle) differs from the film its first step
  started from by less than the tolerance, relative, in every cell. The march is a contraction
  in that state (a perturbation of the starting film decays along the cycle, by a factor of
  100–3000 over a ProSim cycle, measured), so re-running a cycle that passes changes its
  per-step films, minimum film and wear by less than about the tolerance;
  ``tests/test_cycle.py`` and ``hipwear verify`` re-run one to check it. A single cycle can
  pass, where comparing two whole cycles needs at least two; after a wear update two are
  typical.
* A cycle that does not pass is re-run from the state it ended in, and the re-run *joins* the
  cycle it re-runs: as soon as the film of a re-run step equals the film of the same step of
  that cycle within the tolerance (relative, in every cell), the remaining steps are taken from
  it. Step ``k`` depends on the cycle's history only through the film of step ``k−1``, so the
  rest of a full re-run would differ from them by no more than this junction difference, less
  by the contraction (measured: a start perturbation decays by 10 over the first 17 steps of a
  ProSim cycle and by 160 over the whole). The junction difference is that re-run's periodicity
  change; a re-run that joins nowhere is a full cycle and its change is the one above. After a
  wear update this cuts the second cycle to its first few steps
  (``CycleSettings.join = False`` re-runs whole cycles; ``tests/test_cycle.py`` compares).
* A cycle after a wear update may be marched in segments (:func:`run_segmented_cycle`,
  ``numerics.cycle_segments``): each range of steps starts from the film of the step before
  it in the warm-start cycle, so all can be marched at the same time, and a segment whose
  start turns out off by more than the tolerance is re-run from its predecessor's end,
  joining its last solution as above. Each junction adds at most the tolerance to the films
  after it, so S segments agree with the periodic cycle within S × the tolerance
  (``tests/test_cycle.py``, ``hipwear verify``). With one segment it is
  :func:`run_periodic_cycle`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .ehl import ConvergenceError, EHLSolver, StepInput, StepSolution

__all__ = ["CycleSettings", "CycleResult", "SegmentRun", "SegmentTask", "run_cycle",
           "run_periodic_cycle", "run_segment", "run_segmented_cycle", "segment_bounds",
           "state_change"]


@dataclass(frozen=True)
class CycleSettings:
    periodicity_tolerance: float = 1e-3
    max_cycles: int = 10
    max_substeps: int = 4  # a step that fails is retried with 2, 4, … sub-steps (up to this many)
    join: bool = True  # a re-run cycle takes the rest of the cycle it re-runs once it meets it
    # warm starts: step k starts from step k of the previous cycle plus the correction its
    # step k−1 needed (module docstring); False: from step k of the previous cycle as it is
    predictor: bool = True


@dataclass(frozen=True, eq=False)
class CycleResult:
    """One cycle: per-step fields (for wear) and per-step scalars."""

    time: np.ndarray  # (n,) s
    dt: float
    p: np.ndarray  # (n, nθ, nφ) Pa
    h: np.ndarray  # (n, nθ, nφ) m
    e: np.ndarray  # (n, 3) m
    h_min: np.ndarray
    h_central: np.ndarray
    p_max: np.ndarray
    load_residual: np.ndarray
    iterations: np.ndarray
    linear_iterations: np.ndarray
    matvecs: np.ndarray
    contact_fraction: np.ndarray
    seconds: np.ndarray
    cycles: int = 1
    periodicity_change: float = math.nan
    h_start: np.ndarray | None = None  # (nθ, nφ) the film step 0 started from (squeeze term)
    history: tuple = field(default_factory=tuple)  # periodicity change after each cycle
    joined_at: int | None = None  # a re-run that joined the cycle before after this step
    steps_solved: int | None = None  # steps solved for this result, all its cycles together

    @property
    def n_steps(self) -> int:
        return len(self.time)


def _static_at(h_static: np.ndarray, k: int) -> np.ndarray:
    return h_static[k] if h_static.ndim == 3 else h_static


def _solve_step(solver: EHLSolver, inp: StepInput, guess: StepSolution | None,
                cold: tuple[float, float], settings: CycleSettings,
                previous_inputs: StepInput | None, slot: int | None = None) -> StepSolution:
    try:
        if guess is None:
            return solver.solve_cold(inp, *cold)
        # slot: the preconditioner kept for this instant of the cycle (EHLSolver.solve)
        return solver.solve(inp, guess.p, guess.e, slot=slot)
    except ConvergenceError:
        if previous_inputs is None or settings.max_substeps < 2 or guess is None:
            raise
    # retry with sub-steps, linearly interpolating load, motion and surfaces in time
    m = 2
    last_error: ConvergenceError | None = None
    while m <= settings.max_substeps:
        try:
            sol = guess
            h_old = inp.h_old
            for s in range(1, m + 1):
                f = s / m
                sub = StepInput(
                    load=(1 - f) * previous_inputs.load + f * inp.load,
                    omega=(1 - f) * previous_inputs.omega + f * inp.omega,
                    h_static=(1 - f) * previous_inputs.h_static + f * inp.h_static,
                    h_old=h_old, dt=inp.dt / m,
                )
                sol = solver.solve(sub, sol.p, sol.e, reuse_preconditioner=False)
                h_old = sol.h
            return sol
        except ConvergenceError as exc:
            last_error = exc
            m *= 2
    assert last_error is not None
    raise last_error


def run_cycle(
    solver: EHLSolver,
    load: np.ndarray,
    omega: np.ndarray,
    dt: float,
    h_static: np.ndarray,
    cold: tuple[float, float],
    previous: CycleResult | None = None,
    settings: CycleSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
    join: float | None = None,
) -> CycleResult:
    """March one gait cycle of ``n = len(load)`` backward-Euler steps.

    ``h_static`` is ``c + f_cup + w_cup + w_head`` seen by the cup mesh, one array for all
    steps or one per step ``(n, nθ, nφ)``; ``cold`` is ``(E′, c)`` for the Hertzian start.
    With ``previous`` each step is warm-started from the same instant of that cycle, and the
    first step's squeeze term uses its last film.

    With ``join`` (a relative tolerance) and ``previous`` a cycle solved on the same surfaces,
    the march stops at the first step whose film equals the film of that step of ``previous``
    within ``join`` in every cell, and the result takes the remaining steps from ``previous``
    (``joined_at`` is that step; see the module docstring).
    """
    settings = settings or CycleSettings()
    n = len(load)
    if previous is None:
        # start-up: the steady solution at t_0 (no squeeze term), then the first step from it
        steady = solver.solve_cold(
            StepInput(load=load[0], omega=omega[0], h_static=_static_at(h_static, 0)), *cold,
            startup=True,
        )
        sols, _, _ = _march(solver, load, omega, dt, h_static, 0, n, steady.h, None, settings,
                            cold, progress, first_guess=steady)
        return _collect(sols, dt, h_start=steady.h, steps_solved=n)
    h_start = previous.h[-1]
    sols, joined, gap = _march(solver, load, omega, dt, h_static, 0, n, h_start, previous,
                               settings, cold, progress, join=join)
    if joined is not None:
        return _splice(_collect(sols, dt), previous, joined, h_start, gap)
    return _collect(sols, dt, h_start=h_start, steps_solved=n)


def _march(solver: EHLSolver, load, omega, dt: float, h_static: np.ndarray, k0: int, k1: int,
           h_in: np.ndarray, warm, settings: CycleSettings, cold: tuple[float, float],
           progress: Callable[[int, int], None] | None = None, join: float | None = None,
           first_guess: StepSolution | None = None):
    """Steps ``k0..k1−1`` of the cycle, the squeeze term of step ``k0`` from the film ``h_in``.

    ``warm`` (``p``, ``e``, ``h`` of those steps, indexed from ``k0``) warm-starts each step
    (with the predictor, module docstring); without it each step starts from the one before
    (``first_guess`` for step ``k0``). ``h_static`` is indexed by the absolute step (one
    array for all steps, or ``(n, nθ, nφ)``). With ``join`` the march stops after the first
    step before ``k1 − 1`` whose film equals ``warm.h`` of that step within ``join`` (module
    docstring). Returns the solved steps, the index (from ``k0``) of the step it joined after
    (or None) and the junction difference."""
    n = len(load)
    sols: list[StepSolution] = []
    h_prev = h_in
    guess = first_guess
    prev_inp: StepInput | None = None
    for k in range(k0, k1):
        i = k - k0
        inp = StepInput(load=np.asarray(load[k], float), omega=np.asarray(omega[k], float),
                        h_static=_static_at(h_static, k), h_old=h_prev, dt=dt)
        if warm is not None:
            if settings.predictor and sols:
                # the correction step k−1 needed, carried to step k (module docstring)
                guess = _PrevStep(warm.p[i] + (sols[-1].p - warm.p[i - 1]),
                                  warm.e[i] + (sols[-1].e - warm.e[i - 1]))
            else:
                guess = _PrevStep(warm.p[i], warm.e[i])
            if prev_inp is None:
                prev_inp = StepInput(load=np.asarray(load[k - 1], float),
                                     omega=np.asarray(omega[k - 1], float),
                                     h_static=_static_at(h_static, (k - 1) % n), h_old=None,
                                     dt=dt)
        sol = _solve_step(solver, inp, guess, cold, settings, prev_inp, slot=k)
        sols.append(sol)
        h_prev = sol.h
        guess = sol
        prev_inp = inp
        if progress is not None:
            progress(k + 1, n)
        if join is not None and warm is not None and k < k1 - 1:
            gap = float(np.max(np.abs(sol.h - warm.h[i]) / sol.h))
            if gap <= join:
                if progress is not None:
                    progress(n, n)
                return sols, i, gap
    return sols, None, math.nan


_PER_STEP = ("p", "h", "e", "h_min", "h_central", "p_max", "load_residual", "iterations",
             "linear_iterations", "matvecs", "contact_fraction", "seconds")


def _splice(new: CycleResult, old: CycleResult, k: int, h_start: np.ndarray,
            gap: float) -> CycleResult:
    """Steps ``0..k`` of ``new`` followed by steps ``k+1..`` of ``old``; the per-step
    diagnostics (iterations, seconds) stay those of the solve that produced each step."""
    fields = {f: np.concatenate([getattr(new, f), np.asarray(getattr(old, f))[k + 1:]])
              for f in _PER_STEP}
    return CycleResult(time=old.time, dt=old.dt, h_start=h_start, joined_at=k,
                       steps_solved=k + 1, periodicity_change=gap, **fields)


class _PrevStep:
    """The (p, e) of a stored step, used as a warm start (and the film ``h`` of stored steps
    a march may join)."""

    def __init__(self, p, e, h=None):
        self.p = p
        self.e = e
        self.h = h


def _collect(sols: list[StepSolution], dt: float, **kw) -> CycleResult:
    n = len(sols)
    return CycleResult(
        time=np.arange(n) * dt, dt=dt,
        p=np.stack([s.p for s in sols]), h=np.stack([s.h for s in sols]),
        e=np.stack([s.e for s in sols]),
        h_min=np.array([s.h_min for s in sols]), h_central=np.array([s.h_central for s in sols]),
        p_max=np.array([s.p_max for s in sols]),
        load_residual=np.array([s.load_residual for s in sols]),
        iterations=np.array([s.iterations for s in sols]),
        linear_iterations=np.array([s.linear_iterations for s in sols]),
        matvecs=np.array([s.matvecs for s in sols]),
        contact_fraction=np.array([s.contact_fraction for s in sols]),
        seconds=np.array([s.seconds for s in sols]), **kw,
    )


def state_change(cyc: CycleResult) -> float:
    """``max_i |h_end,i − h_start,i| / h_start,i``: the periodicity defect of one cycle; for a
    re-run that joined the cycle before, the film difference at the junction."""
    if cyc.joined_at is not None:
        return float(cyc.periodicity_change)
    if cyc.h_start is None:
        return math.inf
    return float(np.max(np.abs(cyc.h[-1] - cyc.h_start) / cyc.h_start))


def run_periodic_cycle(
    solver: EHLSolver,
    load: np.ndarray,
    omega: np.ndarray,
    dt: float,
    h_static: np.ndarray,
    cold: tuple[float, float],
    previous: CycleResult | None = None,
    settings: CycleSettings | None = None,
    cycle_wear: Callable[[CycleResult], float] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> CycleResult:
    """Repeat :func:`run_cycle` until it is periodic (DESIGN §3.7).

    The change of a cycle is ``max_i |h_end,i − h_start,i| / h_start,i``: how far the film its
    last step ends in (the state the next cycle would start from) is from the film its first
    step started from. With ``cycle_wear``, every cycle after the first is also compared with
    the one before it on the same surfaces (``|Δ wear| / wear``). Raises
    :class:`ConvergenceError` when ``max_cycles`` are not enough.
    """
    settings = settings or CycleSettings()
    history: list[float] = []
    cur = run_cycle(solver, load, omega, dt, h_static, cold, previous, settings, progress)
    ref = None
    cycles = 1
    solved = cur.steps_solved or cur.n_steps
    while True:
        change = state_change(cur)
        if cycle_wear is not None and ref is not None:
            w0, w1 = cycle_wear(ref), cycle_wear(cur)
            change = max(change, abs(w1 - w0) / max(abs(w0), 1e-300))
        history.append(change)
        if change <= settings.periodicity_tolerance:
            break
        if cycles >= settings.max_cycles:
            raise ConvergenceError(
                f"the gait cycle did not become periodic in {cycles} cycles "
                f"(tolerance {settings.periodicity_tolerance:g})",
                history, dict(steps=len(load), dt=dt),
            )
        ref = cur
        # the re-run is on the same surfaces: it may join ``cur`` (module docstring)
        cur = run_cycle(solver, load, omega, dt, h_static, cold, cur, settings, progress,
                        join=settings.periodicity_tolerance if settings.join else None)
        cycles += 1
        solved += cur.steps_solved or cur.n_steps
    return CycleResult(**{**cur.__dict__, "cycles": cycles,
                          "periodicity_change": history[-1] if history else math.nan,
                          "history": tuple(history), "steps_solved": solved})


# --- a cycle in segments ---------------------------------------------------------------------
def segment_bounds(n: int, segments: int) -> tuple[tuple[int, int], ...]:
    """``segments`` contiguous ranges of steps ``[k0, k1)`` covering ``0..n−1``, as equal as
    the step count allows."""
    if isinstance(segments, bool) or not isinstance(segments, int | np.integer) or not (
            1 <= segments <= n):
        raise ValueError(f"segments = {segments!r}: must be an integer from 1 to the "
                         f"{n} steps of the cycle")
    cuts = [(s * n) // segments for s in range(segments + 1)]
    return tuple((cuts[s], cuts[s + 1]) for s in range(segments))


class _Window:
    """Per-step static films of steps ``k0 − 1 .. k1 − 1`` (the step before a segment and the
    segment's own), indexed by the absolute step: what a segment's march reads of
    ``h_static`` (its own steps, and the step before for a sub-stepped first step)."""

    ndim = 3

    def __init__(self, data: np.ndarray, n: int, k0: int):
        self.data, self.n, self.k0 = data, n, k0

    @classmethod
    def of(cls, h_static: np.ndarray, k0: int, k1: int) -> _Window:
        """The window of steps ``k0 − 1 .. k1 − 1`` of a whole cycle's ``(n, nθ, nφ)``."""
        n = len(h_static)
        return cls(np.ascontiguousarray(h_static[[(k0 - 1) % n, *range(k0, k1)]]), n, k0)

    def __getitem__(self, k: int) -> np.ndarray:
        return self.data[(k - self.k0 + 1) % self.n]


@dataclass(frozen=True, eq=False)
class SegmentTask:
    """One march of :func:`run_segment`: steps ``k0..k1−1``, the squeeze term of step ``k0``
    from the film ``h_in``, each step warm-started from ``warm_p``/``warm_e`` (the same
    steps of an earlier solution, indexed from ``k0``); with ``join``, ``warm_h`` is the film
    of a solution on the same surfaces that the march may join (module docstring).
    ``h_static``: one array for all steps, or the steps ``k0 − 1 .. k1 − 1`` (``(k1 − k0 + 1,
    nθ, nφ)``)."""

    k0: int
    k1: int
    h_in: np.ndarray
    warm_p: np.ndarray
    warm_e: np.ndarray
    warm_h: np.ndarray
    h_static: np.ndarray
    join: float | None = None

    @classmethod
    def of(cls, k0: int, k1: int, h_in: np.ndarray, warm: CycleResult | _PrevStep,
           h_static: np.ndarray, join: float | None = None, local: bool = False):
        """The task of steps ``k0..k1−1`` from a whole-cycle ``warm`` (``local``: ``warm`` is
        already the segment's own) and the whole-cycle ``h_static``."""
        sl = slice(None) if local else slice(k0, k1)
        hs = h_static if h_static.ndim == 2 else _Window.of(h_static, k0, k1).data
        return cls(k0, k1, h_in, np.asarray(warm.p)[sl], np.asarray(warm.e)[sl],
                   np.asarray(warm.h)[sl], hs, join)


@dataclass(frozen=True, eq=False)
class SegmentRun:
    """What :func:`run_segment` solved: the steps (a :class:`CycleResult` of them, from
    ``k0``), the step (from ``k0``) it joined the warm solution after, and the junction
    difference."""

    steps: CycleResult
    joined_at: int | None
    gap: float


def run_segment(solver: EHLSolver, load: np.ndarray, omega: np.ndarray, dt: float,
                cold: tuple[float, float], settings: CycleSettings,
                task: SegmentTask) -> SegmentRun:
    """March one segment of a cycle (:class:`SegmentTask`); a pure function of the task and
    of the solver's preconditioners for the segment's instants (``slot = k``)."""
    hs = task.h_static
    if hs.ndim == 3:
        hs = _Window(hs, len(load), task.k0)
    # no preconditioner chained from whatever this solver marched before (it matters only
    # without per-instant preconditioners, SolverSettings.step_preconditioners = False)
    solver.forget_chained()
    warm = _PrevStep(task.warm_p, task.warm_e, task.warm_h)
    sols, joined, gap = _march(solver, load, omega, dt, hs, task.k0, task.k1, task.h_in, warm,
                               settings, cold, join=task.join)
    return SegmentRun(_collect(sols, dt), joined, gap)


def run_segmented_cycle(
    execute: Callable[[list[SegmentTask]], list[SegmentRun]],
    n: int,
    dt: float,
    h_static: np.ndarray,
    previous: CycleResult,
    settings: CycleSettings | None = None,
    segments: int = 2,
) -> CycleResult:
    """:func:`run_periodic_cycle` from a previous cycle, the cycle cut into ``segments``
    ranges of steps that are marched independently of each other, each from its own start
    film, so that ``execute`` may march them at the same time (one process per segment:
    :mod:`hipwear.workers`); ``execute(tasks)`` returns :func:`run_segment` of each task.

    A segment starts (squeeze term of its first step) from the film of the step before it in
    ``previous``, and each step from the same instant of ``previous`` (the warm start of every
    later cycle, DESIGN §3.7). Then, as for a whole cycle, the state each segment ends in is
    compared with the one its successor started from (the last segment's successor is the
    first: the cycle is periodic), ``max_i |h_end,i − h_start,i| / h_start,i``; a segment
    whose start is off by more than the tolerance is re-run from its predecessor's end, and
    that re-run joins the segment's last solution as soon as a step's film equals it within
    the tolerance (module docstring), keeping its end. The cycle is periodic when no start is
    off by more than the tolerance; its change is the largest start difference or junction
    difference. With one segment this is :func:`run_periodic_cycle` step for step
    (``tests/test_cycle.py``). Every re-run is on the same surfaces, so the contraction
    argument of the module docstring holds at each junction: the result differs from a
    sequential march by about the tolerance. ``cycles`` counts rounds (the segments marched
    together), ``steps_solved`` all steps solved in all segments.
    """
    settings = settings or CycleSettings()
    tol = settings.periodicity_tolerance
    bounds = segment_bounds(n, segments)
    S = len(bounds)
    h_in = [np.asarray(previous.h[k0 - 1]) for k0, _ in bounds]
    runs = execute([SegmentTask.of(k0, k1, h_in[s], previous, h_static)
                    for s, (k0, k1) in enumerate(bounds)])
    res = [r.steps for r in runs]
    gaps: list[float | None] = [None] * S
    solved = sum(r.steps.n_steps for r in runs)
    history: list[float] = []
    rounds = 1
    while True:
        off = [float(np.max(np.abs(res[s - 1].h[-1] - h_in[s]) / h_in[s])) for s in range(S)]
        change = max(max(o, g if g is not None else 0.0) for o, g in zip(off, gaps))
        history.append(change)
        if change <= tol:
            break
        if rounds >= settings.max_cycles:
            how = f"{rounds} cycles" if S == 1 else f"{rounds} rounds of its {S} segments"
            raise ConvergenceError(
                f"the gait cycle did not become periodic in {how} (tolerance {tol:g})",
                history, dict(steps=n, dt=dt, segments=S))
        redo = [s for s in range(S) if off[s] > tol]
        for s in redo:
            h_in[s] = res[s - 1].h[-1]
        runs = execute([SegmentTask.of(*bounds[s], h_in[s], res[s], h_static,
                                       join=tol if settings.join else None, local=True)
                        for s in redo])
        for s, r in zip(redo, runs):
            solved += r.steps.n_steps
            if r.joined_at is not None:
                res[s] = _splice(r.steps, res[s], r.joined_at, h_in[s], r.gap)
                gaps[s] = r.gap
            else:
                res[s] = r.steps
                gaps[s] = None
        rounds += 1
    fields = {f: np.concatenate([np.asarray(getattr(r, f)) for r in res]) for f in _PER_STEP}
    return CycleResult(time=np.arange(n) * dt, dt=dt, h_start=h_in[0], cycles=rounds,
                       periodicity_change=history[-1], history=tuple(history),
                       steps_solved=solved, **fields)
