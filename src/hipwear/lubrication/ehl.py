"""Coupled elastohydrodynamic step: Reynolds, elasticity, cavitation, boundary film, load balance.

One time step (or a steady state, ``dt = inf``) of DESIGN §3.1, §3.5–§3.6 is posed as a
nonlinear complementarity problem in the cell pressures ``p`` and the eccentricity ``e``:

    h = h_static − e·n + K p                      (Eq. 16–17; h_static = c + f_cup + wear)
    Φ_i = min( −s_L,i L_i(p, h),  p_i,  s_h (h_i − h_b) ) = 0     for every cell
    Σ_i p_i n_i A_i = W                            (Eq. 18–19)

``Φ_i = 0`` says: all three are non-negative and one of them is zero. ``L_i = 0`` is the
Reynolds equation (fluid region); ``p_i = 0`` with ``−L_i ≥ 0`` is cavitation (the Reynolds
condition, p ≥ 0); ``h_i = h_b`` with ``−L_i ≥ 0`` is the boundary film carrying a contact
pressure. The scales ``s_L`` and ``s_h`` turn each branch into a pressure-like quantity; they do
not change the solution.

The problem is solved by a semismooth (active-set) Newton method. Each Newton system is solved
by right-preconditioned GMRES (:mod:`hipwear.krylov`: it stops on the true linear residual)
with the exact Jacobian–vector product (one DC-FFT deformation evaluation per product) and a
sparse preconditioner: the Reynolds rows use ``A + trunc(B K)`` (the product of the film
derivative with the influence coefficients, truncated to the neighbouring cells), the contact
rows ``trunc(K)``, and the three load rows are eliminated by a Schur complement. Both are
assembled as stencils on a CSR pattern built once per mesh (:mod:`.reynolds`). The factorised
preconditioner is kept and reused while it keeps working, one per instant of the gait cycle
(``slot``), which is what makes warm-started steps cheap. Near convergence GMRES is asked only
for what the Newton step needs (inexact Newton forcing).

Local Newton steps (``SolverSettings.local_threshold``, on by default): where the residual of
an iterate sits on a small part of the mesh (the loaded contact of a warm-started step), the
Newton system is solved on those cells only, with the e unknowns and load rows and the
pressure elsewhere held, and preconditioned by the same truncated matrix restricted to those
cells and factorised afresh, so that it has the iterate's own active set, which a stored
factorisation loses. The convergence test stays on the whole mesh. A local step that does not
halve the residual sends the rest of the step global, except near convergence, where up to
``local_tail_stalls`` such steps are allowed (``local_tail``). An option
(``local_coupling``) also puts the cells whose Reynolds rows the elasticity couples strongly
into every local set.
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import krylov
from .._blas import one_blas_thread
from ..grid import SphereGrid
from . import kernels, reynolds

__all__ = [
    "ConvergenceError",
    "SolverSettings",
    "StepInput",
    "StepSolution",
    "EHLSolver",
    "truncation_for",
]


class ConvergenceError(RuntimeError):
    """A step did not converge. Carries the residual history and the step's inputs."""

    def __init__(self, message: str, history: list[float], inputs: dict):
        self.message = message
        self.history = list(history)
        self.inputs = inputs
        hist = ", ".join(f"{r:.3e}" for r in history[-12:])
        super().__init__(
            f"{message}; residual history (last {min(len(history), 12)}): [{hist}]; "
            f"inputs: {_fmt_inputs(inputs)}"
        )

    def __reduce__(self):
        # what a segment's process raises reaches the main process whole (hipwear.workers)
        return (type(self), (self.message, self.history, self.inputs))


def _fmt_inputs(inputs: dict) -> str:
    parts = []
    for k, v in inputs.items():
        if isinstance(v, np.ndarray) and v.size <= 3:
            parts.append(f"{k}={np.array2string(v, precision=4)}")
        elif isinstance(v, float):
            parts.append(f"{k}={v:.4g}")
        elif not isinstance(v, np.ndarray):
            parts.append(f"{k}={v}")
    return ", ".join(parts)


