"""Elastic deformation of the bearing surfaces: influence coefficients and the DC-FFT operator.

The film sees the elastic deflection (Eq. 16–17)

    δ(θ, φ) = ∬ K(φ − φ′, θ − θ′; θ_m) p(θ′, φ′) dθ′ dφ′,

with the kernel taken at one mean latitude θ_m (default π/2, where the contact lies), so that
on the cell-centred (θ, φ) mesh it is translation invariant in index space: the mesh is treated
as a flat uniform grid with spacings Δs_θ = R Δθ (rows, index i) and Δs_φ = R sin θ_m Δφ
(columns, index j). The discrete operator is

    δ_ij = Σ_{i′j′} K[i − i′, j − j′] p_{i′j′},

where K[di, dj] (m/Pa) is the deflection at the centre of cell (di, dj) caused by a unit
pressure on the cell (0, 0). It is evaluated by the discrete-convolution FFT (DC-FFT) of
Liu, Wang & Liu (Wear 243, 2000): the zero-padded linear convolution of the (n_θ × n_φ)
pressure with the (2n_θ − 1) × (2n_φ − 1) coefficients by a real FFT of size (2n_θ, 2n_φ),
with the kernel's spectrum computed once per (model, grid) and cached.

Models (DESIGN.md §3.4):

* :class:`HalfSpaceModel` – both bodies as half-spaces with the composite modulus
  E′ = 2/[(1 − ν₁²)/E₁ + (1 − ν₂²)/E₂]: δ = (2/(πE′)) ∬ p/r dA. Coefficients from Love's closed
  form for a uniformly loaded rectangle (:func:`love_rectangle_displacement`).
* :class:`LayeredModel` – the cup as a stack of bonded elastic layers on a rigid base
  (the paper: 9.5 mm CoCrMo wall on 2 mm of a soft equivalent support), plus the head as its own
  half-space. The cup's frequency-response function ũ/p̃(k) (:func:`layered_frf`) comes from a
  numerically stable global-matrix (transfer-matrix) solution of the layered Navier problem; its
  influence coefficients are Love's closed form for the top layer (exact singular part) plus a
  smooth, band-limited correction: a closed-form regulariser that removes the 1/k behaviour
  of FRF_cup − FRF_halfspace at small k, and a Fourier series of the remainder on an extended
  periodic domain, evaluated exactly at the cell offsets (see :func:`_layered_cup_correction`).

FFT backend: pre-planned pyfftw (FFTW) transforms when pyfftw is installed (optional extra),
otherwise ``scipy.fft``. Both transform only the non-padded rows on the row pass (the padded
half of the input is zero, the padded half of the output is not needed).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from ._blas import one_blas_thread

if TYPE_CHECKING:  # pragma: no cover
    from hipwear.grid import SphereGrid

__all__ = [
    "ElasticLayer",
    "HalfSpaceModel",
    "LayeredModel",
    "ElasticModel",
    "PAPER_CUP_LAYERS",
    "composite_modulus",
    "rectangle_potential",
    "love_rectangle_displacement",
    "halfspace_influence_coefficients",
    "layered_frf",
    "influence_coefficients",
    "DeformationOperator",
    "deformation_operator",
    "available_backends",
    "WorkUnitTimer",
    "time_work_unit",
]


# --------------------------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------------------------
def _check_modulus(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {value!r} Pa; must be a finite number > 0")
    return v


def _check_poisson(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and -1.0 < v < 0.5):
        raise ValueError(f"{name} = {value!r}; allowed: -1 < nu < 0.5")
    return v


@dataclass(frozen=True)
class ElasticLayer:
    """One isotropic elastic layer: Young's modulus (Pa), Poisson's ratio, thickness (m)."""

    youngs_modulus: float
    poisson_ratio: float
    thickness: float

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "youngs_modulus", _check_modulus("ElasticLayer.youngs_modulus",
                                                   self.youngs_modulus))
        object.__setattr__(
            self, "poisson_ratio", _check_poisson("ElasticLayer.poisson_ratio",
                                                  self.poisson_ratio))
        t = float(self.thickness)
        if not (math.isfinite(t) and t > 0):
            raise ValueError(
                f"ElasticLayer.thickness = {self.thickness!r} m; must be a finite number > 0")
        object.__setattr__(self, "thickness", t)

    @property
    def shear_modulus(self) -> float:
        """μ = E / (2(1 + ν)) (Pa)."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def halfspace_compliance(self) -> float:
        """2(1 − ν²)/E (1/Pa): k·ũ/p̃ of a half-space of this material."""
        return 2.0 * (1.0 - self.poisson_ratio**2) / self.youngs_modulus

    @property
    def column_compliance(self) -> float:
        """t(1 − 2ν)/(2μ(1 − ν)) = t/(λ + 2μ) (m/Pa): the k → 0 limit on a rigid base."""
        nu = self.poisson_ratio
        return self.thickness * (1 - 2 * nu) / (2 * self.shear_modulus * (1 - nu))


def composite_modulus(E1: float, nu1: float, E2: float, nu2: float) -> float:
    """E′ = 2 / [(1 − ν₁²)/E₁ + (1 − ν₂²)/E₂] (Pa); 230.8 GPa for CoCrMo (210 GPa, 0.3) pairs."""
    E1 = _check_modulus("E1", E1)
    E2 = _check_modulus("E2", E2)
    nu1 = _check_poisson("nu1", nu1)
    nu2 = _check_poisson("nu2", nu2)
    return 2.0 / ((1 - nu1**2) / E1 + (1 - nu2**2) / E2)


