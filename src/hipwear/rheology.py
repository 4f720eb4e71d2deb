"""Lubricant rheology: Newtonian and the Cross shear-thinning model (Eq. 14–15, DESIGN §3.3).

Synovial fluid is taken as isoviscous in pressure (no Barus/Roelands term). The Cross model
(Eq. 14) is

``η(γ̇) = η∞ + (η₀ − η∞) / (1 + α γ̇^β)``

with the shear rate ``γ̇ = |v| / h`` (Eq. 15). The paper's values: ``η₀ = 40 Pa·s``,
``η∞ = 0.9 mPa·s``, ``α = 9.54 s^β``, ``β = 0.73``; at hip shear rates (5e4–2e6 1/s) this gives
η ≈ 2.5–1.0 mPa·s.

All functions are vectorised over numpy arrays; SI units (Pa·s, 1/s, m/s, m).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "shear_rate",
    "newtonian",
    "newtonian_derivative",
    "cross",
    "cross_derivative",
    "cross_derivative_at_rest",
    "Newtonian",
    "Cross",
    "PAPER_CROSS",
]


def _real(owner: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name} = {value!r}; must be a finite number")
    return float(value)


def _rates(shear: Any, owner: str) -> np.ndarray:
    g = np.asarray(shear, dtype=float)
    if np.any(g < 0) or np.any(np.isnan(g)):
        bad = g[(g < 0) | np.isnan(g)].ravel()[0]
        raise ValueError(f"{owner}: shear_rate = {bad!r} 1/s; shear rates must be >= 0")
    return g


def shear_rate(speed: Any, film: Any) -> np.ndarray:
    """Mean shear rate across the film, ``γ̇ = |v| / h`` (1/s), Eq. 15.

    ``speed`` (m/s, its absolute value is used) and ``film`` h (m, > 0) broadcast together.
    """
    h = np.asarray(film, dtype=float)
    if np.any(~(h > 0)):
        bad = h[~(h > 0)].ravel()[0]
        raise ValueError(f"shear_rate: film = {bad!r} m; the film thickness must be > 0")
    return np.abs(np.asarray(speed, dtype=float)) / h


def newtonian(shear: Any, viscosity: float) -> np.ndarray:
    """Constant viscosity ``η`` (Pa·s) broadcast to the shape of ``shear`` (1/s)."""
    g = _rates(shear, "newtonian")
    return np.full(g.shape, float(viscosity))


def newtonian_derivative(shear: Any, viscosity: float) -> np.ndarray:
    """``dη/dγ̇ = 0`` for a Newtonian fluid (Pa·s²)."""
    g = _rates(shear, "newtonian")
    return np.zeros(g.shape)


def cross(shear: Any, eta_zero: float, eta_inf: float, alpha: float, beta: float) -> np.ndarray:
    """Cross viscosity (Eq. 14), ``η∞ + (η₀ − η∞)/(1 + α γ̇^β)`` (Pa·s); ``shear`` γ̇ in 1/s."""
    g = _rates(shear, "cross")
    return eta_inf + (eta_zero - eta_inf) / (1.0 + alpha * np.power(g, beta))


def cross_derivative(
    shear: Any, eta_zero: float, eta_inf: float, alpha: float, beta: float
) -> np.ndarray:
    """``dη/dγ̇ = −(η₀ − η∞) α β γ̇^(β−1) / (1 + α γ̇^β)²`` (Pa·s²).

    At ``γ̇ = 0`` this is the one-sided limit: ``−∞`` for ``β < 1`` (the paper's β = 0.73:
    the Cross curve has a vertical tangent at rest), ``−(η₀ − η∞) α`` for ``β = 1`` and 0 for
    ``β > 1``. Newton solvers should guard γ̇ → 0 (there the viscosity itself is η₀).
    """
    g = _rates(shear, "cross")
    d_eta = eta_zero - eta_inf
    with np.errstate(divide="ignore", invalid="ignore"):
        pw = np.power(g, beta)
        # γ̇^(β−1) as γ̇^β / γ̇: one power instead of two (the film terms' kernel does the same)
        out = -d_eta * alpha * beta * (pw / g) / (1.0 + alpha * pw) ** 2
    if np.any(g == 0):
        out = np.where(g == 0, cross_derivative_at_rest(eta_zero, eta_inf, alpha, beta), out)
    return out


def cross_derivative_at_rest(eta_zero: float, eta_inf: float, alpha: float,
                             beta: float) -> float:
    """``dη/dγ̇`` of the Cross model at ``γ̇ = 0`` (the one-sided limit, Pa·s²): ``−∞`` for
    ``β < 1``, ``−(η₀ − η∞) α`` for ``β = 1``, 0 for ``β > 1`` (0 when ``(η₀ − η∞) α = 0``)."""
    d_eta = eta_zero - eta_inf
    if beta < 1:
        return -math.inf if d_eta * alpha > 0 else (math.inf if d_eta * alpha < 0 else 0.0)
    if beta == 1:
        return -d_eta * alpha
    return 0.0


@dataclass(frozen=True, init=False)
class Newtonian:
    """Newtonian fluid: ``Newtonian(viscosity)`` with η (Pa·s, > 0), stored as ``eta``.

    The constant is stored as ``eta`` so that ``.viscosity(shear_rate)`` can be the method of
    the common interface (the same as :meth:`Cross.viscosity`).
    """

    eta: float

    def __init__(self, viscosity: float) -> None:
        v = _real("Newtonian", "viscosity", viscosity)
        if v <= 0:
            raise ValueError(f"Newtonian.viscosity = {viscosity!r} Pa·s; must be > 0")
        object.__setattr__(self, "eta", v)

    def viscosity(self, shear: Any) -> np.ndarray:
        """η (Pa·s) broadcast to the shape of ``shear``."""
        return newtonian(shear, self.eta)

    def __call__(self, shear: Any) -> np.ndarray:
        return self.viscosity(shear)

    def derivative(self, shear: Any) -> np.ndarray:
        """dη/dγ̇ = 0."""
        return newtonian_derivative(shear, self.eta)


@dataclass(frozen=True)
class Cross:
    """Cross shear-thinning fluid (Eq. 14): ``η₀``, ``η∞`` (Pa·s), ``α`` (s^β), ``β`` (–).

    Requires ``η₀ ≥ η∞ > 0``, ``α ≥ 0``, ``β > 0``.
    """

    eta_zero: float
    eta_inf: float
    alpha: float
    beta: float

    def __post_init__(self) -> None:
        for name in ("eta_zero", "eta_inf", "alpha", "beta"):
            _real("Cross", name, getattr(self, name))
        if self.eta_inf <= 0:
            raise ValueError(f"Cross.eta_inf = {self.eta_inf!r} Pa·s; must be > 0")
        if self.eta_zero < self.eta_inf:
            raise ValueError(
                f"Cross.eta_zero = {self.eta_zero!r} Pa·s; must be >= eta_inf = {self.eta_inf!r}"
            )
        if self.alpha < 0:
            raise ValueError(f"Cross.alpha = {self.alpha!r} s^beta; must be >= 0")
        if self.beta <= 0:
            raise ValueError(f"Cross.beta = {self.beta!r}; must be > 0")

    def viscosity(self, shear: Any) -> np.ndarray:
        """η(γ̇) (Pa·s)."""
        return cross(shear, self.eta_zero, self.eta_inf, self.alpha, self.beta)

    def __call__(self, shear: Any) -> np.ndarray:
        return self.viscosity(shear)

    def derivative(self, shear: Any) -> np.ndarray:
        """dη/dγ̇ (Pa·s²); see :func:`cross_derivative` for γ̇ = 0."""
        return cross_derivative(shear, self.eta_zero, self.eta_inf, self.alpha, self.beta)


#: The reference paper's synovial fluid (Eq. 14 values).
PAPER_CROSS = Cross(eta_zero=40.0, eta_inf=0.9e-3, alpha=9.54, beta=0.73)
