"""The wear-evolution loop (DESIGN §1, §3.8), with atomic checkpoints and resume.

For each update ``k`` (Eq. 10):

1. the head's accumulated wear is seen by the cup mesh through ``Q(t_j)`` at every step ``j``,
   giving the film's static part ``c + f_cup + w_cup + w_head(Q(t_j)ᵀ n)`` per step (Eq. 16);
2. a periodic transient cycle is solved, warm-started from the previous update's cycle
   (lubricated mode; while the joint runs in, from the last cycle moved by the wear's change
   of the static film and by the change of the update's own periodic cycle on the halved
   mesh, :func:`coarse_worn_cycle`), or a dry elastic contact at every step (dry Archard
   mode);
3. its wear (Eq. 6–9) on the cup and head meshes is multiplied by the cycles of the update and
   added to both surfaces (Eq. 10); volumes come from the exact cell areas (Eq. 11–12).

The loop is pure: it takes and returns :class:`SimulationState` objects and calls
``on_update(state)`` after every update, which is where the caller checkpoints. Results depend
on ``k_w × cycles`` only (for the lubricated law): the state records both.

Preconditioners across updates: the solver keeps one factorised preconditioner per instant of
the cycle (``SolverSettings.step_preconditioners``) and refreshes one where GMRES needs more
than ``refresh_after`` iterations with it, or more than ``refresh_growth`` × the iterations per
decade of its first solve (it has aged: the surfaces moved on since it was made; session 9).
They are carried from one update to the next
(the surfaces move by one update's wear, nanometres): measured on the paper's numerics at 128²,
a later update took 11.8 s with them against 23.3 s with 107 fresh factorisations, with fewer
deformation evaluations (1 662 against 1 757; NOTES.md, session 8). The matrices they were
factorised from are part of the state (``SimulationState.preconditioners``) and of the
checkpoint, so ``step`` is a function of its state alone: given a state this process did not
just produce (a resumed run, a benchmark repeating an update), it refactorises them first
(SuperLU is deterministic), and a run resumed from a checkpoint repeats the uninterrupted run
exactly. ``Simulation(model, keep_preconditioners=False)`` factorises afresh at every update
(the behaviour up to session 7).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import wear as wear_mod
from .config import override_scenario
from .grid import bilinear_weights, restrict
from .lubrication.cycle import (
    CycleResult,
    run_periodic_cycle,
    run_segment,
    run_segmented_cycle,
    segment_bounds,
)
from .lubrication.ehl import ConvergenceError, StepInput
from .model import Model, build_model, cycle_settings
from .results import atomic_write, load_peaks, ml_section
from .workers import SegmentPool

__all__ = [
    "SimulationState",
    "Simulation",
    "save_checkpoint",
    "load_checkpoint",
    "CheckpointError",
    "UpdateTooDeepError",
    "first_cycle",
    "coarse_worn_cycle",
]


# the coarsest mesh (cells per direction) a first update's coarse-to-fine start goes down to
COARSE_START = 48
# a wear update starts from a cycle on the halved mesh (coarse_worn_cycle) when the start
# extrapolated for the update before was at least this far from its periodic film (the
# record "start_error"), and so does the second update (the first on worn surfaces) ...
PRECYCLE_ERROR = 1.0
# ... where the halved mesh has at least this many cells per direction (the paper's 256²:
# 1.95x on a running-in update, session 26; 128² since session 31, when the fine start became
# the last fine cycle corrected by the halved mesh's change, not the halved mesh's cycle
# itself, which at 64² is too far from the 128² one to gain; NOTES.md); its own cycle may
# start from coarser ones (down to COARSE_START)
PRECYCLE_COARSEST = 64
# the pre-cycle corrects the last fine cycle by the halved mesh's change where the halved mesh
# has fewer cells per direction than this (128²), and is the start itself from there on
# (256²): measured over running-in updates 2–5 at 256², the corrected start solved 24 % more
# deformations and 75 % more factorisations than the 128² cycle itself (session 31)
CORRECTED_BELOW = 128
# the Newton pressure tolerance of the corrected starts' halved-mesh cycles (the scenario's
# where that is looser): a start only needs to be near, and at 1e-4 a 64² running-in cycle
# took 1.8 against 4.5 s with films within 1.4e-2 of the 1e-6 one, against the coarse mesh's
# own difference from the fine one of 0.3–0.9 in the cells that matter (session 31)
PRECYCLE_PRESSURE_TOLERANCE = 1e-4


class UpdateTooDeepError(ConvergenceError):
    """One wear update wore deeper than the radial clearance (:meth:`Simulation.step`): the
    numerics' update interval, not a solver residual, so no residual history is printed."""

    def __init__(self, message: str, history=(), inputs: dict | None = None):
        RuntimeError.__init__(self, message)
        self.message = message
        self.history = list(history)
        self.inputs = dict(inputs or {})


class CheckpointError(ValueError):
    """A checkpoint that cannot be used (missing, corrupt, or of another scenario);
    ``damaged``: the file itself cannot be read as a checkpoint."""

    def __init__(self, message: str, damaged: bool = False):
        super().__init__(message)
        self.damaged = damaged

    def __reduce__(self):
        return (type(self), (str(self), self.damaged))