@dataclass(frozen=True)
class SolverSettings:
    """Tolerances and limits of the coupled step solve."""

    boundary_film: float = 20e-9  # h_b, m
    pressure_tolerance: float = 1e-6  # max |Φ| / p_ref
    load_tolerance: float = 1e-4  # |Σ p n A − W| / |W|
    max_iterations: int = 60
    # radius (cells) of the truncated influence stencil in the preconditioner, ≥ 1. Measured
    # on the ProSim cycle at 64²: radii 1–4 need the same GMRES iterations (what they miss is
    # the elastic far field), and radius 1 factorises and solves fastest. On finer meshes the
    # radius matters: a scenario's solver takes ``truncation_for(mesh)`` (one cell per 128)
    truncation: int = 1
    # the shape of that stencil: "box" (max(|di|, |dj|) ≤ r, 9 points at r = 1) or "diamond"
    # (|di| + |dj| ≤ r, 5 points at r = 1: the Reynolds operator's own pattern, so a cheaper
    # factorisation and a slightly weaker preconditioner). Measured on whole 256² wear
    # updates: no gain (+15 % deformations eat the cheaper factorisations; NOTES.md, session
    # 7), so not the default
    truncation_shape: str = "box"
    # "truncated": J truncated to the box of radius ``truncation``. "distributive": J R
    # truncated to the radius-2 diamond, R the index-space Laplacian on the coupled columns,
    # and J⁻¹ ≈ R M⁻¹ (see _build_distributive): fewer Krylov iterations, a larger LU; faster
    # at 64², slower at 128² and per update at 256² (measured, session 5): not the default
    preconditioner: str = "truncated"
    # the tightest relative tolerance of a Newton step's GMRES solve (most first iterations
    # are asked for it). 1e-2 (default since session 41, with ``local_tail``; 1e-3 before):
    # a step's first iteration was over-solved, as Newton gains ≈ 10× an iteration from the
    # predictor's start whichever way it is solved (session 40, NOTES.md). Measured only
    # with local Newton steps: a scenario without them (``numerics.local_newton = false``,
    # the `quick` preset) keeps ``GMRES_RTOL_GLOBAL`` (model.solver_settings)
    gmres_rtol: float = 1e-2
    # inexact Newton: near convergence the linear solve need only reduce the residual by about
    # forcing × (tolerance / residual), not by gmres_rtol (which is the tightest it is asked
    # for); the relative tolerance is clipped to [gmres_rtol, 0.1]; 0 turns this off. 0.3
    # rather than 0.1 (session 6, warm ProSim cycle with the predictor): Krylov products per
    # step 5.1 → 4.0 at 64², 6.1 → 4.2 at 128², Newton iterations unchanged, films within
    # 2e-5 (both meet the same tolerances); 1.0 costs Newton iterations (1.03 → 1.18 at 64²)
    gmres_forcing: float = 0.3
    gmres_maxiter: int = 200
    # the face film of the Couette term (reynolds.residual): 2 = minmod-limited second-order
    # upwind (default since session 13), 1 = first-order upwind. Measured (docs/theory.md,
    # NOTES.md): on the Couette term's closed form the L1 orders are 2 and 1; on the steady
    # Hamrock–Dowson cases scheme 2 converges at order ≈ 2 (300 N, 1000 N: h_c within ≈ 1 %
    # of its Richardson limit at 192²; 3 kN: 5 %, 3 % at 256²) while scheme 1 is still 5–10 %
    # thick at 192². On coarse meshes (≤ 64²) scheme 2's films are too thin (≈ 10–45 %) and
    # reach the boundary film h_b, scheme 1's too thick (≈ 10–15 %): the `quick` preset (48²)
    # keeps scheme 1
    couette_scheme: int = 2
    # refactorise the stored preconditioner when GMRES needed more than this many iterations
    refresh_after: int = 20
    # ... or when it has aged: a solve needs more than ``refresh_growth`` × the iterations per
    # decade of residual reduction that the preconditioner's first solve needed (and at least
    # ``refresh_min`` iterations). A stored preconditioner is carried across cycles and wear
    # updates; made on surfaces tens of updates ago it needs ≈ 1.7× the Krylov products of a
    # fresh one without ever passing ``refresh_after`` (128² pre-worn run, update 35: 2 047
    # against 1 183 deformations; NOTES.md, session 9). 0 turns this off
    refresh_growth: float = 1.5
    refresh_min: int = 6
    # keep one factorised preconditioner per step of the gait cycle (``slot``): step k of the
    # next cycle starts from the factorisation made at step k of this one (the same instant,
    # surfaces nanometres apart) instead of the last one made, at another load and active set.
    # ProSim cycle at 64²: 15 instead of 28 matvecs per step, no factorisations in a re-run
    # cycle (about 100 in memory: ≈ 6 MB each at 128², ≈ 30 MB at 256²)
    step_preconditioners: bool = True
    # local Newton steps (session 19; scenario key numerics.local_newton): from Newton
    # iteration ``local_from`` on, the Newton system is solved only on the cells whose residual
    # exceeds ``local_threshold`` × ``pressure_tolerance`` × p_ref, grown by ``local_halo``
    # cells (with the three e unknowns and load rows; the pressure elsewhere is held), by
    # GMRES with the truncated preconditioner (radius ``local_truncation``, 0: ``truncation``)
    # of that iterate factorised afresh on those cells. The step's tolerances and convergence
    # test are unchanged (the whole mesh). Where the cells are more than
    # ``local_max_fraction`` of the mesh or a local GMRES fails, that Newton iteration is
    # global, with the stored preconditioner. After ``local_stalls`` local steps that did not
    # halve the residual (stalls), the rest of the step is global (``local_stall_mode``
    # "rest", the default); with "next" (an option, session 21) a stall makes only the next
    # Newton iteration global. ``local_threshold`` 0 turns this off. Why: a carried
    # factorisation loses the active set, not the values (session 17), and the residual of a
    # warm-started step sits on a few thousand cells (the loaded contact). Measured
    # (NOTES.md): later 128² wear updates −27 % deformations, the 256² ones −14 % and nearly
    # no global factorisations (session 19). "next", and why local steps stall (the ring
    # outside their cells, a squeeze-film front crawling near the tolerance), were measured
    # in session 21: no whole-run gain, so an option (NOTES.md, solver decisions)
    local_threshold: float = 0.01
    local_halo: int = 1
    local_from: int = 1
    local_truncation: int = 1
    local_max_fraction: float = 0.3
    local_stalls: int = 1
    local_stall_mode: str = "rest"
    # near convergence (session 40; the default since session 41): a local step that does
    # not halve a residual already within ``local_tail`` × ``pressure_tolerance`` is no
    # stall, up to ``local_tail_stalls`` such steps a Newton solve (then the rule above).
    # Why: near convergence many "stalls" of a later 256² update are a cavitation front of
    # the thick film (p = 0, h 3–25 µm, residual 1–2 × the tolerance) moving a cell per
    # Newton iteration, as each newly pressurised cell raises its neighbour's residual, and
    # a global iteration moves it no faster at ≈ 3× the cost: 12 global Newton iterations
    # for one front, 40 % of the update's step time in steps of over 0.5 s. Measured
    # (NOTES.md, sessions 40–41), with ``gmres_rtol`` 1e-2: on that update global GMRES
    # iterations 1 678 → 763, factorisations 23 → 9; the whole 256² run 1.10e6 against
    # 1.26e6 WU, the 128² one 6.03e5 against 6.79e5. The cap is 2, not more: with 8 the EHL
    # benchmark's warm-cycle step at 256² took 69 against 33 WU (the contact's residual
    # wanders under local steps there, which two global iterations end); with 2, 28 WU.
    # 0 turns this off
    local_tail: float = 10.0
    local_tail_stalls: int = 2
    # the factorisation of a local step's matrix: "ilu0", its incomplete LU without fill
    # (compiled; ≈ 0.7 ms with the load rows' border for the median 2 336 cells at 128²), or
    # "lu", SuperLU's exact one (≈ 5.5 ms; the only one before session 23). Measured on a
    # later 128² update (NOTES.md, session 23): GMRES needs ≈ 8 % more iterations with ILU(0)
    # and a local step 40 % less time; the whole 128² run −8.6 %, 256² running-in updates
    # −15 %, later 256² updates +2.5 % (more products). A zero pivot, or a local GMRES that
    # fails with ILU(0), takes the exact LU
    local_factorization: str = "ilu0"
    # an option (session 43; 0, the default, turns it off): a local step's cells also take
    # every cell whose Reynolds row the elasticity couples strongly, |diag(B K)| >
    # ``local_coupling`` × |diag(A)|, grown by ``local_halo`` like the rest, whatever its
    # residual. Why: near convergence a local step solved its own rows to ≈ 5e-8 and left
    # the residual where it was, because its pressure change pushed loaded cells of the
    # contact just outside its set (h 80–800 nm, residual below the threshold before the
    # step) from 1e-8 to 1–17e-6 through the elastic deformation; a tighter local GMRES
    # changed nothing (``benchmarks/bench_local_set.py``). Measured with 1e-3 (NOTES.md,
    # session 43): the whole 256² run 1.02e6 against 1.10e6 WU (287 914 against 336 026
    # deformations), the 128² one −4.7 % deformations; not the default because issue 3's
    # warm ProSim cycle at 256² then needs a 7-step re-run (its first cycle's change 1.9e-3
    # against 1.5e-4; two converged solutions of one swing step can differ by 0.2 nm in e
    # within the pressure tolerance, and the cycle's path carries it), which makes that
    # cycle 5.7× the 128² one (≤ 5× asked)
    local_coupling: float = 0.0

    def __post_init__(self):
        if self.couette_scheme not in (1, 2):
            raise ValueError(f"solver: couette_scheme = {self.couette_scheme!r}; allowed: 1 or 2")
        if self.preconditioner not in ("truncated", "distributive"):
            raise ValueError(f"solver: preconditioner = {self.preconditioner!r}; allowed: "
                             f"'truncated', 'distributive'")
        if self.truncation_shape not in ("box", "diamond"):
            raise ValueError(f"solver: truncation_shape = {self.truncation_shape!r}; allowed: "
                             f"'box', 'diamond'")
        if not (self.refresh_growth == 0 or self.refresh_growth >= 1):
            raise ValueError(f"solver: refresh_growth = {self.refresh_growth!r}; must be 0 "
                             f"(off) or ≥ 1")
        if not (self.local_threshold >= 0 and math.isfinite(self.local_threshold)):
            raise ValueError(f"solver: local_threshold = {self.local_threshold!r}; must be a "
                             f"finite number ≥ 0 (0: no local Newton steps)")
        if not (self.local_coupling >= 0 and math.isfinite(self.local_coupling)):
            raise ValueError(f"solver: local_coupling = {self.local_coupling!r}; must be a "
                             f"finite number ≥ 0 (a ratio of diagonals; 0: off)")
        if not (self.local_tail >= 0 and math.isfinite(self.local_tail)):
            raise ValueError(f"solver: local_tail = {self.local_tail!r}; must be a finite "
                             f"number ≥ 0 (a multiple of pressure_tolerance; 0: off)")
        if self.local_stall_mode not in ("next", "rest"):
            raise ValueError(f"solver: local_stall_mode = {self.local_stall_mode!r}; allowed: "
                             f"'next', 'rest'")
        if self.local_factorization not in ("ilu0", "lu"):
            raise ValueError(f"solver: local_factorization = {self.local_factorization!r}; "
                             f"allowed: 'ilu0', 'lu'")
        if not (0 < self.local_max_fraction <= 1):
            raise ValueError(f"solver: local_max_fraction = {self.local_max_fraction!r}; must "
                             f"be in (0, 1]")
        # the integer settings: (name, least value, what it counts)
        for name, least, unit in (
                ("refresh_min", 1, "GMRES iterations"), ("local_halo", 0, "cells"),
                ("local_truncation", 0, "cells; 0: truncation"),
                ("local_from", 1, "Newton iterations"),
                ("local_stalls", 1, "local steps that did not halve the residual"),
                ("local_tail_stalls", 0, "stalled local steps near convergence"),
                ("truncation", 1, "cells")):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= least):
                raise ValueError(f"solver: {name} = {value!r}; must be an integer ≥ {least} "
                                 f"({unit})")