@dataclass(frozen=True)
class HalfSpaceModel:
    """Two half-spaces seen through the composite modulus: δ = (2/(πE′)) ∬ p/r dA.

    ``composite_modulus`` is E′ (Pa). For the deflection of one body on its own use
    :meth:`single_body`, which sets E′ = 2E/(1 − ν²) (coefficient (1 − ν²)/(πE)).
    """

    composite_modulus: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "composite_modulus", _check_modulus(
            "HalfSpaceModel.composite_modulus", self.composite_modulus))

    @classmethod
    def from_materials(cls, E1: float, nu1: float, E2: float, nu2: float) -> HalfSpaceModel:
        """Cup (E1, ν1) against head (E2, ν2)."""
        return cls(composite_modulus(E1, nu1, E2, nu2))

    @classmethod
    def single_body(cls, E: float, nu: float) -> HalfSpaceModel:
        """One half-space of modulus E and Poisson's ratio ν."""
        E = _check_modulus("E", E)
        nu = _check_poisson("nu", nu)
        return cls(2.0 * E / (1.0 - nu**2))

    @property
    def coefficient(self) -> float:
        """2/(πE′) (1/Pa): δ = coefficient × ∬ p/r dA."""
        return 2.0 / (np.pi * self.composite_modulus)


#: The paper's cup (Table 1): 9.5 mm CoCrMo wall on a 2 mm equivalent support, rigid base.
PAPER_CUP_LAYERS: tuple[ElasticLayer, ...] = (
    ElasticLayer(210e9, 0.3, 9.5e-3),
    ElasticLayer(2.27e9, 0.23, 2e-3),
)


@dataclass(frozen=True)
class LayeredModel:
    """Cup as bonded layers on a rigid base (top = bearing wall) plus the head as a half-space.

    ``layers`` go from the bearing surface down; the last is bonded to a rigid base, the
    surface carries a frictionless normal pressure. ``head_modulus`` and ``head_poisson`` are
    the head's E and ν (a solid sphere: half-space, DESIGN.md §3.4). ``far_field`` (m) is the
    margin of the extended periodic domain on which the layered correction of the influence
    coefficients is computed, beyond the (2n − 1)-cell span of the kernel; ``None`` picks
    :meth:`default_far_field` (shown converged in the tests).
    """

    layers: tuple[ElasticLayer, ...]
    head_modulus: float
    head_poisson: float
    far_field: float | None = None

    def __post_init__(self) -> None:
        layers = tuple(self.layers)
        if not layers or not all(isinstance(x, ElasticLayer) for x in layers):
            raise ValueError(
                f"LayeredModel.layers = {self.layers!r}; must be a non-empty sequence of "
                "ElasticLayer")
        object.__setattr__(self, "layers", layers)
        object.__setattr__(self, "head_modulus", _check_modulus(
            "LayeredModel.head_modulus", self.head_modulus))
        object.__setattr__(self, "head_poisson", _check_poisson(
            "LayeredModel.head_poisson", self.head_poisson))
        if self.far_field is not None:
            ff = float(self.far_field)
            if not (math.isfinite(ff) and ff > 0):
                raise ValueError(
                    f"LayeredModel.far_field = {self.far_field!r} m; must be None or > 0")
            object.__setattr__(self, "far_field", ff)

    @property
    def total_thickness(self) -> float:
        return float(sum(x.thickness for x in self.layers))

    def length_scale(self) -> float:
        """The longer of the stack thickness and the top layer's bending length (m).

        Bending length ℓ = (D c)^{1/4} of the top layer as a plate (D = E₁t₁³/(12(1 − ν₁²)))
        on the lower layers as a Winkler foundation of compliance c (their column
        compliances): 10.6 mm for the paper's stack, whose thickness, 11.5 mm, is longer.
        """
        top = self.layers[0]
        scale = self.total_thickness
        if len(self.layers) > 1:
            d = top.youngs_modulus * top.thickness**3 / (12 * (1 - top.poisson_ratio**2))
            c = sum(x.column_compliance for x in self.layers[1:])
            scale = max(scale, (d * c) ** 0.25)
        return scale

    def default_far_field(self) -> float:
        """Margin (m) of the periodic domain of the layered correction: 40 × :meth:`length_scale`.

        For the paper's stack (0.46 m) the periodic images then change the deflection under a
        contact-sized load by ~1e-8 of itself (tests/test_elasticity.py measures the sequence);
        an a-posteriori check doubles it where a stack's kernel decays more slowly.
        """
        return 40.0 * self.length_scale()


ElasticModel = HalfSpaceModel | LayeredModel


# --------------------------------------------------------------------------------------------
# Love's closed form for a uniformly loaded rectangle
# --------------------------------------------------------------------------------------------
def _corner_potential(X: np.ndarray, Y: np.ndarray, h: float) -> np.ndarray:
    """F(X, Y) with ∂²F/∂X∂Y = 1/√(X² + Y² + h²), odd in X and in Y (no cancellation).

    F = X asinh(Y/√(X²+h²)) + Y asinh(X/√(Y²+h²)) − h atan(XY/(h√(X²+Y²+h²))); the usual
    X ln(Y + ρ) + Y ln(X + ρ) differs from it by functions of X or of Y alone, which cancel in
    the four-corner sum.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        ax = np.sqrt(X * X + h * h)
        ay = np.sqrt(Y * Y + h * h)
        t1 = np.where(ax > 0, X * np.arcsinh(Y / np.where(ax > 0, ax, 1.0)), 0.0)
        t2 = np.where(ay > 0, Y * np.arcsinh(X / np.where(ay > 0, ay, 1.0)), 0.0)
        if h > 0:
            rho = np.sqrt(X * X + Y * Y + h * h)
            t3 = h * np.arctan(X * Y / (h * rho))
            return t1 + t2 - t3
    return t1 + t2


def rectangle_potential(x, y, a: float, b: float, depth: float = 0.0) -> np.ndarray:
    """∬ dx′dy′ / √((x − x′)² + (y − y′)² + h²) over |x′| ≤ a, |y′| ≤ b (m).

    With ``depth`` h = 0 this is the geometric part of Love's (1929) solution for the surface
    deflection under a uniform pressure on a rectangle; with h > 0 it is the Newtonian
    potential at height h, used to regularise the layered kernel. Closed form as the
    four-corner sum of :func:`_corner_potential`.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    h = float(depth)
    return (_corner_potential(x + a, y + b, h) - _corner_potential(x + a, y - b, h)
            - _corner_potential(x - a, y + b, h) + _corner_potential(x - a, y - b, h))