@dataclass(frozen=True, eq=False)
class SimulationState:
    """Where a wear simulation stands after ``updates_done`` updates."""

    updates_done: int
    cycles_done: int
    w_cup: np.ndarray  # (nθ, nφ) m, accumulated linear wear of the cup (cup mesh)
    w_head: np.ndarray  # (nθ_h, nφ_h) m, of the head (head mesh)
    records: tuple = ()  # one dict of scalars per update
    maps_cup: tuple = ()  # wear map of the cup after each stored update (float64)
    maps_head: tuple = ()
    map_updates: tuple = ()  # which updates the maps belong to
    warm_p: np.ndarray | None = None  # last cycle's per-step pressure (warm start)
    warm_e: np.ndarray | None = None
    warm_h: np.ndarray | None = None
    # the same of the update before: the warm start is extrapolated from the two (see
    # Simulation._lubricated_cycle)
    warm_prev_p: np.ndarray | None = None
    warm_prev_e: np.ndarray | None = None
    warm_prev_h: np.ndarray | None = None
    # the halved mesh's periodic cycle on the surfaces of warm_* (the first update's coarse
    # start or a pre-cycle's, coarse_worn_cycle), per step; None where that update had none
    coarse_p: np.ndarray | None = None
    coarse_e: np.ndarray | None = None
    coarse_h: np.ndarray | None = None
    # the wear of cup and head that warm_* were solved on (kept with coarse_*: Δh_static)
    warm_w_cup: np.ndarray | None = None
    warm_w_head: np.ndarray | None = None
    first_cycle: dict | None = None  # per-step wear and section means of the first cycle
    last_cycle: dict | None = None
    seconds: float = 0.0
    # the matrices of the solver's per-instant preconditioners after this update, by slot
    # (EHLSolver.stored_preconditioners; module docstring); None: none carried
    preconditioners: dict | None = None

    @property
    def finished(self) -> bool:
        return bool(self.records) and self.records[-1].get("final", False)


def _cycle_summary(model: Model, cyc: CycleResult | None, cw: wear_mod.CycleWear,
                   p: np.ndarray, h: np.ndarray | None) -> dict:
    grid = model.grid
    out = {
        "time": np.asarray(model.samples.time, float),
        "cup_step_volume": np.asarray(cw.cup_step_volume, float),
        "head_step_volume": np.asarray(cw.head_step_volume, float),
        "ml_pressure_mean": ml_section(grid, p.mean(axis=0)),
    }
    if h is not None:
        out["ml_film_mean"] = ml_section(grid, h.mean(axis=0))
        out["h_min"] = np.asarray(h.reshape(len(h), -1).min(axis=1), float)
    out["p_max"] = np.asarray(p.reshape(len(p), -1).max(axis=1), float)
    # fields at the two load peaks (the paper's Fig. 8)
    peaks = np.array(load_peaks(model.samples.load), dtype=int)
    out["peak_steps"] = peaks
    out["peak_pressure"] = np.asarray(p[peaks], float)
    if h is not None:
        out["peak_film"] = np.asarray(h[peaks], float)
    return out


