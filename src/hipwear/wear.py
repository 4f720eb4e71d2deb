"""Wear of the cup and the head: film-dependent Archard law, accumulation, volumes (Eq. 4–12).

Wear law (Eq. 4–6). The linear wear rate (wear depth per unit time, m/s) is

    rate = k_w p |v| (R_a/h)^a   where λ = h/R_a < λ_cut,   0 where λ ≥ λ_cut,

with the film ratio λ of Eq. 5, the (fluid or contact) pressure ``p``, the sliding speed
``|v| = |ω × R n|`` (Eq. 7–8) and the film ``h``; paper values k_w = 2e-17 m³/(N·m), a = 2.24,
R_a = 40 nm, λ_cut = 3 (:class:`WearLaw`). The dry-contact Archard baseline (DESIGN §3.8) is
``rate = k p |v|`` with a constant coefficient, optionally a running-in coefficient for the
first cycles (:class:`ArchardLaw`). The depth worn in one time step is ``rate · Δt`` (Eq. 6).

Where the wear happens (DESIGN §3.8, the paper's §3):

* the cup wears on the cup (lubrication) mesh, straight from each step's ``p``, ``h`` and the
  sliding speed at the cup cells;
* the head wears on a head-fixed mesh (:func:`hipwear.grid.head_grid`): at step ``k`` a head
  cell ``X`` sits at ``x_c = Q(t_k) X`` in the cup frame; ``p`` and ``h`` are interpolated there
  from the cup mesh (bilinear; points outside the cup hemisphere get ``p = 0``, hence no wear)
  and the sliding speed is ``|ω × R x_c| = |(Qᵀω) × R X|`` (rotations keep lengths);
* the other way round, the head's accumulated wear seen by the cup mesh at step ``k`` is
  ``w_head(Q(t_k)ᵀ n)``, bilinear from the (φ-periodic) head mesh; it enters the film, Eq. 16.

The interpolation weights depend only on the orientations ``Q(t_k)``, which are fixed for a
gait, so they are computed once: :class:`HeadSampler` (cup mesh → head mesh) and
:class:`CupSampler` (head mesh → cup mesh), each one sparse matrix acting on the fields of all
steps stacked (one matrix–vector product per field and cycle).

Per cycle the step depths are summed (Eq. 9, :func:`cycle_wear`); an update multiplies the
cycle's wear by the cycles it stands for and adds it to the surfaces (Eq. 10,
:func:`apply_update`). Volumes are depth × exact cell area summed over the mesh (Eq. 11; the
exact areas replace the midpoint form of Eq. 12).

``k_w`` and the number of cycles enter only as their product: doubling ``k_w`` and halving the
cycles per update gives the same surfaces (bit for bit, as scaling by a power of two is exact;
to round-off for other factors).

Units: SI (m, Pa, s, N, rad) throughout; :func:`to_mm3`, :func:`to_um` and
:func:`to_mm3_per_mc` convert at the edges.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from hipwear.grid import SphereGrid, bilinear_weights, cartesian_to_angles

__all__ = [
    "WearLaw",
    "ArchardLaw",
    "PAPER_WEAR_LAW",
    "wear_depth",
    "HeadSampler",
    "CupSampler",
    "CycleWear",
    "cycle_wear",
    "apply_update",
    "volume",
    "film_statistics",
    "to_mm3",
    "to_um",
    "to_mm3_per_mc",
]


# --------------------------------------------------------------------------------------
# input checks
# --------------------------------------------------------------------------------------
def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _check_number(name: str, value: object, *, positive: bool = False) -> None:
    if not (_is_real(value) and math.isfinite(value)):
        raise ValueError(f"{name} = {value!r}; must be a finite number")
    if positive and not value > 0:
        raise ValueError(f"{name} = {value!r}; must be > 0")
    if not positive and value < 0:
        raise ValueError(f"{name} = {value!r}; must be >= 0")


def _as_field(name: str, values: object, *, positive: bool = False) -> np.ndarray:
    """A float array, finite and >= 0 (or > 0 with ``positive``), else ValueError."""
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return arr
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)].ravel()[0]
        raise ValueError(f"{name} contains {bad!r}; all values must be finite")
    low = float(arr.min())
    if positive and not low > 0:
        raise ValueError(f"{name} has minimum {low!r}; all values must be > 0 (m)")
    if not positive and low < 0:
        raise ValueError(f"{name} has minimum {low!r}; all values must be >= 0")
    return arr


def _check_rotations(rotations: object) -> np.ndarray:
    q = np.asarray(rotations, dtype=float)
    if q.ndim != 3 or q.shape[1:] != (3, 3) or q.shape[0] < 1:
        raise ValueError(f"rotations: shape {q.shape}; expected (n, 3, 3) with n >= 1")
    if not np.all(np.isfinite(q)):
        raise ValueError("rotations: all entries must be finite")
    err = float(np.max(np.abs(np.swapaxes(q, 1, 2) @ q - np.eye(3))))
    if err > 1e-9:
        raise ValueError(
            f"rotations: max|QᵀQ − I| = {err:.3g}; each Q(t_k) must be a rotation matrix"
        )
    if np.any(np.linalg.det(q) < 0):
        raise ValueError("rotations: det Q < 0 at some step; proper rotations only")
    return q


def _check_pair(cup: SphereGrid, head: SphereGrid) -> None:
    if not isinstance(cup, SphereGrid) or not isinstance(head, SphereGrid):
        raise ValueError(f"cup, head = {cup!r}, {head!r}; both must be SphereGrid meshes")
    if cup.periodic_phi:
        raise ValueError(f"cup grid: phi_span = {cup.phi_span!r}; the cup mesh is a hemisphere "
                         "(use grid.cup_grid)")
    if not head.periodic_phi:
        raise ValueError(f"head grid: phi_span = {head.phi_span!r}; the head mesh must cover the "
                         "whole sphere (phi_span = 2π, use grid.head_grid)")
    if not math.isclose(cup.radius, head.radius, rel_tol=1e-12):
        raise ValueError(f"head grid: radius = {head.radius!r} m; must equal the cup mesh's "
                         f"{cup.radius!r} m")


# --------------------------------------------------------------------------------------
# wear laws (Eq. 4–6)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WearLaw:
    """Film-dependent Archard law of Eq. 4–5 (paper defaults).

    ``coefficient`` k_w (m³/(N·m)), ``exponent`` a, ``roughness`` composite R_a (m),
    ``lambda_cutoff``: no wear where λ = h/R_a ≥ this (full-film lubrication).

    The cut-off test allows for the binary representation of decimal inputs: λ within
    4 ulp below ``lambda_cutoff`` counts as at it (h = 120 nm, R_a = 40 nm give
    λ = 2.9999999999999996 in floating point, and that film is at the cut-off).
    """

    coefficient: float = 2e-17
    exponent: float = 2.24
    roughness: float = 40e-9
    lambda_cutoff: float = 3.0

    def __post_init__(self) -> None:
        _check_number("WearLaw.coefficient", self.coefficient)
        _check_number("WearLaw.exponent", self.exponent)
        _check_number("WearLaw.roughness", self.roughness, positive=True)
        _check_number("WearLaw.lambda_cutoff", self.lambda_cutoff, positive=True)

    @property
    def lambda_threshold(self) -> float:
        """λ below this wears: ``lambda_cutoff`` less 4 ulp (see the class docstring)."""
        return self.lambda_cutoff * (1.0 - 4.0 * np.finfo(float).eps)

    def film_ratio(self, h: np.ndarray) -> np.ndarray:
        """λ = h / R_a (Eq. 5)."""
        return np.asarray(h, dtype=float) / self.roughness

    def film_factor(self, h: np.ndarray) -> np.ndarray:
        """``(R_a/h)^a = λ^(−a)`` where λ < λ_cut, else 0 (``h`` > 0, m)."""
        lam = self.film_ratio(_as_field("wear law: film h", h, positive=True))
        return self._factor(lam)

    def _factor(self, lam: np.ndarray) -> np.ndarray:
        out = np.zeros_like(lam)
        worn = lam < self.lambda_threshold
        out[worn] = lam[worn] ** (-self.exponent)
        return out

    def rate(self, p: np.ndarray, speed: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Linear wear rate ``k_w p |v| (R_a/h)^a`` (m/s) where λ < λ_cut, else 0 (Eq. 4–5).

        ``p`` (Pa) >= 0, ``speed`` (m/s) >= 0, ``h`` (m) > 0, broadcast together.
        """
        p = _as_field("wear law: pressure p", p)
        speed = _as_field("wear law: sliding speed", speed)
        lam = self.film_ratio(_as_field("wear law: film h", h, positive=True))
        return (self.coefficient * p) * speed * self._factor(lam)