def love_rectangle_displacement(x, y, a: float, b: float, pressure: float, E: float,
                                nu: float) -> np.ndarray:
    """Surface deflection (m) of one half-space at (x, y) under a uniform pressure on a rectangle.

    Love (1929) / Johnson (1985) §3.2: u = (1 − ν²)/(πE) · p · ∬_{|x′|≤a, |y′|≤b} dA′/r, with the
    integral in closed form (:func:`rectangle_potential`). Positive into the body.
    """
    E = _check_modulus("E", E)
    nu = _check_poisson("nu", nu)
    if not (a > 0 and b > 0):
        raise ValueError(f"rectangle half-widths a = {a!r}, b = {b!r} m; both must be > 0")
    return (1 - nu**2) / (np.pi * E) * pressure * rectangle_potential(x, y, a, b)


def _offsets(n: int, ds: float) -> np.ndarray:
    return ds * np.arange(-(n - 1), n, dtype=float)


def halfspace_influence_coefficients(coefficient: float, n_theta: int, n_phi: int,
                                     ds_theta: float, ds_phi: float) -> np.ndarray:
    """coefficient × ∬_cell dA/r at every cell offset: shape (2n_θ − 1, 2n_φ − 1), m/Pa."""
    xt = _offsets(n_theta, ds_theta)[:, None]
    xp = _offsets(n_phi, ds_phi)[None, :]
    return coefficient * rectangle_potential(xt, xp, 0.5 * ds_theta, 0.5 * ds_phi)


# --------------------------------------------------------------------------------------------
# Layered frequency-response function
# --------------------------------------------------------------------------------------------
def _mode_basis(zeta: np.ndarray, tau: np.ndarray, nu: float) -> np.ndarray:
    """Basis of one Fourier mode in a layer, normalised so that no term exceeds O(1).

    Plane strain with u_x = i U e^{ikx}, u_z = W e^{ikx}, z into the solid, ζ = k(z − z_top),
    τ = kt. Columns: the two solutions decaying downward from the layer's top,
    e^{−ζ}(1, −1) and e^{−ζ}(ζ, −κ − ζ), and the two decaying upward from its bottom,
    e^{ζ−τ}(1, 1) and e^{ζ−τ}(s, s − κ) with s = ζ − τ, κ = 3 − 4ν. Rows: U, W (in units of
    p/(kμ_ref)), σ_zz/(kμ·…) and σ_xz/(i kμ·…) (in units of p μ/μ_ref). Shape (..., 4, 4).
    """
    kap = 3.0 - 4.0 * nu
    em = np.exp(-zeta)
    s = zeta - tau
    ep = np.exp(s)
    b = np.empty(np.shape(zeta) + (4, 4))
    b[..., 0, 0] = em
    b[..., 0, 1] = zeta * em
    b[..., 0, 2] = ep
    b[..., 0, 3] = s * ep
    b[..., 1, 0] = -em
    b[..., 1, 1] = (-kap - zeta) * em
    b[..., 1, 2] = ep
    b[..., 1, 3] = (s - kap) * ep
    b[..., 2, 0] = 2 * em
    b[..., 2, 1] = (4 * (1 - nu) + 2 * zeta) * em
    b[..., 2, 2] = 2 * ep
    b[..., 2, 3] = (-4 * (1 - nu) + 2 * s) * ep
    b[..., 3, 0] = -2 * em
    b[..., 3, 1] = (-2 * (1 - 2 * nu) - 2 * zeta) * em
    b[..., 3, 2] = 2 * ep
    b[..., 3, 3] = (-2 * (1 - 2 * nu) + 2 * s) * ep
    return b


def _coerce_layers(layers) -> tuple[ElasticLayer, ...]:
    out = tuple(layers)
    if not out or not all(isinstance(x, ElasticLayer) for x in out):
        raise ValueError(f"layers = {layers!r}; must be a non-empty sequence of ElasticLayer")
    return out


def _layered_frf_positive(k: np.ndarray, layers: tuple[ElasticLayer, ...]) -> np.ndarray:
    """Global-matrix solve for k > 0 (batched over k): returns ũ/p̃."""
    n = len(layers)
    nk = k.size
    mu0 = layers[0].shear_modulus
    a = np.zeros((nk, 4 * n, 4 * n))
    zero = np.zeros(nk)
    top0 = None
    for ell, lay in enumerate(layers):
        tau = k * lay.thickness
        scale = np.array([1.0, 1.0, lay.shear_modulus / mu0, lay.shear_modulus / mu0])
        top = _mode_basis(zero, tau, lay.poisson_ratio) * scale[:, None]
        bot = _mode_basis(tau, tau, lay.poisson_ratio) * scale[:, None]
        cols = slice(4 * ell, 4 * ell + 4)
        if ell == 0:
            top0 = top
            a[:, 0, cols] = top[:, 3]  # σ_xz = 0 on the surface
            a[:, 1, cols] = top[:, 2]  # σ_zz = −p
        else:
            r = 2 + 4 * (ell - 1)
            a[:, r:r + 4, cols] = -top  # continuity of U, W, σ_zz, σ_xz
        if ell < n - 1:
            r = 2 + 4 * ell
            a[:, r:r + 4, cols] = bot
        else:
            a[:, 4 * n - 2:, cols] = bot[:, 0:2]  # U = W = 0 on the rigid base
    rhs = np.zeros((nk, 4 * n, 1))
    rhs[:, 1, 0] = -1.0
    coef = np.linalg.solve(a, rhs)[..., 0]
    w_top = np.einsum("ij,ij->i", top0[:, 1, :], coef[:, 0:4])
    return w_top / (k * mu0)