class Simulation:
    """The wear evolution of one scenario (``Simulation(model).run()``)."""

    def __init__(self, model: Model, map_every: int = 1, keep_preconditioners: bool = True,
                 coarse_start: int = COARSE_START, processes: bool = False,
                 precycle_error: float = PRECYCLE_ERROR,
                 precycle_coarsest: int = PRECYCLE_COARSEST):
        self.model = model
        sc = model.scenario
        # the ranges of steps a wear update's cycle is marched in (run_segmented_cycle), and
        # whether segments 1.. run in processes of their own (hipwear.workers; the same result)
        self.bounds = segment_bounds(model.samples.n_steps, sc.numerics.segments)
        # (a daemonic process, such as a multiprocessing pool's worker, may not start any)
        self.processes = (bool(processes) and len(self.bounds) > 1
                          and not multiprocessing.current_process().daemon)
        self._pool = None
        self._pool_live = None  # the preconditioners the pool's processes were given
        self.map_every = max(1, int(map_every))
        self.keep_preconditioners = bool(keep_preconditioners)
        # the coarsest mesh (cells per direction) of the first update's coarse-to-fine start;
        # 0: none (see coarse_start_cycle)
        self.coarse_start = int(coarse_start)
        # the start error (record "start_error") from which a wear update starts from a cycle
        # on the halved mesh (coarse_worn_cycle), and the fewest cells per direction of that
        # mesh (coarse_start = 0: never)
        self.precycle_error = float(precycle_error)
        self.precycle_coarsest = int(precycle_coarsest)
        self._coarse_models: dict = {}  # the halved meshes' models, built once
        self._live = None  # the preconditioners of the state this process last produced
        self.schedule = tuple(int(c) for c in sc.numerics.update_cycles)
        w = sc.wear
        if w.mode == "dry":
            self.law = wear_mod.ArchardLaw(w.dry_wear_coefficient, w.dry_running_in_coefficient,
                                           w.dry_running_in_cycles)
        else:
            self.law = wear_mod.WearLaw(w.wear_coefficient, w.exponent, w.roughness,
                                        w.lambda_cutoff)
        rot = np.asarray(model.samples.rotation)
        self.head_sampler = wear_mod.HeadSampler.build(model.grid, model.head, rot)
        self.cup_sampler = wear_mod.CupSampler.build(model.grid, model.head, rot)

    # --- state -------------------------------------------------------------------------------
    def initial_state(self) -> SimulationState:
        return SimulationState(0, 0, np.zeros(self.model.grid.shape),
                               np.zeros(self.model.head.shape))

    @property
    def n_updates(self) -> int:
        return len(self.schedule)

    def h_static(self, state: SimulationState) -> np.ndarray:
        """The film's static part at every step, (n, nθ, nφ) (Eq. 16 without e and δ)."""
        seen = self.cup_sampler.seen(state.w_head)
        return self.model.h_static(state.w_cup)[None, :, :] + seen

    # --- warm starts -------------------------------------------------------------------------
    def _warm_start(self, state: SimulationState) -> _WarmCycle | None:
        """The cycle a wear update starts from: the last one, extrapolated (below)."""
        if state.warm_p is None:
            return None
        prev = _WarmCycle(state.warm_p, state.warm_e, state.warm_h)
        k = state.updates_done
        if state.warm_prev_p is not None and k >= 2:
            # the surfaces change by about the same from update to update: extrapolate the
            # last two cycles' per-step solutions linearly in the worn cycles, so that the
            # first cycle starts near its periodic state (its start film is the squeeze
            # term's state; one cycle fewer per update where it passes the test)
            r = self.schedule[k - 1] / self.schedule[k - 2]
            prev = _WarmCycle(
                np.maximum(state.warm_p + r * (state.warm_p - state.warm_prev_p), 0.0),
                state.warm_e + r * (state.warm_e - state.warm_prev_e),
                np.maximum(state.warm_h + r * (state.warm_h - state.warm_prev_h),
                           0.5 * state.warm_h))
        return prev

    def precycle_due(self, state: SimulationState) -> bool:
        """Whether the update after ``state`` starts from a cycle on the halved mesh
        (:func:`coarse_worn_cycle`): the first update on worn surfaces (its start is the
        unworn cycle), and an update after one whose extrapolated start was at least
        ``precycle_error`` from its periodic film (running in), where the halved mesh has at
        least ``precycle_coarsest`` cells per direction. A function of the state."""
        if (self.coarse_start <= 0 or state.warm_p is None or not state.records
                or not _halvable(self.model, max(self.precycle_coarsest, self.coarse_start))):
            return False
        if state.updates_done == 1:
            return True
        return bool(state.records[-1].get("start_error", 0.0) >= self.precycle_error)

    def _coarse_model(self, model: Model) -> Model:
        """:func:`halved_model` of ``model``, built once per mesh."""
        shape = model.grid.shape
        if shape not in self._coarse_models:
            self._coarse_models[shape] = halved_model(model)
        return self._coarse_models[shape]

    # --- one update --------------------------------------------------------------------------
    def _lubricated_cycle(self, state: SimulationState, h_static: np.ndarray):
        m = self.model
        s = m.samples
        prev = self._warm_start(state)
        settings = cycle_settings(m.scenario)
        info = {}
        if prev is None:
            # the first update: from the periodic cycle of a coarser mesh where there is one
            # (first_cycle), else from a cold steady solve and a start-up march; that coarse
            # cycle is kept as the reference of the second update's start (coarse_worn_cycle)
            try:
                start = coarse_start_cycle(m, self.coarse_start)
            except ConvergenceError:
                start = None
            cyc = first_cycle(m, h_static, settings, self.coarse_start, start=start)
            info["coarse"] = start.coarse if start is not None and self._corrects else None
        else:
            start, coarse_steps = prev, 0
            info["coarse"] = None
            if self.precycle_due(state):
                pre = coarse_worn_cycle(m, h_static, prev, self.coarse_start,
                                        self._coarse_model, *self._reference(state))
                if pre is not None:
                    start, coarse_steps = pre
                    info["coarse"] = start.coarse if self._corrects else None
            # in segments (one segment: run_periodic_cycle step for step), segments 1.. in
            # their processes where there are some
            def local(task):
                return run_segment(m.solver, s.load, s.omega, s.dt, m.cold, settings, task)

            if self._pool is not None:
                def execute(tasks):
                    return self._pool.execute(tasks, local)
            else:
                def execute(tasks):
                    return [local(t) for t in tasks]
            cyc = run_segmented_cycle(execute, s.n_steps, s.dt, h_static, start, settings,
                                      len(self.bounds))
            # how far the extrapolated start films of the segments were from the periodic
            # ones (what decides the next update's pre-cycle)
            at = [k0 - 1 for k0, _ in self.bounds]
            info.update(
                start_error=float(np.max(np.abs(cyc.h[at] - prev.h[at]) / prev.h[at])),
                coarse_steps=int(coarse_steps))
        return cyc, cyc.p, cyc.h, info

    @property
    def _corrects(self) -> bool:
        """Whether a pre-cycle corrects the last cycle (the halved mesh under
        ``CORRECTED_BELOW`` cells per direction), so that the halved mesh's cycles are kept."""
        return min(self.model.grid.shape) // 2 < CORRECTED_BELOW

    def _reference(self, state: SimulationState) -> tuple:
        """What a pre-cycle's start is corrected from (:func:`coarse_worn_cycle`): the last
        cycle with the halved mesh's cycle on the same surfaces, and those surfaces' static
        film; ``(None, None)`` where the state has no such coarse cycle or the mesh is too
        fine for a corrected start (``CORRECTED_BELOW``)."""
        if state.coarse_h is None or state.warm_w_cup is None or not self._corrects:
            return None, None
        ref = _WarmCycle(state.warm_p, state.warm_e, state.warm_h,
                         coarse=_WarmCycle(state.coarse_p, state.coarse_e, state.coarse_h))
        then = replace(state, w_cup=state.warm_w_cup, w_head=state.warm_w_head)
        return ref, self.h_static(then)

    @property
    def _carrying(self) -> bool:
        """Whether the per-instant preconditioners go from one update to the next."""
        return self.keep_preconditioners and self.model.solver.settings.step_preconditioners

    def prepare(self, state: SimulationState) -> None:
        """Put the solver's per-instant preconditioners in the state ``state`` carries (module
        docstring): nothing to do for the state this process just produced; otherwise the
        stored matrices are factorised (or the store cleared). Called by :meth:`step`; a
        benchmark calls it first to keep those factorisations out of its timing."""
        solver = self.model.solver
        lubricated = not isinstance(self.law, wear_mod.ArchardLaw)
        if self.processes and self._pool is None and lubricated and state.warm_p is not None:
            # a lubricated update after the first: the segments' processes (hipwear.workers)
            # with this solver's settings, which may differ from the scenario's (a benchmark's
            # variant): the segments' answer must not depend on where they are marched
            self._pool = SegmentPool(self.model.scenario, self.bounds,
                                     self.model.solver.settings)
            self._pool_live = None
        if not self._carrying:
            solver.reset()
            self._live = None
            if self._pool is not None:
                self._pool.restore({})
                self._pool_live = None
            return
        stored = state.preconditioners or {}
        if self._pool is not None:
            # this process keeps the preconditioners of segment 0's instants only
            own = self._pool.slots(0)
            if state.preconditioners is None or state.preconditioners is not self._pool_live:
                self._pool.restore(stored)  # the processes factorise theirs meanwhile
                self._pool_live = state.preconditioners
            else:
                self._pool.trim()
            if state.preconditioners is not None and state.preconditioners is self._live:
                solver.keep_slots(own)
                solver.trim_memory()
            else:
                solver.restore({k: v for k, v in stored.items() if k in own})
                self._live = state.preconditioners
            return
        if state.preconditioners is not None and state.preconditioners is self._live:
            solver.trim_memory()  # what the last update's refreshes freed (NOTES.md)
            return
        solver.restore(stored)
        self._live = state.preconditioners

    def _dry_cycle(self, state: SimulationState, h_static: np.ndarray):
        """Dry elastic contact at every step (the Archard baseline), by the active-set solve,
        each step started from the contact set of the step before."""
        m = self.model
        s = m.samples
        sols = []
        guess = None
        for k in range(s.n_steps):
            inp = StepInput(load=np.asarray(s.load[k], float), omega=np.zeros(3),
                            h_static=h_static[k])
            try:
                sol = m.solver.solve_dry(inp, None if guess is None else guess.p,
                                         None if guess is None else guess.e)
            except ConvergenceError:
                # the active set can alternate on coarse meshes: semismooth Newton instead
                sol = None
                if guess is not None:
                    scale = float(np.linalg.norm(s.load[k])
                                  / max(np.linalg.norm(s.load[k - 1]), 1e-300))
                    try:
                        sol = m.solver.solve(inp, guess.p * scale, guess.e, dry=True)
                    except ConvergenceError:
                        sol = None
                if sol is None:
                    p0, e0 = m.solver.initial_guess(inp, *m.cold)
                    sol = m.solver.solve(inp, p0, e0, dry=True, reuse_preconditioner=False)
            sols.append(sol)
            guess = sol
        p = np.stack([x.p for x in sols])
        e = np.stack([x.e for x in sols])
        return _DryCycle(p, e, np.array([x.load_residual for x in sols])), p, None

    def step(self, state: SimulationState) -> SimulationState:
        """Run update ``state.updates_done`` and return the new state: one periodic cycle,
        its wear (Eq. 6, 9) times the update's cycles added to both surfaces (Eq. 10), the
        volumes (Eq. 11–12)."""
        t0 = time.perf_counter()
        k = state.updates_done
        if k >= self.n_updates:
            raise ValueError(f"simulation: all {self.n_updates} updates are done")
        m = self.model
        n_cycles = self.schedule[k]
        h_static = self.h_static(state)
        dry = isinstance(self.law, wear_mod.ArchardLaw)
        # the solver's preconditioners as the state carries them (a dry state carries none:
        # its fall-back solves then start from none, as a resumed run would)
        self.prepare(state)
        try:
            if dry:
                cyc, p, h = self._dry_cycle(state, h_static)
                info = {}
            else:
                cyc, p, h, info = self._lubricated_cycle(state, h_static)
        except ConvergenceError as exc:
            self._live = self._pool_live = None
            # which update failed (the progress bar still shows the last finished one)
            raise ConvergenceError(
                f"update {k + 1} of {self.n_updates} (after {state.cycles_done} cycles): "
                f"{exc.message}", exc.history, exc.inputs) from exc
        except BaseException:
            # the preconditioners have moved on from the state's: a retry refactorises them
            self._live = self._pool_live = None
            raise
        coarse = info.pop("coarse", None)
        cw = wear_mod.cycle_wear(self.law, m.grid, self.head_sampler, p, h, m.samples.omega,
                                 m.samples.dt, cycles_done=state.cycles_done)
        if dry and self.law.running_in_cycles:
            # the update may straddle the end of running-in: split its cycles by coefficient
            factor = self.law.coefficient_cycles(state.cycles_done, n_cycles) / (
                self.law.coefficient_at(state.cycles_done) * n_cycles)
        else:
            factor = 1.0
        w_cup, w_head = wear_mod.apply_update(state.w_cup, state.w_head, cw, n_cycles * factor)
        self._check_update_depth(k, n_cycles, float((w_cup - state.w_cup).max()),
                                 float((w_head - state.w_head).max()))
        cup_v = wear_mod.volume(m.grid, w_cup)
        head_v = wear_mod.volume(m.head, w_head)
        rec = {
            "update": k,
            "cycles_start": state.cycles_done,
            "cycles_end": state.cycles_done + n_cycles,
            "update_cycles": n_cycles,
            "cup_rate": cw.cup_volume * factor,  # m³ per cycle
            "head_rate": cw.head_volume * factor,
            "cup_volume": cup_v,
            "head_volume": head_v,
            "cup_max_depth": float(w_cup.max()),
            "head_max_depth": float(w_head.max()),
            "p_max": float(p.max()),
            "seconds": 0.0,
            "final": k + 1 == self.n_updates,
        }
        if h is not None:
            rec.update({
                **wear_mod.film_statistics(self.law, m.grid, p, h),
                "cycles_to_periodic": int(cyc.cycles),
                # steps solved over those cycles (a re-run that joins the cycle before
                # solves only its first steps; lubrication.cycle)
                "steps_solved": int(cyc.steps_solved),
                "iterations": int(np.sum(cyc.iterations)),
                **info,
            })
        summary = _cycle_summary(m, cyc, cw, p, h)
        maps_cup, maps_head, map_updates = state.maps_cup, state.maps_head, state.map_updates
        if (k + 1) % self.map_every == 0 or rec["final"]:
            maps_cup += (w_cup.copy(),)
            maps_head += (w_head.copy(),)
            map_updates += (k + 1,)
        warm = dict(warm_p=cyc.p, warm_e=cyc.e, warm_h=getattr(cyc, "h", None),
                    warm_prev_p=state.warm_p, warm_prev_e=state.warm_e,
                    warm_prev_h=state.warm_h,
                    warm_w_cup=None if coarse is None else state.w_cup,
                    warm_w_head=None if coarse is None else state.w_head,
                    coarse_p=None if coarse is None else coarse.p,
                    coarse_e=None if coarse is None else coarse.e,
                    coarse_h=None if coarse is None else coarse.h)
        pre = None
        if self._carrying and not dry and not rec["final"]:
            # (a finished run's checkpoint carries none: no update follows it)
            pre = m.solver.stored_preconditioners()
            if self._pool is not None:
                # the processes' instants: as they were given them, and what they changed
                own = self._pool.slots(0)
                pre = {**{k: v for k, v in (state.preconditioners or {}).items()
                          if k not in own}, **self._pool.changed(), **pre}
                pre = dict(sorted(pre.items()))
                self._pool_live = pre
        self._live = pre
        seconds = time.perf_counter() - t0
        rec["seconds"] = seconds
        return replace(
            state, updates_done=k + 1, cycles_done=state.cycles_done + n_cycles,
            w_cup=w_cup, w_head=w_head, records=state.records + (rec,),
            maps_cup=maps_cup, maps_head=maps_head, map_updates=map_updates,
            first_cycle=state.first_cycle if state.first_cycle is not None else summary,
            last_cycle=summary, seconds=state.seconds + seconds, preconditioners=pre, **warm,
        )

    def _check_update_depth(self, k: int, n_cycles: int, cup: float, head: float) -> None:
        """One update's wear (Eq. 10) must change the surfaces by much less than the gap the
        film lives in, or the next cycle's geometry is not the one that wore: an update that
        wears deeper than the radial clearance is an error (before its state is kept), not
        a result. Seen with a long update interval on a coarse mesh, and with a roughness so
        large that (R_a/h)^a on the boundary film wears metres (session 44)."""
        c = self.model.clearance
        deepest = max(cup, head)
        if c > 0 and deepest > c:
            where = "cup" if cup >= head else "head"
            raise UpdateTooDeepError(
                f"update {k + 1} of {self.n_updates}: its {n_cycles} cycles wear the {where} "
                f"{deepest * 1e6:.4g} µm deep, more than the radial clearance "
                f"({c * 1e6:.4g} µm); one update must change the surfaces by much less than "
                f"the gap: give fewer numerics.cycles_per_update (and check wear.roughness "
                f"and wear.wear_coefficient)", [deepest / c],
                dict(update=k + 1, update_cycles=n_cycles))

    def run(self, state: SimulationState | None = None,
            on_update: Callable[[SimulationState], None] | None = None) -> SimulationState:
        """Run (or continue) to the total cycles; the segments' processes end with it."""
        state = state or self.initial_state()
        try:
            while state.updates_done < self.n_updates:
                state = self.step(state)
                if on_update is not None:
                    on_update(state)
        finally:
            self.close()
        return state

    def worker_counts(self) -> dict:
        """Deformation evaluations and factorisations in the segments' processes so far
        (instrumentation for the benchmarks; zeros without processes)."""
        if self._pool is None:
            return dict(deformations=0, factorizations=0, local_factorizations=0)
        return self._pool.counts()

    def close(self) -> None:
        """End the segments' processes (a later update starts them again)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None
            self._pool_live = None


def _halvable(model: Model, coarsest: int) -> bool:
    """Whether the mesh of ``model`` halves to one of at least ``coarsest`` cells per
    direction (both counts even)."""
    nt, nph = model.grid.shape
    return coarsest > 0 and not nt % 2 and not nph % 2 and min(nt, nph) // 2 >= coarsest


def halved_model(model: Model) -> Model:
    """The model of ``model``'s scenario on the mesh halved in both directions."""
    nt, nph = model.grid.shape
    return build_model(override_scenario(model.scenario, {"numerics.n_theta": nt // 2,
                                                          "numerics.n_phi": nph // 2}))


def _coarse_settings(model: Model):
    """A coarse start's cycle settings: the scenario's, periodic to 1e-2 at most (its
    discretisation error, several per cent against the fine mesh, makes a tighter one
    pointless)."""
    base = cycle_settings(model.scenario)
    return replace(base, periodicity_tolerance=max(base.periodicity_tolerance, 1e-2))


def _prolongation(coarse: Model, model: Model) -> Callable[[np.ndarray], np.ndarray]:
    """Bilinear interpolation from the mesh of ``coarse`` to that of ``model`` of per-step
    fields ``(n, nθ_c, nφ_c)``, the weights computed once."""
    th, ph = model.grid.mesh()
    index, weight, _ = bilinear_weights(coarse.grid, th, ph)

    def fine(f):
        return np.stack([np.sum(weight * np.asarray(x, float).ravel()[index],
                                axis=0).reshape(th.shape) for x in f])

    return fine


def _kept(cyc) -> _WarmCycle:
    """The per-step (p, e, h) of a cycle as a warm start (what a start keeps as ``coarse``)."""
    return _WarmCycle(np.asarray(cyc.p), np.array(cyc.e, float), np.asarray(cyc.h))


def _to_fine(coarse: Model, model: Model, cyc) -> _WarmCycle:
    """A coarse cycle interpolated bilinearly to the mesh of ``model`` (p, h per step; e as
    it is), keeping the coarse cycle itself (``coarse``)."""
    fine = _prolongation(coarse, model)
    kept = _kept(cyc)
    return _WarmCycle(fine(kept.p), kept.e, fine(kept.h), coarse=kept)


def _corrected_start(coarse: Model, model: Model, reference: _WarmCycle, dh_static: np.ndarray,
                     cyc) -> _WarmCycle:
    """The start of a pre-cycled wear update on the mesh of ``model``: the cycle
    ``reference`` of the update before (with ``reference.coarse``, the halved mesh's cycle on
    the same surfaces) moved by what changed since, ``dh_static`` (the static film's change,
    per step, on this mesh) and the halved mesh's change from ``reference.coarse`` to ``cyc``:

    p = max(p_ref + I Δp_c, 0),   e = e_ref + Δe_c,
    h = max(h_ref + Δh_s + I(Δh_c − R Δh_s), h_ref / 2)

    with I the bilinear interpolation to this mesh and R the 2×2 restriction. The film's
    static part (the wear itself, sharp at the scar's edge) is taken exactly; the coarse mesh
    gives only how the rest of the film (e·n and the deflection, Eq. 16) and the pressure
    moved, and its own discretisation error, the same in both coarse cycles, cancels. The
    floor is the one of the extrapolated start (:meth:`Simulation._warm_start`). Keeps
    ``cyc`` as ``coarse``. Measured at 128² (NOTES.md, session 31): running-in updates 2–9
    solve ≈ 53 000 against 86 000 deformations from the extrapolated start, and 75 000 from
    the halved mesh's cycle itself."""
    fine = _prolongation(coarse, model)
    old, new = reference.coarse, _kept(cyc)
    dh_s = np.broadcast_to(np.asarray(dh_static, float), reference.h.shape)
    dp = fine(new.p - old.p)
    dg = fine(new.h - old.h - restrict(dh_s))
    return _WarmCycle(np.maximum(reference.p + dp, 0.0), reference.e + (new.e - old.e),
                      np.maximum(reference.h + dh_s + dg, 0.5 * reference.h), coarse=new)


def coarse_start_cycle(model: Model, coarsest: int = COARSE_START,
                       progress: Callable[[str, int, int], None] | None = None
                       ) -> _WarmCycle | None:
    """A start for the first (unworn) cycle of ``model``: the periodic cycle of the same
    scenario on the mesh halved in both directions, itself started this way while the halved
    mesh has at least ``coarsest`` cells per direction, interpolated bilinearly to this mesh
    (p, h per step; e as it is). ``None`` where the mesh is odd or halving it would go below
    ``coarsest``. Raises :class:`ConvergenceError` if the coarse cycle fails. ``progress``
    is passed on to :func:`first_cycle` of the coarse mesh.

    The fine cycle started from it is solved to the full tolerances and tested for
    periodicity as any other, so the start changes the result only within those tolerances
    (``tests/test_simulation.py``). What it saves is the cold steady solve and the start-up
    cycles on the fine mesh: the 256² cold step took 633 s (its Hertz guess is poor there and
    it went through the fall-backs) and the 256² first update 1 174–1 567 s in session 7.
    The coarse cycle is solved to a periodicity of 1e-2 at most (:func:`_coarse_settings`).
    """
    if not _halvable(model, coarsest):
        return None
    coarse = halved_model(model)
    cyc = first_cycle(coarse, settings=_coarse_settings(model), coarsest=coarsest,
                      progress=progress)
    coarse.solver.reset()
    return _to_fine(coarse, model, cyc)


def coarse_worn_cycle(model: Model, h_static: np.ndarray, previous: _WarmCycle,
                      coarsest: int = COARSE_START,
                      coarse_model: Callable[[Model], Model] | None = None,
                      reference: _WarmCycle | None = None,
                      reference_static: np.ndarray | None = None
                      ) -> tuple[_WarmCycle, int] | None:
    """A start for a wear update's cycle on worn surfaces, from the periodic cycle of the same
    update on the mesh halved in both directions, with the steps it solved (coarser meshes'
    included); the halved mesh's cycle is kept as the start's ``coarse``. ``None`` where the
    mesh is odd or halving it would go below ``coarsest``, or where the coarse cycle fails
    (:class:`ConvergenceError`; the update then starts from ``previous``).

    On the halved mesh the static film (Eq. 16 without e and δ) is the coarse model's own
    unworn one plus the worn part of ``h_static`` (cup wear and the head wear seen at each
    step) restricted by 2×2 means (:func:`grid.restrict`). With ``reference`` (the last
    cycle, whose ``coarse`` is the halved mesh's cycle on its surfaces, whose static film was
    ``reference_static``) the coarse cycle starts from ``reference.coarse`` and the start is
    ``reference`` corrected by the coarse change (:func:`_corrected_start`). Without, the
    coarse cycle starts from ``previous`` restricted, itself from the cycle of the mesh
    halved again where there is one (recursively, as :func:`coarse_start_cycle`), and the
    start is the coarse cycle interpolated bilinearly (p, h per step; e as it is). The coarse
    cycle is solved with a fresh solver (no carried preconditioners, so the update stays a
    function of its state) to a periodicity of 1e-2, as the first update's coarse start,
    and, with a reference, to a Newton pressure tolerance of ``PRECYCLE_PRESSURE_TOLERANCE``
    (or the scenario's, if looser). ``coarse_model(model)`` gives the halved mesh's model
    (:func:`halved_model` if ``None``). :class:`Simulation` passes a reference where the
    halved mesh has fewer than ``CORRECTED_BELOW`` cells per direction (128²: the 64² cycle
    is 0.3–0.9 off the fine one in the cells that matter); on finer meshes the halved mesh's
    cycle itself is the better start (256², session 31).

    Why: while the joint runs in, the wear of an update moves the periodic film far from
    the start extrapolated from the updates before (2.5–75 × the film in swing-phase cells,
    NOTES.md), and the march then needs 3–8 cycles (rounds of its segments) to forget it.
    The halved mesh's cycle itself is within its discretisation error (≈ 0.3–0.9 in those
    cells) of the fine one at 128²; corrected by its change only, the start is within
    0.1–0.5 in a few cells and 1e-2 in all but ≈ 150–650 (128², session 31). The fine
    cycle is solved and tested as any other, so the start changes the result only within
    the periodicity tolerance (``tests/test_simulation.py``).
    """
    if not _halvable(model, coarsest):
        return None
    coarse_model = coarse_model or halved_model
    coarse = coarse_model(model)
    # (h_static: per step, or one film for all steps)
    hs = coarse.h_static() + restrict(np.asarray(h_static) - model.h_static())
    steps = 0
    if reference is not None:
        start = reference.coarse
    else:
        start = _WarmCycle(restrict(previous.p), np.array(previous.e, float),
                           restrict(previous.h))
        deeper = coarse_worn_cycle(coarse, hs, start, coarsest, coarse_model)
        if deeper is not None:
            start, steps = deeper
    s = coarse.samples
    solver = coarse.solver
    own = solver.settings
    if reference is not None:
        solver.settings = replace(own, pressure_tolerance=max(own.pressure_tolerance,
                                                              PRECYCLE_PRESSURE_TOLERANCE))
    solver.reset()
    try:
        cyc = run_periodic_cycle(solver, s.load, s.omega, s.dt, hs, coarse.cold, start,
                                 _coarse_settings(model))
    except ConvergenceError:
        return None
    finally:
        solver.reset()
        solver.settings = own
    steps += int(cyc.steps_solved)
    if reference is not None:
        dh = np.asarray(h_static) - np.asarray(reference_static)
        return _corrected_start(coarse, model, reference, dh, cyc), steps
    return _to_fine(coarse, model, cyc), steps


def first_cycle(model: Model, h_static: np.ndarray | None = None, settings=None,
                coarsest: int = COARSE_START,
                progress: Callable[[str, int, int], None] | None = None,
                start: _WarmCycle | None | str = "coarse") -> CycleResult:
    """The periodic cycle on the unworn surfaces of ``model`` (``h_static``: the model's own
    by default; ``settings``: the scenario's cycle settings by default), started from
    :func:`coarse_start_cycle` where there is one and it succeeds, otherwise (or if the cycle
    from it fails) cold, from scratch (``coarsest = 0``: always cold). What a wear run's
    first update and ``hipwear cycle`` solve. ``progress(mesh, k, n)`` is told each solved
    step, ``mesh`` naming the mesh (``"128×128"``), coarse ones included. ``start``: that
    coarse start computed already (``None``: there is none), instead of ``"coarse"``."""
    s = model.samples
    h_static = model.h_static() if h_static is None else h_static
    settings = cycle_settings(model.scenario) if settings is None else settings
    label = "×".join(str(k) for k in model.grid.shape)
    on_step = None if progress is None else (lambda k, n: progress(label, k, n))
    if isinstance(start, str):
        try:
            prev = coarse_start_cycle(model, coarsest, progress)
        except ConvergenceError:
            prev = None
    else:
        prev = start
    if prev is not None:
        try:
            return run_periodic_cycle(model.solver, s.load, s.omega, s.dt, h_static,
                                      model.cold, prev, settings, progress=on_step)
        except ConvergenceError:
            model.solver.reset()
    return run_periodic_cycle(model.solver, s.load, s.omega, s.dt, h_static, model.cold, None,
                              settings, progress=on_step)


@dataclass(frozen=True, eq=False)
class _WarmCycle:
    """The per-step (p, e, h) of a previous cycle, for warm starts."""

    p: np.ndarray
    e: np.ndarray
    h: np.ndarray
    # the halved mesh's cycle this one was interpolated or corrected from (_to_fine)
    coarse: _WarmCycle | None = None
    h_min: np.ndarray = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "h_min", self.h.reshape(len(self.h), -1).min(axis=1))


@dataclass(frozen=True, eq=False)
class _DryCycle:
    p: np.ndarray
    e: np.ndarray
    load_residual: np.ndarray
    cycles: int = 1
    h: None = None


# --- checkpoints ---------------------------------------------------------------------------------
_ARRAYS = ("w_cup", "w_head", "warm_p", "warm_e", "warm_h", "warm_prev_p", "warm_prev_e",
           "warm_prev_h", "coarse_p", "coarse_e", "coarse_h", "warm_w_cup", "warm_w_head")


def save_checkpoint(state: SimulationState, path: str | Path, scenario_hash: str) -> Path:
    """Write the state atomically (temporary file + ``os.replace``): a crash mid-write leaves
    the previous checkpoint intact."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {}
    for name in _ARRAYS:
        v = getattr(state, name)
        if v is not None:
            arrays[name] = np.asarray(v)
    for i, (mc, mh) in enumerate(zip(state.maps_cup, state.maps_head)):
        arrays[f"map_cup_{i}"] = mc
        arrays[f"map_head_{i}"] = mh
    for tag in ("first_cycle", "last_cycle"):
        d = getattr(state, tag)
        if d is not None:
            for key, val in d.items():
                arrays[f"{tag}.{key}"] = np.asarray(val)
    for slot, d in (state.preconditioners or {}).items():
        for key, val in d.items():
            arrays[f"precond.{int(slot)}.{key}"] = np.asarray(val)
    meta = {
        "format": 1,
        "scenario_hash": scenario_hash,
        "updates_done": state.updates_done,
        "cycles_done": state.cycles_done,
        "records": list(state.records),
        "map_updates": list(state.map_updates),
        "seconds": state.seconds,
        "preconditioners": state.preconditioners is not None,
    }
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    return atomic_write(path, write)


def load_checkpoint(path: str | Path, scenario_hash: str | None = None) -> SimulationState:
    """Read a checkpoint written by :func:`save_checkpoint`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint '{path}': no such file")
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as exc:  # unreadable (permissions, I/O): not a traceback
        raise CheckpointError(f"checkpoint '{path}' cannot be read: {exc.strerror or exc}"
                              ) from exc
    if magic != b"PK\x03\x04":  # not a zip: np.load would take it for a pickle and say so
        raise CheckpointError(f"checkpoint '{path}' is not a checkpoint (not an .npz "
                              f"archive)", damaged=True)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(bytes(data.pop("meta")).decode())
    except Exception as exc:  # corrupt or truncated file
        raise CheckpointError(f"checkpoint '{path}' cannot be read: {exc}",
                              damaged=True) from exc
    if scenario_hash is not None and meta.get("scenario_hash") != scenario_hash:
        raise CheckpointError(
            f"checkpoint '{path}' belongs to another scenario (hash {meta.get('scenario_hash')!r},"
            f" expected {scenario_hash!r}): the scenario, or a data file it reads (a csv gait, "
            f"a measured cup map), has changed since the checkpoint was written")
    n_maps = len(meta["map_updates"])
    cycles = {}
    for tag in ("first_cycle", "last_cycle"):
        d = {k.split(".", 1)[1]: v for k, v in data.items() if k.startswith(tag + ".")}
        cycles[tag] = d or None
    pre = None
    if meta.get("preconditioners"):
        pre = {}
        for key, val in data.items():
            if key.startswith("precond."):
                _, slot, name = key.split(".", 2)
                pre.setdefault(int(slot), {})[name] = val
    return SimulationState(
        updates_done=int(meta["updates_done"]), cycles_done=int(meta["cycles_done"]),
        w_cup=data["w_cup"], w_head=data["w_head"], records=tuple(meta["records"]),
        maps_cup=tuple(data[f"map_cup_{i}"] for i in range(n_maps)),
        maps_head=tuple(data[f"map_head_{i}"] for i in range(n_maps)),
        map_updates=tuple(meta["map_updates"]),
        warm_p=data.get("warm_p"), warm_e=data.get("warm_e"), warm_h=data.get("warm_h"),
        warm_prev_p=data.get("warm_prev_p"), warm_prev_e=data.get("warm_prev_e"),
        warm_prev_h=data.get("warm_prev_h"), coarse_p=data.get("coarse_p"),
        coarse_e=data.get("coarse_e"), coarse_h=data.get("coarse_h"),
        warm_w_cup=data.get("warm_w_cup"), warm_w_head=data.get("warm_w_head"),
        first_cycle=cycles["first_cycle"], last_cycle=cycles["last_cycle"],
        seconds=float(meta.get("seconds", 0.0)), preconditioners=pre,
    )


def rates_from_records(records) -> tuple[np.ndarray, np.ndarray]:
    """(cycles at mid-update, total wear rate m³/cycle) of each update."""
    mid = np.array([0.5 * (r["cycles_start"] + r["cycles_end"]) for r in records], float)
    rate = np.array([r["cup_rate"] + r["head_rate"] for r in records], float)
    return mid, rate


def _isfinite_state(state: SimulationState) -> bool:
    return bool(np.all(np.isfinite(state.w_cup)) and np.all(np.isfinite(state.w_head))
                and all(math.isfinite(r["cup_rate"]) for r in state.records))
