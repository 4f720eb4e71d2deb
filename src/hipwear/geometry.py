"""Cup bearing-surface shapes as radial departures from the reference cup sphere (DESIGN §3.1).

The film (Eq. 16) is ``h = c − e·n + δ + f_cup(θ, φ) + …``; this module provides ``f_cup``:
the radial distance (m) of the cup surface beyond the reference sphere of radius
``R_c = head radius + radial clearance``, measured along the cup-frame direction
``n(θ, φ) = (sinθ cosφ, sinθ sinφ, cosθ)``; positive = deeper (the gap opens). The cup axis
is ``y`` (the dome is ``θ = φ = 90°``, ``n = (0, 1, 0)``).

Shapes (each a frozen dataclass with ``.departure(theta, phi, cup_radius)``):

* :class:`SphereShape` — 0.
* :class:`GaussianShape` — the rotational Gaussian dimple of Eq. 3,
  ``f = d exp(−½[(φ−φ₀)² + (θ−θ₀)²]/σ²)``, all angles in rad. The exponent is a ratio of
  squared angles, so the paper's ``σ = 15°`` with angles in degrees is the same shape as
  ``σ = 15π/180`` with angles in radians.
* :class:`AlparabolaShape` — Eq. 2, ``x²/(R²/α) + (y − R + R/α)²/(R²/α²) + z²/(R²/α) = 1``:
  an ellipsoid of revolution about the cup axis, centred at ``y = R − R/α``, semi-axes
  ``R/√α`` (x, z) and ``R/α`` (y), whose curvature radius at the dome ``(R/√α)²/(R/α) = R`` is
  the minimum; we take ``R = R_c`` so the departure is 0 at the dome. ``0 < α ≤ 1``
  (``α = 1`` is the sphere).
* :class:`EllipsoidShape` — an ellipsoid centred at the origin with semi-axes ``(a_x, a_y,
  a_z)``: ``r(n) = 1/√(n_x²/a_x² + n_y²/a_y² + n_z²/a_z²)``.
* :class:`ConchoidShape` — the rotational conchoid of Eq. 1, ``r = a + b cos ψ`` with ``ψ`` the
  angle from the cup axis (``cos ψ = n_y``).
* :class:`MeasuredShape` — a departure map on a regular ``(θ, φ)`` grid, interpolated linearly
  (constant beyond the map's edges).

For the closed-form surfaces the departure is ``r(n) − R_c``, with ``r(n)`` the distance from
the cup centre to the surface along ``n``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from scipy.interpolate import RegularGridInterpolator

__all__ = [
    "SphereShape",
    "GaussianShape",
    "AlparabolaShape",
    "EllipsoidShape",
    "ConchoidShape",
    "MeasuredShape",
    "SHAPES",
    "make_shape",
    "departure",
]


def _real(owner: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} = {value!r}; must be a finite number")
    return float(value)


def _positive(owner: str, name: str, value: Any) -> float:
    v = _real(owner, name, value)
    if v <= 0:
        raise ValueError(f"{owner}.{name} = {value!r}; must be > 0")
    return v


def _check_radius(cup_radius: float) -> float:
    return _positive("departure", "cup_radius", cup_radius)


def _normal(theta: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    th = np.asarray(theta, dtype=float)
    ph = np.asarray(phi, dtype=float)
    st = np.sin(th)
    return st * np.cos(ph), st * np.sin(ph), np.cos(th) + 0.0 * ph


@dataclass(frozen=True)
class SphereShape:
    """The spherical cup: departure 0."""

    kind = "sphere"

    def departure(self, theta: np.ndarray, phi: np.ndarray, cup_radius: float) -> np.ndarray:
        """Zero everywhere: the spherical cup of radius ``cup_radius`` is the reference."""
        _check_radius(cup_radius)
        return np.zeros(np.broadcast_shapes(np.shape(theta), np.shape(phi)))


@dataclass(frozen=True)
class GaussianShape:
    """Rotational Gaussian dimple, Eq. 3: ``d exp(−½[(φ−φ₀)² + (θ−θ₀)²]/σ²)``.

    ``depth`` d (m, positive = deeper), ``sigma`` σ (rad), centre ``theta0`` θ₀, ``phi0`` φ₀
    (rad; for a vertical load with inclination β the contact centre is θ₀ = π/2, φ₀ = π/2 + β).
    The distance is measured in the (θ, φ) coordinates as in the paper, not along the sphere.
    """

    depth: float
    sigma: float
    theta0: float
    phi0: float

    kind = "gaussian"

    def __post_init__(self) -> None:
        _real("GaussianShape", "depth", self.depth)
        _positive("GaussianShape", "sigma", self.sigma)
        _real("GaussianShape", "theta0", self.theta0)
        _real("GaussianShape", "phi0", self.phi0)

    def departure(self, theta: np.ndarray, phi: np.ndarray, cup_radius: float) -> np.ndarray:
        """Eq. 3: ``d exp(−½[(φ−φ₀)² + (θ−θ₀)²]/σ²)`` (m, positive = deeper)."""
        _check_radius(cup_radius)
        th = np.asarray(theta, dtype=float)
        ph = np.asarray(phi, dtype=float)
        q = ((ph - self.phi0) ** 2 + (th - self.theta0) ** 2) / self.sigma**2
        return self.depth * np.exp(-0.5 * q)


@dataclass(frozen=True)
class AlparabolaShape:
    """Alparabola cup, Eq. 2, with ``R = R_c`` (minimum curvature radius, at the dome).

    Along ``n`` the surface point ``r n`` satisfies ``α r² (n_x² + n_z²) + α² (r n_y − k)² = R²``
    with ``k = R − R/α`` (the centre's offset along y), i.e. ``A r² + B r + C = 0`` with
    ``A = α(n_x² + n_z²) + α² n_y²``, ``B = −2α² k n_y``, ``C = α² k² − R² < 0`` (the origin is
    inside), whose positive root ``r = −2C / (B + √(B² − 4AC))`` is taken in this cancellation-free
    form. Departure ``r − R_c``.
    """

    alpha: float

    kind = "alparabola"

    def __post_init__(self) -> None:
        a = _real("AlparabolaShape", "alpha", self.alpha)
        if not 0.0 < a <= 1.0:
            raise ValueError(
                f"AlparabolaShape.alpha = {self.alpha!r}; must be in (0, 1] (close to but below 1)"
            )

    def radius_along(self, theta: np.ndarray, phi: np.ndarray, cup_radius: float) -> np.ndarray:
        """``r(n)``: distance from the cup centre to the surface along ``n`` (m)."""
        big_r = _check_radius(cup_radius)
        a = float(self.alpha)
        nx, ny, nz = _normal(theta, phi)
        k = big_r - big_r / a
        qa = a * (nx * nx + nz * nz) + a * a * ny * ny
        qb = -2.0 * a * a * k * ny
        qc = a * a * k * k - big_r * big_r
        return -2.0 * qc / (qb + np.sqrt(qb * qb - 4.0 * qa * qc))

    def departure(self, theta: np.ndarray, phi: np.ndarray, cup_radius: float) -> np.ndarray:
        """Eq. 2: the Alparabola cup's radius along (θ, φ) less ``cup_radius`` (m)."""
        return self.radius_along(theta, phi, cup_radius) - float(cup_radius)


@dataclass(frozen=True)
class EllipsoidShape:
    """Ellipsoid centred at the cup centre with semi-axes ``ax``, ``ay`` (cup axis), ``az`` (m).

    ``r(n) = 1/√(n_x²/a_x² + n_y²/a_y² + n_z²/a_z²)``; departure ``r − R_c``.
    """

    ax: float
    ay: float
    az: float

    kind = "ellipsoid"

    def __post_init__(self) -> None:
        for name in ("ax", "ay", "az"):
            _positive("EllipsoidShape", name, getattr(self, name))

    def departure(self, theta: np.ndarray, phi: np.ndarray, cup_radius: float) -> np.ndarray:
        """The ellipsoid's radius along the normal at (θ, φ) less ``cup_radius`` (m)."""
        rc = _check_radius(cup_radius)
        nx, ny, nz = _normal(theta, phi)
        s = (nx / self.ax) ** 2 + (ny / self.ay) ** 2 + (nz / self.az) ** 2
        return 1.0 / np.sqrt(s) - rc


@dataclass(frozen=True)
class ConchoidShape:
    """Rotational conchoid, Eq. 1: ``r = a + b cos ψ``, ``cos ψ = n_y`` (ψ from the cup axis).

    ``a``, ``b`` in m (``a + b`` is the radius at the dome); departure ``a + b n_y − R_c``.
    """

    a: float
    b: float

    kind = "conchoid"

    def __post_init__(self) -> None:
        _positive("ConchoidShape", "a", self.a)
        _real("ConchoidShape", "b", self.b)
        if abs(self.b) >= self.a:
            raise ValueError(
                f"ConchoidShape.b = {self.b!r}; |b| must be below a = {self.a!r} (r > 0)"
            )

    def departure(self, theta: np.ndarray, phi: np.ndarray, cup_radius: float) -> np.ndarray:
        """Eq. 1: the conchoid r = a + b cos ψ less ``cup_radius`` (m; cos ψ = n_y)."""
        rc = _check_radius(cup_radius)
        _, ny, _ = _normal(theta, phi)
        return self.a + self.b * ny - rc


@dataclass(frozen=True, eq=False)
class MeasuredShape:
    """A measured departure map ``departure[i, j]`` (m) at ``theta[i]``, ``phi[j]`` (rad).

    Interpolated linearly (``scipy.interpolate.RegularGridInterpolator``); points beyond the
    map's edges take the value at the nearest edge (constant extrapolation).
    """

    theta: np.ndarray
    phi: np.ndarray
    departure_map: np.ndarray

    kind = "measured"

    def __post_init__(self) -> None:
        th = np.asarray(self.theta, dtype=float)
        ph = np.asarray(self.phi, dtype=float)
        d = np.asarray(self.departure_map, dtype=float)
        for name, arr in (("theta", th), ("phi", ph)):
            if arr.ndim != 1 or arr.size < 2:
                raise ValueError(f"MeasuredShape.{name}: shape {arr.shape}; need >= 2 values")
            if not (np.all(np.isfinite(arr)) and np.all(np.diff(arr) > 0)):
                raise ValueError(f"MeasuredShape.{name} must be finite and strictly increasing")
        if d.shape != (th.size, ph.size):
            raise ValueError(
                f"MeasuredShape.departure_map: shape {d.shape}; expected ({th.size}, {ph.size})"
            )
        if not np.all(np.isfinite(d)):
            raise ValueError("MeasuredShape.departure_map must be finite")
        for name, arr in (("theta", th), ("phi", ph), ("departure_map", d)):
            arr = arr.copy()
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(
            self, "_interp", RegularGridInterpolator((th, ph), d, method="linear")
        )

    def departure(self, theta: np.ndarray, phi: np.ndarray, cup_radius: float) -> np.ndarray:
        """The measured map interpolated at (θ, φ), clipped to its grid (m)."""
        _check_radius(cup_radius)
        th, ph = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(phi, dtype=float))
        pts = np.stack([np.clip(th, self.theta[0], self.theta[-1]),
                        np.clip(ph, self.phi[0], self.phi[-1])], axis=-1)
        return self._interp(pts.reshape(-1, 2)).reshape(th.shape)