#: kt₁ beyond which the top layer is a half-space to round-off (the correction ~ e^{−2kt₁}).
_KT_HALFSPACE = 40.0
#: k·(total thickness) below which the constrained column (+ O(kt)²) is used.
_KT_COLUMN = 1e-6


def layered_frf(k, layers) -> np.ndarray:
    """ũ/p̃(k) (m/Pa) of bonded elastic layers on a rigid base under a normal pressure mode
    (the layered kernel of Eq. 17).

    ``layers`` (sequence of :class:`ElasticLayer`) go from the loaded surface down; interfaces
    are bonded, the last layer is bonded to a rigid base, the surface traction is a frictionless
    normal pressure p̃ e^{ik·x}. Returns the surface deflection per unit pressure amplitude
    (positive into the solid) for every |k| (rad/m) in ``k``, vectorised.

    Method: in each layer the mode is a combination of four Papkovich–Neuber-type solutions
    e^{∓kz}(A + Bz) (:func:`_mode_basis`), written relative to the layer's own top and bottom so
    that every exponential is ≤ 1 (the "global matrix" form of the Burmister / O'Sullivan &
    King transfer matrices); the 4N × 4N system of surface, interface and base conditions is
    solved for all k at once. This is stable for any kt: for kt₁ > 40 the top layer is returned
    as a half-space, 2(1 − ν₁²)/(E₁k), and for k → 0 the constrained column
    Σ t(1 − 2ν)/(2μ(1 − ν)) (k = 0 exactly, and k t_total < 1e-6, where the O((kt)²) correction
    is below round-off).
    """
    lays = _coerce_layers(layers)
    kk = np.asarray(k, dtype=float)
    if np.any(~np.isfinite(kk)) or np.any(kk < 0):
        raise ValueError("layered_frf: k must be finite and >= 0 (rad/m)")
    flat = kk.ravel()
    out = np.empty_like(flat)
    top = lays[0]
    t_total = sum(x.thickness for x in lays)
    col = sum(x.column_compliance for x in lays)
    big = flat * top.thickness > _KT_HALFSPACE
    small = flat * t_total < _KT_COLUMN
    mid = ~(big | small)
    with np.errstate(divide="ignore"):
        out[big] = top.halfspace_compliance / flat[big]
    out[small] = col
    if np.any(mid):
        out[mid] = _layered_frf_positive(flat[mid], lays)
    return out.reshape(kk.shape)


# --------------------------------------------------------------------------------------------
# Influence coefficients
# --------------------------------------------------------------------------------------------
def _check_grid_args(n_theta, n_phi, ds_theta, ds_phi) -> tuple[int, int, float, float]:
    nt, nph = int(n_theta), int(n_phi)
    if nt < 1 or nph < 1 or nt != n_theta or nph != n_phi:
        raise ValueError(f"n_theta = {n_theta!r}, n_phi = {n_phi!r}; must be integers >= 1")
    for name, v in (("ds_theta", ds_theta), ("ds_phi", ds_phi)):
        if not (math.isfinite(float(v)) and float(v) > 0):
            raise ValueError(f"{name} = {v!r} m; must be a finite number > 0")
    return nt, nph, float(ds_theta), float(ds_phi)


def _frf_interpolant(layers: tuple[ElasticLayer, ...], k_lo: float, k_hi: float,
                     points_per_decade: int = 400):
    """q(k) = k·FRF(k)/c − 1 (c = top layer's 2(1 − ν²)/E) from a cubic spline in log k.

    The spline interpolates log(k·FRF/c), smooth in log k (→ log k + const as k → 0, → 0 for
    kt₁ → ∞), so the FRF's *relative* error is uniform; 400 points per decade of direct solves
    give < 1e-10 (tested). Beyond kt₁ = 40, q = 0.
    """
    from scipy.interpolate import CubicSpline

    c = layers[0].halfspace_compliance
    k_hi = min(k_hi, _KT_HALFSPACE / layers[0].thickness)
    k_lo = min(k_lo, 0.5 * k_hi)
    n_tab = max(16, int(points_per_decade * math.log10(k_hi / k_lo)) + 1)
    k_tab = np.geomspace(k_lo * 0.999, k_hi * 1.001, n_tab)
    spline = CubicSpline(np.log(k_tab), np.log(k_tab * layered_frf(k_tab, layers) / c))

    def q(k: np.ndarray) -> np.ndarray:
        inside = k < k_tab[-1]
        return np.where(inside, np.expm1(spline(np.log(np.clip(k, k_tab[0], k_tab[-1])))), 0.0)

    return q


#: a-posteriori check of the extended domain: the cup kernel per unit load at the far edge of
#: the periodic domain must be below this fraction of the half-space point response at one
#: length scale, (1 − ν²)/(πEℓ) (else the margin is doubled). The paper's stack gives 2e-5
#: at the default margin and 1e-4 at half of it.
_TAIL_TOL = 1e-4
#: largest number of wavenumbers of the correction's Fourier sum (memory guard).
_MAX_MODES = 40_000_000