@dataclass(frozen=True)
class ArchardLaw:
    """Dry-contact Archard wear, ``rate = k p |v|`` (DESIGN §3.8, the literature baseline).

    ``coefficient`` k (m³/(N·m)) is the steady one; with ``running_in_coefficient`` and
    ``running_in_cycles`` (both or neither) the first ``running_in_cycles`` cycles use the
    running-in coefficient. The film plays no part.
    """

    coefficient: float = 2e-17
    running_in_coefficient: float | None = None
    running_in_cycles: int | None = None

    def __post_init__(self) -> None:
        _check_number("ArchardLaw.coefficient", self.coefficient)
        a, n = self.running_in_coefficient, self.running_in_cycles
        if (a is None) != (n is None):
            given = "running_in_coefficient" if a is not None else "running_in_cycles"
            value = a if a is not None else n
            raise ValueError(f"ArchardLaw.{given} = {value!r}; give running_in_coefficient and "
                             "running_in_cycles together (both or neither)")
        if a is not None:
            _check_number("ArchardLaw.running_in_coefficient", a)
            if not (isinstance(n, numbers.Integral) and not isinstance(n, bool) and n >= 1):
                raise ValueError(f"ArchardLaw.running_in_cycles = {n!r}; must be an integer >= 1")

    def coefficient_at(self, cycles_done: float) -> float:
        """The coefficient of the cycle after ``cycles_done`` completed cycles."""
        _check_number("cycles_done", cycles_done)
        if self.running_in_cycles is not None and cycles_done < self.running_in_cycles:
            return float(self.running_in_coefficient)
        return float(self.coefficient)

    def coefficient_cycles(self, cycles_done: float, n_cycles: float) -> float:
        """``∫ k dN`` over the cycles ``[cycles_done, cycles_done + n_cycles)`` (m³/(N·m)).

        For fixed fields the wear of these cycles is this times the wear of one cycle at unit
        coefficient; use it for an update that straddles the end of running-in.
        """
        _check_number("cycles_done", cycles_done)
        _check_number("n_cycles", n_cycles)
        if self.running_in_cycles is None:
            return float(self.coefficient) * n_cycles
        run = min(max(self.running_in_cycles - cycles_done, 0.0), n_cycles)
        return float(self.running_in_coefficient) * run + float(self.coefficient) * (
            n_cycles - run)

    def rate(self, p: np.ndarray, speed: np.ndarray, cycles_done: float = 0) -> np.ndarray:
        """Linear wear rate ``k p |v|`` (m/s) with ``k = coefficient_at(cycles_done)``."""
        p = _as_field("wear law: pressure p", p)
        speed = _as_field("wear law: sliding speed", speed)
        return (self.coefficient_at(cycles_done) * p) * speed