#: shape kind → dataclass
SHAPES: dict[str, type] = {
    cls.kind: cls
    for cls in (SphereShape, GaussianShape, AlparabolaShape, EllipsoidShape, ConchoidShape,
                MeasuredShape)
}


def make_shape(shape_kind: str, params: Any = None):
    """The shape object for ``shape_kind`` from a dict of its fields or an existing object."""
    if shape_kind not in SHAPES:
        raise ValueError(f"shape_kind = {shape_kind!r}; allowed: {', '.join(SHAPES)}")
    cls = SHAPES[shape_kind]
    if isinstance(params, cls):
        return params
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise ValueError(
            f"shape params for {shape_kind!r}: got {type(params).__name__}; expected a dict or a "
            f"{cls.__name__}"
        )
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(params) - set(names))
    missing = sorted(set(names) - set(params))
    if unknown or missing:
        raise ValueError(
            f"shape params for {shape_kind!r}: unknown {unknown}, missing {missing}; "
            f"expected exactly {names}"
        )
    return cls(**params)


def departure(
    shape_kind: str, params: Any, theta: np.ndarray, phi: np.ndarray, cup_radius: float
) -> np.ndarray:
    """Radial departure (m, positive = deeper) of the cup surface ``shape_kind`` at ``(θ, φ)``.

    ``params``: a dict of the shape's fields or the shape dataclass itself (see :data:`SHAPES`);
    ``cup_radius`` ``R_c`` = head radius + radial clearance (m).
    """
    return make_shape(shape_kind, params).departure(theta, phi, cup_radius)