def _layered_cup_correction(model: LayeredModel, n_theta: int, n_phi: int, ds_t: float,
                            ds_p: float, far_field: float | None = None,
                            depth: float | None = None, points_per_decade: int = 400,
                            check_tail: bool = True) -> np.ndarray:
    """K_cup − K_halfspace(top layer) at every cell offset, shape (2n_θ − 1, 2n_φ − 1).

    Split FRF_cup − c/k = [FRF_cup − c(1 − g)/k] − c g/k with c = 2(1 − ν₁²)/E₁ and
    g(k) = (4/3)e^{−kh} − (1/3)e^{−2kh} (h = total thickness by default):

    * c g/k is the Fourier transform of (1 − ν₁²)/(πE₁) [(4/3)/√(r² + h²) − (1/3)/√(r² + 4h²)],
      whose cell integrals are closed-form (:func:`rectangle_potential` at depths h, 2h);
    * the remainder R(k) = FRF_cup − c(1 − g)/k is finite at k = 0 (the column compliance
      minus 2ch/3), even in k up to a k³ cusp (so the regulariser leaves only an r⁻⁵ tail in
      real space), and decays like e^{−min(kh, 2kt₁)}: times the cell's pressure spectrum
      P̂ = (2a sinc ka)(2b sinc kb) it is negligible (< e^{−37}) beyond k_c = 37/min(h, 2t₁).

    The remainder's coefficients are the Fourier series of R·P̂ on a periodic domain of
    (2n − 1) cells + ``far_field`` in each direction, summed over all wavenumbers below k_c and
    evaluated exactly at the cell offsets as a separable cosine sum (R·P̂ is even in k_x and
    k_y): C_θ (R·P̂) C_φᵀ. No FFT grid, no aliasing: the spacing of the cells does not limit the
    accuracy, and the cost scales with (k_c L)², not with the number of cells in the domain.

    The periodic images are what ``far_field`` (default :meth:`LayeredModel.default_far_field`)
    controls. With ``check_tail`` the cup kernel is measured at the far edge of the periodic
    domain along both axes; where it has not decayed (see ``_TAIL_TOL``) the margin is doubled
    and the sum redone (at most three times, then a RuntimeWarning).
    """
    top = model.layers[0]
    c = top.halfspace_compliance
    c_love = (1 - top.poisson_ratio**2) / (np.pi * top.youngs_modulus)
    a, b = 0.5 * ds_t, 0.5 * ds_p
    margin = model.far_field if far_field is None else float(far_field)
    if margin is None:
        margin = model.default_far_field()
    h = model.total_thickness if depth is None else float(depth)
    k_cut = 37.0 / min(h, 2.0 * top.thickness)
    r0 = sum(x.column_compliance for x in model.layers) - c * 2.0 * h / 3.0

    def remainder(kk: np.ndarray, q) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            g_over_k = (4.0 / 3.0 * np.exp(-kk * h) - 1.0 / 3.0 * np.exp(-2.0 * kk * h)) / kk
            out = c * (q(kk) / kk + g_over_k)  # FRF_cup − c(1−g)/k = c q/k + c g/k
        return np.where(kk > 0, out, r0)

    def cup_far(x, y) -> np.ndarray:  # K_hs(top) − K_reg: the closed-form part of K_cup
        return c_love * (rectangle_potential(x, y, a, b)
                         - 4.0 / 3.0 * rectangle_potential(x, y, a, b, h)
                         + 1.0 / 3.0 * rectangle_potential(x, y, a, b, 2 * h))

    xt = ds_t * np.arange(n_theta)
    xp = ds_p * np.arange(n_phi)
    for _attempt in range(4):
        len_t = (2 * n_theta - 1) * ds_t + margin
        len_p = (2 * n_phi - 1) * ds_p + margin
        kt = 2 * np.pi / len_t * np.arange(int(k_cut * len_t / (2 * np.pi)) + 2)
        kp = 2 * np.pi / len_p * np.arange(int(k_cut * len_p / (2 * np.pi)) + 2)
        if kt.size * kp.size > _MAX_MODES:
            raise ValueError(
                f"LayeredModel.layers[0].thickness = {top.thickness!r} m is too thin for a "
                f"{len_t:.3g} m × {len_p:.3g} m kernel domain: the layered correction would "
                f"need {kt.size * kp.size} Fourier modes (limit {_MAX_MODES}); allowed: a top "
                "layer thicker than about 1e-4 of the domain (fold a thin coating into the "
                "layer below)")
        q = _frf_interpolant(model.layers, min(kt[1], kp[1]), math.hypot(kt[-1], kp[-1]),
                             points_per_decade)
        wt = np.where(np.arange(kt.size) == 0, 1.0, 2.0)  # cosine series: ±k pairs
        wp = np.where(np.arange(kp.size) == 0, 1.0, 2.0)
        sx = wt * 2 * a * np.sinc(kt * a / np.pi)
        sy = wp * 2 * b * np.sinc(kp * b / np.pi)
        spec = remainder(np.hypot(kt[:, None], kp[None, :]), q) * sx[:, None] * sy[None, :]
        spec /= len_t * len_p
        cos_t = np.cos(np.outer(xt, kt))
        cos_p = np.cos(np.outer(xp, kp))
        quarter = cos_t @ (spec @ cos_p.T)  # offsets (i, j) >= 0
        if not check_tail:
            break
        # a-posteriori check: the cup kernel at the points of the periodic domain farthest
        # from the origin (distance L/2, or from 3/4 of the margin where the domain reaches
        # that far). There it is at least its images' size in the kernel's span (which come
        # from >= margin away) as long as it decays. Normalised per unit load by the
        # half-space point response at one length scale, (1 − ν²)/(πE ℓ).
        d_t = min(0.75 * margin, 0.5 * len_t - ds_t)
        d_p = min(0.75 * margin, 0.5 * len_p - ds_p)
        far_t = np.arange(d_t, 0.5 * len_t + 0.5 * ds_t, ds_t)
        far_p = np.arange(d_p, 0.5 * len_p + 0.5 * ds_p, ds_p)
        tail_t = np.cos(np.outer(far_t, kt)) @ spec.sum(axis=1) + cup_far(far_t, 0.0)
        tail_p = np.cos(np.outer(far_p, kp)) @ spec.sum(axis=0) + cup_far(0.0, far_p)
        tail = max(np.max(np.abs(tail_t)), np.max(np.abs(tail_p))) / (4 * a * b)
        if tail <= _TAIL_TOL * c_love / model.length_scale():
            break
        if _attempt == 3:
            warnings.warn(
                f"LayeredModel: the layered kernel has not decayed within far_field = "
                f"{margin!r} m (tail {tail:.3g} m/N); its periodic images may be significant. "
                "Set LayeredModel.far_field larger.", RuntimeWarning, stacklevel=3)
            break
        margin *= 2.0
    full = np.empty((2 * n_theta - 1, 2 * n_phi - 1))
    it = np.abs(np.arange(-(n_theta - 1), n_theta))
    ip = np.abs(np.arange(-(n_phi - 1), n_phi))
    full[:] = quarter[np.ix_(it, ip)]
    x_off = _offsets(n_theta, ds_t)[:, None]
    y_off = _offsets(n_phi, ds_p)[None, :]
    k_reg = c_love * (4.0 / 3.0 * rectangle_potential(x_off, y_off, a, b, h)
                      - 1.0 / 3.0 * rectangle_potential(x_off, y_off, a, b, 2 * h))
    return full - k_reg


