"""From a validated :class:`~hipwear.config.Scenario` to the physics objects (built once).

This is the only place where configuration meets physics: it turns the sections of a scenario
into the mesh, the gait samples, the cup's departure from the sphere, the fluid, the elastic
operator and the coupled step solver. Everything it returns is a frozen object or a pure
function; nothing here reads files except through the config's own readers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import elasticity, geometry, rheology
from . import gait as gait_mod
from .config import AlparabolaShape as CfgAlparabola
from .config import ConchoidShape as CfgConchoid
from .config import ConfigError, Scenario
from .config import EllipsoidShape as CfgEllipsoid
from .config import GaussianShape as CfgGaussian
from .config import MeasuredShape as CfgMeasured
from .grid import SphereGrid, cup_grid, head_grid
from .lubrication import kernels
from .lubrication.cycle import CycleSettings
from .lubrication.ehl import EHLSolver, SolverSettings, truncation_for

__all__ = [
    "Model",
    "build_model",
    "check_loads",
    "make_gait",
    "gait_samples",
    "make_rheology",
    "make_elastic_model",
    "make_cup_shape",
    "composite_modulus",
]


def make_gait(scenario: Scenario):
    """The gait object of :mod:`hipwear.gait` for the scenario's ``[gait]`` section."""
    g = scenario.gait
    kind = g.kind
    if kind == "prosim":
        return gait_mod.ProSimGait(
            period=g.period, load_times=tuple(g.load_times), load_values=tuple(g.load_values),
            fe_mean_deg=g.fe_mean_deg, fe_amplitude_deg=g.fe_amplitude_deg,
            ie_amplitude_deg=g.ie_amplitude_deg,
        )
    if kind == "iso14242":
        return gait_mod.ISO14242Gait(
            period=g.period, peak_load=g.peak_load, swing_load=g.swing_load,
            valley_load=g.valley_load, fe_max_deg=g.fe_max_deg, fe_min_deg=g.fe_min_deg,
            aa_max_deg=g.aa_max_deg, aa_min_deg=g.aa_min_deg, ie_max_deg=g.ie_max_deg,
            ie_min_deg=g.ie_min_deg, fe_peak_fraction=g.fe_peak_fraction,
            aa_peak_fraction=g.aa_peak_fraction, ie_peak_fraction=g.ie_peak_fraction,
        )
    if kind == "constant":
        return gait_mod.ConstantGait(load=g.load, angular_speed=g.angular_speed, axis=g.axis,
                                     period=g.period)
    if kind == "csv":
        t = g.read()
        return gait_mod.TableGait(t.time, t.load, t.fe, t.aa, t.ie, period=t.period)
    raise ValueError(f"gait.kind = {kind!r}; allowed: prosim, iso14242, constant, csv")


def gait_samples(scenario: Scenario, steps_per_cycle: int | None = None) -> gait_mod.GaitSamples:
    """The gait on the solver's time steps, in the cup frame."""
    n = int(steps_per_cycle or scenario.numerics.steps_per_cycle)
    return gait_mod.sample_gait(make_gait(scenario), n, scenario.bearing.inclination,
                                scenario.gait.load_frame)


def make_rheology(scenario: Scenario):
    f = scenario.fluid
    if f.model == "newtonian":
        return rheology.Newtonian(f.viscosity)
    return rheology.Cross(f.eta_zero, f.eta_inf, f.alpha, f.beta)


def make_cup_shape(scenario: Scenario):
    """The cup's departure from the reference sphere as a :mod:`hipwear.geometry` shape."""
    s = scenario.bearing.resolved_cup_shape()
    if isinstance(s, CfgGaussian):
        return geometry.GaussianShape(s.depth, math.radians(s.sigma_deg),
                                      math.radians(s.theta0_deg), math.radians(s.phi0_deg))
    if isinstance(s, CfgAlparabola):
        return geometry.AlparabolaShape(s.alpha)
    if isinstance(s, CfgEllipsoid):
        return geometry.EllipsoidShape(s.radius_x, s.radius_y, s.radius_z)
    if isinstance(s, CfgConchoid):
        return geometry.ConchoidShape(s.a, s.b)
    if isinstance(s, CfgMeasured):
        m = s.read()
        return geometry.MeasuredShape(m.theta, m.phi, m.departure)
    return geometry.SphereShape()


def composite_modulus(scenario: Scenario) -> float:
    """E′ = 2 / [(1−ν₁²)/E₁ + (1−ν₂²)/E₂] of cup wall and head (DESIGN §5.4)."""
    m = scenario.materials
    return elasticity.composite_modulus(m.head.youngs_modulus, m.head.poisson_ratio,
                                        m.cup.youngs_modulus, m.cup.poisson_ratio)


def make_elastic_model(scenario: Scenario):
    m = scenario.materials
    if m.elastic_model == "half_space":
        return elasticity.HalfSpaceModel.from_materials(
            m.head.youngs_modulus, m.head.poisson_ratio, m.cup.youngs_modulus,
            m.cup.poisson_ratio)
    layers = [elasticity.ElasticLayer(m.cup.youngs_modulus, m.cup.poisson_ratio, m.cup.thickness)]
    layers += [elasticity.ElasticLayer(s.youngs_modulus, s.poisson_ratio, s.thickness)
               for s in m.support]
    return elasticity.LayeredModel(tuple(layers), m.head.youngs_modulus, m.head.poisson_ratio)


# GMRES's tightest relative tolerance for a scenario without local Newton steps: the solver's
# default (1e-2 since session 41) was measured with local steps only, and the global-only
# path (the `quick` preset) keeps the 1e-3 with which it was measured and its reference made
GMRES_RTOL_GLOBAL = 1e-3


