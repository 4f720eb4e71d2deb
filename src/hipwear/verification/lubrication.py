"""Verification cases of the lubrication model (DESIGN §5.3–§5.6)."""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from ..grid import cup_grid
from ..lubrication import reynolds
from . import Row, register


def squeeze_film_pressure(cos_psi, radius, clearance, e, e_dot, viscosity):
    """Closed-form squeeze-film pressure p(ψ) = (3ηR²ė/e)[1/(c − e cosψ)² − 1/c²] (DESIGN §5.3)."""
    return 3.0 * viscosity * radius**2 * e_dot / e * (
        1.0 / (clearance - e * cos_psi) ** 2 - 1.0 / clearance**2
    )


def squeeze_film_load(radius, clearance, e, e_dot, viscosity):
    """Closed-form load ∫ p cosψ dA of the squeeze film over the hemisphere (N)."""
    c = clearance
    bracket = (c / (c - e) - 1.0 + np.log((c - e) / c)) / e**2 - 1.0 / (2.0 * c**2)
    return 2.0 * np.pi * radius**2 * 3.0 * viscosity * radius**2 * e_dot / e * bracket


def squeeze_film_solution(n: int, eps_ratio: float = 0.5, radius: float = 0.018,
                          clearance: float = 25e-6, viscosity: float = 1e-3,
                          approach_speed: float = 1e-6):
    """Solve the rigid isoviscous squeeze film (head approaching along the cup axis y).

    Returns the grid, the numerical pressure, the closed-form pressure and the two loads.
    The film is h = c − e cosψ with cosψ = n_y; ∂h/∂t = −ė cosψ (exact rate).
    """
    g = cup_grid(n, n, radius)
    geom = reynolds.face_geometry(g)
    e = eps_ratio * clearance
    cos_psi = geom.normals[1]
    h = clearance - e * cos_psi
    eps = h**3 / viscosity
    zero = np.zeros(3)
    ut, up = reynolds.velocity_fluxes(g, zero)
    a_mat, _ = reynolds.jacobians(geom, np.zeros(g.shape), h, eps, 3 * h**2 / viscosity,
                                  ut, up, np.inf)
    # L(p) = A p − 12 A_i ∂h/∂t = 0
    rhs = 12.0 * geom.area * (-approach_speed * cos_psi)
    p = spla.spsolve(a_mat.tocsc(), rhs.ravel()).reshape(g.shape)
    p_ref = squeeze_film_pressure(cos_psi, radius, clearance, e, approach_speed,
                                            viscosity)
    w_num = float(np.sum(p * geom.area * cos_psi))
    w_ref = squeeze_film_load(radius, clearance, e, approach_speed, viscosity)
    return g, p, p_ref, w_num, w_ref


@register("squeeze film (rigid, isoviscous)")
def case_squeeze_film() -> list[Row]:
    rows = []
    errs = []
    sizes = (32, 64, 128)
    for n in sizes:
        _, p, p_ref, w_num, w_ref = squeeze_film_solution(n)
        err = float(np.abs(p - p_ref).max() / np.abs(p_ref).max())
        errs.append(err)
        # second-order scheme: measured errors are ≈ 0.85/n² (pressure) and ≈ 1.2/n² (load);
        # the bounds allow 1.7× that, so a first-order slip (error ∝ 1/n) fails them.
        rows.append(Row.compare("squeeze film", f"load, {n}x{n}", w_ref, w_num, 2.0 / n**2))
        rows.append(Row.check("squeeze film", f"max pressure error / p_max, {n}x{n}", err,
                              1.5 / n**2))
    order = float(np.log(errs[-2] / errs[-1]) / np.log(2.0))
    # second-order finite volumes: the observed order must be close to 2
    rows.append(Row.compare("squeeze film", "observed order of accuracy (pressure)", 2.0, order, 0.15))
    return rows