#: The paper's law (Eq. 4–5 with its Table 1 / §3 values).
PAPER_WEAR_LAW = WearLaw()

Law = WearLaw | ArchardLaw


def wear_depth(law: Law, p: np.ndarray, speed: np.ndarray, h: np.ndarray | None, dt: float,
               cycles_done: float = 0) -> np.ndarray:
    """Linear wear of one time step, ``rate · Δt`` (m, Eq. 6); ``h`` is unused by Archard."""
    _check_number("dt", dt, positive=True)
    if isinstance(law, ArchardLaw):
        return law.rate(p, speed, cycles_done) * dt
    if isinstance(law, WearLaw):
        if h is None:
            raise ValueError("wear_depth: h = None; the lubricated wear law needs the film")
        return law.rate(p, speed, h) * dt
    raise ValueError(f"law = {law!r}; expected a WearLaw or an ArchardLaw")


# --------------------------------------------------------------------------------------
# frame samplers
# --------------------------------------------------------------------------------------
def _interpolation_matrix(index: np.ndarray, weight: np.ndarray, shape: tuple[int, int]
                          ) -> sp.csr_matrix:
    """CSR matrix with 4 entries per row from bilinear ``(4, rows)`` indices and weights."""
    rows = index.shape[1]
    return sp.csr_matrix(
        (np.ascontiguousarray(weight.T).ravel(), np.ascontiguousarray(index.T).ravel(),
         np.arange(0, 4 * rows + 1, 4)), shape=shape)


