"""Finite-volume Reynolds equation on the cup's hemisphere (Eq. 13, DESIGN §3.5).

The equation in conservative form on the sphere of radius R,

    ∇·(h³/η ∇p) = 6 ∇·(h v) + 12 ∂h/∂t,        v = ω_rel × R n,

is Eq. 13 divided by R² sin²θ (for ω = (ω_x, ω_y, 0); ``v`` is a rigid rotation, so
``∇·(h v) = v·∇h``). It is integrated over each (θ, φ) cell of the cup mesh:

    L_i(p, h) = Σ_f C_f (p_nb − p_i)  −  6 Σ_f s_f h_up(f) U_f  −  12 A_i (h_i − h_i^old)/Δt

* ``C_f`` are the Poiseuille face conductances: (h³/η) averaged between the two cells times
  the face length over the centre distance (θ-faces: sinθ_f Δφ/Δθ; φ-faces: Δθ/(sinθ_i Δφ)).
  On the rim (φ = 0, π) the pressure is zero on the face (half-cell distance); the θ-poles are
  points of the rim with zero face length.
* ``U_f`` is the exact integral of ``v·ν`` over face f (m²/s), so the discrete velocity field is
  exactly divergence free, as the rigid rotation is; ``s_f = ±1`` is the outward sign and
  ``h_f`` the upwind face film: second-order upwind with a minmod limiter by default
  (``scheme=2``), first-order ``h_up`` with ``scheme=1``.
* Backward Euler for ∂h/∂t (``dt = inf`` gives the steady equation).

Every term has units of m³/s. ``L = 0`` is the discrete Reynolds equation; the solver adds
cavitation and the boundary film as complementarity conditions (see :mod:`.ehl`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..grid import SphereGrid
from . import kernels

__all__ = [
    "FaceGeometry", "face_geometry", "velocity_fluxes", "velocity_fluxes_plain", "residual",
    "residual_plain", "jacobians", "jacobian_stencils", "jacobian_stencils_plain",
    "StencilPattern", "stencil_pattern", "box_offsets", "OFFSETS_5", "OFFSETS_9",
]


@dataclass(frozen=True, eq=False)
class FaceGeometry:
    """Geometric factors of the finite-volume cells of a hemisphere mesh (built once)."""

    grid: SphereGrid
    area: np.ndarray = field(repr=False)  # (nθ, nφ) exact cell areas, m²
    normals: np.ndarray = field(repr=False)  # (3, nθ, nφ)
    g_theta: np.ndarray = field(repr=False)  # (nθ-1,) sinθ_{i+½} Δφ/Δθ on interior θ-faces
    g_phi: np.ndarray = field(repr=False)  # (nθ,) Δθ/(sinθ_i Δφ) on interior φ-faces
    g_rim: np.ndarray = field(repr=False)  # (nθ,) Δθ/(sinθ_i Δφ/2) on the φ = 0, π faces
    g_trim: tuple = (0.0, 0.0)  # sinθ_b Δφ/(Δθ/2) on the θ-boundaries (0 at the poles)


def face_geometry(grid: SphereGrid) -> FaceGeometry:
    if grid.periodic_phi:
        raise ValueError("reynolds: the lubrication mesh must be the cup hemisphere or a patch "
                         "of it (phi_span <= pi), not the periodic head sphere")
    tf = grid.theta_faces[1:-1]
    g_theta = np.sin(tf) * grid.dphi / grid.dtheta
    g_phi = grid.dtheta / (np.sin(grid.theta) * grid.dphi)
    sb = [np.sin(t) if min(t, np.pi - t) > 1e-12 else 0.0
          for t in (grid.theta_faces[0], grid.theta_faces[-1])]
    g_trim = tuple(float(v) * grid.dphi / (0.5 * grid.dtheta) for v in sb)
    return FaceGeometry(grid, grid.cell_areas(), grid.normals(), g_theta, g_phi, 2.0 * g_phi,
                        g_trim)


@functools.lru_cache(maxsize=32)
def _flux_trig(grid: SphereGrid):
    """The ω-independent factors of :func:`velocity_fluxes` for ``grid`` (cached by the grid
    object: a solver calls it at every step with its own grid)."""
    tf, pf = grid.theta_faces, grid.phi_faces
    out = (np.diff(np.sin(pf)), np.diff(np.cos(pf)), np.sin(tf), np.diff(np.sin(tf)),
           -np.diff(np.cos(tf)), np.sin(pf), np.cos(pf))
    for a in out:
        a.flags.writeable = False
    return out


def velocity_fluxes(grid: SphereGrid, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact face integrals of v·ν for v = ω × R n (Eq. 7–8 are the components of v).

    Returns ``(U_theta, U_phi)`` with shapes ``(nθ+1, nφ)`` (all θ-faces, +θ direction) and
    ``(nθ, nφ+1)`` (all φ-faces, +φ direction), in m²/s. Computed by the compiled
    :func:`.kernels.velocity_fluxes`, equal to :func:`velocity_fluxes_plain` bit for bit.
    """
    wx, wy, wz = (float(c) for c in omega)
    return kernels.velocity_fluxes(wx, wy, wz, float(grid.radius**2), *_flux_trig(grid))