def solver_settings(scenario: Scenario) -> SolverSettings:
    n = scenario.numerics
    local = n.local_newton
    return SolverSettings(boundary_film=scenario.wear.boundary_film,
                          pressure_tolerance=n.pressure_tolerance,
                          load_tolerance=n.load_tolerance, max_iterations=n.max_iterations,
                          couette_scheme=n.couette_scheme,
                          truncation=truncation_for((n.n_theta, n.n_phi)),
                          local_threshold=SolverSettings.local_threshold if local else 0.0,
                          gmres_rtol=SolverSettings.gmres_rtol if local else GMRES_RTOL_GLOBAL)


def cycle_settings(scenario: Scenario) -> CycleSettings:
    n = scenario.numerics
    return CycleSettings(periodicity_tolerance=n.periodicity_tolerance, max_cycles=n.max_cycles)


@dataclass(frozen=True, eq=False)
class Model:
    """Everything a simulation of one scenario needs, built once."""

    scenario: Scenario
    grid: SphereGrid
    head: SphereGrid
    samples: gait_mod.GaitSamples
    cup_shape: object
    cup_departure: np.ndarray = field(repr=False)
    fluid: object = field(repr=False)
    elastic: object = field(repr=False)
    solver: EHLSolver = field(repr=False)
    modulus: float = 0.0
    clearance: float = 0.0

    @property
    def cold(self) -> tuple[float, float]:
        """(E′, c) for the Hertzian cold start."""
        return (self.modulus, self.clearance)

    def h_static(self, w_cup: np.ndarray | None = None,
                 w_head_seen: np.ndarray | None = None) -> np.ndarray:
        """c + f_cup + w_cup + w_head (Eq. 16 without the eccentricity and deformation)."""
        h = self.clearance + self.cup_departure
        if w_cup is not None:
            h = h + w_cup
        if w_head_seen is not None:
            h = h + w_head_seen
        return h


def check_loads(scenario: Scenario, samples: gait_mod.GaitSamples | None = None,
                grid: SphereGrid | None = None) -> None:
    """Every load of the gait must be one the fluid can carry (Eq. 18–19): ∫ p n dA = W
    with p ≥ 0 makes W a non-negative sum of the cells' area-weighted normals n_i A_i, so
    W · a ≥ m |W| with a the cup's axis (the area-weighted mean normal) and m = min_i n_i · a
    (that of the cells nearest the rim: small but positive). A load outside that cone (pointing
    out of the cup or along its rim plane, e.g. a gait file's sign, a wrong
    ``gait.load_frame``, ``inclination_deg`` 90) or a zero load is a ``ConfigError`` here,
    before anything is built or run, not a cold start that fails later. Cheap: the gait's
    samples and the mesh's normals."""
    num = scenario.numerics
    grid = grid or cup_grid(num.n_theta, num.n_phi, scenario.bearing.head_radius)
    samples = samples or gait_samples(scenario)
    n = grid.normals().reshape(3, -1)
    a = (n * grid.cell_areas().ravel()).sum(axis=1)
    a = a / np.linalg.norm(a)
    m = float((a @ n).min())
    load = np.asarray(samples.load, float)
    size = np.linalg.norm(load, axis=1)
    along = load @ a
    zero = np.flatnonzero(size == 0.0)
    if zero.size:
        k = int(zero[0])
        raise ConfigError(
            f"gait: at t = {float(samples.time[k]):.6g} s (step {k}"
            + (f", and {zero.size - 1} more steps" if zero.size > 1 else "")
            + ") the load is zero: the fluid film needs a load to carry at every step "
            "(a swing load or a load value > 0)")
    bad = np.flatnonzero(along < m * size * (1.0 - 1e-9))
    if bad.size:
        k = int(bad[0])
        w = ", ".join(f"{x:.6g}" for x in load[k])
        raise ConfigError(
            f"gait: at t = {float(samples.time[k]):.6g} s (step {k}"
            + (f", and {bad.size - 1} more steps" if bad.size > 1 else "")
            + f") the load ({w}) N in the cup frame points out of the cup or along its rim "
            f"(its component along the cup's axis is {float(along[k]):.6g} N, must be at "
            f"least {m:.3g} × |W| = {m * float(size[k]):.6g} N: the fluid can only push on "
            f"the cup's cells); check the load's sign, gait.load_frame and "
            f"bearing.inclination_deg")


def build_model(scenario: Scenario, steps_per_cycle: int | None = None) -> Model:
    """Build the mesh, gait, surfaces, fluid, elastic operator and solver of a scenario."""
    num = scenario.numerics
    r = scenario.bearing.head_radius
    grid = cup_grid(num.n_theta, num.n_phi, r)
    head = head_grid(num.n_theta, num.n_phi, r)
    samples = gait_samples(scenario, steps_per_cycle)
    check_loads(scenario, samples, grid)  # before the slow parts
    shape = make_cup_shape(scenario)
    th, ph = grid.mesh()
    departure = np.asarray(shape.departure(th, ph, scenario.bearing.resolved_cup_radius), float)
    fluid = make_rheology(scenario)
    elastic = make_elastic_model(scenario)
    op = elasticity.deformation_operator(elastic, grid)
    film_terms = kernels.cross_film_terms(fluid) if isinstance(fluid, rheology.Cross) else None
    solver = EHLSolver(grid, op, op.kernel, fluid.viscosity, fluid.derivative,
                       solver_settings(scenario), film_terms=film_terms)
    return Model(scenario, grid, head, samples, shape, departure, fluid, elastic, solver,
                 composite_modulus(scenario), scenario.bearing.resolved_clearance)