@dataclass(frozen=True, eq=False)
class HeadSampler:
    """Cup-mesh fields at the head cells' current places, every step of a gait (built once):
    the head's wear of Eq. 6 is the cup-mesh rate read where each head point is.

    At step ``k`` the head cell ``X`` sits at ``Q(t_k) X`` in the cup frame. Samples are kept
    only for head cells inside the cup hemisphere at their step (about half of them); the
    others see ``p = 0`` (no wear). Sample ``s`` belongs to step ``k`` for
    ``offsets[k] <= s < offsets[k+1]`` and to the head cell ``cells[s]`` (flat index);
    ``matrix`` (samples × n·N_cup, 4 bilinear weights a row) acts on the fields of all steps
    stacked, ``values.reshape(-1)`` of shape ``(n, nθ, nφ)``.

    Memory: about ``n · N_head / 2`` samples of 4 entries of 12 bytes (float64 weight + int32
    index) plus 8 bytes (row pointer, cell): 56 bytes a sample, ≈ 0.9 MB a step and 92 MB in
    all at 128² × 100 steps (N_head = 2 · 128²), ≈ 3.7 MB a step and 370 MB at 256² × 100
    steps. Build with :meth:`build`.
    """

    cup: SphereGrid
    head: SphereGrid
    rotations: np.ndarray
    offsets: np.ndarray
    cells: np.ndarray
    matrix: sp.csr_matrix

    @classmethod
    def build(cls, cup: SphereGrid, head: SphereGrid, rotations: np.ndarray) -> HeadSampler:
        """Weights for the orientations ``rotations`` (n, 3, 3) = ``Q(t_k)`` (head → cup)."""
        _check_pair(cup, head)
        q = _check_rotations(rotations)
        n = q.shape[0]
        n_cup = cup.n_theta * cup.n_phi
        x = head.normals().reshape(3, -1)
        placed = np.einsum("kij,jc->kic", q, x)  # (n, 3, N_head): Q(t_k) X
        # only points in (or at the edge of) the cup half-space y >= 0 can be inside; the
        # exact test is bilinear_weights' own ``inside``
        step, cell = np.nonzero(placed[:, 1, :] > -1e-12)
        pts = placed[step, :, cell].T
        theta, phi = cartesian_to_angles(pts)
        index, weight, inside = bilinear_weights(cup, theta, phi)
        step, cell = step[inside], cell[inside]
        index = index[:, inside] + (step * n_cup)[None, :]
        matrix = _interpolation_matrix(index, weight[:, inside], (step.size, n * n_cup))
        offsets = np.searchsorted(step, np.arange(n + 1)).astype(np.int64)
        cells = cell.astype(np.int32)
        for arr in (q, offsets, cells):
            arr.setflags(write=False)
        return cls(cup, head, q, offsets, cells, matrix)

    @property
    def n_steps(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def n_samples(self) -> int:
        return int(self.cells.size)

    @property
    def nbytes(self) -> int:
        """Memory held by the weights, indices and bookkeeping (bytes)."""
        m = self.matrix
        return int(m.data.nbytes + m.indices.nbytes + m.indptr.nbytes + self.cells.nbytes
                   + self.offsets.nbytes)

    def steps(self) -> np.ndarray:
        """Step index of every sample, shape ``(n_samples,)``."""
        return np.repeat(np.arange(self.n_steps), np.diff(self.offsets))

    def _check_stack(self, name: str, values: object) -> np.ndarray:
        arr = np.asarray(values, dtype=float)
        expected = (self.n_steps, *self.cup.shape)
        if arr.shape != expected:
            raise ValueError(f"{name}: shape {arr.shape}; expected {expected} "
                             "(steps, n_theta, n_phi of the cup mesh)")
        return arr

    def sample(self, values: np.ndarray) -> np.ndarray:
        """Cup fields ``(n, nθ, nφ)`` interpolated at the samples, shape ``(n_samples,)``."""
        arr = self._check_stack("HeadSampler.sample: values", values)
        return self.matrix @ arr.reshape(-1)

    def to_head(self, values: np.ndarray) -> np.ndarray:
        """Cup fields ``(n, nθ, nφ)`` seen by the head mesh, ``(n, nθ_h, nφ_h)``; 0 outside."""
        out = np.zeros((self.n_steps, self.head.n_theta * self.head.n_phi))
        out[self.steps(), self.cells] = self.sample(values)
        return out.reshape(self.n_steps, *self.head.shape)


@dataclass(frozen=True, eq=False)
class CupSampler:
    """The head mesh's field seen by the cup mesh at every step: ``w(Q(t_k)ᵀ n)`` (built once).

    ``matrix`` (n·N_cup × N_head, 4 bilinear weights a row, φ periodic on the head mesh) maps
    a head field to the stacked cup-mesh fields of all steps. Memory: ``n · N_cup · 4``
    entries of 12 bytes plus 4 bytes a row: ≈ 85 MB at 128² × 100 steps, ≈ 340 MB at
    256² × 100 steps. Build with :meth:`build`.
    """

    cup: SphereGrid
    head: SphereGrid
    rotations: np.ndarray
    matrix: sp.csr_matrix

    @classmethod
    def build(cls, cup: SphereGrid, head: SphereGrid, rotations: np.ndarray) -> CupSampler:
        _check_pair(cup, head)
        q = _check_rotations(rotations)
        n_head = head.n_theta * head.n_phi
        nrm = cup.normals().reshape(3, -1)
        placed = np.einsum("kji,jc->kic", q, nrm)  # (n, 3, N_cup): Q(t_k)ᵀ n
        theta, phi = cartesian_to_angles(np.moveaxis(placed, 1, 0).reshape(3, -1))
        index, weight, _ = bilinear_weights(head, theta, phi)
        matrix = _interpolation_matrix(index, weight, (index.shape[1], n_head))
        q.setflags(write=False)
        return cls(cup, head, q, matrix)

    @property
    def n_steps(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def nbytes(self) -> int:
        m = self.matrix
        return int(m.data.nbytes + m.indices.nbytes + m.indptr.nbytes)

    def seen(self, head_values: np.ndarray) -> np.ndarray:
        """``head_values`` (nθ_h, nφ_h) seen by the cup mesh at every step, (n, nθ, nφ).

        With the head's accumulated wear this is the ``w_head(Q(t)ᵀ n)`` of Eq. 16.
        """
        arr = np.asarray(head_values, dtype=float)
        if arr.shape != self.head.shape:
            raise ValueError(f"CupSampler.seen: head_values shape {arr.shape}; expected "
                             f"{self.head.shape} (the head mesh)")
        return (self.matrix @ arr.reshape(-1)).reshape(self.n_steps, *self.cup.shape)


# --------------------------------------------------------------------------------------
# one cycle (Eq. 6–9), updates (Eq. 10), volumes (Eq. 11–12)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CycleWear:
    """Wear of one gait cycle (Eq. 9).

    ``cup_depth`` (nθ, nφ) and ``head_depth`` (nθ_h, nφ_h): linear wear per cycle (m) on the
    cup and head meshes; ``cup_step_volume``, ``head_step_volume`` (n,): volume worn in each
    step (m³), the paper's Fig. 7.
    """

    cup_depth: np.ndarray
    head_depth: np.ndarray
    cup_step_volume: np.ndarray
    head_step_volume: np.ndarray

    @property
    def cup_volume(self) -> float:
        """Cup volume worn in the cycle (m³)."""
        return float(np.sum(self.cup_step_volume))

    @property
    def head_volume(self) -> float:
        """Head volume worn in the cycle (m³)."""
        return float(np.sum(self.head_step_volume))


def _rates(law: Law, p: np.ndarray, lam: np.ndarray | None, speed: np.ndarray,
           cycles_done: float) -> np.ndarray:
    if isinstance(law, ArchardLaw):
        return (law.coefficient_at(cycles_done) * p) * speed
    return (law.coefficient * p) * speed * lam ** (-law.exponent)


def _speeds(omega: np.ndarray, normals: np.ndarray, radius: float) -> np.ndarray:
    """``|ω_s × R n_s|`` for rows ``omega`` (m, 3) and ``normals`` (m, 3)."""
    v = np.cross(omega, normals)
    return radius * np.sqrt(np.einsum("ij,ij->i", v, v))


def _accumulate(where: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """``out[where] += values`` for repeated indices, float64 even when nothing is worn."""
    return np.bincount(where, weights=values, minlength=size).astype(float, copy=False)


def _worn(law: Law, p: np.ndarray, lam: np.ndarray | None) -> np.ndarray:
    """Where the rate can be non-zero: p > 0 (and λ < λ_cut for the lubricated law)."""
    worn = p > 0
    if isinstance(law, WearLaw):
        worn &= lam < law.lambda_threshold
    return worn


HEAD_SAMPLING = ("rate", "fields")


def cycle_wear(law: Law, cup_grid: SphereGrid, head_sampler: HeadSampler, p: np.ndarray,
               h: np.ndarray | None, omega: np.ndarray, dt: float,
               cycles_done: float = 0, head_sampling: str = "rate") -> CycleWear:
    """Cup and head wear of one cycle (Eq. 6–9).

    ``p``, ``h`` (n, nθ, nφ): each step's pressure (Pa) and film (m) on the cup mesh (``h``
    may be None for :class:`ArchardLaw`, whose pressure comes from a dry-contact solve);
    ``omega`` (n, 3) rad/s: the head's angular velocity relative to the cup, cup frame;
    ``dt`` (s): the time step. ``head_sampler`` holds the same steps' orientations.
    ``cycles_done`` picks the Archard coefficient (running-in); the lubricated law ignores it.

    Cup: ``Σ_k rate(p_k, |ω_k × R n|, h_k) Δt`` at every cup cell. Head, at every head cell X:

    * ``head_sampling="rate"`` (default): the cup mesh's wear-rate field of step k interpolated
      at ``Q(t_k) X``. Both surfaces wear at the same rate at the same contact point (same p,
      |v| and h), so this is the same physical field moved with the head; bilinear
      interpolation keeps its integral to second order, so cup and head volumes agree.
    * ``head_sampling="fields"`` (the paper's wording, Eq. 6 text): ``p`` and ``h``
      interpolated at ``Q(t_k) X`` and the law applied there with ``|ω_k × R Q(t_k) X|``.
      Interpolating the inputs of the steep law (λ^−2.24 with its cut-off) biases the head low
      on coarse meshes: 21 % at 32², 5.6 % at 64², 1.5 % at 128² for a smooth contact, and
      far more once the wear localises the thin film into a few cells.
    """
    if head_sampling not in HEAD_SAMPLING:
        raise ValueError(f"cycle_wear: head_sampling = {head_sampling!r}; allowed: "
                         f"{', '.join(HEAD_SAMPLING)}")
    if not isinstance(law, WearLaw | ArchardLaw):
        raise ValueError(f"law = {law!r}; expected a WearLaw or an ArchardLaw")
    if not isinstance(head_sampler, HeadSampler):
        raise ValueError(f"head_sampler = {head_sampler!r}; expected a HeadSampler")
    if head_sampler.cup.shape != cup_grid.shape or not math.isclose(
            head_sampler.cup.radius, cup_grid.radius, rel_tol=1e-12):
        raise ValueError(f"cup_grid {cup_grid.shape}, R = {cup_grid.radius!r} m; the head "
                         f"sampler was built for {head_sampler.cup.shape}, R = "
                         f"{head_sampler.cup.radius!r} m")
    _check_number("dt", dt, positive=True)
    _check_number("cycles_done", cycles_done)
    n = head_sampler.n_steps
    p = _as_field("cycle_wear: pressure p", head_sampler._check_stack("cycle_wear: p", p))
    lubricated = isinstance(law, WearLaw)
    if lubricated:
        if h is None:
            raise ValueError("cycle_wear: h = None; the lubricated wear law needs the film")
        h = _as_field("cycle_wear: film h", head_sampler._check_stack("cycle_wear: h", h),
                      positive=True)
    w = np.asarray(omega, dtype=float)
    if w.shape != (n, 3) or not np.all(np.isfinite(w)):
        raise ValueError(f"cycle_wear: omega shape {w.shape}; expected ({n}, 3), finite (rad/s)")
    radius = cup_grid.radius
    n_cup = cup_grid.n_theta * cup_grid.n_phi

    # cup (Eq. 6 on the cup mesh); evaluate the law only where it can be non-zero
    p_flat = p.reshape(n, n_cup)
    lam_flat = h.reshape(n, n_cup) / law.roughness if lubricated else None
    step, cell = np.nonzero(_worn(law, p_flat, lam_flat))
    normals = cup_grid.normals().reshape(3, -1)
    rate = _rates(law, p_flat[step, cell], lam_flat[step, cell] if lubricated else None,
                  _speeds(w[step], normals[:, cell].T, radius), cycles_done)
    depth = rate * dt
    cup_depth = _accumulate(cell, depth, n_cup)
    area = cup_grid.cell_areas().reshape(-1)
    cup_step_volume = _accumulate(step, depth * area[cell], n)

    # head (Eq. 6 on the head mesh)
    head = head_sampler.head
    n_head = head.n_theta * head.n_phi
    h_area = head.cell_areas().reshape(-1)
    if head_sampling == "rate":
        rate_field = np.zeros((n, n_cup))
        rate_field[step, cell] = rate
        rs = head_sampler.sample(rate_field.reshape(n, *cup_grid.shape))
        sel = np.nonzero(rs > 0)[0]
        s_step = np.searchsorted(head_sampler.offsets, sel, side="right") - 1
        s_cell = head_sampler.cells[sel]
        depth = rs[sel] * dt
    else:
        ps = head_sampler.sample(p)
        lam_s = head_sampler.sample(h) / law.roughness if lubricated else None
        sel = np.nonzero(_worn(law, ps, lam_s))[0]
        s_step = np.searchsorted(head_sampler.offsets, sel, side="right") - 1
        s_cell = head_sampler.cells[sel]
        # |ω × R Q X| = |(Qᵀ ω) × R X|
        w_head = np.einsum("kji,kj->ki", head_sampler.rotations, w)
        h_normals = head.normals().reshape(3, -1)
        rate_h = _rates(law, ps[sel], lam_s[sel] if lubricated else None,
                        _speeds(w_head[s_step], h_normals[:, s_cell].T, radius), cycles_done)
        depth = rate_h * dt
    head_depth = _accumulate(s_cell, depth, n_head)
    head_step_volume = _accumulate(s_step, depth * h_area[s_cell], n)
    return CycleWear(cup_depth.reshape(cup_grid.shape), head_depth.reshape(head.shape),
                     cup_step_volume, head_step_volume)


def apply_update(w_cup: np.ndarray, w_head: np.ndarray, cycle: CycleWear, n_cycles: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Surfaces after ``n_cycles`` more cycles of the same wear (Eq. 10); new arrays.

    ``w_cup`` and ``w_head``: accumulated linear wear (m) on the cup and head meshes.
    """
    _check_number("n_cycles", n_cycles)
    a = np.asarray(w_cup, dtype=float)
    b = np.asarray(w_head, dtype=float)
    if a.shape != cycle.cup_depth.shape:
        raise ValueError(f"apply_update: w_cup shape {a.shape}; expected "
                         f"{cycle.cup_depth.shape}")
    if b.shape != cycle.head_depth.shape:
        raise ValueError(f"apply_update: w_head shape {b.shape}; expected "
                         f"{cycle.head_depth.shape}")
    return a + n_cycles * cycle.cup_depth, b + n_cycles * cycle.head_depth


def volume(grid: SphereGrid, depth: np.ndarray) -> float:
    """Worn volume ``Σ depth × A`` (m³) with the exact cell areas (Eq. 11–12)."""
    d = np.asarray(depth, dtype=float)
    if d.shape != grid.shape:
        raise ValueError(f"volume: depth shape {d.shape}; expected the grid's {grid.shape}")
    return float(np.sum(d * grid.cell_areas()))


def film_statistics(law: WearLaw, grid: SphereGrid, p: np.ndarray, h: np.ndarray) -> dict:
    """Film and λ statistics of a cycle (the result file's per-update columns).

    ``p``, ``h``: the cycle's pressure (Pa) and film (m), shape (steps, nθ, nφ) on ``grid``.
    λ = h / R_a (Eq. 4). "Loaded" cells are those with p > 0, weighted by their exact areas
    (Eq. 11) and summed over the steps: ``low_lambda_fraction`` is the loaded area with λ
    below ``law.lambda_cutoff`` over all loaded area. ``lambda_load_mean`` is λ averaged with
    the load, Σ p λ A / Σ p A over the cells and steps: the film parameter where the load is
    carried. (An area mean over the loaded cells would be the thick inlet's, hundreds at
    256².) Where nothing is loaded: 0 and the area mean over the whole surface. ``h_min``
    and ``lambda_min`` are over every cell and step, ``h_min_mean`` is the steps' mean of
    their minimum film.
    """
    p = np.asarray(p, dtype=float)
    h = np.asarray(h, dtype=float)
    if p.shape != h.shape or p.ndim != 3 or p.shape[1:] != grid.shape:
        raise ValueError(f"film_statistics: p {p.shape} and h {h.shape} must both be "
                         f"(steps, {grid.shape[0]}, {grid.shape[1]})")
    loaded = p > 0
    lam = h / law.roughness
    area = np.broadcast_to(grid.cell_areas()[None], p.shape)
    a_loaded = float(np.sum(area[loaded]))
    low = loaded & (lam < law.lambda_cutoff)
    w = p * area  # the load on each cell and step (N, along the normals)
    w_sum = float(np.sum(w[loaded]))
    if a_loaded > 0 and w_sum > 0:
        low_fraction = float(np.sum(area[low])) / a_loaded
        lam_mean = float(np.sum((lam * w)[loaded])) / w_sum
    else:  # nothing loaded (no lubricated cycle carries its load so): the whole surface
        low_fraction = 0.0
        lam_mean = float(np.sum(lam * area)) / float(np.sum(area))
    return {
        "h_min": float(h.min()),
        "h_min_mean": float(h.reshape(len(h), -1).min(axis=1).mean()),
        "low_lambda_fraction": low_fraction,
        "lambda_min": float(lam.min()),
        "lambda_load_mean": lam_mean,
    }


# --------------------------------------------------------------------------------------
# unit helpers (edges only)
# --------------------------------------------------------------------------------------
def to_mm3(volume_m3: float | np.ndarray) -> float | np.ndarray:
    """m³ → mm³."""
    return np.asarray(volume_m3) * 1e9 if np.ndim(volume_m3) else float(volume_m3) * 1e9


def to_um(depth_m: float | np.ndarray) -> float | np.ndarray:
    """m → µm."""
    return np.asarray(depth_m) * 1e6 if np.ndim(depth_m) else float(depth_m) * 1e6


def to_mm3_per_mc(volume_per_cycle_m3: float | np.ndarray) -> float | np.ndarray:
    """Wear rate: m³ per cycle → mm³ per million cycles."""
    return to_mm3(volume_per_cycle_m3) * 1e6