def truncation_for(shape: tuple[int, int]) -> int:
    """The truncation radius of the preconditioner's influence stencil for a mesh of
    ``shape = (nθ, nφ)`` cells: one cell per 128 cells of the shorter direction, at least one,
    so that the stencil reaches about the same distance on the sphere on every mesh.

    Measured on the paper's joint (``benchmarks/bench_truncation.py``, session 15): the
    first periodic cycle from the coarse start, then a warm cycle after a 1 nm surface
    change. At 128², radius 2 needs more Krylov products per warm step than radius 1 (5.74
    against 4.89) and its cycles cost the same within the noise. At 256², radius 2 needs
    fewer (8.65 against 11.58): the warm cycle takes 27.1 against 32.7 s and the first cycle
    238 against 263 s, with 20 % more factor entries. Radius 3 at 256² saves no more (8.42
    products). At 64², radii 1–4 need the same. Whole 256² wear updates are the same at
    radius 1 and 2 within 2.4 % (``benchmarks/results/checkpoint_update.txt``). With local
    Newton steps, radius 1 at 256² and ``local_stall_mode="next"`` made alternating later
    updates 15 % cheaper, but not a whole run (NOTES.md, session 21).
    """
    return max(1, min(int(shape[0]), int(shape[1])) // 128)


@dataclass(frozen=True, eq=False)
class StepInput:
    """What one step needs: the load, the motion and the current surfaces."""

    load: np.ndarray  # (3,) N, the force the fluid must carry, cup frame
    omega: np.ndarray  # (3,) rad/s, head relative to cup, cup frame
    h_static: np.ndarray  # (nθ, nφ) m: c + f_cup + w_cup + w_head (seen by the cup mesh)
    h_old: np.ndarray | None = None  # film at the previous step (backward Euler), m
    dt: float = math.inf  # s; inf = steady


@dataclass(frozen=True, eq=False)
class StepSolution:
    """A converged step: fields and diagnostics."""

    p: np.ndarray
    h: np.ndarray
    deformation: np.ndarray
    e: np.ndarray
    viscosity: np.ndarray
    iterations: int
    residual_history: tuple[float, ...]
    load_residual: float
    h_min: float
    h_central: float
    p_max: float
    contact_fraction: float  # area at the boundary film / loaded area
    linear_iterations: int
    matvecs: int
    factorizations: int
    seconds: float
    extra: dict = field(default_factory=dict)
    local_iterations: int = 0  # Newton iterations solved on part of the mesh (local steps)


def _cycling(history: list[float], period_max: int = 4, repeats: int = 4) -> bool:
    """True when the last residuals repeat with a short period (active-set cycling)."""
    for per in range(1, period_max + 1):
        n = per * repeats
        if len(history) < n + 1:
            continue
        tail = np.array(history[-n:])
        ref = np.tile(tail[-per:], repeats)
        if np.allclose(tail, ref, rtol=1e-6) and tail.min() > 0:
            return True
    return False


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    """``mask`` grown by ``r`` cells in θ, φ and diagonally (the box of radius r; no wrap):
    ``ndimage.binary_dilation`` with a 3×3 structure ``r`` times, by separable shifted ORs
    (16 µs against 0.28 ms at 128²; the same cells, tests/test_cycle.py). The definition of
    :func:`.kernels.halo_cells`, which the solver calls (session 28)."""
    out = mask.copy()
    for s in range(1, r + 1):
        out[s:] |= mask[:-s]
        out[:-s] |= mask[s:]
    rows = out.copy()
    for s in range(1, r + 1):
        out[:, s:] |= rows[:, :-s]
        out[:, :-s] |= rows[:, s:]
    return out


def _release_freed_memory() -> None:
    """Give the memory of freed factorisations back to the operating system (glibc only).

    SuperLU allocates its factors with malloc. After large blocks are freed, glibc raises its
    mmap threshold and serves the next factorisations from the heap, which then fragments: a
    run's resident memory grew by ≈ 0.6 GB per wear update at 256² (measured, session 5: a
    paper-preset run reached 18 GB and was killed by the OOM killer after 42 updates), and by
    60 % over 10 updates at 64². ``malloc_trim(0)`` returns the free pages; elsewhere (no
    glibc) this does nothing.
    """
    global _MALLOC_TRIM
    if _MALLOC_TRIM is None:
        try:
            import ctypes
            import ctypes.util

            _MALLOC_TRIM = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
        except (OSError, AttributeError):
            _MALLOC_TRIM = False
    if _MALLOC_TRIM:
        _MALLOC_TRIM(0)


_MALLOC_TRIM = None


# SuperLU's panel width (columns) and supernode relaxation (columns); see _Preconditioner
_LU_OPTIONS = dict(panel_size=1, relax=1)


@dataclass(frozen=True, eq=False)
class _CSRArrays:
    """A square CSR matrix as its three arrays, the columns ascending in every row (what
    :func:`.kernels.local_truncated_matrix` returns): all that :class:`_Preconditioner` and
    :class:`_ILU0` read of a matrix. A local step's matrix stays in this form: building a
    ``scipy.sparse.csr_matrix`` of it (the index checks and dtype choice of its constructor)
    was ≈ 3 % of a 64² step (session 28); :meth:`tocsr` makes one when asked."""

    indptr: np.ndarray
    indices: np.ndarray
    data: np.ndarray

    has_sorted_indices = True

    @property
    def shape(self) -> tuple[int, int]:
        k = len(self.indptr) - 1
        return (k, k)

    def tocsr(self) -> sp.csr_matrix:
        return sp.csr_matrix((self.data, self.indices, self.indptr), shape=self.shape)

    def toarray(self) -> np.ndarray:
        return self.tocsr().toarray()


class _ILU0:
    """ILU(0) of a CSR matrix with ascending column indices (:func:`.kernels.ilu0`), with the
    ``solve(b, trans="T")`` of a SuperLU object factorising its transpose, so that
    :class:`_Preconditioner` can hold either. ``ok`` false: a zero pivot (do not use)."""

    def __init__(self, m: sp.csr_matrix | _CSRArrays):
        if not m.has_sorted_indices:  # the local matrices come sorted; the kernel needs it
            m = m.sorted_indices()
        self.indptr = np.ascontiguousarray(m.indptr, dtype=np.int64)
        self.indices = np.ascontiguousarray(m.indices, dtype=np.int64)
        self.lu, self.diag, self.ok = kernels.ilu0(self.indptr, self.indices,
                                                   np.ascontiguousarray(m.data, dtype=float))

    def solve(self, b: np.ndarray, trans: str = "T") -> np.ndarray:
        b = np.asarray(b, dtype=float)
        x = kernels.ilu0_solve(self.indptr, self.indices, self.lu, self.diag,
                               np.ascontiguousarray(b.reshape(b.shape[0], -1)))
        return x.reshape(b.shape)


_SERIAL = itertools.count()  # tells one factorisation from another (EHLSolver.slot_versions)


class _Preconditioner:
    """LU of the sparse approximate Jacobian, bordered with the three load rows; with
    ``factor = "ilu0"`` its incomplete LU without fill instead (local steps, session 23)."""

    def __init__(self, m_pp: sp.csr_matrix | _CSRArrays, e_cols: np.ndarray, g_rows: np.ndarray,
                 right: sp.csr_matrix | None = None, factor: str = "lu"):
        self.m_pp = m_pp  # kept: what the factorisation is rebuilt from (EHLSolver.restore)
        self.serial = next(_SERIAL)
        self.e_cols = e_cols
        self.g_rows = g_rows
        self.n = m_pp.shape[0]
        # right preconditioner R: M approximates J R, so J⁻¹ ≈ R M⁻¹ (pressure part only)
        self.right = right
        # GMRES iterations per decade of its first solve (EHLSolver._aged); None before it
        self.baseline: float | None = None
        if factor == "ilu0":
            self.lu = _ILU0(m_pp)
            self.ok = self.lu.ok
            if self.ok:
                self._border()
            return
        # the CSR arrays of M are the CSC arrays of Mᵀ: factorise Mᵀ, solve with trans="T"
        mt = sp.csc_matrix((m_pp.data, m_pp.indices, m_pp.indptr), shape=m_pp.shape[::-1])
        # minimum degree on Mᵀ + M: the pattern is structurally symmetric; 40 % less fill than
        # COLAMD at 128² (measured), so cheaper factorisations and solves. No relaxed
        # supernodes (relax 1, against SuperLU's 10) and a 1-column panel (session 7 chose 4;
        # SuperLU's default is 20): the same fill and factors (to rounding) without the
        # explicit zeros that padded supernodes carry. Against session 7's choice, the
        # whole-mesh matrices factorise 16–22 % and solve 11–13 % faster at 128²–256², a local
        # step's 37–52 % and 30–41 % (session 20, NOTES.md)
        self.lu = spla.splu(mt, permc_spec="MMD_AT_PLUS_A", **_LU_OPTIONS)
        self.ok = True
        self._border()

    def _border(self):
        """The 3×3 Schur complement of the load rows."""
        self.x_e = self.lu.solve(self.e_cols, trans="T")
        s = -self.g_rows @ self.x_e
        # with few active contact rows the 3×3 Schur complement can be singular (e.g. a guess
        # without contact): the pseudo-inverse keeps the preconditioner defined
        self.s_inv = np.linalg.pinv(s, rcond=1e-12)

    def solve(self, r: np.ndarray) -> np.ndarray:
        n = self.n
        z = self.lu.solve(r[:n], trans="T")
        y = self.s_inv @ (r[n:] - self.g_rows @ z)
        x = z - self.x_e @ y
        if self.right is not None:
            x = self.right @ x
        return np.concatenate([x, y])


class EHLSolver:
    """The coupled step solver for one mesh, elastic model and fluid (built once)."""

    def __init__(
        self,
        grid: SphereGrid,
        deformation: Callable[[np.ndarray], np.ndarray],
        kernel: np.ndarray,
        viscosity: Callable[[np.ndarray], np.ndarray],
        viscosity_derivative: Callable[[np.ndarray], np.ndarray],
        settings: SolverSettings | None = None,
        film_terms: Callable | None = None,
    ):
        """``film_terms(h, speed, h_floor) -> (ε, dε/dh, η)``, optional: a compiled form of
        :meth:`_eps` for the fluid of ``viscosity`` (:func:`.kernels.cross_film_terms`), which
        must give the same values."""
        self.grid = grid
        self.geom = reynolds.face_geometry(grid)
        self.deform = deformation
        self.kernel = kernel
        self.eta = viscosity
        self.deta = viscosity_derivative
        self.film_terms = film_terms
        self.settings = settings or SolverSettings()
        nt, nph = grid.shape
        self.n = nt * nph
        self.area_n = (self.geom.normals * self.geom.area).reshape(3, -1)  # (3, n)
        self.normals_flat = self.geom.normals.reshape(3, -1)
        self._normals_c = np.ascontiguousarray(self.geom.normals, dtype=np.float64)
        self.k_self = float(kernel[nt - 1, nph - 1])
        self._offset_i, self._offset_j = self._index_offsets()
        self._precond: _Preconditioner | None = None
        self._slots: dict[int, _Preconditioner] = {}
        self._tables: dict = {}  # _influence_table, _kernel_row
        self._dist = None
        self.factorizations = 0
        self.local_factorizations = 0

    def reset(self) -> None:
        """Forget the stored preconditioner (the next solve factorises afresh): makes a cycle's
        result independent of what was solved before it."""
        self._precond = None
        self._slots.clear()
        _release_freed_memory()

    def forget_chained(self) -> None:
        """Forget the preconditioner the last solve used (the per-instant ones stay): the
        next solve without a stored one for its slot factorises afresh."""
        self._precond = None

    def keep_slots(self, slots) -> None:
        """Forget the per-instant preconditioners of every slot not in ``slots`` (a process
        that marches only some instants of the cycle; hipwear.workers)."""
        keep = set(slots)
        for slot in [k for k in self._slots if k not in keep]:
            del self._slots[slot]
        self._precond = None

    def slot_versions(self) -> dict[int, tuple]:
        """By slot, what tells whether its preconditioner changed since: the factorisation
        and its baseline (a process reporting only what changed; hipwear.workers)."""
        return {k: (pc.serial, pc.baseline) for k, pc in self._slots.items()}

    def trim_memory(self) -> None:
        """Return the memory of freed factorisations to the system (glibc), keeping the
        stored ones: a long run that carries them (no :meth:`reset`) calls it between
        updates, where the refreshed factorisations leave freed blocks behind."""
        _release_freed_memory()

    def stored_preconditioners(self) -> dict[int, dict[str, np.ndarray]]:
        """The matrices the per-instant preconditioners (``slot``) were factorised from, by slot:
        ``data``, ``indices``, ``indptr`` (CSR of M), ``e_cols``, and ``g_rows`` / ``right_*``
        where they are not the defaults. With :meth:`restore` they rebuild the same
        factorisations (SuperLU is deterministic), so a process that carries them on (a
        resumed wear run) solves exactly what the one that made them would have. The arrays
        are the preconditioners' own, not copies."""
        out: dict[int, dict[str, np.ndarray]] = {}
        for slot, pc in sorted(self._slots.items()):
            d = dict(data=pc.m_pp.data, indices=pc.m_pp.indices, indptr=pc.m_pp.indptr,
                     e_cols=pc.e_cols)
            if pc.g_rows is not self.area_n:
                d["g_rows"] = pc.g_rows
            if pc.right is not None:
                d.update(right_data=pc.right.data, right_indices=pc.right.indices,
                         right_indptr=pc.right.indptr)
            if pc.baseline is not None:
                d["baseline"] = np.array(pc.baseline)
            out[int(slot)] = d
        return out

    def restore(self, stored: dict[int, dict[str, np.ndarray]]) -> None:
        """Replace the per-instant preconditioners by factorisations of ``stored`` (from
        :meth:`stored_preconditioners`, possibly read back from a file); ``{}`` is
        :meth:`reset`."""
        self.reset()
        n = self.n
        for slot, d in stored.items():
            m_pp = sp.csr_matrix((d["data"], d["indices"], d["indptr"]), shape=(n, n))
            right = None
            if "right_data" in d:
                right = sp.csr_matrix((d["right_data"], d["right_indices"], d["right_indptr"]),
                                      shape=(n, n))
            g_rows = d.get("g_rows", self.area_n)
            self.factorizations += 1
            pc = _Preconditioner(m_pp, np.asarray(d["e_cols"]), g_rows, right=right)
            if "baseline" in d:
                pc.baseline = float(d["baseline"])
            self._slots[int(slot)] = pc

    def _aged(self, pc: _Preconditioner, iterations: int, rtol: float) -> bool:
        """Whether ``pc`` needed so many more GMRES iterations than at its first solve that it
        is refactorised (``SolverSettings.refresh_growth``). Iterations are compared per
        decade of residual reduction (the relative tolerance differs from solve to solve,
        inexact Newton); the first solve sets the baseline. A function of the iteration
        counts alone, so a resumed run (whose restored preconditioners carry their
        baselines) refreshes exactly where the uninterrupted run does."""
        g = self.settings.refresh_growth
        if g <= 0:
            return False
        rate = iterations / max(-math.log10(rtol), 1.0)
        if pc.baseline is None:
            pc.baseline = max(rate, 1.0)
            return False
        return iterations >= self.settings.refresh_min and rate > g * pc.baseline

    # --- building blocks -------------------------------------------------------------------
    def _index_offsets(self):
        nt, nph = self.grid.shape
        ii, jj = np.meshgrid(np.arange(nt), np.arange(nph), indexing="ij")
        return ii.ravel(), jj.ravel()

    def speed(self, omega: np.ndarray) -> np.ndarray:
        """Sliding speed |ω × R n| at the cell centres (Eq. 7–8), m/s: :meth:`speed_plain`
        compiled (:func:`.kernels.sliding_speed`, equal bit for bit)."""
        w = np.asarray(omega, float)
        if w.shape != (3,):
            return self.speed_plain(w)
        return kernels.sliding_speed(float(w[0]), float(w[1]), float(w[2]), self._normals_c,
                                     float(self.grid.radius))

    def speed_plain(self, omega: np.ndarray) -> np.ndarray:
        """Sliding speed |ω × R n| at the cell centres (Eq. 7–8), m/s (numpy). The same
        magnitude as :func:`hipwear.gait.sliding_speed`, which scales by R before squaring
        (so equal to rounding); this order is the solver's own, and it defines its
        results bit for bit."""
        v = np.cross(np.asarray(omega, float), self.geom.normals, axisa=0, axisb=0, axisc=0)
        return self.grid.radius * np.sqrt(np.sum(v * v, axis=0))

    def film(self, inp: StepInput, p: np.ndarray, e: np.ndarray):
        """Film h = h_static − e·n + δ(p) (Eq. 16; δ of Eq. 17) and δ, at pressure ``p``
        and eccentricity ``e``."""
        d = self.deform(p)
        h = inp.h_static - self._along_normals(e) + d
        return h, d

    def _along_normals(self, e: np.ndarray) -> np.ndarray:
        """e·n at the cells (mesh-shaped): ``np.tensordot(e, normals, axes=1)`` without its
        wrapper (tensordot makes this very product, a (1, 3) row by the (3, n) normals, so
        equal bit for bit; the wrapper was ≈ 1 % of a 64² step, session 28)."""
        return np.dot(np.reshape(e, (1, 3)), self.normals_flat).reshape(self.grid.shape)

    def _eps(self, h: np.ndarray, speed: np.ndarray):
        """ε = h³/η(|v|/h), dε/dh (with the shear-thinning term) and η at the cells (Eq.
        14–15), the film floored at 1e-3 h_b."""
        if self.film_terms is not None:
            return self.film_terms(h, speed, 1e-3 * self.settings.boundary_film)
        hs = np.maximum(h, 1e-3 * self.settings.boundary_film)
        rate = speed / hs
        eta = self.eta(rate)
        moving = speed > 0
        # dη/dγ̇ is unbounded at γ̇ = 0 for a Cross fluid with β < 1; there the film derivative
        # of ε = h³/η(|v|/h) has no shear-thinning term (|v| = 0)
        deta = np.where(moving, self.deta(np.where(moving, rate, 1.0)), 0.0)
        eps = hs * hs * hs / eta
        deps = 3.0 * hs**2 / eta + hs * speed * deta / eta**2
        return eps, deps, eta

    # --- the NCP residual ------------------------------------------------------------------
    def _evaluate(self, inp, p, e, ut, up, speed, scales, film=None):
        """The NCP residual at ``(p, e)``; ``film`` = ``(h, d, eps, deps, eta)`` already
        computed at that iterate saves the deformation and the viscosity."""
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(e))):
            raise ConvergenceError("the Newton iterate became non-finite", [],
                                   dict(load=np.asarray(inp.load), dt=float(inp.dt)))
        if film is None:
            h, d = self.film(inp, p, e)
            eps, deps, eta = self._eps(h, speed)
        else:
            h, d, eps, deps, eta = film
        lres = reynolds.residual(self.geom, p, h, eps, ut, up, inp.h_old, inp.dt,
                                 self.settings.couette_scheme)
        s_l, s_h = scales
        a = -s_l * lres
        c = s_h * (h - self.settings.boundary_film)
        phi = np.minimum(np.minimum(a, p), c)
        load = self.area_n @ p.ravel() - inp.load
        return dict(h=h, d=d, eps=eps, deps=deps, eta=eta, L=lres, a=a, c=c, phi=phi, load=load)

    def _scales(self, inp, p, h, eps, deps, ut, up):
        scheme = self.settings.couette_scheme
        a_st, b_st = reynolds.jacobian_stencils(self.geom, p, h, eps, deps, ut, up, inp.dt,
                                                scheme)
        offs_b = reynolds.OFFSETS_9 if scheme == 2 else reynolds.OFFSETS_5
        # diagonal of B K: Σ_s B_s(i) K(s), s over the stencil offsets of B
        # (np.tensordot(K(offs_b), b_st, axes=1), written as the product it makes)
        bk_diag = np.dot(self._kernel_row(offs_b), b_st.reshape(len(offs_b), -1)).ravel()
        a_diag = a_st[0].ravel()
        diag = np.abs(a_diag + bk_diag)
        s_l = 1.0 / np.maximum(diag, 1e-300 + 1e-12 * diag.max())
        s_h = 1.0 / self.k_self
        coupled = np.abs(bk_diag) > 1e-4 * np.abs(a_diag)
        strong = None
        if self.settings.local_coupling > 0:
            strong = np.abs(bk_diag) > self.settings.local_coupling * np.abs(a_diag)
        jac = _Jacobian(a_st, b_st, offs_b, strong)
        return (s_l.reshape(p.shape), s_h), jac, coupled

    def _kernel_row(self, offsets: tuple) -> np.ndarray:
        """:meth:`_kernel_at` as a (1, len(offsets)) row, made once per stencil."""
        row = self._tables.get(("kernel row", offsets))
        if row is None:
            row = self._tables["kernel row", offsets] = self._kernel_at(offsets).reshape(1, -1)
        return row

    def _kernel_at(self, offsets) -> np.ndarray:
        """Influence coefficients K(di, dj) at the given cell offsets."""
        nt, nph = self.grid.shape
        return np.array([self.kernel[nt - 1 + di, nph - 1 + dj] for di, dj in offsets])

    # --- solve -----------------------------------------------------------------------------
    def solve(
        self,
        inp: StepInput,
        p0: np.ndarray,
        e0: np.ndarray,
        dry: bool = False,
        reuse_preconditioner: bool = True,
        slot: int | None = None,
    ) -> StepSolution:
        """Solve one step from the initial guess ``(p0, e0)``: the Reynolds equation (Eq. 13)
        with the film of Eq. 16 (deformation Eq. 17, Cross viscosity Eq. 14–15) and the load
        balance ∫ p n dA = W (Eq. 18–19) as three rows of the Newton system.

        ``dry=True`` drops the Reynolds branch: a dry elastic contact with the gap held at
        ``h ≥ h_b`` (the dry-contact limit and the Archard baseline). ``slot`` (the step's
        index in the cycle) selects the preconditioner kept for that instant when
        ``settings.step_preconditioners`` is on: the one stored there, or a fresh
        factorisation at the first iterate if there is none; the one in use at the end is
        stored back. Newton systems whose residual sits on few cells are solved there
        (local steps, module docstring). Raises :class:`ConvergenceError` if the tolerances
        are not met.
        """
        t0 = time.perf_counter()
        st = self.settings
        shape = self.grid.shape
        n = self.n
        w_norm = float(np.linalg.norm(inp.load))
        if not (w_norm > 0 and np.isfinite(w_norm)):
            raise ValueError(f"step: load = {inp.load!r} N; must be a finite non-zero vector")
        p = np.maximum(np.asarray(p0, float).copy(), 0.0)
        e = np.asarray(e0, float).copy()
        omega = np.asarray(inp.omega, float)
        ut, up = reynolds.velocity_fluxes(self.grid, omega)
        speed = self.speed(omega)
        p_ref = max(float(p.max()), w_norm / float(self.geom.area.sum()))
        history: list[float] = []
        lin_its = 0
        matvecs = 0
        n_fact0 = self.factorizations
        if slot is not None and not st.step_preconditioners:
            slot = None
        if not reuse_preconditioner:
            self._precond = None
        elif slot is not None:
            self._precond = self._slots.get(slot)

        h, d = self.film(inp, p, e)
        eps, deps, eta = self._eps(h, speed)
        scales, jac, bk = self._scales(inp, p, h, eps, deps, ut, up)
        ev = self._evaluate(inp, p, e, ut, up, speed, scales, film=(h, d, eps, deps, eta))
        if dry:
            ev["a"][:] = np.inf
            ev["phi"] = np.minimum(p, ev["c"])

        def merit(ev_):
            # smooth merit: L2 norm of the scaled NCP residual and the scaled load residual
            r_p = krylov.norm2(ev_["phi"]) / p_ref
            r_w = krylov.norm2(ev_["load"]) / w_norm * math.sqrt(n)
            return math.hypot(r_p, r_w)

        it = 0
        converged = False
        cycled = False
        local_ok = True
        skip_local = False  # the iteration after a stalled local step is global
        stalls = 0
        tail_stalls = 0
        local_steps = 0
        m_best = math.inf
        watchdog = 3
        while True:
            res_p = float(np.abs(ev["phi"]).max()) / p_ref
            res_w = krylov.norm2(ev["load"]) / w_norm
            history.append(max(res_p, res_w))
            if res_p <= st.pressure_tolerance and res_w <= st.load_tolerance:
                converged = True
                break
            if it >= st.max_iterations:
                break
            if it >= 24 and _cycling(history):
                cycled = True
                break  # the active set cycles: stop early, the caller may try another start
            it += 1
            excess = max(res_p / st.pressure_tolerance, res_w / st.load_tolerance)
            rtol = st.gmres_rtol
            if st.gmres_forcing > 0:
                rtol = min(0.1, max(st.gmres_rtol, st.gmres_forcing / excess))
            # active branches
            phi = ev["phi"].ravel()
            a = ev["a"].ravel()
            c = ev["c"].ravel()
            pf = p.ravel()
            branch = np.where(pf <= np.minimum(a, c), 1, np.where(a <= c, 0, 2))
            if dry:
                branch = np.where(pf <= c, 1, 2)
            rey = branch == 0
            cav = branch == 1
            con = branch == 2
            s_l = scales[0].ravel()
            s_h = scales[1]
            nrm = self.normals_flat  # (3, n)

            # exact Jacobian-vector product: its pressure rows into ``out`` (also what a local
            # step's product restricts), then the load rows
            def matvec_rows(dp, de, out, cells=None, jac_=jac, s_l=s_l, rey=rey, cav=cav,
                            nrm=nrm, s_h=s_h):
                dh = self.deform(dp.reshape(shape)).ravel() - de @ nrm
                # where(rey, −s_L (A dp + B dh), where(cav, dp, s_h dh)), compiled; with
                # ``cells`` only those rows (out[q]: row cells[q])
                jac_.rows(dp.reshape(shape), dh.reshape(shape), s_l, s_h, rey, cav, out, cells)

            def matvec(x):
                nonlocal matvecs
                matvecs += 1
                out = np.empty(n + 3)
                matvec_rows(x[:n], x[n:], out[:n])
                out[n:] = self.area_n @ x[:n]
                return out

            rhs = -np.concatenate([phi, ev["load"]])
            cells = None
            if (st.local_threshold > 0 and local_ok and not skip_local and not dry
                    and it >= st.local_from and st.preconditioner == "truncated"):
                cells = self._local_cells(phi, p_ref, jac.strong)
            if cells is not None:
                x, n_lin, n_mv = self._local_solve(cells, matvec_rows, jac, bk, s_l, s_h, rey,
                                                   cav, con, rhs, rtol)
                lin_its += n_lin
                matvecs += n_mv
                local_steps += x is not None
            if cells is None or x is None:
                x, n_lin = self._global_solve(matvec, rhs, rtol, jac, bk, s_l, s_h, rey, cav,
                                              con, reuse_preconditioner)
                lin_its += n_lin
            res_before = res_p
            dp = x[:n].reshape(shape)
            de = x[n:]
            # damped update with a backtracking line search on the merit function
            # (non-monotone: a full step that raises the merit is still taken a few times in
            # a row — the active set of a contact problem often needs it — watchdog style)
            m0 = merit(ev)
            m_best = min(m_best, m0)
            lam = 1.0
            for _ in range(8):
                p_new = np.maximum(p + lam * dp, 0.0)
                e_new = e + lam * de
                ev_new = self._evaluate(inp, p_new, e_new, ut, up, speed, scales)
                if dry:
                    ev_new["a"][:] = np.inf
                    ev_new["phi"] = np.minimum(p_new, ev_new["c"])
                m_new = merit(ev_new)
                if m_new < (1 - 1e-4 * lam) * m0 or lam < 0.05:
                    break
                if lam == 1.0 and watchdog > 0 and m_new < 10.0 * m_best:
                    watchdog -= 1
                    break
                lam *= 0.5
            if m_new < m_best:
                watchdog = 3
            p, e = p_new, e_new
            p_ref = max(p_ref, float(p.max()))
            skip_local = False
            if cells is not None and (float(np.abs(ev_new["phi"]).max()) / p_ref
                                      > 0.5 * res_before):
                # a local step that stalls: the next Newton iteration is global ("next"), or
                # after ``local_stalls`` of them the rest of the step is ("rest"); near
                # convergence the first ``local_tail_stalls`` do not count
                if (res_before <= st.local_tail * st.pressure_tolerance
                        and tail_stalls < st.local_tail_stalls):
                    tail_stalls += 1
                else:
                    stalls += 1
                    if st.local_stall_mode == "next":
                        skip_local = True
                    else:
                        local_ok = stalls < st.local_stalls
            # converged already with the scales of the iterate before (they differ by the last
            # Newton step): stop here, the Jacobian at this iterate would go unused
            res_p = float(np.abs(ev_new["phi"]).max()) / p_ref
            res_w = krylov.norm2(ev_new["load"]) / w_norm
            if res_p <= st.pressure_tolerance and res_w <= st.load_tolerance:
                history.append(max(res_p, res_w))
                ev = ev_new
                converged = True
                break
            # refresh the Jacobian (and the scales) at the new iterate
            h = ev_new["h"]
            eps, deps = ev_new["eps"], ev_new["deps"]
            scales, jac, bk = self._scales(inp, p, h, eps, deps, ut, up)
            # the accepted trial's film and Reynolds residual stand; only the scaling of the
            # Reynolds branch changes (no second deformation evaluation)
            ev = dict(ev_new)
            ev["a"] = np.inf * np.ones_like(p) if dry else -scales[0] * ev_new["L"]
            ev["phi"] = np.minimum(np.minimum(ev["a"], p), ev["c"])

        if slot is not None and self._precond is not None:
            self._slots[slot] = self._precond
        if not converged:
            raise ConvergenceError(
                f"EHL step did not converge in {it} Newton iterations "
                + ("(stopped early: the active set cycles through the same residuals; "
                   if cycled else "(")
                + f"tolerances: pressure {st.pressure_tolerance:g}, load {st.load_tolerance:g})",
                history,
                dict(load=np.asarray(inp.load), omega=omega, dt=float(inp.dt), dry=dry,
                     grid=f"{shape[0]}x{shape[1]}"),
            )
        h = ev["h"]
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(h))):
            raise ConvergenceError("EHL step produced non-finite fields", history, {})
        # central film: at the centre of the contact, where the pressure-weighted mean normal
        # (the load direction) meets the surface, interpolated bilinearly
        from ..grid import cartesian_to_angles, interpolate_point

        w_dir = (self.area_n @ p.ravel()).reshape(3, 1)
        th_c, ph_c = cartesian_to_angles(w_dir)
        h_centre = interpolate_point(self.grid, h, th_c[0], ph_c[0])
        i_c = np.unravel_index(np.argmax(p), shape)
        return StepSolution(
            p=p, h=h, deformation=ev["d"], e=e, viscosity=ev["eta"], iterations=it,
            residual_history=tuple(history),
            load_residual=float(np.linalg.norm(ev["load"])) / w_norm,
            h_min=float(h.min()), h_central=h_centre, p_max=float(p.max()),
            contact_fraction=float(
                np.sum(self.geom.area[(h <= st.boundary_film * (1 + 1e-9)) & (p > 0)])
                / max(np.sum(self.geom.area[p > 0]), 1e-300)
            ),
            linear_iterations=lin_its, matvecs=matvecs,
            factorizations=self.factorizations - n_fact0,
            seconds=time.perf_counter() - t0,
            extra={"h_at_p_max": float(h[i_c])},
            local_iterations=local_steps,
        )

    def _global_solve(self, matvec, rhs, rtol, jac, bk, s_l, s_h, rey, cav, con,
                      reuse_preconditioner):
        """GMRES on the whole Newton system with the stored (or a fresh) preconditioner; the
        refresh rules of ``refresh_after`` and ``refresh_growth``. Returns (x, iterations)."""
        st = self.settings
        precond = self._precond
        if precond is None or not reuse_preconditioner:
            precond = self._build_preconditioner(jac, bk, s_l, s_h, rey, cav, con)
            self._precond = precond
        sol = krylov.gmres(matvec, rhs, precond.solve, rtol=rtol, restart=60,
                           maxiter=st.gmres_maxiter)
        its = sol.iterations
        if (not sol.converged or sol.iterations > st.refresh_after
                or self._aged(precond, sol.iterations, rtol)):
            # the stored factorisation no longer fits: refresh it now (and retry if failing)
            precond = self._build_preconditioner(jac, bk, s_l, s_h, rey, cav, con)
            self._precond = precond
            if not sol.converged:
                sol = krylov.gmres(matvec, rhs, precond.solve, rtol=rtol, restart=60,
                                   maxiter=st.gmres_maxiter)
                its += sol.iterations
        return sol.x, its

    def _local_cells(self, phi: np.ndarray, p_ref: float,
                     strong: np.ndarray | None = None) -> np.ndarray | None:
        """The cells of a local Newton step: residual above ``local_threshold`` ×
        ``pressure_tolerance`` × p_ref, and the cells of ``strong`` (the strongly coupled
        ones, ``local_coupling``), grown by ``local_halo`` cells (None: no cell or too many).
        A strongly coupled cell counts only with at least one cell above the threshold."""
        st = self.settings
        nt, nph = self.grid.shape
        threshold = float(st.local_threshold * st.pressure_tolerance * p_ref)
        if strong is not None and np.any(np.abs(phi) > threshold):
            phi = np.where(strong.reshape(phi.shape), np.inf, phi)
        # np.flatnonzero(_dilate(|phi| > threshold, halo)), compiled
        cells = kernels.halo_cells(np.ascontiguousarray(phi, dtype=np.float64),
                                   threshold, nt, nph, int(st.local_halo))
        if len(cells) == 0 or len(cells) > st.local_max_fraction * self.n:
            return None
        return cells

    def _local_solve(self, cells, matvec_rows, jac, bk, s_l, s_h, rey, cav, con, rhs, rtol):
        """GMRES on the Newton system restricted to ``cells`` (and the three e unknowns and
        load rows), the pressure elsewhere held; the preconditioner is the truncated one of
        this iterate on those cells, factorised afresh, so it has this iterate's branches.
        Returns (x on the whole mesh or None if GMRES failed, iterations, products)."""
        n = self.n
        m_loc, e_loc = self._local_matrix(jac, bk, s_l, s_h, rey, cav, con, cells)
        g_loc = np.ascontiguousarray(self.area_n[:, cells])
        factor = self.settings.local_factorization
        pc = _Preconditioner(m_loc, e_loc, g_loc, factor=factor)
        if not pc.ok:  # a zero pivot of the incomplete LU: the exact one
            factor = "lu"
            pc = _Preconditioner(m_loc, e_loc, g_loc)
        self.local_factorizations += 1
        k = len(cells)
        count = [0]
        dp = np.zeros(n)
        cells_c = np.ascontiguousarray(cells, dtype=np.int64)

        def matvec(x):
            count[0] += 1
            dp[cells] = x[:k]  # zero elsewhere, always
            out = np.empty(k + 3)
            matvec_rows(dp, x[k:], out[:k], cells_c)  # the rows of ``cells`` only
            out[k:] = g_loc @ x[:k]
            return out

        b = np.concatenate([rhs[:n][cells], rhs[n:]])
        sol = krylov.gmres(matvec, b, pc.solve, rtol=rtol, restart=60,
                           maxiter=self.settings.gmres_maxiter)
        its = sol.iterations
        if not sol.converged and factor == "ilu0":  # again with the exact LU
            pc = _Preconditioner(m_loc, e_loc, g_loc)
            self.local_factorizations += 1
            sol = krylov.gmres(matvec, b, pc.solve, rtol=rtol, restart=60,
                               maxiter=self.settings.gmres_maxiter)
            its += sol.iterations
        if not sol.converged:
            return None, its, count[0]
        x = np.zeros(n + 3)
        x[cells] = sol.x[:k]
        x[n:] = sol.x[k:]
        return x, its, count[0]

    def _local_matrix(self, jac, coupled, s_l, s_h, rey, cav, con, cells):
        """The truncated preconditioner matrix of :meth:`_truncated_matrix` restricted to the
        rows and columns ``cells`` (ascending flat indices) and its e columns there, assembled
        on those rows only (compiled: :func:`.kernels.local_truncated_matrix`), as
        :class:`_CSRArrays`."""
        nt, nph = self.grid.shape
        t = self._influence_table(self.settings.local_truncation or self.settings.truncation,
                                  jac.offsets_b)
        n = self.n
        indptr, indices, data, e_loc = kernels.local_truncated_matrix(
            np.ascontiguousarray(cells, dtype=np.int64), nt, nph, t["box_di"], t["box_dj"],
            t["order"], t["k_os"], t["k_o"], jac.a_st.reshape(len(reynolds.OFFSETS_5), n),
            t["a_box"], jac.b_st.reshape(len(jac.offsets_b), n), t["b_di"], t["b_dj"], s_l,
            float(s_h), rey, cav, con, coupled, self.normals_flat)
        return _CSRArrays(indptr, indices, data), e_loc

    def _influence_table(self, r: int, offsets_b: tuple) -> dict:
        """The truncation stencil of radius ``r`` (``settings.truncation_shape``) and what the
        preconditioner matrices need of it, made once per radius, shape and B stencil:
        ``box`` (its offsets o), ``k_os`` = K(o − s) for B's offsets s, ``k_o`` = K(o), and
        for the compiled local assembly the offsets as arrays, the box slots in column order
        and the box slot of each of A's offsets."""
        kind = self.settings.truncation_shape
        key = (r, kind, offsets_b)
        table = self._tables.get(key)
        if table is None:
            nt, nph = self.grid.shape
            box = (reynolds.diamond_offsets if kind == "diamond" else reynolds.box_offsets)(r)
            k_os = np.array([[self.kernel[nt - 1 + oi - si, nph - 1 + oj - sj]
                              for (si, sj) in offsets_b] for (oi, oj) in box])
            box_di = np.array([o[0] for o in box], dtype=np.int64)
            box_dj = np.array([o[1] for o in box], dtype=np.int64)
            table = self._tables[key] = dict(
                box=box, k_os=k_os, k_o=self._kernel_at(box), box_di=box_di, box_dj=box_dj,
                order=np.argsort(box_di * nph + box_dj, kind="stable"),
                a_box=np.array([box.index(o) for o in reynolds.OFFSETS_5], dtype=np.int64),
                b_di=np.array([o[0] for o in offsets_b], dtype=np.int64),
                b_dj=np.array([o[1] for o in offsets_b], dtype=np.int64))
        return table

    def _local_matrix_plain(self, jac, coupled, s_l, s_h, rey, cav, con, cells):
        """:meth:`_local_matrix` in numpy (the definition the compiled kernel replaces)."""
        nt, nph = self.grid.shape
        t = self._influence_table(self.settings.local_truncation or self.settings.truncation,
                                  jac.offsets_b)
        box, k_os, k_o = t["box"], t["k_os"], t["k_o"]
        k = len(cells)
        nb = len(jac.offsets_b)
        rey_c, cav_c, con_c = rey[cells], cav[cells], con[cells]
        b_c = jac.b_st.reshape(nb, -1)[:, cells]
        coef = k_os @ (b_c * (rey_c & coupled[cells]))
        a_c = jac.a_st.reshape(len(reynolds.OFFSETS_5), -1)[:, cells]
        for q, o in enumerate(reynolds.OFFSETS_5):
            coef[box.index(o)] += a_c[q]
        coef *= -s_l[cells] * rey_c
        coef[0] += cav_c
        coef += k_o[:, None] * (s_h * con_c)
        local = np.full(nt * nph, -1, dtype=np.int64)
        local[cells] = np.arange(k)
        ci, cj = np.divmod(cells, nph)
        rows, cols, vals = [], [], []
        for q, (oi, oj) in enumerate(box):
            ti, tj = ci + oi, cj + oj
            inside = (ti >= 0) & (ti < nt) & (tj >= 0) & (tj < nph)
            col = np.where(inside, local[np.where(inside, ti * nph + tj, 0)], -1)
            keep = (col >= 0) & (coef[q] != 0)
            rows.append(np.flatnonzero(keep))
            cols.append(col[keep])
            vals.append(coef[q][keep])
        m_loc = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                      np.concatenate(cols))), shape=(k, k))
        m_loc.sort_indices()
        # e columns: ∂h/∂e = −n; (B n) on the rows of ``cells`` from B's stencil
        nrm = self.normals_flat  # (3, n)
        bn = np.zeros((3, k))
        for q, (oi, oj) in enumerate(jac.offsets_b):
            ti, tj = ci + oi, cj + oj
            inside = (ti >= 0) & (ti < nt) & (tj >= 0) & (tj < nph)
            g = np.where(inside, ti * nph + tj, 0)
            bn += np.where(inside, b_c[q], 0.0) * nrm[:, g]
        e_loc = ((s_l[cells] * rey_c) * bn - s_h * con_c * nrm[:, cells]).T
        return m_loc, np.ascontiguousarray(e_loc)

    def initial_guess(self, inp: StepInput, composite_modulus: float, clearance: float,
                      centre_film: float | None = None):
        """A Hertzian start: pressure p₀√(1 − (ψR/a)²) about the load direction with the
        equivalent radius R_x = R(R + c)/c (DESIGN §5.5), and the eccentricity that brings the
        centre of that contact to a film of a few boundary films."""
        w = float(np.linalg.norm(inp.load))
        direction = np.asarray(inp.load, float) / w
        r = self.grid.radius
        r_x = r * (r + clearance) / clearance
        a = (3.0 * w * r_x / (2.0 * composite_modulus)) ** (1.0 / 3.0)
        p0 = 3.0 * w / (2.0 * np.pi * a * a)
        cos_psi = np.tensordot(direction, self.geom.normals, axes=1)
        psi = np.arccos(np.clip(cos_psi, -1.0, 1.0))
        p = p0 * np.sqrt(np.clip(1.0 - (psi * r / a) ** 2, 0.0, None))
        d = self.deform(p)
        i_c = np.unravel_index(np.argmax(cos_psi), cos_psi.shape)
        film = 3.0 * self.settings.boundary_film if centre_film is None else centre_film
        gap = inp.h_static[i_c] + d[i_c] - film
        return p, gap * direction

    def solve_dry(self, inp: StepInput, p0: np.ndarray | None = None,
                  e0: np.ndarray | None = None, max_iterations: int = 200) -> StepSolution:
        """Dry elastic contact by an active-set method with exact solves on the contact set.

        For a contact set C the equations h_i = h_b (i ∈ C), p_i = 0 (i ∉ C) and the load
        balance Σ p n A = W are linear: [K_CC  −N_C; G_C  0] [p_C; e] = [h_b − h_static,C; W]
        (dense, |C| + 3 unknowns). Cells with p < 0 leave C; cells outside C with h < h_b join
        it; repeat until neither happens. Robust where the semismooth Newton cycles (very
        conforming, worn cups); cost grows as |C|³.

        The dense solves run on one BLAS thread: with OpenBLAS's default threads and another
        busy process on a 2-core machine the quick study's dry baseline took 11 min 42 s of
        update time, against 38 s on one thread with the same neighbour, with results equal to
        ≤ 6e-15 relative (session 13; 48 s on a quiet machine with the default threads).
        """
        with one_blas_thread():
            return self._solve_dry(inp, p0, e0, max_iterations)

    def _solve_dry(self, inp, p0, e0, max_iterations) -> StepSolution:
        t0 = time.perf_counter()
        st = self.settings
        hb = st.boundary_film
        nt, nph = self.grid.shape
        w = np.asarray(inp.load, float)
        w_norm = float(np.linalg.norm(w))
        if not (w_norm > 0 and np.isfinite(w_norm)):
            raise ValueError(f"step: load = {inp.load!r} N; must be a finite non-zero vector")
        g = np.asarray(inp.h_static, float).ravel()
        nrm = self.normals_flat  # (3, n)
        if p0 is not None and np.any(np.asarray(p0) > 0):
            active = np.asarray(p0).ravel() > 0
        else:
            # the cells closest to the head along the load direction
            gap = g - (nrm.T @ (w / w_norm)) * (g.min() + 1.0)
            active = gap <= np.quantile(gap, 0.01)
        history: list[float] = []
        p = np.zeros(self.n)
        e = np.zeros(3) if e0 is None else np.asarray(e0, float)
        it = 0
        settled = False
        while it < max_iterations:
            it += 1
            idx = np.nonzero(active)[0]
            ii, jj = self._offset_i[idx], self._offset_j[idx]
            k_cc = self.kernel[nt - 1 + ii[:, None] - ii[None, :],
                               nph - 1 + jj[:, None] - jj[None, :]]
            m = len(idx)
            mat = np.zeros((m + 3, m + 3))
            mat[:m, :m] = k_cc
            mat[:m, m:] = -nrm[:, idx].T
            mat[m:, :m] = self.area_n[:, idx]
            rhs = np.concatenate([hb - g[idx], w])
            try:
                sol = np.linalg.solve(mat, rhs)
            except np.linalg.LinAlgError:
                sol = np.linalg.lstsq(mat, rhs, rcond=None)[0]
            p = np.zeros(self.n)
            p[idx] = sol[:m]
            e = sol[m:]
            neg = p < 0
            if neg.any():
                active &= ~neg
                history.append(float(-p.min() / max(p.max(), 1e-300)))
                continue
            h = g - e @ nrm + self.deform(p.reshape(nt, nph)).ravel()
            viol = (~active) & (h < hb * (1.0 - 1e-9))
            history.append(float(max(0.0, (hb - h.min()) / hb)))
            if not viol.any():
                settled = True
                break
            # add the most violated half: adding every violated cell at once can make the
            # removals and additions alternate on coarse meshes
            depth = np.where(viol, hb - h, 0.0)
            active |= viol & (depth >= 0.5 * depth.max())
        if not settled:
            raise ConvergenceError(
                f"dry contact (active set) did not settle in {max_iterations} iterations",
                history, dict(load=w, grid=f"{nt}x{nph}"))
        pp = p.reshape(nt, nph)
        hh = h.reshape(nt, nph)
        load_res = float(np.linalg.norm(self.area_n @ p - w)) / w_norm
        return StepSolution(
            p=pp, h=np.maximum(hh, hb), deformation=self.deform(pp), e=e,
            viscosity=np.zeros_like(pp), iterations=it, residual_history=tuple(history),
            load_residual=load_res, h_min=float(hh.min()), h_central=float("nan"),
            p_max=float(p.max()), contact_fraction=1.0, linear_iterations=0, matvecs=it,
            factorizations=0, seconds=time.perf_counter() - t0)

    def solve_cold(self, inp: StepInput, composite_modulus: float, clearance: float,
                   dry: bool = False, startup: bool = False) -> StepSolution:
        """Solve without a previous solution.

        With ``startup=True`` (the start of a transient cycle) the converged last step of the
        pseudo-transient continuation is returned when the steady solve itself fails.

        Dry: the active-set solve (:meth:`solve_dry`), the semismooth Newton from the Hertz
        guess if that fails. Lubricated: from the Hertz pressure with the centre film of
        the Hamrock–Dowson estimate (never from the dry solution: the boundary-film model also
        admits the dry state with h = h_b over the whole contact, and Newton started there
        stays there; started above it, it finds the hydrodynamic film, which is the physical
        branch whenever the fluid can carry the load above h_b).
        """
        if dry:
            try:
                return self.solve_dry(inp)
            except ConvergenceError:
                p, e = self.initial_guess(inp, composite_modulus, clearance)
                return self.solve(inp, p, e, dry=True, reuse_preconditioner=False)
        r = self.grid.radius
        r_x = r * (r + clearance) / clearance
        w = float(np.linalg.norm(inp.load))
        u = 0.5 * r * float(np.linalg.norm(np.cross(inp.omega, np.asarray(inp.load) / w)))
        h_est = 2.0 * self.settings.boundary_film
        if u > 0:
            for _ in range(3):  # viscosity at the estimated shear rate
                eta = float(self.eta(np.array([2.0 * u / h_est]))[0])
                h_est = 3.34 * r_x * (eta * u / (composite_modulus * r_x)) ** 0.64 * (
                    w / (composite_modulus * r_x**2)) ** -0.22
        h_est = max(h_est, 2.0 * self.settings.boundary_film)
        p, e = self.initial_guess(inp, composite_modulus, clearance, centre_film=h_est)
        try:
            return self.solve(inp, p, e, reuse_preconditioner=False)
        except ConvergenceError as first:
            # a non-spherical or worn cup can make the Hertz guess poor: start instead from
            # the dry contact of the actual surfaces, lifted by the estimated film
            try:
                dry = self.solve_dry(inp)
                direction = np.asarray(inp.load, float) / w
                return self.solve(inp, dry.p, dry.e - h_est * direction,
                                  reuse_preconditioner=False)
            except ConvergenceError as second:
                errors = (first, second)
        # pseudo-transient continuation: the squeeze term of a backward-Euler step adds
        # 12 A/Δt to the diagonal of the Reynolds rows and stops the active set from cycling;
        # march in pseudo time from the guess with growing steps, then solve the steady state
        try:
            sol = None
            pc, ec = p, e
            h_prev = self.film(inp, pc, ec)[0]
            for dt in (1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0):
                step = StepInput(inp.load, inp.omega, inp.h_static, h_prev, dt) \
                    if not np.isfinite(inp.dt) else StepInput(
                        inp.load, inp.omega, inp.h_static, h_prev, min(dt, inp.dt))
                sol = self.solve(step, pc, ec, reuse_preconditioner=False)
                pc, ec, h_prev = sol.p, sol.e, sol.h
            try:
                return self.solve(inp, pc, ec, reuse_preconditioner=False)
            except ConvergenceError:
                if startup and sol is not None:
                    # a start for a transient march needs a converged nearby state, not the
                    # steady one: the 1 s pseudo-time step (load and motion of this instant)
                    return sol
                raise
        except ConvergenceError as third:
            raise ConvergenceError(
                "cold start failed from the Hertz guess, from the lifted dry contact and by "
                "pseudo-transient continuation",
                [h for err in (*errors, third) for h in err.history], third.inputs) from third

    def _build_preconditioner(self, jac, coupled, s_l, s_h, rey, cav, con):
        if self.settings.preconditioner == "distributive":
            return self._build_distributive(jac, coupled, s_l, s_h, rey, cav, con)
        return self._build_truncated(jac, coupled, s_l, s_h, rey, cav, con)

    def _distributive_tables(self, offsets_b):
        """Offsets, kernel values and shift masks for :meth:`_build_distributive` (built once
        per mesh and B-stencil)."""
        if self._dist is not None and self._dist[0] == offsets_b:
            return self._dist[1]
        nt, nph = self.grid.shape
        out_offs = reynolds.diamond_offsets(2)
        q_offs = reynolds.diamond_offsets(3)
        q_at = {q: k for k, q in enumerate(q_offs)}
        k_qs = np.array([[self.kernel[nt - 1 + qi - si, nph - 1 + qj - sj]
                          for (si, sj) in offsets_b] for (qi, qj) in q_offs])
        k_q = self._kernel_at(q_offs)
        # (J R)[i, i+o] = J[i, i+o] + c(i+o) (3 J[i, i+o] − Σ_d J[i, i+o+d]), the sum over
        # the neighbours i+o+d on the mesh (R = Δ on the columns c, identity elsewhere)
        cross = ((1, 0), (-1, 0), (0, 1), (0, -1))
        ii, jj = np.meshgrid(np.arange(nt), np.arange(nph), indexing="ij")

        def on_mesh(di, dj):
            return ((ii + di >= 0) & (ii + di < nt) & (jj + dj >= 0) & (jj + dj < nph))

        terms = [(q_at[o], [(q_at[(o[0] + d[0], o[1] + d[1])],
                             on_mesh(o[0] + d[0], o[1] + d[1]).astype(float)) for d in cross])
                 for o in out_offs]
        tables = (out_offs, q_offs, k_qs, k_q, terms, [q_at[o] for o in reynolds.OFFSETS_5])
        self._dist = (offsets_b, tables)
        return tables

    @staticmethod
    def _shifted(a: np.ndarray, di: int, dj: int) -> np.ndarray:
        """b[i, j] = a[i + di, j + dj], zero off the mesh."""
        nt, nph = a.shape
        b = np.zeros_like(a)
        b[max(0, -di):nt - max(0, di), max(0, -dj):nph - max(0, dj)] = \
            a[max(0, di):nt - max(0, -di), max(0, dj):nph - max(0, -dj)]
        return b

    def _build_distributive(self, jac, coupled, s_l, s_h, rey, cav, con):
        # Distributive preconditioner (the idea of Venner and Lubrecht's distributive
        # relaxation, here as a right preconditioner of the Newton–Krylov solve). Let c be
        # the elastically coupled Reynolds rows and the contact rows, and R the 5-point
        # index-space Laplacian Δ (4 on the diagonal, −1 to each neighbour on the mesh) on
        # the columns in c and the identity on the others (invertible: block triangular with
        # Δ_cc). In J R the influence coefficients of those columns appear as K Δ, which
        # decays like 1/r³ for a half-space (K: 1/r), so truncating J R to the radius-2
        # diamond keeps more of the elastic coupling than truncating J; the Poiseuille part
        # A Δ (13 points) is kept exactly. M ≈ trunc(J R) is factorised and J⁻¹ ≈ R M⁻¹.
        # Row by row, with J[i, i+q] the full Jacobian entry at offset q,
        #   J[i, i+q] = −s_L rey (A_q + sel Σ_s B_s K(q − s)) + cav δ_q0 + s_h con K(q)
        #   M[i, i+o] = J[i, i+o] + c(i+o) (3 J[i, i+o] − Σ_d [i+o+d on the mesh] J[i, i+o+d])
        # for |o|₁ ≤ 2 (the plain code: M = trunc_diamond2(J_dense @ R)).
        # Measured (session 5): GMRES iterations to 1e-6 on ProSim steps 3–4 against 11–14
        # (32²) and 4–6 against 13–16 (64²) with R = Δ everywhere; in the solver, per Newton
        # iteration, 3.3 against 6.1 at 64² but 3.2 against 3.6 at 128², where its larger LU
        # (7.6e5 against 4.6e5 factor entries) makes the cycle 20 % slower. The layered
        # cup's kernel decays slower than 1/r (r K(r) grows 2.3× from 1 to 30 cells at 128²):
        # the smooth far field of the backing is what a diamond misses at fine meshes.
        shape = self.grid.shape
        out_offs, q_offs, k_qs, k_q, terms, a_at = self._distributive_tables(jac.offsets_b)
        sel = (rey & coupled).reshape(shape)
        cols = (sel | con.reshape(shape)).astype(float)
        nb = len(jac.offsets_b)
        jq = (k_qs @ (jac.b_st * sel).reshape(nb, -1)).reshape(len(q_offs), *shape)
        for k, q in enumerate(a_at):
            jq[q] += jac.a_st[k]
        jq *= (-s_l * rey).reshape(shape)
        jq[0] += cav.reshape(shape)
        jq += k_q[:, None, None] * (s_h * con).reshape(shape)
        coef = np.empty((len(out_offs), *shape))
        for k, (q0, nbrs) in enumerate(terms):
            dist = 3.0 * jq[q0]
            for q, inside in nbrs:
                dist -= inside * jq[q]
            coef[k] = jq[q0] + self._shifted(cols, *out_offs[k]) * dist
        m_pp = reynolds.stencil_pattern(shape, out_offs).csr(coef)
        m_pp.eliminate_zeros()
        # R = Δ on the columns c, identity elsewhere
        lap = np.empty((5, *shape))
        lap[0] = np.where(cols > 0, 4.0, 1.0)
        for k, o in enumerate(reynolds.OFFSETS_5[1:], start=1):
            lap[k] = -self._shifted(cols, *o)
        right = reynolds.stencil_pattern(shape, reynolds.OFFSETS_5).csr(lap)
        right.eliminate_zeros()
        nrm = self.normals_flat.T  # (n, 3)
        e_cols = (s_l * rey)[:, None] * (jac.b @ nrm) - s_h * con[:, None] * nrm
        g_rows = (right.T @ self.area_n.T).T  # the load rows of J R
        self.factorizations += 1
        return _Preconditioner(m_pp, e_cols, np.ascontiguousarray(g_rows), right=right)

    def _build_truncated(self, jac, coupled, s_l, s_h, rey, cav, con):
        m_pp, e_cols = self._truncated_matrix(jac, coupled, s_l, s_h, rey, cav, con)
        self.factorizations += 1
        return _Preconditioner(m_pp, e_cols, self.area_n)

    def _truncated_matrix(self, jac, coupled, s_l, s_h, rey, cav, con):
        # Only rows whose film derivative matters (elastically coupled Reynolds rows) and the
        # contact rows carry the truncated influence stencil; elsewhere the 5-point operator.
        # As a stencil on the box (or diamond) of radius r:
        #   M[o] = −s_L rey (A[o] + sel Σ_s B_s K(o − s)) + cav δ_o0 + s_h con K(o)
        # (the same entries as trunc_r(diag(−s_L rey)(A + diag(sel) B K) + …), built without
        # sparse products), stored CSR; SuperLU factorises its transpose (CSC of the same
        # arrays) and solves with trans="T".
        shape = self.grid.shape
        t = self._influence_table(self.settings.truncation, jac.offsets_b)
        box, k_os, k_o = t["box"], t["k_os"], t["k_o"]
        sel = (rey & coupled).reshape(shape)
        nb = len(jac.offsets_b)
        coef = (k_os @ (jac.b_st * sel).reshape(nb, -1)).reshape(len(box), *shape)
        for k, o in enumerate(reynolds.OFFSETS_5):
            coef[box.index(o)] += jac.a_st[k]
        coef *= (-s_l * rey).reshape(shape)
        coef[0] += cav.reshape(shape)
        coef += k_o[:, None, None] * (s_h * con).reshape(shape)
        m_pp = reynolds.stencil_pattern(shape, box).csr(coef)
        m_pp.eliminate_zeros()  # uncoupled and cavitated rows: keep the factorisation sparse
        # e columns: ∂h/∂e = −n
        nrm = self.normals_flat.T  # (n, 3)
        e_rey = (s_l * rey)[:, None] * (jac.b @ nrm)
        e_con = -s_h * con[:, None] * nrm
        e_cols = e_rey + e_con
        return m_pp, e_cols