def velocity_fluxes_plain(grid: SphereGrid,
                          omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`velocity_fluxes` in numpy (the definition)."""
    wx, wy, wz = (float(c) for c in omega)
    r2 = grid.radius**2
    dsin_p, dcos_p, sin_t, dsin_t, dcos_t, sin_p, cos_p = _flux_trig(grid)
    # θ-face at θ_f over [φ_a, φ_b]: R² sinθ_f [ω_y (sinφ_b − sinφ_a) + ω_x (cosφ_b − cosφ_a)]
    u_theta = r2 * np.outer(sin_t, wy * dsin_p + wx * dcos_p)
    # φ-face at φ_f over [θ_a, θ_b]:
    #   R² [−(ω_y sinφ_f + ω_x cosφ_f)(sinθ_b − sinθ_a) + ω_z (cosθ_a − cosθ_b)]
    u_phi = r2 * (-np.outer(dsin_t, wy * sin_p + wx * cos_p) + wz * dcos_t[:, None])
    return u_theta, u_phi


def _upwind_stencil(h: np.ndarray, u: np.ndarray, axis: int, scheme: int):
    """Cells (indices along ``axis``) and weights of the film on the interior faces.

    ``scheme=1``: first-order upwind, h_f = h_up. ``scheme=2``: second-order upwind with the
    minmod limiter, h_f = h_up + ½ minmod(h_up − h_upup, h_down − h_up), which stays between
    the neighbouring films (an unlimited linear upwind face film turns negative at the steep
    inlet of the contact). Next to the rim it falls back to first order.
    Returns ``[(i_up, w_up), (i_upup, w_upup), (i_down, w_down)]``, each of the faces' shape.

    The plain (index-array) form, the definition :func:`.kernels.residual` and
    :func:`.kernels.jacobian_stencils` follow.
    """
    n_along = h.shape[axis]
    f = np.arange(n_along - 1)
    f = f[:, None] if axis == 0 else f[None, :]
    pos = u > 0
    i_up = np.broadcast_to(np.where(pos, f, f + 1), u.shape)
    i_dn = np.broadcast_to(np.where(pos, f + 1, f), u.shape)
    i_uu = np.where(pos, f - 1, f + 2)
    valid = (i_uu >= 0) & (i_uu <= n_along - 1)
    i_uu = np.broadcast_to(np.clip(i_uu, 0, n_along - 1), u.shape)
    w_up = np.ones(u.shape)
    w_uu = np.zeros(u.shape)
    w_dn = np.zeros(u.shape)
    if scheme == 2:
        take = _take(h, axis)
        a = take(i_up) - take(i_uu)
        b = take(i_dn) - take(i_up)
        lim = valid & (a * b > 0)
        first = lim & (np.abs(a) <= np.abs(b))  # h_f = 1.5 h_up − 0.5 h_upup
        second = lim & ~first  # h_f = 0.5 h_up + 0.5 h_down
        w_up = np.where(first, 1.5, np.where(second, 0.5, 1.0))
        w_uu = np.where(first, -0.5, 0.0)
        w_dn = np.where(second, 0.5, 0.0)
    elif scheme != 1:
        raise ValueError(f"reynolds: couette_scheme = {scheme!r}; allowed: 1 or 2")
    return [(i_up, w_up), (i_uu, w_uu), (i_dn, w_dn)]


def _take(a: np.ndarray, axis: int):
    if axis == 0:
        j = np.arange(a.shape[1])[None, :]
        return lambda i: a[i, j]
    i0 = np.arange(a.shape[0])[:, None]
    return lambda j: a[i0, j]


def _face_film(h: np.ndarray, u: np.ndarray, axis: int, scheme: int) -> np.ndarray:
    if scheme == 1:
        # first-order upwind by slices: the same values as the general stencil below
        # (1 · h_up + 0 · h_upup + 0 · h_down), without its index arrays
        lo, hi = (h[:-1], h[1:]) if axis == 0 else (h[:, :-1], h[:, 1:])
        return np.where(u > 0, lo, hi)
    take = _take(h, axis)
    return sum(w * take(i) for i, w in _upwind_stencil(h, u, axis, scheme))


def _conductances(geom: FaceGeometry, eps: np.ndarray):
    """Face conductances from the cell values ε = h³/η (arithmetic face average)."""
    c_t = 0.5 * (eps[1:, :] + eps[:-1, :]) * geom.g_theta[:, None]
    c_p = 0.5 * (eps[:, 1:] + eps[:, :-1]) * geom.g_phi[:, None]
    c_r0 = eps[:, 0] * geom.g_rim
    c_r1 = eps[:, -1] * geom.g_rim
    return c_t, c_p, c_r0, c_r1


def _check_scheme(scheme) -> int:
    if scheme not in (1, 2) or isinstance(scheme, bool):
        raise ValueError(f"reynolds: couette_scheme = {scheme!r}; allowed: 1 or 2")
    return int(scheme)


def _f64(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def residual(
    geom: FaceGeometry,
    p: np.ndarray,
    h: np.ndarray,
    eps: np.ndarray,
    u_theta: np.ndarray,
    u_phi: np.ndarray,
    h_old: np.ndarray | None,
    dt: float,
    scheme: int = 2,
) -> np.ndarray:
    """Discrete Reynolds residual ``L_i`` (m³/s) of every cell (Eq. 13, conservative
    finite volumes on the sphere); ``eps = h³/η``.

    Computed by the compiled :func:`.kernels.residual`, which equals :func:`residual_plain`
    (the definition, in numpy) bit for bit."""
    scheme = _check_scheme(scheme)
    has_old = h_old is not None and bool(np.isfinite(dt))
    p, h = _f64(p), _f64(h)
    return kernels.residual(
        p, h, _f64(eps), _f64(u_theta), _f64(u_phi), _f64(h_old) if has_old else h,
        has_old, float(dt), geom.area, geom.g_theta, geom.g_phi, geom.g_rim,
        float(geom.g_trim[0]), float(geom.g_trim[1]), scheme)


def residual_plain(
    geom: FaceGeometry,
    p: np.ndarray,
    h: np.ndarray,
    eps: np.ndarray,
    u_theta: np.ndarray,
    u_phi: np.ndarray,
    h_old: np.ndarray | None,
    dt: float,
    scheme: int = 2,
) -> np.ndarray:
    """:func:`residual` in numpy array statements: the definition the kernel follows."""
    c_t, c_p, c_r0, c_r1 = _conductances(geom, eps)
    out = np.zeros_like(p)
    # Poiseuille: net inflow Σ C (p_nb − p_i)
    f_t = c_t * (p[1:, :] - p[:-1, :])  # flux toward +θ is −f_t; inflow to lower cell = +f_t
    out[:-1, :] += f_t
    out[1:, :] -= f_t
    f_p = c_p * (p[:, 1:] - p[:, :-1])
    out[:, :-1] += f_p
    out[:, 1:] -= f_p
    out[:, 0] -= c_r0 * p[:, 0]
    out[:, -1] -= c_r1 * p[:, -1]
    if geom.g_trim[0]:
        out[0, :] -= eps[0, :] * geom.g_trim[0] * p[0, :]
    if geom.g_trim[1]:
        out[-1, :] -= eps[-1, :] * geom.g_trim[1] * p[-1, :]
    # Couette: −6 Σ_f s_f h_f U_f with upwind face films
    cou = np.zeros_like(p)
    q_t = _face_film(h, u_theta[1:-1], 0, scheme) * u_theta[1:-1]  # flux toward +θ
    cou[:-1, :] += q_t
    cou[1:, :] -= q_t
    up = u_phi
    q_p = _face_film(h, up[:, 1:-1], 1, scheme) * up[:, 1:-1]
    cou[:, :-1] += q_p
    cou[:, 1:] -= q_p
    # rim faces: the film outside is taken equal to the edge cell's (zero gradient)
    cou[:, 0] -= h[:, 0] * up[:, 0]
    cou[:, -1] += h[:, -1] * up[:, -1]
    cou[0, :] -= h[0, :] * u_theta[0, :]  # θ-boundaries: zero length at the poles
    cou[-1, :] += h[-1, :] * u_theta[-1, :]
    out -= 6.0 * cou
    if h_old is not None and np.isfinite(dt):
        out -= 12.0 * geom.area * (h - h_old) / dt
    return out


# --------------------------------------------------------------------------------------
# Jacobians in stencil form
# --------------------------------------------------------------------------------------
OFFSETS_5 = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1))
OFFSETS_9 = OFFSETS_5 + ((2, 0), (-2, 0), (0, 2), (0, -2))


def box_offsets(radius: int) -> tuple:
    """All offsets ``(di, dj)`` with ``max(|di|, |dj|) <= radius``, the centre first."""
    out = [(0, 0)]
    out += [(di, dj) for di in range(-radius, radius + 1) for dj in range(-radius, radius + 1)
            if (di, dj) != (0, 0)]
    return tuple(out)


def diamond_offsets(radius: int) -> tuple:
    """All offsets ``(di, dj)`` with ``|di| + |dj| <= radius``, the centre first."""
    out = [(0, 0)]
    out += [(di, dj) for di in range(-radius, radius + 1) for dj in range(-radius, radius + 1)
            if (di, dj) != (0, 0) and abs(di) + abs(dj) <= radius]
    return tuple(out)


@dataclass(frozen=True, eq=False)
class StencilPattern:
    """The CSR pattern of a constant-offset stencil on an (nθ, nφ) mesh, built once.

    A stencil is an array ``coef`` of shape ``(len(offsets), nθ, nφ)``: ``coef[k, i, j]`` is the
    matrix entry of row ``(i, j)`` and column ``(i + di_k, j + dj_k)``. Entries whose column
    falls off the mesh are not part of the matrix (they must be zero). :meth:`csr` turns a
    stencil into a CSR matrix by one gather, with no sorting or duplicate summation.
    """

    shape: tuple
    offsets: tuple
    indptr: np.ndarray = field(repr=False)
    indices: np.ndarray = field(repr=False)
    gather: np.ndarray = field(repr=False)

    @classmethod
    def build(cls, shape: tuple, offsets: tuple) -> StencilPattern:
        nt, nph = shape
        n = nt * nph
        ii, jj = np.meshgrid(np.arange(nt), np.arange(nph), indexing="ij")
        rows, cols, src = [], [], []
        for k, (di, dj) in enumerate(offsets):
            ok = (ii + di >= 0) & (ii + di < nt) & (jj + dj >= 0) & (jj + dj < nph)
            r = (ii * nph + jj)[ok]
            rows.append(r)
            cols.append(((ii + di) * nph + jj + dj)[ok])
            src.append(k * n + r)
        rows, cols, src = (np.concatenate(x) for x in (rows, cols, src))
        order = np.lexsort((cols, rows))
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
        return cls(tuple(shape), tuple(offsets), indptr.astype(np.int32),
                   cols[order].astype(np.int32), src[order])

    def slot(self, offset: tuple) -> int:
        return self.offsets.index(offset)

    def csr(self, coef: np.ndarray) -> sp.csr_matrix:
        n = self.shape[0] * self.shape[1]
        # copies of the index arrays: in-place methods of the result (eliminate_zeros, …)
        # must not change the shared pattern
        m = sp.csr_matrix((coef.reshape(-1)[self.gather], self.indices.copy(),
                           self.indptr.copy()), shape=(n, n))
        m.has_sorted_indices = True
        return m


def _couette_b(b: np.ndarray, slot: dict, h: np.ndarray, u_theta: np.ndarray,
               u_phi: np.ndarray, scheme: int, general: bool = False) -> None:
    """Add the interior faces' Couette terms of ``B = ∂L/∂h`` to the stencil ``b``.

    Each face's −6 U_f times the weights of its upwind cells (:func:`_upwind_stencil`). For
    the first-order scheme the upwind cell is the face's lower (U_f > 0) or upper neighbour,
    and the terms are added by slices, in the same order and with the same values as the
    general loop (``general=True`` forces the loop; the tests compare the two).
    """
    C = slot[(0, 0)]
    if scheme == 1 and not general:
        for axis, uf in ((0, u_theta[1:-1]), (1, u_phi[:, 1:-1])):
            val = -6.0 * uf
            pos = uf > 0
            v_lo = np.where(pos, val, 0.0)  # upwind cell = the lower one (d = 0)
            v_hi = np.where(~pos, val, 0.0)  # upwind cell = the upper one (d = 1)
            if axis == 0:
                b[C, :-1] += v_lo
                b[slot[(-1, 0)], 1:] -= v_lo
                b[slot[(1, 0)], :-1] += v_hi
                b[C, 1:] -= v_hi
            else:
                b[C, :, :-1] += v_lo
                b[slot[(0, -1)], :, 1:] -= v_lo
                b[slot[(0, 1)], :, :-1] += v_hi
                b[C, :, 1:] -= v_hi
        return
    for axis, uf in ((0, u_theta[1:-1]), (1, u_phi[:, 1:-1])):
        f = np.arange(uf.shape[axis])
        f = f[:, None] if axis == 0 else f[None, :]
        lo = (slice(None), slice(0, -1)) if axis == 1 else (slice(0, -1), slice(None))
        hi = (slice(None), slice(1, None)) if axis == 1 else (slice(1, None), slice(None))
        for cells, w in _upwind_stencil(h, uf, axis, scheme):
            d = cells - f
            val = -6.0 * uf * w
            for dd in (-1, 0, 1, 2):
                sel = (d == dd) & (w != 0)
                if not sel.any():
                    continue
                v = np.where(sel, val, 0.0)
                o_lo = (dd, 0) if axis == 0 else (0, dd)
                o_hi = (dd - 1, 0) if axis == 0 else (0, dd - 1)
                b[(slot[o_lo], *lo)] += v
                b[(slot[o_hi], *hi)] -= v


def jacobian_stencils(
    geom: FaceGeometry,
    p: np.ndarray,
    h: np.ndarray,
    eps: np.ndarray,
    deps_dh: np.ndarray,
    u_theta: np.ndarray,
    u_phi: np.ndarray,
    dt: float,
    scheme: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """``A = ∂L/∂p`` on :data:`OFFSETS_5` and ``B = ∂L/∂h`` on :data:`OFFSETS_5` (scheme 1) or
    :data:`OFFSETS_9` (scheme 2), as stencils (see :class:`StencilPattern`).

    ``deps_dh`` is dε/dh for ε = h³/η(γ̇(h)) (includes the shear-thinning term). Computed by
    the compiled :func:`.kernels.jacobian_stencils`, which equals
    :func:`jacobian_stencils_plain` bit for bit.
    """
    scheme = _check_scheme(scheme)
    return kernels.jacobian_stencils(
        _f64(p), _f64(h), _f64(eps), _f64(deps_dh), _f64(u_theta), _f64(u_phi), float(dt),
        geom.area, geom.g_theta, geom.g_phi, geom.g_rim, float(geom.g_trim[0]),
        float(geom.g_trim[1]), scheme)


def jacobian_stencils_plain(
    geom: FaceGeometry,
    p: np.ndarray,
    h: np.ndarray,
    eps: np.ndarray,
    deps_dh: np.ndarray,
    u_theta: np.ndarray,
    u_phi: np.ndarray,
    dt: float,
    scheme: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`jacobian_stencils` in numpy array statements, built with whole-array slices:
    the face terms of :func:`residual_plain` differentiated one by one (the definition the
    kernel follows)."""
    offsets = OFFSETS_9 if scheme == 2 else OFFSETS_5
    slot = {o: k for k, o in enumerate(offsets)}
    C, N, S, E, W = (slot[o] for o in OFFSETS_5)
    nt, nph = p.shape
    c_t, c_p, c_r0, c_r1 = _conductances(geom, eps)
    a = np.zeros((5, nt, nph))
    # --- A: Poiseuille operator -------------------------------------------------------------
    a[N, :-1] += c_t
    a[C, :-1] -= c_t
    a[S, 1:] += c_t
    a[C, 1:] -= c_t
    a[E, :, :-1] += c_p
    a[C, :, :-1] -= c_p
    a[W, :, 1:] += c_p
    a[C, :, 1:] -= c_p
    a[C, :, 0] -= c_r0
    a[C, :, -1] -= c_r1
    a[C, 0, :] -= eps[0, :] * geom.g_trim[0]
    a[C, -1, :] -= eps[-1, :] * geom.g_trim[1]

    # --- B: derivative with respect to the film ---------------------------------------------
    b = np.zeros((len(offsets), nt, nph))
    # Poiseuille coefficients: ∂/∂h_k of C_f (p_nb − p_i), C_f = ½(ε_P + ε_N) g
    dp_t = (p[1:, :] - p[:-1, :]) * 0.5 * geom.g_theta[:, None]
    b[C, :-1] += dp_t * deps_dh[:-1]
    b[N, :-1] += dp_t * deps_dh[1:]
    b[S, 1:] -= dp_t * deps_dh[:-1]
    b[C, 1:] -= dp_t * deps_dh[1:]
    dp_p = (p[:, 1:] - p[:, :-1]) * 0.5 * geom.g_phi[:, None]
    b[C, :, :-1] += dp_p * deps_dh[:, :-1]
    b[E, :, :-1] += dp_p * deps_dh[:, 1:]
    b[W, :, 1:] -= dp_p * deps_dh[:, :-1]
    b[C, :, 1:] -= dp_p * deps_dh[:, 1:]
    b[C, :, 0] -= geom.g_rim * deps_dh[:, 0] * p[:, 0]
    b[C, :, -1] -= geom.g_rim * deps_dh[:, -1] * p[:, -1]
    b[C, 0, :] -= geom.g_trim[0] * deps_dh[0, :] * p[0, :]
    b[C, -1, :] -= geom.g_trim[1] * deps_dh[-1, :] * p[-1, :]
    # Couette: −6 (±U_f) times the weights of the upwind cells in the face film. A face f
    # lies between cells f (row "lo") and f + 1 (row "hi"); a stencil cell at index i along the
    # axis is offset d = i − f from lo and d − 1 from hi.
    _couette_b(b, slot, h, u_theta, u_phi, scheme)
    b[C, :, 0] += 6.0 * u_phi[:, 0]
    b[C, :, -1] -= 6.0 * u_phi[:, -1]
    b[C, 0, :] += 6.0 * u_theta[0, :]
    b[C, -1, :] -= 6.0 * u_theta[-1, :]
    if np.isfinite(dt):
        b[C] -= 12.0 * geom.area / dt
    return a, b


_PATTERNS: dict = {}


def stencil_pattern(shape: tuple, offsets: tuple) -> StencilPattern:
    """A cached :class:`StencilPattern` (one per mesh shape and offset set)."""
    key = (tuple(shape), tuple(offsets))
    if key not in _PATTERNS:
        _PATTERNS[key] = StencilPattern.build(*key)
    return _PATTERNS[key]


def jacobians(
    geom: FaceGeometry,
    p: np.ndarray,
    h: np.ndarray,
    eps: np.ndarray,
    deps_dh: np.ndarray,
    u_theta: np.ndarray,
    u_phi: np.ndarray,
    dt: float,
    scheme: int = 2,
) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Sparse ``A = ∂L/∂p`` (at fixed film) and ``B = ∂L/∂h`` (CSR) of the Reynolds
    residual (Eq. 13), from :func:`jacobian_stencils`."""
    a, b = jacobian_stencils(geom, p, h, eps, deps_dh, u_theta, u_phi, dt, scheme)
    offs_b = OFFSETS_9 if scheme == 2 else OFFSETS_5
    return (stencil_pattern(p.shape, OFFSETS_5).csr(a),
            stencil_pattern(p.shape, offs_b).csr(b))
