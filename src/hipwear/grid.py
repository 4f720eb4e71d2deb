"""Spherical meshes of the cup and head frames, cell areas, normals, rotations and interpolation.

Conventions (DESIGN.md §2):

* Cup frame C: ``z`` along the anterior–posterior axis, ``y`` along the cup axis toward the
  dome, ``x`` completing a right-handed set. The unit normal at polar angle ``θ`` and azimuth
  ``φ`` is ``n = (sinθ cosφ, sinθ sinφ, cosθ)``.
* The lubrication mesh covers the cup's hemisphere ``θ ∈ [0, π]``, ``φ ∈ [0, π]`` with cell
  centres; the two θ-poles and the lines φ = 0, π all lie on the cup rim. The dome is
  ``(θ, φ) = (90°, 90°)``.
* The head mesh is fixed to the head and covers the whole sphere (``φ ∈ [0, 2π)``, periodic),
  because the head turns under the cup and points outside the cup's hemisphere can reach it.
* Fields are arrays indexed ``[i_theta, j_phi]``.

Cell areas are exact, ``A_ij = R² (cos θ_i−½ − cos θ_i+½) Δφ`` (the paper's Eq. 12 is the
midpoint approximation ``(πR/m)² sin θ_ij`` of this).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "SphereGrid",
    "cup_grid",
    "head_grid",
    "rotation_matrix",
    "cartesian_to_angles",
    "bilinear_weights",
    "interpolate",
    "interpolate_point",
    "restrict",
]


@dataclass(frozen=True, eq=False)
class SphereGrid:
    """A cell-centred (θ, φ) mesh on a sphere of radius ``radius`` (m).

    ``phi_span`` is π for the cup hemisphere and 2π for the (periodic) head sphere.
    """

    n_theta: int
    n_phi: int
    radius: float
    phi_span: float = np.pi
    theta_min: float = 0.0
    theta_max: float = np.pi
    phi_min: float = 0.0
    theta: np.ndarray = field(init=False, repr=False)
    phi: np.ndarray = field(init=False, repr=False)
    theta_faces: np.ndarray = field(init=False, repr=False)
    phi_faces: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if int(self.n_theta) < 2 or int(self.n_phi) < 2:
            raise ValueError(
                f"grid: n_theta = {self.n_theta}, n_phi = {self.n_phi}; both must be >= 2"
            )
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"grid: radius = {self.radius!r} m; must be a positive number")
        if not (0 < self.phi_span <= 2 * np.pi):
            raise ValueError(f"grid: phi_span = {self.phi_span!r}; allowed: 0 < phi_span <= 2*pi")
        if not (0 <= self.theta_min < self.theta_max <= np.pi):
            raise ValueError(
                f"grid: theta range = [{self.theta_min!r}, {self.theta_max!r}]; "
                "allowed: 0 <= theta_min < theta_max <= pi"
            )
        tf = np.linspace(self.theta_min, self.theta_max, self.n_theta + 1)
        pf = np.linspace(self.phi_min, self.phi_min + self.phi_span, self.n_phi + 1)
        object.__setattr__(self, "theta_faces", tf)
        object.__setattr__(self, "phi_faces", pf)
        object.__setattr__(self, "theta", 0.5 * (tf[1:] + tf[:-1]))
        object.__setattr__(self, "phi", 0.5 * (pf[1:] + pf[:-1]))
        for name in ("theta", "phi", "theta_faces", "phi_faces"):
            getattr(self, name).setflags(write=False)

    # --- geometry -------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return (self.n_theta, self.n_phi)

    @property
    def dtheta(self) -> float:
        return (self.theta_max - self.theta_min) / self.n_theta

    @property
    def dphi(self) -> float:
        return self.phi_span / self.n_phi

    @property
    def periodic_phi(self) -> bool:
        return self.phi_span == 2 * np.pi

    @property
    def is_patch(self) -> bool:
        """True for a mesh on part of the hemisphere (pressure zero on all four sides)."""
        return not (self.theta_min == 0.0 and self.theta_max == np.pi and self.phi_min == 0.0
                    and self.phi_span in (np.pi, 2 * np.pi))

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """``(θ, φ)`` of every cell centre, each of shape ``(n_theta, n_phi)``."""
        return np.meshgrid(self.theta, self.phi, indexing="ij")

    def cell_areas(self) -> np.ndarray:
        """Exact areas of the cells (m²), shape ``(n_theta, n_phi)``; Eq. 12 made exact."""
        band = np.cos(self.theta_faces[:-1]) - np.cos(self.theta_faces[1:])
        return np.outer(self.radius**2 * band * self.dphi, np.ones(self.n_phi))

    def normals(self) -> np.ndarray:
        """Unit outward normals of the cell centres, shape ``(3, n_theta, n_phi)``."""
        th, ph = self.mesh()
        return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])

    def points(self) -> np.ndarray:
        """Cartesian positions ``R n`` of the cell centres (m), shape ``(3, n_theta, n_phi)``."""
        return self.radius * self.normals()

    def tangent_basis(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit vectors ``e_θ`` and ``e_φ`` at the cell centres, each ``(3, n_theta, n_phi)``."""
        th, ph = self.mesh()
        e_t = np.stack([np.cos(th) * np.cos(ph), np.cos(th) * np.sin(ph), -np.sin(th)])
        e_p = np.stack([-np.sin(ph), np.cos(ph), np.zeros_like(ph)])
        return e_t, e_p

    def index_of(self, theta: float, phi: float) -> tuple[int, int]:
        """Indices of the cell containing the angles (rad)."""
        i = int(np.clip((theta - self.theta_min) // self.dtheta, 0, self.n_theta - 1))
        j = int(np.clip(((phi - self.phi_min) % (2 * np.pi)) // self.dphi, 0, self.n_phi - 1))
        return i, j


def cup_grid(n_theta: int, n_phi: int, radius: float) -> SphereGrid:
    """The cup-frame lubrication mesh on the hemisphere φ ∈ [0, π]."""
    return SphereGrid(int(n_theta), int(n_phi), float(radius), np.pi)


def patch_grid(n_theta: int, n_phi: int, radius: float, theta_range: tuple[float, float],
               phi_range: tuple[float, float]) -> SphereGrid:
    """A mesh on a (θ, φ) patch of the sphere (e.g. a ball-on-plane verification run on a
    large sphere); the pressure is zero on all four sides."""
    return SphereGrid(int(n_theta), int(n_phi), float(radius), float(phi_range[1] - phi_range[0]),
                      float(theta_range[0]), float(theta_range[1]), float(phi_range[0]))


def head_grid(n_theta: int, n_phi: int, radius: float) -> SphereGrid:
    """A head-fixed mesh on the whole sphere with the cup mesh's spacing.

    ``n_phi`` is the number of cells over π (the cup mesh's count); the head mesh has twice
    as many over 2π, so that at Q = I the head cells with φ < π coincide with the cup cells.
    """
    return SphereGrid(int(n_theta), 2 * int(n_phi), float(radius), 2 * np.pi)


def rotation_matrix(axis: np.ndarray, angle: float | np.ndarray) -> np.ndarray:
    """Right-handed rotation by ``angle`` (rad) about the unit vector ``axis`` (Rodrigues).

    With an array of angles of shape ``(n,)`` returns ``(n, 3, 3)``.
    """
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    ang = np.asarray(angle, dtype=float)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s = np.sin(ang)[..., None, None]
    c = np.cos(ang)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def cartesian_to_angles(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(θ, φ)`` of the direction of vectors ``xyz`` of shape ``(3, ...)``; φ in [0, 2π)."""
    x, y, z = xyz
    r = np.sqrt(x * x + y * y + z * z)
    theta = np.arccos(np.clip(z / r, -1.0, 1.0))
    phi = np.mod(np.arctan2(y, x), 2 * np.pi)
    return theta, phi


def bilinear_weights(
    grid: SphereGrid, theta: np.ndarray, phi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat indices and weights of the bilinear interpolation of cell-centred data.

    Returns ``(index, weight, inside)`` where ``index`` and ``weight`` have shape
    ``(4, npts)``: the value at a point is ``Σ_k weight[k] * field.ravel()[index[k]]``.
    On the hemisphere, points with φ outside [0, π] are outside the cup (``inside`` False,
    weights zero); between the last cell centre and the rim the value is linearly
    extrapolated toward the edge cell (constant). On the periodic sphere φ wraps. Near the
    θ-poles the nearest ring is used (constant extrapolation).
    The scheme is second-order accurate for smooth fields.
    """
    th = np.asarray(theta, dtype=float).ravel()
    ph = np.mod(np.asarray(phi, dtype=float).ravel(), 2 * np.pi)
    if grid.periodic_phi:
        inside = np.ones(th.shape, dtype=bool)
    else:
        ph = np.mod(ph - grid.phi_min, 2 * np.pi)
        inside = ph <= grid.phi_span
        if grid.is_patch:
            inside &= (th >= grid.theta_min) & (th <= grid.theta_max)
    # fractional indices relative to the cell centres
    u = (th - grid.theta_min) / grid.dtheta - 0.5
    i0 = np.floor(u).astype(np.int64)
    fu = u - i0
    lo = i0 < 0
    hi = i0 >= grid.n_theta - 1
    i0 = np.clip(i0, 0, grid.n_theta - 2)
    fu = np.where(lo, 0.0, np.where(hi, 1.0, fu))

    v = ph / grid.dphi - 0.5
    j0 = np.floor(v).astype(np.int64)
    fv = v - j0
    if grid.periodic_phi:
        j0 = np.mod(j0, grid.n_phi)
        j1 = np.mod(j0 + 1, grid.n_phi)
    else:
        lo = j0 < 0
        hi = j0 >= grid.n_phi - 1
        j0 = np.clip(j0, 0, grid.n_phi - 2)
        fv = np.where(lo, 0.0, np.where(hi, 1.0, fv))
        j1 = j0 + 1
    n_p = grid.n_phi
    index = np.stack(
        [i0 * n_p + j0, i0 * n_p + j1, (i0 + 1) * n_p + j0, (i0 + 1) * n_p + j1]
    )
    weight = np.stack([(1 - fu) * (1 - fv), (1 - fu) * fv, fu * (1 - fv), fu * fv])
    weight *= inside
    return index, weight, inside


def restrict(field_values: np.ndarray) -> np.ndarray:
    """The mean of each 2×2 block of cells of a field on a mesh with even cell counts, the
    last two axes being (θ, φ): the field on the mesh halved in both directions, whose cell
    centres are the blocks' centres in (θ, φ). Exact for fields linear in θ and φ, second
    order for smooth ones (the counterpart of :func:`interpolate` in the coarse-to-fine
    starts, ``simulation.coarse_worn_cycle``)."""
    f = np.asarray(field_values, dtype=float)
    if f.ndim < 2 or f.shape[-1] % 2 or f.shape[-2] % 2:
        raise ValueError(f"restrict: field of shape {f.shape}; the last two axes (θ, φ) "
                         "must have even lengths")
    s = f.shape
    return f.reshape(*s[:-2], s[-2] // 2, 2, s[-1] // 2, 2).mean(axis=(-3, -1))


def interpolate(
    grid: SphereGrid, field_values: np.ndarray, theta: np.ndarray, phi: np.ndarray
) -> np.ndarray:
    """Bilinear interpolation of a cell-centred field at the angles ``(θ, φ)``.

    Points outside a hemisphere mesh get 0 (they are outside the cup: no pressure, no film
    contribution). Returns an array shaped like ``theta``.
    """
    index, weight, _ = bilinear_weights(grid, theta, phi)
    flat = np.asarray(field_values, dtype=float).ravel()
    return np.sum(weight * flat[index], axis=0).reshape(np.shape(theta))


def interpolate_point(grid: SphereGrid, field_values: np.ndarray, theta: float,
                      phi: float) -> float:
    """:func:`interpolate` at one point ``(θ, φ)``, in scalar arithmetic: the same operations
    in the same order, so the same value bit for bit at finite angles (``tests/test_grid.py``),
    without the ≈ 30 array operations of :func:`bilinear_weights` (0.1 ms: the solver's
    central film at every step, session 27). A non-finite angle gives NaN (``interpolate``
    gives an edge cell's value or 0 there, from the integer cast of NaN)."""
    two_pi = 2 * np.pi
    th = np.float64(theta)
    if not (np.isfinite(th) and np.isfinite(phi)):
        return float("nan")
    ph = np.mod(np.float64(phi), two_pi)
    inside = True
    if not grid.periodic_phi:
        ph = np.mod(ph - grid.phi_min, two_pi)
        inside = bool(ph <= grid.phi_span)
        if grid.is_patch:
            inside = inside and bool(grid.theta_min <= th <= grid.theta_max)
    if not inside:
        return 0.0
    u = (th - grid.theta_min) / grid.dtheta - 0.5
    i0 = int(np.floor(u))
    fu = u - np.float64(i0)
    if i0 < 0:
        fu = np.float64(0.0)
    elif i0 >= grid.n_theta - 1:
        fu = np.float64(1.0)
    i0 = min(max(i0, 0), grid.n_theta - 2)
    v = ph / grid.dphi - 0.5
    j0 = int(np.floor(v))
    fv = v - np.float64(j0)
    if grid.periodic_phi:
        j0 %= grid.n_phi
        j1 = (j0 + 1) % grid.n_phi
    else:
        if j0 < 0:
            fv = np.float64(0.0)
        elif j0 >= grid.n_phi - 1:
            fv = np.float64(1.0)
        j0 = min(max(j0, 0), grid.n_phi - 2)
        j1 = j0 + 1
    f = np.asarray(field_values, dtype=float)
    i1 = i0 + 1
    return float((1 - fu) * (1 - fv) * f[i0, j0] + (1 - fu) * fv * f[i0, j1]
                 + fu * (1 - fv) * f[i1, j0] + fu * fv * f[i1, j1])
