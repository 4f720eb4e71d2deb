"""Least-squares fit of the rotational Gaussian dimple (Eq. 3) to a worn-depth map (DESIGN §3.9).

The paper (§2, §5) fits the total worn geometry of the spherical run — the cup wear plus the
head wear seen in the cup frame — with Eq. 3,

    f(φ, θ) = d exp(−½ [(φ − φ₀)² + (θ − θ₀)²] / σ²),

and applies the fitted surface to a fresh cup (the "pre-worn" cup). The distance in the
exponent is measured in the (θ, φ) coordinates, not along the sphere (as in
:class:`hipwear.geometry.GaussianShape`).

Units: the paper quotes ``σ = 15°`` "for θ and φ in degrees". The exponent is a ratio of
squared angles, so that is the same surface as ``σ = 15π/180 rad`` with θ, φ in radians; this
module works in radians (SI) throughout and reports the degree values as convenience
properties (``sigma_deg`` …).

The fit (:func:`fit_gaussian`) minimises the weighted sum of squares

    S(p) = Σ_ij w_ij [f(θ_i, φ_j; p) − D_ij]²,

with the map ``D`` sampled at the cell centres of the mesh and, by default, ``w`` the cell
areas ``A_ij`` (residuals weighted by √A), so that ``S`` is the midpoint-rule approximation of
the L2 distance ``∫ (f − D)² dA`` on the sphere. It uses
:func:`scipy.optimize.least_squares` (trust-region reflective, analytic Jacobian) with bounds
``d ≥ 0``, ``σ ∈ (0, π/2]`` and the centre inside the mesh's angular range (``θ₀, φ₀ ∈ [0, π]``
on the cup mesh). Internally the depth is scaled by the map's maximum and the weights are
normalised, so all unknowns and residuals are of order one.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.optimize import least_squares

from .geometry import GaussianShape
from .grid import SphereGrid

__all__ = ["GaussianFit", "fit_gaussian", "gaussian_surface", "SIGMA_MAX", "SIGMA_MIN"]

#: upper bound on σ (rad): a dimple wider than this is no longer a local "pre-worn" feature
SIGMA_MAX = 0.5 * math.pi
#: lower bound on σ (rad), only to keep σ > 0 (far below any resolvable width)
SIGMA_MIN = 1e-6

_PARAM_NAMES = ("depth", "sigma", "theta0", "phi0")


def gaussian_surface(
    theta: np.ndarray, phi: np.ndarray, depth: float, sigma: float, theta0: float, phi0: float
) -> np.ndarray:
    """Eq. 3 at the angles ``(θ, φ)`` (rad): ``d exp(−½[(φ−φ₀)² + (θ−θ₀)²]/σ²)`` (m)."""
    q = ((np.asarray(phi, float) - phi0) ** 2 + (np.asarray(theta, float) - theta0) ** 2)
    return depth * np.exp(-0.5 * q / sigma**2)


@dataclass(frozen=True)
class GaussianFit:
    """Result of :func:`fit_gaussian` (SI: m, rad).

    ``depth`` d, ``sigma`` σ, centre ``theta0`` θ₀, ``phi0`` φ₀ of Eq. 3.
    ``residual_rms`` is the weighted RMS misfit ``√(Σ w (f − D)² / Σ w)`` (m; area-weighted by
    default); ``r_squared`` the weighted coefficient of determination
    ``1 − Σ w (D − f)² / Σ w (D − D̄)²`` with ``D̄ = Σ w D / Σ w`` (0 for a constant map);
    ``n_cells`` the number of cells with non-zero weight; ``success``/``message`` from the
    optimiser (always True here: a failed fit raises).
    ``covariance`` (4×4, order depth, sigma, theta0, phi0; rows/columns of fixed parameters are
    zero) is the linearised covariance of the estimates if the map's errors are independent with
    equal variance in every cell, that variance estimated from the residuals (see
    :func:`fit_gaussian`); ``fixed_centre`` is True when θ₀, φ₀ were held fixed.
    """

    depth: float
    sigma: float
    theta0: float
    phi0: float
    residual_rms: float
    r_squared: float
    n_cells: int
    success: bool
    message: str
    covariance: tuple[tuple[float, ...], ...] = field(default=(), repr=False)
    fixed_centre: bool = False

    @property
    def sigma_deg(self) -> float:
        """σ in degrees (the paper's "σ = 15° for θ and φ in degrees")."""
        return math.degrees(self.sigma)

    @property
    def theta0_deg(self) -> float:
        return math.degrees(self.theta0)

    @property
    def phi0_deg(self) -> float:
        return math.degrees(self.phi0)

    @property
    def stderr(self) -> dict[str, float]:
        """Standard errors (SI) of the parameters from :attr:`covariance` (0 for fixed ones)."""
        if not self.covariance:
            return {k: float("nan") for k in _PARAM_NAMES}
        diag = np.diag(np.asarray(self.covariance, dtype=float))
        return {k: float(math.sqrt(max(v, 0.0))) for k, v in zip(_PARAM_NAMES, diag, strict=True)}

    def shape(self) -> GaussianShape:
        """The fitted surface as a cup shape (for the pre-worn run)."""
        return GaussianShape(depth=self.depth, sigma=self.sigma, theta0=self.theta0,
                             phi0=self.phi0)

    def evaluate(self, theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """The fitted Eq. 3 at ``(θ, φ)`` (rad), in m."""
        return gaussian_surface(theta, phi, self.depth, self.sigma, self.theta0, self.phi0)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python summary (SI plus degree fields), ready for ``summary.json``."""
        se = self.stderr
        return {
            "depth": self.depth,
            "sigma": self.sigma,
            "theta0": self.theta0,
            "phi0": self.phi0,
            "sigma_deg": self.sigma_deg,
            "theta0_deg": self.theta0_deg,
            "phi0_deg": self.phi0_deg,
            "depth_stderr": se["depth"],
            "sigma_stderr": se["sigma"],
            "theta0_stderr": se["theta0"],
            "phi0_stderr": se["phi0"],
            "residual_rms": self.residual_rms,
            "r_squared": self.r_squared,
            "n_cells": self.n_cells,
            "fixed_centre": self.fixed_centre,
            "success": self.success,
            "message": self.message,
        }


# --- input checks ---------------------------------------------------------------------------

def _finite_real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"fit_gaussian: {name} = {value!r}; must be a finite number")
    return float(value)


def _check_map(grid: SphereGrid, depth_map: Any) -> np.ndarray:
    try:
        dmap = np.asarray(depth_map, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"fit_gaussian: depth_map is not a numeric array ({exc})") from None
    if dmap.shape != grid.shape:
        raise ValueError(
            f"fit_gaussian: depth_map has shape {dmap.shape}; expected the grid's shape "
            f"{grid.shape} (indexed [i_theta, j_phi])"
        )
    bad = ~np.isfinite(dmap)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(
            f"fit_gaussian: depth_map has {int(bad.sum())} non-finite value(s) (NaN/inf), first "
            f"at [{i}, {j}] = {dmap[i, j]!r}; all values must be finite (use weights = 0 and any "
            "finite value to exclude cells)"
        )
    return dmap


def _check_weights(grid: SphereGrid, weights: Any) -> np.ndarray:
    if weights is None:
        return grid.cell_areas()
    try:
        w = np.asarray(weights, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"fit_gaussian: weights is not a numeric array ({exc})") from None
    if w.shape != grid.shape:
        raise ValueError(
            f"fit_gaussian: weights has shape {w.shape}; expected the grid's shape {grid.shape}"
        )
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("fit_gaussian: weights must be finite and >= 0 in every cell")
    if not np.any(w > 0):
        raise ValueError("fit_gaussian: weights are zero in every cell; need some > 0")
    return w


def _initial_tuple(initial: Any) -> tuple[float, float, float, float]:
    if isinstance(initial, GaussianShape):
        vals = (initial.depth, initial.sigma, initial.theta0, initial.phi0)
    elif isinstance(initial, GaussianFit):
        vals = (initial.depth, initial.sigma, initial.theta0, initial.phi0)
    elif isinstance(initial, Mapping):
        missing = [k for k in _PARAM_NAMES if k not in initial]
        if missing:
            raise ValueError(
                f"fit_gaussian: initial is missing {missing}; expected keys {list(_PARAM_NAMES)}"
            )
        vals = tuple(initial[k] for k in _PARAM_NAMES)
    elif (isinstance(initial, Sequence | np.ndarray) and not isinstance(initial, str)
          and len(initial) == 4):
        vals = tuple(initial)
    else:
        raise ValueError(
            f"fit_gaussian: initial = {initial!r}; expected a GaussianShape, a dict with keys "
            f"{list(_PARAM_NAMES)} or a sequence (depth, sigma, theta0, phi0)"
        )
    return tuple(_finite_real(f"initial.{k}", v) for k, v in zip(_PARAM_NAMES, vals,
                                                                 strict=True))  # type: ignore


def _auto_initial(grid: SphereGrid, dmap: np.ndarray, w: np.ndarray) -> tuple[float, ...]:
    """Initial guess: d = max; centre = depth-weighted centroid of the connected region around
    the maximum where D > d/2; σ from that region's (θ, φ)-coordinate area ``S``: for Eq. 3 the
    half-depth region is a disc of radius ``σ√(2 ln 2)``, so ``σ = √(S / (2π ln 2))``."""
    used = w > 0
    masked = np.where(used, dmap, -np.inf)
    i, j = np.unravel_index(int(np.argmax(masked)), dmap.shape)
    d0 = float(dmap[i, j])
    labels, _ = ndimage.label(used & (dmap > 0.5 * d0))
    region = labels == labels[i, j]
    th, ph = grid.mesh()
    wt = dmap[region]
    theta0 = float(np.sum(wt * th[region]) / np.sum(wt))
    phi0 = float(np.sum(wt * ph[region]) / np.sum(wt))
    area = float(region.sum()) * grid.dtheta * grid.dphi
    sigma = math.sqrt(area / (2.0 * math.pi * math.log(2.0)))
    sigma = min(max(sigma, 0.5 * min(grid.dtheta, grid.dphi)), SIGMA_MAX)
    return d0, sigma, theta0, phi0


# --- the fit ------------------------------------------------------------------------------

def fit_gaussian(
    grid: SphereGrid,
    depth_map: np.ndarray,
    weights: np.ndarray | None = None,
    initial: Any = None,
    fix_centre: tuple[float, float] | None = None,
) -> GaussianFit:
    """Fit Eq. 3 to ``depth_map`` (m, positive = deeper, indexed ``[i_theta, j_phi]`` on
    ``grid``) by weighted least squares; see the module docstring.

    ``weights``: per-cell weights ``w ≥ 0`` of the squared residuals (default: the cell areas,
    an area-weighted L2 fit on the sphere); cells with ``w = 0`` are ignored (to mask a region
    and keep the area weighting pass ``grid.cell_areas() * mask``).
    ``initial``: starting point — a :class:`~hipwear.geometry.GaussianShape`, a dict with keys
    ``depth, sigma, theta0, phi0`` or a 4-sequence in that order (SI); default an automatic
    guess from the map (maximum, half-depth region). It must lie inside the bounds.
    ``fix_centre``: ``(theta0, phi0)`` (rad) to fit only d and σ with the centre held fixed.

    The returned :attr:`GaussianFit.covariance` is the sandwich estimate
    ``s² B⁻¹ (Jᵀ W² J) B⁻¹``, ``B = Jᵀ W J``, with ``J = ∂f/∂p`` at the optimum, ``W = diag(w)``
    and ``s² = Σ_{w>0} (f − D)² / (n_cells − n_free)``: the linearised covariance when the map's
    errors are independent with one variance (it reduces to ``s² (JᵀJ)⁻¹`` for equal weights).
    For a map that is not a Gaussian the misfit is systematic, and the estimate then only says
    how well the data constrain the parameters.

    Raises ``ValueError`` for a wrong shape, non-finite values, a map without any positive depth
    (all zero), bad weights or starting point, and when the optimiser fails or ends at d = 0.
    """
    if not isinstance(grid, SphereGrid):
        raise ValueError(f"fit_gaussian: grid = {type(grid).__name__}; expected a SphereGrid")
    dmap = _check_map(grid, depth_map)
    w = _check_weights(grid, weights)
    used = w > 0
    n_cells = int(used.sum())
    d_scale = float(np.max(dmap[used]))
    if not d_scale > 0.0:
        what = "all zero" if not np.any(dmap[used]) else "nowhere positive"
        raise ValueError(
            f"fit_gaussian: depth_map is {what} on the weighted cells (max = {d_scale!r} m); "
            "need a worn region with depth > 0 to fit Eq. 3"
        )

    th_lo, th_hi = grid.theta_min, grid.theta_max
    ph_lo, ph_hi = grid.phi_min, grid.phi_min + grid.phi_span
    if fix_centre is not None:
        if not (isinstance(fix_centre, Sequence | np.ndarray) and len(fix_centre) == 2):
            raise ValueError(
                f"fit_gaussian: fix_centre = {fix_centre!r}; expected (theta0, phi0) in rad"
            )
        c_th = _finite_real("fix_centre[0] (theta0)", fix_centre[0])
        c_ph = _finite_real("fix_centre[1] (phi0)", fix_centre[1])
    else:
        c_th = c_ph = float("nan")

    p0 = _auto_initial(grid, dmap, w) if initial is None else _initial_tuple(initial)
    lower = (0.0, SIGMA_MIN, th_lo, ph_lo)
    upper = (math.inf, SIGMA_MAX, th_hi, ph_hi)
    n_free = 2 if fix_centre is not None else 4
    for k in range(n_free):
        if not lower[k] <= p0[k] <= upper[k]:
            src = "initial" if initial is not None else "automatic initial guess"
            raise ValueError(
                f"fit_gaussian: {src} {_PARAM_NAMES[k]} = {p0[k]!r}; allowed "
                f"[{lower[k]!r}, {upper[k]!r}]"
            )

    # scaled problem: x = (d/d_scale, σ, θ₀, φ₀); residual r = √(w/Σw) (f − D)/d_scale
    th_all, ph_all = grid.mesh()
    th_c = th_all[used]
    ph_c = ph_all[used]
    dd = dmap[used] / d_scale
    sw = np.sqrt(w[used] / np.sum(w[used]))

    def full(x: np.ndarray) -> tuple[float, float, float, float]:
        if fix_centre is None:
            return float(x[0]), float(x[1]), float(x[2]), float(x[3])
        return float(x[0]), float(x[1]), c_th, c_ph

    def model_and_jac(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, s, t0, p0_ = full(x)
        dt = th_c - t0
        dp = ph_c - p0_
        q = (dt * dt + dp * dp) / (s * s)
        g = np.exp(-0.5 * q)
        f = a * g
        cols = [g, f * q / s]  # ∂f/∂a, ∂f/∂σ
        if fix_centre is None:
            cols += [f * dt / (s * s), f * dp / (s * s)]  # ∂f/∂θ₀, ∂f/∂φ₀
        return f, np.stack(cols, axis=1)

    def resid(x: np.ndarray) -> np.ndarray:
        a, s, t0, p0_ = full(x)
        return sw * (gaussian_surface(th_c, ph_c, a, s, t0, p0_) - dd)

    def jac(x: np.ndarray) -> np.ndarray:
        return sw[:, None] * model_and_jac(x)[1]

    x0 = np.array([p0[0] / d_scale, *p0[1:n_free]], dtype=float)
    res = least_squares(
        resid, x0, jac=jac, bounds=(lower[:n_free], upper[:n_free]), method="trf",
        x_scale="jac", ftol=1e-14, xtol=1e-14, gtol=1e-14, max_nfev=500,
    )
    if res.status <= 0 or not res.success:
        raise ValueError(f"fit_gaussian: the optimiser failed (status {res.status}): "
                         f"{res.message}")
    x = np.asarray(res.x, dtype=float)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"fit_gaussian: the optimiser returned non-finite parameters {x}")
    if not x[0] > 0.0:
        raise ValueError(
            "fit_gaussian: the fit ended at depth d = 0 (no Gaussian dimple explains the map); "
            "check the map or give an initial guess"
        )
    a, s, t0, p0_ = full(x)

    # quality (SI)
    f_sc, j0 = model_and_jac(x)
    err = (f_sc - dd) * d_scale
    wn = w[used] / np.sum(w[used])
    rms = math.sqrt(float(np.sum(wn * err * err)))
    d_used = dmap[used]
    mean = float(np.sum(wn * d_used))
    ss_tot = float(np.sum(wn * (d_used - mean) ** 2))
    # a constant map has no variance to explain: R² is then reported as 0
    r2 = 1.0 - rms * rms / ss_tot if ss_tot > (1e-12 * d_scale) ** 2 else 0.0

    # sandwich covariance (scaled units, then to SI)
    cov = np.zeros((4, 4))
    dof = n_cells - n_free
    if dof > 0:
        s2 = float(np.sum(((f_sc - dd)) ** 2)) / dof
        bmat = j0.T @ (wn[:, None] * j0)
        mmat = j0.T @ ((wn * wn)[:, None] * j0)
        binv = np.linalg.pinv(bmat)
        c_sc = s2 * binv @ mmat @ binv
        scale = np.array([d_scale, 1.0, 1.0, 1.0])[:n_free]
        cov[:n_free, :n_free] = c_sc * np.outer(scale, scale)
    cov_t = tuple(tuple(float(v) for v in row) for row in cov)

    return GaussianFit(
        depth=a * d_scale, sigma=s, theta0=t0, phi0=p0_, residual_rms=rms, r_squared=r2,
        n_cells=n_cells, success=bool(res.success), message=str(res.message),
        covariance=cov_t, fixed_centre=fix_centre is not None,
    )
