"""Compiled (numba) forms of the per-iteration Reynolds work of :mod:`.reynolds` and :mod:`.ehl`.

Each kernel replaces a plain numpy function that stays in the package as its definition and
its test reference:

* :func:`residual` — :func:`.reynolds.residual` (Eq. 13 integrated over the cells);
* :func:`jacobian_stencils` — :func:`.reynolds.jacobian_stencils` (A = ∂L/∂p, B = ∂L/∂h);
* :func:`film_terms_cross` — ε = h³/η, dε/dh and η of :meth:`.ehl.EHLSolver._eps` for the
  Cross fluid (:func:`hipwear.rheology.cross` and :func:`~hipwear.rheology.cross_derivative`);
* :func:`reynolds_rows` — ``where(rey, −s_L (A dp + B dh), where(cav, dp, s_h dh))``, the
  Newton Jacobian-vector product of :meth:`.ehl.EHLSolver.solve` with A and B applied as
  stencils instead of as CSR matrices (``A @ dp`` sums a row's entries in column order; so
  does this);
* :func:`velocity_fluxes` — the face fluxes of :func:`.reynolds.velocity_fluxes_plain`;
* :func:`halo_cells` — the cells of a local Newton step, ``flatnonzero`` of
  :func:`.ehl._dilate` of the residual mask;
* :func:`sliding_speed` — ``R |ω × n|`` of :meth:`.ehl.EHLSolver.speed_plain` (Eq. 7–8),
  ``np.cross`` and the sum of squares in numpy's order (session 27: 0.17 ms a step at 64²,
  0.5 ms at 128², against 0.005 and 0.02 ms);
* :func:`local_truncated_matrix` — the truncated preconditioner matrix of
  :meth:`.ehl.EHLSolver._truncated_matrix` restricted to the cells of a local Newton step,
  ``M[cells][:, cells]``, and its e columns there (:meth:`.ehl.EHLSolver._local_matrix_plain`).

Two kernels replace no numpy code (numpy and scipy have no incomplete LU without fill):
:func:`ilu0` and :func:`ilu0_solve`, the incomplete LU without fill of a local step's matrix
and its triangular solves (session 23; their reference is the exact LU on patterns that
produce no fill and the defining property (LU)ᵢⱼ = Mᵢⱼ on the pattern, ``tests/test_kernels.py``).

They do the same floating-point operations in the same order as the code they replace, so the
results are equal bit for bit (``tests/test_kernels.py``; numba does not contract a·b + c into
fused multiply-adds unless asked to with ``fastmath``). Two exceptions: the powers of the
Cross film terms on CPUs where numpy has its own SIMD power (:func:`film_terms_cross`), and
:func:`local_truncated_matrix`, whose influence sums are not in BLAS's order (equal to
rounding; it feeds only a preconditioner). What
they save is numpy's temporaries and passes: ≈ 20 array operations per residual, ≈ 60 per
Jacobian (session 14).

Offsets and faces follow :mod:`.reynolds`: fields are ``[i_θ, j_φ]``; θ-face ``i`` lies between
cells ``i`` and ``i + 1`` (``u_theta[i + 1]``), φ-face ``j`` between ``j`` and ``j + 1``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..rheology import cross_derivative_at_rest

__all__ = ["residual", "jacobian_stencils", "reynolds_rows", "sliding_speed",
           "velocity_fluxes", "halo_cells", "film_terms_cross", "cross_film_terms",
           "local_truncated_matrix", "ilu0", "ilu0_solve"]


@njit(cache=True)
def _face(h_lo, h_hi, h_lolo, h_hihi, u, has_lolo, has_hihi, scheme):
    """Film and stencil weights of one interior face (reynolds._upwind_stencil, one face).

    Returns ``(film, pos, w_up, w_uu, w_dn)``; ``pos = u > 0`` (the upwind cell is the lower
    one). Scheme 1: ``w_up = 1``, the others 0. Scheme 2: minmod-limited second order; an
    upup cell off the mesh (``has_*`` false) keeps first order.
    """
    pos = u > 0
    if pos:
        h_up, h_dn, h_uu, valid = h_lo, h_hi, h_lolo, has_lolo
    else:
        h_up, h_dn, h_uu, valid = h_hi, h_lo, h_hihi, has_hihi
    w_up = 1.0
    w_uu = 0.0
    w_dn = 0.0
    if scheme == 2:
        a = h_up - h_uu
        b = h_dn - h_up
        if valid and a * b > 0:
            if abs(a) <= abs(b):
                w_up = 1.5
                w_uu = -0.5
            else:
                w_up = 0.5
                w_dn = 0.5
        film = w_up * h_up + w_uu * h_uu + w_dn * h_dn
    else:
        film = h_up
    return film, pos, w_up, w_uu, w_dn


@njit(cache=True)
def _face_tables(h, u_theta, u_phi, scheme):
    """Per interior face of both directions: film, direction and the three weights."""
    nt, nph = h.shape
    ft = np.empty((nt - 1, nph))
    pt = np.empty((nt - 1, nph), dtype=np.bool_)
    wt = np.empty((3, nt - 1, nph))
    for i in range(nt - 1):
        for j in range(nph):
            lolo = h[i - 1, j] if i >= 1 else h[0, j]
            hihi = h[i + 2, j] if i + 2 <= nt - 1 else h[nt - 1, j]
            f, pos, w0, w1, w2 = _face(h[i, j], h[i + 1, j], lolo, hihi, u_theta[i + 1, j],
                                       i >= 1, i + 2 <= nt - 1, scheme)
            ft[i, j] = f
            pt[i, j] = pos
            wt[0, i, j] = w0
            wt[1, i, j] = w1
            wt[2, i, j] = w2
    fp = np.empty((nt, nph - 1))
    pp = np.empty((nt, nph - 1), dtype=np.bool_)
    wp = np.empty((3, nt, nph - 1))
    for i in range(nt):
        for j in range(nph - 1):
            lolo = h[i, j - 1] if j >= 1 else h[i, 0]
            hihi = h[i, j + 2] if j + 2 <= nph - 1 else h[i, nph - 1]
            f, pos, w0, w1, w2 = _face(h[i, j], h[i, j + 1], lolo, hihi, u_phi[i, j + 1],
                                       j >= 1, j + 2 <= nph - 1, scheme)
            fp[i, j] = f
            pp[i, j] = pos
            wp[0, i, j] = w0
            wp[1, i, j] = w1
            wp[2, i, j] = w2
    return ft, pt, wt, fp, pp, wp


@njit(cache=True)
def residual(p, h, eps, u_theta, u_phi, h_old, has_old, dt, area, g_theta, g_phi, g_rim,
             g_trim0, g_trim1, scheme):
    """:func:`.reynolds.residual` (m³/s per cell); ``has_old`` false: steady (no squeeze)."""
    nt, nph = p.shape
    out = np.zeros((nt, nph))
    # Poiseuille: the face fluxes, then the cells in the order of the array statements
    f_t = np.empty((nt - 1, nph))
    for i in range(nt - 1):
        for j in range(nph):
            f_t[i, j] = 0.5 * (eps[i + 1, j] + eps[i, j]) * g_theta[i] * (p[i + 1, j] - p[i, j])
    f_p = np.empty((nt, nph - 1))
    for i in range(nt):
        for j in range(nph - 1):
            f_p[i, j] = 0.5 * (eps[i, j + 1] + eps[i, j]) * g_phi[i] * (p[i, j + 1] - p[i, j])
    ft, pt, wt, fp, pp, wp = _face_tables(h, u_theta, u_phi, scheme)
    for i in range(nt):
        for j in range(nph):
            o = 0.0
            if i < nt - 1:
                o += f_t[i, j]
            if i >= 1:
                o -= f_t[i - 1, j]
            if j < nph - 1:
                o += f_p[i, j]
            if j >= 1:
                o -= f_p[i, j - 1]
            if j == 0:
                o -= eps[i, 0] * g_rim[i] * p[i, 0]
            if j == nph - 1:
                o -= eps[i, nph - 1] * g_rim[i] * p[i, nph - 1]
            if g_trim0 != 0.0 and i == 0:
                o -= eps[0, j] * g_trim0 * p[0, j]
            if g_trim1 != 0.0 and i == nt - 1:
                o -= eps[nt - 1, j] * g_trim1 * p[nt - 1, j]
            # Couette: −6 Σ_f s_f h_f U_f
            c = 0.0
            if i < nt - 1:
                c += ft[i, j] * u_theta[i + 1, j]
            if i >= 1:
                c -= ft[i - 1, j] * u_theta[i, j]
            if j < nph - 1:
                c += fp[i, j] * u_phi[i, j + 1]
            if j >= 1:
                c -= fp[i, j - 1] * u_phi[i, j]
            if j == 0:
                c -= h[i, 0] * u_phi[i, 0]
            if j == nph - 1:
                c += h[i, nph - 1] * u_phi[i, nph]
            if i == 0:
                c -= h[0, j] * u_theta[0, j]
            if i == nt - 1:
                c += h[nt - 1, j] * u_theta[nt, j]
            o -= 6.0 * c
            if has_old:
                o -= 12.0 * area[i, j] * (h[i, j] - h_old[i, j]) / dt
            out[i, j] = o
    return out


@njit(cache=True)
def _kind_at(pos, d):
    """Which of a face's cells (0 up, 1 upup, 2 down) lies at offset ``d`` from the face's
    lower cell, for ``pos`` (U > 0: up = lower) or not (up = upper); −1 for none."""
    if pos:
        if d == 0:
            return 0
        if d == -1:
            return 1
        if d == 1:
            return 2
    else:
        if d == 1:
            return 0
        if d == 2:
            return 1
        if d == 0:
            return 2
    return -1


@njit(cache=True)
def _couette_b(b, pos, w, u, axis, nt, nph, s_m2, s_m1, s_0, s_p1, s_p2):
    """Add one direction's interior-face Couette terms to ``b`` (reynolds._couette_b).

    The plain form loops over the cell kinds (up, upup, down), then the offsets d ascending,
    and adds every face's term to its lower cell, then subtracts it from its upper cell. An
    entry (offset o, cell r) so receives at most two terms: from the face above r, whose
    kind K sits at d = o (added at step (K, o, lower)), and from the face below r, whose kind
    K' sits at d = o + 1 (subtracted at step (K', o + 1, upper)). The first comes first when
    K ≤ K'. This applies both in that order, one pass over the cells. ``s_*`` are the slots
    of the offsets −2 … 2 along ``axis`` (−1 where the offset set has none: scheme 1, whose
    upup and down weights are 0, has no terms there)."""
    slots = (s_m2, s_m1, s_0, s_p1, s_p2)
    for i in range(nt):
        for j in range(nph):
            idx = i if axis == 0 else j
            n_along = nt if axis == 0 else nph
            for o in range(-2, 3):
                k = slots[o + 2]
                if k < 0:
                    continue
                k_lo = -1
                v_lo = 0.0
                if idx < n_along - 1:  # the face above: lower cell r
                    kind = _kind_at(pos[i, j], o)
                    if kind >= 0 and w[kind, i, j] != 0.0:
                        uf = u[i + 1, j] if axis == 0 else u[i, j + 1]
                        k_lo = kind
                        v_lo = -6.0 * uf * w[kind, i, j]
                k_hi = -1
                v_hi = 0.0
                if idx >= 1:  # the face below: upper cell r
                    fi = i - 1 if axis == 0 else i
                    fj = j if axis == 0 else j - 1
                    kind = _kind_at(pos[fi, fj], o + 1)
                    if kind >= 0 and w[kind, fi, fj] != 0.0:
                        k_hi = kind
                        v_hi = -6.0 * u[i, j] * w[kind, fi, fj]
                if k_lo >= 0 and (k_hi < 0 or k_lo <= k_hi):
                    b[k, i, j] += v_lo
                    if k_hi >= 0:
                        b[k, i, j] -= v_hi
                elif k_hi >= 0:
                    b[k, i, j] -= v_hi
                    if k_lo >= 0:
                        b[k, i, j] += v_lo


@njit(cache=True)
def jacobian_stencils(p, h, eps, deps, u_theta, u_phi, dt, area, g_theta, g_phi, g_rim,
                      g_trim0, g_trim1, scheme):
    """:func:`.reynolds.jacobian_stencils`: A on OFFSETS_5, B on OFFSETS_5 (scheme 1) or
    OFFSETS_9 (scheme 2), slots in the order of those tuples.

    A mesh row at a time (session 38): each face family's terms are added along the whole row,
    in the order the cell-by-cell form took them for each entry (N, S, E, W faces, then the rim
    and the θ-boundary faces), so every entry receives the same terms in the same order and
    the bits are those of :func:`.reynolds.jacobian_stencils_plain` (``tests/test_kernels.py``)."""
    nt, nph = p.shape
    C, N, S, E, W = 0, 1, 2, 3, 4
    a = np.zeros((5, nt, nph))
    nb = 9 if scheme == 2 else 5
    b = np.zeros((nb, nt, nph))
    for i in range(nt):
        aC = a[C, i]
        bC = b[C, i]
        e0 = eps[i]
        d0 = deps[i]
        p0 = p[i]
        if i < nt - 1:
            aN = a[N, i]
            bN = b[N, i]
            e1 = eps[i + 1]
            d1 = deps[i + 1]
            p1 = p[i + 1]
            g = g_theta[i]
            for j in range(nph):
                c = 0.5 * (e1[j] + e0[j]) * g
                aN[j] += c
                aC[j] -= c
        if i >= 1:
            aS = a[S, i]
            em = eps[i - 1]
            g = g_theta[i - 1]
            for j in range(nph):
                c = 0.5 * (e0[j] + em[j]) * g
                aS[j] += c
                aC[j] -= c
        aE = a[E, i]
        aW = a[W, i]
        g = g_phi[i]
        for j in range(nph - 1):
            c = 0.5 * (e0[j + 1] + e0[j]) * g
            aE[j] += c
            aC[j] -= c
        for j in range(1, nph):
            c = 0.5 * (e0[j] + e0[j - 1]) * g
            aW[j] += c
            aC[j] -= c
        aC[0] -= e0[0] * g_rim[i]
        aC[nph - 1] -= e0[nph - 1] * g_rim[i]
        if i == 0:
            for j in range(nph):
                aC[j] -= e0[j] * g_trim0
        if i == nt - 1:
            for j in range(nph):
                aC[j] -= e0[j] * g_trim1
        # --- B, Poiseuille part
        if i < nt - 1:
            g = g_theta[i]
            for j in range(nph):
                dpt = (p1[j] - p0[j]) * 0.5 * g
                bC[j] += dpt * d0[j]
                bN[j] += dpt * d1[j]
        if i >= 1:
            bS = b[S, i]
            dm = deps[i - 1]
            pm = p[i - 1]
            g = g_theta[i - 1]
            for j in range(nph):
                dpt = (p0[j] - pm[j]) * 0.5 * g
                bS[j] -= dpt * dm[j]
                bC[j] -= dpt * d0[j]
        bE = b[E, i]
        bW = b[W, i]
        g = g_phi[i]
        for j in range(nph - 1):
            dpp = (p0[j + 1] - p0[j]) * 0.5 * g
            bC[j] += dpp * d0[j]
            bE[j] += dpp * d0[j + 1]
        for j in range(1, nph):
            dpp = (p0[j] - p0[j - 1]) * 0.5 * g
            bW[j] -= dpp * d0[j - 1]
            bC[j] -= dpp * d0[j]
        bC[0] -= g_rim[i] * d0[0] * p0[0]
        bC[nph - 1] -= g_rim[i] * d0[nph - 1] * p0[nph - 1]
        if i == 0:
            for j in range(nph):
                bC[j] -= g_trim0 * d0[j] * p0[j]
        if i == nt - 1:
            for j in range(nph):
                bC[j] -= g_trim1 * d0[j] * p0[j]
    _, pt, wt, _, pp, wp = _face_tables(h, u_theta, u_phi, scheme)
    if scheme == 2:
        _couette_b(b, pt, wt, u_theta, 0, nt, nph, 6, S, C, N, 5)
        _couette_b(b, pp, wp, u_phi, 1, nt, nph, 8, W, C, E, 7)
    else:
        _couette_b(b, pt, wt, u_theta, 0, nt, nph, -1, S, C, N, -1)
        _couette_b(b, pp, wp, u_phi, 1, nt, nph, -1, W, C, E, -1)
    steady = not np.isfinite(dt)
    for i in range(nt):
        bC = b[C, i]
        bC[0] += 6.0 * u_phi[i, 0]
        bC[nph - 1] -= 6.0 * u_phi[i, nph]
        if i == 0:
            for j in range(nph):
                bC[j] += 6.0 * u_theta[0, j]
        if i == nt - 1:
            for j in range(nph):
                bC[j] -= 6.0 * u_theta[nt, j]
        if not steady:
            ar = area[i]
            for j in range(nph):
                bC[j] -= 12.0 * ar[j] / dt
    return a, b


@njit(cache=True)
def _accumulate(acc, st, field, i, ii, k, dj, j0, j1):
    """``acc[j] += st[k, i, j] · field[ii, j + dj]`` for the ``j`` in ``[j0, j1)`` whose
    ``j + dj`` is on the mesh (one stencil entry of a row of :func:`reynolds_rows`). Over
    slices, so that the loop's indices are known to be non-negative and it is vectorised (the
    additions of one cell stay in their order, and without ``fastmath`` nothing is fused)."""
    nph = acc.size
    j0 = max(j0, -dj)
    j1 = min(j1, nph - dj)
    if j1 <= j0:
        return
    coef = st[k, i, j0:j1]
    val = field[ii, j0 + dj:j1 + dj]
    part = acc[j0:j1]
    for q in range(coef.size):
        part[q] += coef[q] * val[q]


@njit(cache=True)
def reynolds_rows(a_st, a_k, a_di, a_dj, b_st, b_k, b_di, b_dj, dp, dh, s_l, s_h, rey, cav,
                  out):
    """``out[i] = −s_L (A dp + B dh)`` on the Reynolds rows, ``dp`` on the cavitated ones and
    ``s_h dh`` on the contact rows (all flat, length nθ·nφ); A and B as stencils, their
    offsets visited in column order (ascending di, then dj) as the CSR product sums them:
    the t-th is the stencil slot ``a_k[t]`` at offset ``(a_di[t], a_dj[t])`` (the stencils
    are read in place, not copied into that order: session 28).

    A mesh row at a time: each stencil entry is added along the whole row (vectorised, see
    :func:`_accumulate`), then the rows' branches are taken. Every cell's sums are formed from
    0 with the same terms in the same order as the cell-by-cell loop of
    :func:`reynolds_rows_at` (which this was until session 38), so the bits are equal; the
    Reynolds sums of cavitated and contact cells are formed and not used. At 256² the product
    less its deformation is ≈ 0.7 ms (30 %) cheaper a global Newton-Krylov iteration
    (session 38, ``NOTES.md``; ``benchmarks/bench_iteration_parts.py``)."""
    nt, nph = dp.shape
    sa = np.empty(nph)
    sb = np.empty(nph)
    for i in range(nt):
        sa[:] = 0.0
        sb[:] = 0.0
        for t in range(a_di.size):
            ii = i + a_di[t]
            if 0 <= ii < nt:
                _accumulate(sa, a_st, dp, i, ii, a_k[t], a_dj[t], 0, nph)
        for t in range(b_di.size):
            ii = i + b_di[t]
            if 0 <= ii < nt:
                _accumulate(sb, b_st, dh, i, ii, b_k[t], b_dj[t], 0, nph)
        base = i * nph
        for j in range(nph):
            r = base + j
            if rey[r]:
                out[r] = -s_l[r] * (sa[j] + sb[j])
            elif cav[r]:
                out[r] = dp[i, j]
            else:
                out[r] = s_h * dh[i, j]


@njit(cache=True)
def reynolds_rows_at(cells, a_st, a_k, a_di, a_dj, b_st, b_k, b_di, b_dj, dp, dh, s_l, s_h,
                     rey, cav, out):
    """:func:`reynolds_rows` on the rows ``cells`` (flat indices) only, ``out[q]`` being row
    ``cells[q]``: the same operations, bit for bit (a local Newton step's product), cell by
    cell (a local step's cells come in short runs along a row, too short for the row-wise
    form). A cell farther than the stencils' reach from the mesh's edges reads its terms by
    flat offsets, without the bounds tests (session 38: a local iteration's product less its
    deformation 0.85 against 1.15 ms at 256²); the row is written out
    here, not shared through a helper: with one (also with ``inline="always"``) the kernel ran
    8–10× slower (measured, session 20)."""
    nt, nph = dp.shape
    n = nt * nph
    na = a_di.size
    nb = b_di.size
    a_flat = a_st.ravel()
    b_flat = b_st.ravel()
    dp_flat = dp.ravel()
    dh_flat = dh.ravel()
    a_off = np.empty(na, np.int64)
    a_pl = np.empty(na, np.int64)
    b_off = np.empty(nb, np.int64)
    b_pl = np.empty(nb, np.int64)
    reach = 0
    for t in range(na):
        a_off[t] = a_di[t] * nph + a_dj[t]
        a_pl[t] = a_k[t] * n
        reach = max(reach, abs(a_di[t]), abs(a_dj[t]))
    for t in range(nb):
        b_off[t] = b_di[t] * nph + b_dj[t]
        b_pl[t] = b_k[t] * n
        reach = max(reach, abs(b_di[t]), abs(b_dj[t]))
    for q in range(cells.size):
        r = cells[q]
        i = r // nph
        j = r - i * nph
        if rey[r]:
            sa = 0.0
            sb = 0.0
            if reach <= i < nt - reach and reach <= j < nph - reach:
                for t in range(na):
                    sa += a_flat[a_pl[t] + r] * dp_flat[r + a_off[t]]
                for t in range(nb):
                    sb += b_flat[b_pl[t] + r] * dh_flat[r + b_off[t]]
            else:
                for t in range(na):
                    ii = i + a_di[t]
                    jj = j + a_dj[t]
                    if 0 <= ii < nt and 0 <= jj < nph:
                        sa += a_st[a_k[t], i, j] * dp[ii, jj]
                for t in range(nb):
                    ii = i + b_di[t]
                    jj = j + b_dj[t]
                    if 0 <= ii < nt and 0 <= jj < nph:
                        sb += b_st[b_k[t], i, j] * dh[ii, jj]
            out[q] = -s_l[r] * (sa + sb)
        elif cav[r]:
            out[q] = dp_flat[r]
        else:
            out[q] = s_h * dh_flat[r]


@njit(cache=True)
def halo_cells(phi, threshold, nt, nph, r):
    """The flat indices (ascending) of the cells within the box of radius ``r`` (θ, φ and
    diagonally; no wrap) of a cell where ``|phi| > threshold``: ``np.flatnonzero`` of
    :func:`.ehl._dilate` of that mask, in one pass (the cells of a local Newton step;
    session 28: ≈ 1.5 % of a 64² step in numpy's temporaries)."""
    # separable: first along θ, then along φ (the box is the product of the two ranges)
    rows = np.zeros((nt, nph), np.bool_)
    for i in range(nt):
        for j in range(nph):
            if abs(phi[i * nph + j]) > threshold:
                for ii in range(max(0, i - r), min(nt, i + r + 1)):
                    rows[ii, j] = True
    count = 0
    out = np.empty(nt * nph, np.int64)
    for i in range(nt):
        for j in range(nph):
            near = False
            for jj in range(max(0, j - r), min(nph, j + r + 1)):
                if rows[i, jj]:
                    near = True
                    break
            if near:
                out[count] = i * nph + j
                count += 1
    return out[:count].copy()


@njit(cache=True)
def velocity_fluxes(wx, wy, wz, r2, dsin_p, dcos_p, sin_t, dsin_t, dcos_t, sin_p, cos_p):
    """The face fluxes ``(U_θ, U_φ)`` of :func:`.reynolds.velocity_fluxes_plain` from its
    cached trigonometry, in its operations: ``R² · (sinθ_f · (ω_y Δsinφ + ω_x Δcosφ))`` and
    ``R² · (−(Δsinθ · (ω_y sinφ_f + ω_x cosφ_f)) + ω_z Δcosθ)`` (``np.outer`` is the product
    of the two factors; session 28: 1.4 % of a 64² step in numpy's temporaries)."""
    nt = dsin_t.size
    nph = dsin_p.size
    q = wy * dsin_p + wx * dcos_p
    u_theta = np.empty((nt + 1, nph))
    for i in range(nt + 1):
        for j in range(nph):
            u_theta[i, j] = r2 * (sin_t[i] * q[j])
    c = wy * sin_p + wx * cos_p
    u_phi = np.empty((nt, nph + 1))
    for i in range(nt):
        z = wz * dcos_t[i]
        for j in range(nph + 1):
            u_phi[i, j] = r2 * (-(dsin_t[i] * c[j]) + z)
    return u_theta, u_phi


@njit(cache=True)
def sliding_speed(w0, w1, w2, normals, radius):
    """``radius · |ω × n|`` at the cells, ``normals`` of shape (3, nθ, nφ): numpy's
    ``cross`` (``a₁b₂ − a₂b₁``, ``a₂b₀ − a₀b₂``, ``a₀b₁ − a₁b₀``), then ``(v₀² + v₁²) + v₂²``
    (``sum`` over the first axis), ``sqrt`` and the product with the radius."""
    _, nt, nph = normals.shape
    out = np.empty((nt, nph))
    for i in range(nt):
        for j in range(nph):
            n0 = normals[0, i, j]
            n1 = normals[1, i, j]
            n2 = normals[2, i, j]
            v0 = w1 * n2 - w2 * n1
            v1 = w2 * n0 - w0 * n2
            v2 = w0 * n1 - w1 * n0
            out[i, j] = radius * np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    return out


@njit(cache=True)
def film_terms_cross(h, speed, h_floor, eta_zero, eta_inf, alpha, beta, d_rest):
    """ε = h³/η, dε/dh and η for a Cross fluid with γ̇ = |v|/h (Eq. 14–15), the film floored
    at ``h_floor``: :meth:`.ehl.EHLSolver._eps` with :func:`hipwear.rheology.cross` and
    :func:`hipwear.rheology.cross_derivative`, in the same operations: bit for bit where
    numpy's ``power`` is the C library's ``pow``, which numba calls. Where numpy dispatches
    power to its own SIMD code (seen on an AMD Zen 5 host), it is one ulp off ``pow`` in
    ≈ 5 % of values; the solver's results then follow this kernel, not the numpy path
    (``tests/test_kernels.py``).

    Returns ``(eps, deps, eta)``. Where ``speed = 0`` the shear-thinning term of dε/dh is 0
    (dη/dγ̇ is unbounded at γ̇ = 0 for β < 1, and |v| = 0 multiplies it); where a moving
    cell's γ̇ underflows to 0, dη/dγ̇ is ``d_rest``
    (:func:`hipwear.rheology.cross_derivative_at_rest`).
    """
    nt, nph = h.shape
    eps = np.empty((nt, nph))
    deps = np.empty((nt, nph))
    eta = np.empty((nt, nph))
    d_eta = eta_zero - eta_inf
    coef = -d_eta * alpha * beta
    for i in range(nt):
        for j in range(nph):
            hs = max(h[i, j], h_floor)
            v = speed[i, j]
            rate = v / hs
            rb = rate ** beta  # the one power (γ̇^(β−1) = γ̇^β / γ̇, h³ = h·h·h)
            den = 1.0 + alpha * rb
            e = eta_inf + d_eta / den
            de = 0.0
            if v > 0:
                if rate == 0:
                    de = d_rest
                else:
                    de = coef * (rb / rate) / (den * den)
            eta[i, j] = e
            eps[i, j] = hs * hs * hs / e
            deps[i, j] = 3.0 * (hs * hs) / e + hs * v * de / (e * e)
    return eps, deps, eta


def cross_film_terms(fluid):
    """``film_terms(h, speed, h_floor)`` for :class:`~.ehl.EHLSolver` and a
    :class:`hipwear.rheology.Cross` fluid: :func:`film_terms_cross` with its parameters."""
    params = (float(fluid.eta_zero), float(fluid.eta_inf), float(fluid.alpha),
              float(fluid.beta))
    params += (float(cross_derivative_at_rest(*params)),)

    def film_terms(h, speed, h_floor):
        return film_terms_cross(np.ascontiguousarray(h, dtype=np.float64),
                                np.ascontiguousarray(speed, dtype=np.float64), float(h_floor),
                                *params)

    return film_terms


@njit(cache=True)
def local_truncated_matrix(cells, nt, nph, box_di, box_dj, order, k_os, k_o, a_st, a_box,
                           b_st, b_di, b_dj, s_l, s_h, rey, cav, con, coupled, nrm):
    """The rows and columns ``cells`` (ascending flat indices) of the truncated preconditioner
    matrix ``M[o] = −s_L rey (A[o] + sel Σ_s B_s K(o − s)) + cav δ_o0 + s_h con K(o)`` on the
    box offsets ``(box_di, box_dj)`` (``order``: the box slots in column order), as CSR
    arrays ``(indptr, indices, data)`` without zero entries, and its e columns
    ``s_L rey (B n) − s_h con n`` on those rows, shape ``(len(cells), 3)``. ``k_os[o, s]`` is
    K(o − s), ``k_o[o]`` K(o), ``a_box[t]`` the box slot of A's offset t; ``a_st``, ``b_st``
    are (offsets, nθ·nφ)."""
    n = nt * nph
    k = cells.size
    nbox = box_di.size
    nb = b_di.size
    local = np.full(n, -1, dtype=np.int64)
    for r in range(k):
        local[cells[r]] = r
    indptr = np.zeros(k + 1, dtype=np.int64)
    indices = np.empty(k * nbox, dtype=np.int64)
    data = np.empty(k * nbox)
    e_loc = np.zeros((k, 3))
    coef = np.empty(nbox)
    m = 0
    for r in range(k):
        g = cells[r]
        i = g // nph
        j = g - i * nph
        for q in range(nbox):
            coef[q] = 0.0
        if rey[g]:
            if coupled[g]:
                for q in range(nbox):
                    acc = 0.0
                    for t in range(nb):
                        acc += k_os[q, t] * b_st[t, g]
                    coef[q] = acc
            for t in range(a_box.size):
                coef[a_box[t]] += a_st[t, g]
            for q in range(nbox):
                coef[q] *= -s_l[g]
            bn0 = 0.0
            bn1 = 0.0
            bn2 = 0.0
            for t in range(nb):
                ii = i + b_di[t]
                jj = j + b_dj[t]
                if 0 <= ii < nt and 0 <= jj < nph:
                    gg = ii * nph + jj
                    bn0 += b_st[t, g] * nrm[0, gg]
                    bn1 += b_st[t, g] * nrm[1, gg]
                    bn2 += b_st[t, g] * nrm[2, gg]
            e_loc[r, 0] = s_l[g] * bn0
            e_loc[r, 1] = s_l[g] * bn1
            e_loc[r, 2] = s_l[g] * bn2
        elif cav[g]:
            coef[0] = 1.0
        elif con[g]:
            for q in range(nbox):
                coef[q] = k_o[q] * s_h
            e_loc[r, 0] = -s_h * nrm[0, g]
            e_loc[r, 1] = -s_h * nrm[1, g]
            e_loc[r, 2] = -s_h * nrm[2, g]
        for u in range(nbox):
            q = order[u]
            ii = i + box_di[q]
            jj = j + box_dj[q]
            if 0 <= ii < nt and 0 <= jj < nph and coef[q] != 0.0:
                c = local[ii * nph + jj]
                if c >= 0:
                    indices[m] = c
                    data[m] = coef[q]
                    m += 1
        indptr[r + 1] = m
    return indptr, indices[:m].copy(), data[:m].copy(), e_loc


@njit(cache=True)
def ilu0(indptr, indices, data):
    """Incomplete LU without fill, ILU(0), of a square CSR matrix M whose rows have ascending
    column indices and a stored diagonal: L (unit lower triangular) and U with the pattern of
    M, such that (LU)ᵢⱼ = Mᵢⱼ wherever Mᵢⱼ is stored (Saad, *Iterative Methods for Sparse
    Linear Systems*, §10.3, the IKJ form). No pivoting.

    Returns ``(lu, diag, ok)``: the factors in M's pattern (L strictly below the diagonal, U
    on and above it), the position of each row's diagonal in ``lu``, and ``ok`` false when a
    row has no stored diagonal or a pivot is zero (the factors are then unusable)."""
    n = indptr.size - 1
    lu = data.copy()
    diag = np.full(n, -1, np.int64)
    for i in range(n):
        for q in range(indptr[i], indptr[i + 1]):
            if indices[q] == i:
                diag[i] = q
        if diag[i] < 0:
            return lu, diag, False
    pos = np.full(n, -1, np.int64)  # position in row i of each column, −1 where not stored
    for i in range(n):
        for q in range(indptr[i], indptr[i + 1]):
            pos[indices[q]] = q
        for q in range(indptr[i], diag[i]):  # the columns k < i, ascending
            k = indices[q]
            f = lu[q] / lu[diag[k]]
            lu[q] = f
            for r in range(diag[k] + 1, indptr[k + 1]):  # U's row k right of its diagonal
                t = pos[indices[r]]
                if t >= 0:
                    lu[t] -= f * lu[r]
        for q in range(indptr[i], indptr[i + 1]):
            pos[indices[q]] = -1
        if lu[diag[i]] == 0.0 or not np.isfinite(lu[diag[i]]):
            return lu, diag, False
    return lu, diag, True


@njit(cache=True)
def ilu0_solve(indptr, indices, lu, diag, b):
    """``x = U⁻¹ L⁻¹ b`` with the factors of :func:`ilu0`, for each column of ``b`` (n, m)."""
    n = indptr.size - 1
    x = b.copy()
    for c in range(x.shape[1]):
        for i in range(n):
            s = x[i, c]
            for q in range(indptr[i], diag[i]):
                s -= lu[q] * x[indices[q], c]
            x[i, c] = s
        for i in range(n - 1, -1, -1):
            s = x[i, c]
            for q in range(diag[i] + 1, indptr[i + 1]):
                s -= lu[q] * x[indices[q], c]
            x[i, c] = s / lu[diag[i]]
    return x