def influence_coefficients(model: HalfSpaceModel | LayeredModel, n_theta: int, n_phi: int,
                           ds_theta: float, ds_phi: float) -> np.ndarray:
    """Influence coefficients K[di + n_θ − 1, dj + n_φ − 1] (m/Pa) of a flat uniform grid
    (Eq. 17's kernel, taken at a mean latitude).

    K[di, dj] is the total deflection (both bodies, positive opening the film) at the centre of
    the cell offset by (di Δs_θ, dj Δs_φ) from a cell carrying unit pressure; di ∈ [−(n_θ−1),
    n_θ−1], dj ∈ [−(n_φ−1), n_φ−1]. Shape (2n_θ − 1, 2n_φ − 1), even in di and in dj.

    * :class:`HalfSpaceModel`: (2/(πE′)) ∬_cell dA/r, Love's closed form.
    * :class:`LayeredModel`: the head's half-space (Love, E_head, ν_head) plus the layered cup,
      which is Love's half-space for the top layer plus the smooth layered correction of
      :func:`_layered_cup_correction` (exact singular part, Fourier-series long-range part).
    """
    nt, nph, ds_t, ds_p = _check_grid_args(n_theta, n_phi, ds_theta, ds_phi)
    if isinstance(model, HalfSpaceModel):
        kern = halfspace_influence_coefficients(model.coefficient, nt, nph, ds_t, ds_p)
    elif isinstance(model, LayeredModel):
        top = model.layers[0]
        coef = ((1 - top.poisson_ratio**2) / top.youngs_modulus
                + (1 - model.head_poisson**2) / model.head_modulus) / np.pi
        kern = halfspace_influence_coefficients(coef, nt, nph, ds_t, ds_p)
        # one BLAS thread: the correction's cosine sums are matrix products, and OpenBLAS
        # (0.3.31, numpy 2.4) splits a product's sums by thread, so a two-thread process and a
        # one-thread sweep worker built kernels differing in the last bits, and their wear
        # results by ~1e-13 (session 12). Built once per mesh; the solve is unaffected.
        with one_blas_thread():
            kern = kern + _layered_cup_correction(model, nt, nph, ds_t, ds_p)
    else:
        raise ValueError(
            f"model = {model!r}; allowed: HalfSpaceModel or LayeredModel")
    # enforce the exact symmetry (round-off of the Fourier part) so the spectrum is real
    kern = 0.25 * (kern + kern[::-1, :] + kern[:, ::-1] + kern[::-1, ::-1])
    return kern


# --------------------------------------------------------------------------------------------
# DC-FFT operator
# --------------------------------------------------------------------------------------------
def _have_pyfftw() -> bool:
    try:
        import pyfftw  # noqa: F401
    except ImportError:
        return False
    return True


def available_backends() -> tuple[str, ...]:
    """FFT backends usable here, fastest first: ("pyfftw", "scipy") or ("scipy",)."""
    return ("pyfftw", "scipy") if _have_pyfftw() else ("scipy",)


def _default_threads(n_theta: int, n_phi: int, backend: str) -> int:
    """One thread: measured on the 2-core machine (benchmarks/bench_workunit.py), a second
    FFTW thread gains at most 1.3× at 256²–512² when the other core is idle, but the median
    evaluation went from ~1.5 ms to ~30 ms at 128²–256² when another process held that core;
    scipy.fft's ``workers=2`` was slower than 1 at every size. Ask for ``threads=2`` where
    a core is known to be free."""
    return 1