@dataclass(frozen=True, eq=False)
class _Jacobian:
    """The Reynolds Jacobians of one iterate as stencils (A on OFFSETS_5, B on ``offsets_b``);
    the Newton products apply them as stencils (:meth:`rows`), the preconditioner builds take
    the CSR matrices, made only when asked for."""

    a_st: np.ndarray
    b_st: np.ndarray
    offsets_b: tuple
    # the strongly coupled cells of ``SolverSettings.local_coupling`` (flat; None: off)
    strong: np.ndarray | None = None

    @functools.cached_property
    def a(self) -> sp.csr_matrix:
        return reynolds.stencil_pattern(self.a_st.shape[1:], reynolds.OFFSETS_5).csr(self.a_st)

    @functools.cached_property
    def b(self) -> sp.csr_matrix:
        return reynolds.stencil_pattern(self.b_st.shape[1:], self.offsets_b).csr(self.b_st)

    @functools.cached_property
    def _by_column(self):
        """The kernels' stencil arguments: each stencil with its slots and offsets in column
        order (:func:`_column_order`)."""
        nph = self.a_st.shape[2]
        return ((self.a_st, *_column_order(reynolds.OFFSETS_5, nph))
                + (self.b_st, *_column_order(self.offsets_b, nph)))

    def rows(self, dp, dh, s_l, s_h, rey, cav, out, cells=None) -> None:
        """``out = where(rey, −s_L (A dp + B dh), where(cav, dp, s_h dh))`` (flat rows; ``dp``
        and ``dh`` on the mesh), summed as ``A @ dp + B @ dh`` with the CSR matrices would
        (bit for bit: :func:`.kernels.reynolds_rows`); with ``cells`` (flat indices) only
        those rows, ``out[q]`` being row ``cells[q]`` (:func:`.kernels.reynolds_rows_at`)."""
        if cells is None:
            kernels.reynolds_rows(*self._by_column, dp, dh, s_l, float(s_h), rey, cav, out)
        else:
            kernels.reynolds_rows_at(cells, *self._by_column, dp, dh, s_l, float(s_h), rey,
                                     cav, out)


@functools.cache
def _column_order(offsets: tuple, nph: int):
    """The stencil offsets in the order of their CSR columns (ascending di·nφ + dj): the
    slots, di and dj."""
    order = sorted(range(len(offsets)), key=lambda k: offsets[k][0] * nph + offsets[k][1])
    di = np.array([offsets[k][0] for k in order], dtype=np.int64)
    dj = np.array([offsets[k][1] for k in order], dtype=np.int64)
    return np.array(order, dtype=np.int64), di, dj