class DeformationOperator:
    """The DC-FFT deformation operator δ = K * p (Eq. 17) of one (model, grid); built once,
    applied often.

    Holds the real-space influence coefficients (:attr:`kernel`, read-only, indexed
    [di + n_θ − 1, dj + n_φ − 1]), the cached kernel spectrum and preallocated work arrays.
    The operator is linear and symmetric (K is even). Its work arrays make one instance
    unsafe to call from several threads at once.

    ``backend``: "auto" (pyfftw if installed, else scipy), "pyfftw" or "scipy".
    ``threads``: FFT threads (None: 1, see :func:`_default_threads`).
    ``kernel``: precomputed coefficients of shape (2n_θ − 1, 2n_φ − 1), even in both offsets
    (default: :func:`influence_coefficients` of ``model``; ``model`` is then only a label).
    """

    __slots__ = ("_model", "_nt", "_np", "_ds", "_kernel", "_backend", "_threads",
                 "_spec", "_in", "_half", "_full", "_outbuf", "_plans", "_frozen")

    def __init__(self, model: HalfSpaceModel | LayeredModel, n_theta: int, n_phi: int,
                 ds_theta: float, ds_phi: float, *, backend: str = "auto",
                 threads: int | None = None, kernel: np.ndarray | None = None) -> None:
        nt, nph, ds_t, ds_p = _check_grid_args(n_theta, n_phi, ds_theta, ds_phi)
        if backend not in ("auto", "pyfftw", "scipy"):
            raise ValueError(f"backend = {backend!r}; allowed: 'auto', 'pyfftw', 'scipy'")
        if backend == "auto":
            backend = available_backends()[0]
        if backend == "pyfftw" and not _have_pyfftw():
            raise ValueError("backend = 'pyfftw' but pyfftw is not installed (pip install pyfftw)")
        if threads is None:
            threads = _default_threads(nt, nph, backend)
        if int(threads) < 1:
            raise ValueError(f"threads = {threads!r}; must be >= 1")
        if kernel is None:
            kernel = influence_coefficients(model, nt, nph, ds_t, ds_p)
        kernel = np.array(kernel, dtype=float)
        if kernel.shape != (2 * nt - 1, 2 * nph - 1):
            raise ValueError(f"kernel shape {kernel.shape}; expected {(2 * nt - 1, 2 * nph - 1)}")
        scale = np.max(np.abs(kernel))
        if not (np.all(np.isfinite(kernel)) and np.max(np.abs(kernel - kernel[::-1, ::-1]))
                <= 1e-12 * scale and np.max(np.abs(kernel - kernel[::-1, :])) <= 1e-12 * scale):
            raise ValueError("kernel must be finite and even in di and in dj (K[-di, dj] = "
                             "K[di, -dj] = K[di, dj])")
        kernel.setflags(write=False)
        s = object.__setattr__
        s(self, "_frozen", False)
        s(self, "_model", model)
        s(self, "_nt", nt)
        s(self, "_np", nph)
        s(self, "_ds", (ds_t, ds_p))
        s(self, "_kernel", kernel)
        s(self, "_backend", backend)
        s(self, "_threads", int(threads))
        # wrap-around layout of the kernel on the (2n_θ, 2n_φ) torus; index n stays 0
        wrapped = np.zeros((2 * nt, 2 * nph))
        it = np.arange(-(nt - 1), nt) % (2 * nt)
        ip = np.arange(-(nph - 1), nph) % (2 * nph)
        wrapped[np.ix_(it, ip)] = kernel
        spec = np.fft.rfft2(wrapped)
        # K is even in both indices, so its spectrum is real; keep the real part only
        spec = np.ascontiguousarray(spec.real)
        if backend == "pyfftw":
            self._setup_pyfftw(spec)
        else:
            spec.setflags(write=False)
            s(self, "_spec", spec)
            s(self, "_in", None)
            s(self, "_half", None)
            s(self, "_full", None)
            s(self, "_outbuf", None)
            s(self, "_plans", None)
        s(self, "_frozen", True)

    def _setup_pyfftw(self, spec: np.ndarray) -> None:
        import pyfftw

        nt, nph, thr = self._nt, self._np, self._threads
        s = object.__setattr__
        inp = pyfftw.zeros_aligned((nt, 2 * nph), dtype=np.float64)  # cols n_φ.. stay 0
        half = pyfftw.zeros_aligned((2 * nt, nph + 1), dtype=np.complex128)  # rows n_θ.. stay 0
        full = pyfftw.zeros_aligned((2 * nt, nph + 1), dtype=np.complex128)
        outb = pyfftw.zeros_aligned((nt, 2 * nph), dtype=np.float64)
        # FFTW_ESTIMATE: the plan (and so every bit of the result) is the same in every
        # process; FFTW_MEASURE picks plans by timing, which made runs differ in the last bits
        # between processes (and resumed runs differ from uninterrupted ones)
        flags = ("FFTW_ESTIMATE",)
        plans = (
            pyfftw.FFTW(inp, half[:nt], axes=(1,), threads=thr, flags=flags),
            pyfftw.FFTW(half, full, axes=(0,), threads=thr, flags=flags),
            pyfftw.FFTW(full, full, axes=(0,), direction="FFTW_BACKWARD", threads=thr,
                        flags=flags),
            pyfftw.FFTW(full[:nt], outb, axes=(1,), direction="FFTW_BACKWARD", threads=thr,
                        flags=flags + ("FFTW_DESTROY_INPUT",)),
        )
        # planning with FFTW_MEASURE scribbles on the arrays: restore the zero padding
        inp[:] = 0.0
        half[:] = 0.0
        # execute() does not normalise: fold 1/(2n_θ · 2n_φ) into the spectrum
        spec = spec / (4.0 * nt * nph)
        spec.setflags(write=False)
        s(self, "_spec", spec)
        s(self, "_in", inp)
        s(self, "_half", half)
        s(self, "_full", full)
        s(self, "_outbuf", outb)
        s(self, "_plans", plans)

    def __setattr__(self, name, value):  # frozen after construction
        if getattr(self, "_frozen", False):
            raise AttributeError(f"DeformationOperator is immutable; cannot set {name!r}")
        object.__setattr__(self, name, value)

    # --- read-only attributes ---------------------------------------------------------------
    @property
    def model(self):
        return self._model

    @property
    def shape(self) -> tuple[int, int]:
        return (self._nt, self._np)

    @property
    def n_theta(self) -> int:
        return self._nt

    @property
    def n_phi(self) -> int:
        return self._np

    @property
    def ds_theta(self) -> float:
        return self._ds[0]

    @property
    def ds_phi(self) -> float:
        return self._ds[1]

    @property
    def kernel(self) -> np.ndarray:
        """Real-space influence coefficients K[di + n_θ − 1, dj + n_φ − 1] (m/Pa), read-only."""
        return self._kernel

    @property
    def spectrum(self) -> np.ndarray:
        """The cached (real) kernel spectrum on the (2n_θ, n_φ + 1) rfft grid (read-only)."""
        return self._spec

    @property
    def backend(self) -> str:
        return self._backend

    @property
    def threads(self) -> int:
        return self._threads

    def coefficient(self, di: int, dj: int) -> float:
        """K at the cell offset (di, dj)."""
        return float(self._kernel[di + self._nt - 1, dj + self._np - 1])

    # --- application ------------------------------------------------------------------------
    def __call__(self, p: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Deflection δ (m) of the pressure field ``p`` (Pa, shape (n_θ, n_φ)).

        ``out`` (optional, float64, shape (n_θ, n_φ)) receives the result; otherwise a new
        array is returned.
        """
        nt, nph = self._nt, self._np
        p = np.asarray(p)
        if p.shape != (nt, nph):
            raise ValueError(f"pressure shape {p.shape}; expected {(nt, nph)}")
        if out is None:
            out = np.empty((nt, nph))
        if self._plans is not None:
            inp = self._in
            np.copyto(inp[:, :nph], p)
            f_row, f_col, b_col, b_row = self._plans
            f_row.execute()
            f_col.execute()
            np.multiply(self._full, self._spec, out=self._full)
            b_col.execute()
            b_row.execute()
            np.copyto(out, self._outbuf[:, :nph])
            return out
        import scipy.fft as sfft

        w = self._threads
        a = sfft.rfft(p, n=2 * nph, axis=1, workers=w)
        a = sfft.fft(a, n=2 * nt, axis=0, workers=w, overwrite_x=True)
        a *= self._spec
        a = sfft.ifft(a, axis=0, workers=w, overwrite_x=True)[:nt]
        np.copyto(out, sfft.irfft(a, n=2 * nph, axis=1, workers=w)[:, :nph])
        return out

    def direct(self, p: np.ndarray) -> np.ndarray:
        """The same convolution by direct O(N²) summation (for checks on small grids)."""
        nt, nph = self._nt, self._np
        p = np.asarray(p, dtype=float)
        out = np.zeros((nt, nph))
        for i in range(nt):
            for j in range(nph):
                if p[i, j] != 0.0:
                    out += p[i, j] * self._kernel[nt - 1 - i: 2 * nt - 1 - i,
                                                  nph - 1 - j: 2 * nph - 1 - j]
        return out

    def __repr__(self) -> str:
        return (f"DeformationOperator({self._model!r}, n_theta={self._nt}, n_phi={self._np}, "
                f"ds=({self._ds[0]:.4g}, {self._ds[1]:.4g}) m, backend={self._backend!r}, "
                f"threads={self._threads})")


@lru_cache(maxsize=8)
def _cached_operator(model, n_theta: int, n_phi: int, ds_t: float, ds_p: float,
                     backend: str, threads: int | None) -> DeformationOperator:
    return DeformationOperator(model, n_theta, n_phi, ds_t, ds_p, backend=backend,
                               threads=threads)


def deformation_operator(model: HalfSpaceModel | LayeredModel, grid: SphereGrid,
                         theta_m: float = np.pi / 2, *, backend: str = "auto",
                         threads: int | None = None) -> DeformationOperator:
    """The cached DC-FFT operator of ``model`` on the cup mesh ``grid`` (Eq. 17).

    The kernel is taken at the mean latitude ``theta_m`` (rad): Δs_θ = R Δθ, Δs_φ = R sin θ_m Δφ.
    Cached on (model, n_θ, n_φ, Δs_θ, Δs_φ, backend, threads), so every caller with the same
    mesh shares one operator (and its work arrays: not thread-safe).
    """
    tm = float(theta_m)
    if not (0.0 < tm < np.pi):
        raise ValueError(f"theta_m = {theta_m!r} rad; allowed: 0 < theta_m < pi")
    ds_t = float(grid.radius * grid.dtheta)
    ds_p = float(grid.radius * math.sin(tm) * grid.dphi)
    return _cached_operator(model, int(grid.n_theta), int(grid.n_phi), ds_t, ds_p, backend,
                            threads)


# --------------------------------------------------------------------------------------------
# The work unit
# --------------------------------------------------------------------------------------------
class WorkUnitTimer:
    """Times DC-FFT deformation evaluations (the work unit, WU; DESIGN.md §7) on an
    (n_θ × n_φ) grid, as often as asked, on one operator built once: a half-space operator
    (spectrum cached, plans made outside the timing) applied to a fixed random pressure field.

    ``timer(k)`` returns the seconds of ``k`` timed applications, after one untimed one. A
    benchmark can so sample the work unit between the steps it times (``bench_ehl.py``), where
    one timing of a few milliseconds before a run misreads the host's speed by up to 2× (session
    27)."""

    def __init__(self, n_theta: int, n_phi: int | None = None, *, backend: str = "auto",
                 threads: int | None = None):
        n_phi = n_theta if n_phi is None else n_phi
        self._op = DeformationOperator(HalfSpaceModel(230.8e9), n_theta, n_phi, 2.2e-4,
                                       2.2e-4, backend=backend, threads=threads)
        self._p = np.random.default_rng(0).random((n_theta, n_phi)) * 1e6
        self._out = np.empty_like(self._p)

    def __call__(self, repeats: int, warmup: int = 1) -> np.ndarray:
        if int(repeats) < 1:
            raise ValueError(f"repeats = {repeats!r}; must be >= 1")
        op, p, out = self._op, self._p, self._out
        for _ in range(max(0, int(warmup))):
            op(p, out=out)
        times = np.empty(int(repeats))
        for r in range(int(repeats)):
            t0 = time.perf_counter()
            op(p, out=out)
            times[r] = time.perf_counter() - t0
        return times


def time_work_unit(n_theta: int, n_phi: int | None = None, *, repeats: int = 50,
                   warmup: int = 5, backend: str = "auto", threads: int | None = None,
                   statistic: str = "median") -> float:
    """Seconds per DC-FFT deformation evaluation (the work unit, WU; DESIGN.md §7).

    A :class:`WorkUnitTimer` applied ``warmup`` times, then the ``statistic`` ("median" or
    "min"; the minimum is steadier on a shared machine) of ``repeats`` timed applications.
    """
    if statistic not in ("median", "min"):
        raise ValueError(f"statistic = {statistic!r}; allowed: 'median', 'min'")
    if int(repeats) < 1:
        raise ValueError(f"repeats = {repeats!r}; must be >= 1")
    times = WorkUnitTimer(n_theta, n_phi, backend=backend, threads=threads)(repeats, warmup)
    return float(np.median(times) if statistic == "median" else np.min(times))
