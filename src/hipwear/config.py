"""The scenario schema (pydantic v2), TOML loading and saving, presets and clear errors.

This is the only module that knows TOML. A :class:`Scenario` is a frozen tree of sections —
``bearing``, ``materials``, ``fluid``, ``gait``, ``wear``, ``numerics`` — whose defaults are
the reference paper's Table 1 and DESIGN.md (the ``paper`` preset). Units are SI (m, Pa, s,
N, rad/s); angles are in degrees and carry a ``_deg`` suffix (convert with :func:`math.radians`
at the edge; :attr:`Bearing.inclination` is given in radians for convenience).

Rules of a config file
----------------------
* Every section forbids unknown keys (with a "did you mean" hint); values are checked for type
  (no strings for numbers, no booleans for numbers, no floats with a fraction for integers; an
  integral float such as ``2e6`` is accepted for an integer), for finiteness (TOML's
  ``nan``/``inf`` are rejected) and for range.
* An empty file is valid and means the defaults (= the ``paper`` preset).
* ``bearing``: give ``radial_clearance`` *or* ``cup_radius`` (neither: 25 µm clearance).
* ``bearing.cup_shape`` and ``gait`` are tagged on ``kind``; a section without ``kind`` takes
  the default kind (``sphere``, ``prosim``).
* File references (``bearing.cup_shape.file`` of a ``measured`` shape, ``gait.file`` of a
  ``csv`` gait) are resolved against the config file's directory (against ``base_dir`` in
  :func:`scenario_from_dict`, the current directory if that is ``None``), opened and checked
  at load time, and kept as absolute paths (not data) so that a dump reloads anywhere.
* A ``csv`` gait takes its period from the file (see :mod:`hipwear.inputs`); a ``period``
  given as well must agree with it.
* ``numerics.total_cycles`` need not be a multiple of ``cycles_per_update``: the last update
  covers the remainder (:attr:`Numerics.update_cycles`).

Errors: every problem raises :class:`ConfigError` (a :class:`ValueError`) whose message has one
line per problem, ``<dotted.field> = <value!r>: <what is allowed>``; no pydantic text, URLs or
tracebacks. Configs are data: nothing in them is ever evaluated.

Merging (:func:`load_scenario`): preset, then the file, then the overrides, by a deep merge of
tables; a table whose ``kind`` changes is replaced rather than merged, giving
``cup_radius`` drops an inherited ``radial_clearance`` (and vice versa), giving a new
``file`` drops an inherited ``period``, and lists are replaced whole.
"""

from __future__ import annotations

import copy
import difflib
import functools
import hashlib
import math
import numbers
import re
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import annotated_types as at
import tomli_w
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    model_validator,
)
from pydantic_core import PydanticCustomError

from hipwear.inputs import ConfigError, DepartureMap, GaitTable, read_departure_map, read_gait_csv

__all__ = [
    "ConfigError",
    "Scenario",
    "Bearing",
    "SphereShape",
    "GaussianShape",
    "AlparabolaShape",
    "EllipsoidShape",
    "ConchoidShape",
    "MeasuredShape",
    "Solid",
    "Layer",
    "SupportLayer",
    "Materials",
    "Fluid",
    "ProsimGait",
    "Iso14242Gait",
    "ConstantGait",
    "CsvGait",
    "Wear",
    "Numerics",
    "PRESETS",
    "load_scenario",
    "scenario_from_dict",
    "override_scenario",
    "parse_overrides",
    "preset",
    "dump_scenario",
    "save_scenario",
    "scenario_hash",
]

PRESETS: tuple[str, ...] = ("paper", "quick")

# --------------------------------------------------------------------------------------------
# strict scalar types


def _number(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise PydanticCustomError("number_type", "not a number")
    try:
        return float(v)
    except OverflowError:
        raise PydanticCustomError("number_type", "too large") from None


def _integer(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise PydanticCustomError("int_type", "not an integer")
    if isinstance(v, numbers.Integral):
        return int(v)
    f = float(v)
    if not f.is_integer():
        raise PydanticCustomError("int_type", "not an integer")
    return int(f)


def _boolean(v: Any) -> bool:
    if not isinstance(v, bool):
        raise PydanticCustomError("bool_type", "not true or false")
    return v


def _string(v: Any) -> str:
    if not isinstance(v, str):
        raise PydanticCustomError("string_type", "not a string")
    return v


Real = Annotated[float, BeforeValidator(_number)]
Int = Annotated[int, BeforeValidator(_integer)]
Str = Annotated[str, BeforeValidator(_string)]
Bool = Annotated[bool, BeforeValidator(_boolean)]


def _f(default: Any = ..., *, unit: str = "", description: str | None = None, **kw: Any) -> Any:
    """A field with constraints and a unit (used in error messages)."""
    extra = {"unit": unit} if unit else None
    return Field(default, description=description, json_schema_extra=extra, **kw)


class _FieldProblem(ValueError):
    """Raised by validators: ``field`` is dotted, relative to the model being validated."""

    def __init__(self, field: str, value: Any, allowed: str) -> None:
        super().__init__(f"{field} = {value!r}: {allowed}")
        self.field = field
        self.value = value
        self.allowed = allowed


_MISSING = object()


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# --------------------------------------------------------------------------------------------
# bearing and cup shapes


class SphereShape(_Model):
    """A spherical cup (f_cup = 0 in Eq. 16)."""

    kind: Literal["sphere"] = "sphere"


class GaussianShape(_Model):
    """The rotational Gaussian dimple of Eq. 3 (angles in degrees, as in the paper's fit).

    ``phi0_deg`` defaults to ``90 + inclination_deg`` (the contact centre, DESIGN.md §2);
    :meth:`Bearing.resolved_cup_shape` fills it in.
    """

    kind: Literal["gaussian"] = "gaussian"
    depth: Real = _f(1.25e-6, ge=0, le=50e-6, unit="m")
    sigma_deg: Real = _f(15.0, gt=0, le=90, unit="deg")
    theta0_deg: Real = _f(90.0, ge=0, le=180, unit="deg")
    phi0_deg: Real | None = _f(None, ge=0, le=180, unit="deg")


class AlparabolaShape(_Model):
    """The Alparabola cup of Eq. 2 (R = the cup radius, the minimum curvature radius)."""

    kind: Literal["alparabola"] = "alparabola"
    alpha: Real = _f(0.995, gt=0, le=1)


class EllipsoidShape(_Model):
    """An ellipsoidal cup with semi-axes along the cup frame's x, y, z (default: cup radius)."""

    kind: Literal["ellipsoid"] = "ellipsoid"
    radius_x: Real | None = _f(None, gt=0, le=0.2, unit="m")
    radius_y: Real | None = _f(None, gt=0, le=0.2, unit="m")
    radius_z: Real | None = _f(None, gt=0, le=0.2, unit="m")


class ConchoidShape(_Model):
    """The rotational conchoid of Eq. 1, r = a + b cos ψ (ψ from the cup axis).

    ``a`` defaults to ``cup_radius − b`` (so that r = cup radius at the dome).
    """

    kind: Literal["conchoid"] = "conchoid"
    b: Real = _f(..., ge=-1e-3, le=1e-3, unit="m")
    a: Real | None = _f(None, gt=0, le=0.2, unit="m")


def _resolve_file(value: str, info: ValidationInfo) -> Path:
    try:
        p = Path(value)
        if not p.is_absolute():
            base = (info.context or {}).get("base_dir")
            p = Path(base if base is not None else Path.cwd()) / p
        return p.resolve()
    except (OSError, ValueError) as exc:
        raise _FieldProblem("file", value, f"not a usable file path ({exc})") from None


def _read_checked(data: dict, info: ValidationInfo, reader) -> tuple[dict, Any]:
    """Open and check the section's ``file`` with ``reader`` at load time (a bad file fails
    here, naming the field); the section keeps the resolved path, not the data."""
    resolved = _resolve_file(data["file"], info)
    try:
        content = reader(resolved)
    except ConfigError as exc:
        raise _FieldProblem("file", data["file"], str(exc)) from None
    return {**data, "file": str(resolved)}, content


class MeasuredShape(_Model):
    """A measured departure map (CSV, see :func:`hipwear.inputs.read_departure_map`)."""

    kind: Literal["measured"] = "measured"
    file: Str = _f(..., description="a path to a measured-map CSV file (theta_deg, phi_deg, "
                   "departure_m), relative to the config file")

    @model_validator(mode="before")
    @classmethod
    def _check_file(cls, data: Any, info: ValidationInfo) -> Any:
        if isinstance(data, dict) and isinstance(data.get("file"), str):
            data, _ = _read_checked(data, info, read_departure_map)
        return data

    def read(self) -> DepartureMap:
        """The departure map (re-read from the file)."""
        return read_departure_map(self.file)


def _with_default_kind(default: str) -> BeforeValidator:
    def fill(v: Any) -> Any:
        if isinstance(v, dict) and "kind" not in v:
            return {"kind": default, **v}
        return v

    return BeforeValidator(fill)


CupShape = Annotated[
    Union[SphereShape, GaussianShape, AlparabolaShape, EllipsoidShape, ConchoidShape,  # noqa: UP007
          MeasuredShape],
    Field(discriminator="kind"),
    _with_default_kind("sphere"),
]

DEFAULT_RADIAL_CLEARANCE = 25e-6


class Bearing(_Model):
    """Head, clearance (or cup radius), cup inclination and cup shape (Table 1)."""

    head_radius: Real = _f(0.018, gt=0, le=0.1, unit="m")
    radial_clearance: Real | None = _f(None, gt=0, le=1e-3, unit="m")
    cup_radius: Real | None = _f(None, gt=0, le=0.101, unit="m")
    inclination_deg: Real = _f(45.0, ge=0, le=90, unit="deg")
    cup_shape: CupShape = Field(default_factory=SphereShape)

    @model_validator(mode="before")
    @classmethod
    def _clearance_or_radius(cls, data: Any) -> Any:
        if isinstance(data, dict):
            c, r = data.get("radial_clearance"), data.get("cup_radius")
            if c is not None and r is not None:
                raise _FieldProblem(
                    "cup_radius", r,
                    f"give bearing.radial_clearance or bearing.cup_radius, not both "
                    f"(bearing.radial_clearance = {c!r} is given too)",
                )
            if c is None and r is None:
                data = {**data, "radial_clearance": DEFAULT_RADIAL_CLEARANCE}
        return data

    @model_validator(mode="after")
    def _geometry(self) -> Bearing:
        R = self.head_radius
        if self.cup_radius is not None:
            if self.cup_radius <= R:
                raise _FieldProblem(
                    "cup_radius", self.cup_radius,
                    f"the head must be smaller than the cup: cup_radius must be > head_radius "
                    f"= {R!r} m",
                )
            if self.cup_radius - R > 1e-3:
                raise _FieldProblem(
                    "cup_radius", self.cup_radius,
                    f"cup_radius - head_radius is the radial clearance and must be <= 0.001 m "
                    f"(head_radius = {R!r} m)",
                )
        shape = self.resolved_cup_shape()
        if isinstance(shape, EllipsoidShape):
            for axis in ("radius_x", "radius_y", "radius_z"):
                v = getattr(shape, axis)
                if v <= R:
                    raise _FieldProblem(
                        f"cup_shape.{axis}", v,
                        f"each ellipsoid semi-axis must be > head_radius = {R!r} m (the head "
                        "must fit in the cup)",
                    )
        if isinstance(shape, ConchoidShape):
            r_min = min(shape.a, shape.a + shape.b)
            if shape.a > 0.2 or shape.a <= 0:
                raise _FieldProblem("cup_shape.a", shape.a, "a number > 0 and <= 0.2 (m)")
            if r_min <= R:
                raise _FieldProblem(
                    "cup_shape.b", shape.b,
                    f"the conchoid r = a + b cos(psi) (a = {shape.a!r} m) must stay outside the "
                    f"head: min(a, a + b) = {r_min!r} m must be > head_radius = {R!r} m",
                )
        return self

    @property
    def resolved_clearance(self) -> float:
        """Radial clearance c = cup radius − head radius (m)."""
        if self.radial_clearance is not None:
            return self.radial_clearance
        return self.cup_radius - self.head_radius

    @property
    def resolved_cup_radius(self) -> float:
        """Cup radius (m)."""
        if self.cup_radius is not None:
            return self.cup_radius
        return self.head_radius + self.radial_clearance

    @property
    def inclination(self) -> float:
        """Cup inclination β (rad)."""
        return math.radians(self.inclination_deg)

    def resolved_cup_shape(self):
        """The cup shape with every optional parameter filled in from the bearing."""
        s = self.cup_shape
        Rc = self.resolved_cup_radius
        if isinstance(s, GaussianShape) and s.phi0_deg is None:
            return s.model_copy(update={"phi0_deg": 90.0 + self.inclination_deg})
        if isinstance(s, EllipsoidShape):
            return s.model_copy(update={
                k: (getattr(s, k) if getattr(s, k) is not None else Rc)
                for k in ("radius_x", "radius_y", "radius_z")
            })
        if isinstance(s, ConchoidShape) and s.a is None:
            return s.model_copy(update={"a": Rc - s.b})
        return s


# --------------------------------------------------------------------------------------------
# materials


class Solid(_Model):
    """An isotropic elastic solid."""

    youngs_modulus: Real = _f(210e9, ge=1e6, le=2e12, unit="Pa")
    poisson_ratio: Real = _f(0.3, ge=0, lt=0.5)


class Layer(Solid):
    """An elastic layer of finite thickness."""

    thickness: Real = _f(9.5e-3, gt=0, le=0.1, unit="m")


class SupportLayer(Layer):
    """A support layer under the cup wall: every property must be given."""

    youngs_modulus: Real = _f(..., ge=1e6, le=2e12, unit="Pa")
    poisson_ratio: Real = _f(..., ge=0, lt=0.5)
    thickness: Real = _f(..., gt=0, le=0.1, unit="m")


def _default_support() -> tuple[SupportLayer, ...]:
    return (SupportLayer(youngs_modulus=2.27e9, poisson_ratio=0.23, thickness=2e-3),)


class Materials(_Model):
    """Elastic model and solids (Table 1): CoCrMo head, cup wall on a support, rigid base."""

    elastic_model: Literal["layered", "half_space"] = "layered"
    head: Solid = Field(default_factory=Solid)
    cup: Layer = Field(default_factory=Layer)
    support: tuple[SupportLayer, ...] = Field(
        default_factory=_default_support, max_length=5,
        description="a list of 0 to 5 layers ([[materials.support]] tables with "
        "youngs_modulus, poisson_ratio, thickness), top to bottom, on a rigid base",
    )


# --------------------------------------------------------------------------------------------
# fluid


class Fluid(_Model):
    """Rheology (Eq. 14–15): Newtonian ``viscosity`` or the Cross model's parameters."""

    model: Literal["cross", "newtonian"] = "cross"
    viscosity: Real = _f(0.9e-3, gt=0, le=1e3, unit="Pa s")
    eta_zero: Real = _f(40.0, gt=0, le=1e4, unit="Pa s")
    eta_inf: Real = _f(0.9e-3, gt=0, le=1e3, unit="Pa s")
    alpha: Real = _f(9.54, ge=0, le=1e6, unit="s^beta")
    beta: Real = _f(0.73, gt=0, le=1.5)

    @model_validator(mode="after")
    def _order(self) -> Fluid:
        if self.eta_zero <= self.eta_inf:
            raise _FieldProblem(
                "eta_zero", self.eta_zero,
                f"must be > fluid.eta_inf = {self.eta_inf!r} Pa s (the Cross model thins from "
                "eta_zero to eta_inf)",
            )
        return self


# --------------------------------------------------------------------------------------------
# gait

_LoadFrame = Literal["cup", "space"]
_PERIOD = dict(gt=0, le=100, unit="s")

# ProSim reconstruction (DESIGN.md §3.2): control points of a periodic PCHIP through the
# vertical load (the same as hipwear.gait.ProSimGait's). Heel strike at t = 0 from the 300 N
# swing level through 1.5 kN at 10 %, twin 3 kN peaks at 20 % and 40 % with a 1.8 kN valley at
# 30 %, 1.5 kN at 50 %, toe-off by 60 %, flat 300 N swing from 60 % to 100 % (PCHIP keeps
# equal neighbours flat and puts zero slope at the peaks and the valley: no overshoot).
PROSIM_LOAD_TIMES: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8)
PROSIM_LOAD_VALUES: tuple[float, ...] = (300.0, 1500.0, 3000.0, 1800.0, 3000.0, 1500.0,
                                         300.0, 300.0)


class ProsimGait(_Model):
    """ProSim walking (DESIGN.md §3.2 reconstruction).

    Load magnitude: periodic PCHIP through (``load_times`` × period, ``load_values``), along
    the superior direction. FE (cup) = ``fe_mean_deg + fe_amplitude_deg · cos 2πt/T``;
    IE (head) = ``ie_amplitude_deg · sin 2πt/T``.
    """

    kind: Literal["prosim"] = "prosim"
    period: Real = _f(1.0, **_PERIOD)
    load_frame: _LoadFrame = "cup"
    load_times: tuple[Real, ...] = _f(
        PROSIM_LOAD_TIMES,
        description="a list of at least 3 fractions of the cycle in [0, 1), strictly "
        "increasing, as long as gait.load_values",
    )
    load_values: tuple[Real, ...] = _f(
        PROSIM_LOAD_VALUES,
        description="a list of loads in N within [0, 1e5], as long as gait.load_times, not "
        "all zero",
    )
    fe_mean_deg: Real = _f(7.5, ge=-90, le=90, unit="deg")
    fe_amplitude_deg: Real = _f(22.5, ge=0, le=90, unit="deg")
    ie_amplitude_deg: Real = _f(10.0, ge=0, le=90, unit="deg")

    @model_validator(mode="after")
    def _points(self) -> ProsimGait:
        t, w = self.load_times, self.load_values
        if len(t) < 3:
            raise _FieldProblem("load_times", list(t), "at least 3 control points are required")
        if len(w) != len(t):
            raise _FieldProblem(
                "load_values", list(w),
                f"must have as many entries as gait.load_times ({len(t)})",
            )
        for k, x in enumerate(t):
            if not 0 <= x < 1:
                raise _FieldProblem(f"load_times[{k}]", x, "a fraction of the cycle in [0, 1)")
            if k and x <= t[k - 1]:
                raise _FieldProblem(
                    f"load_times[{k}]", x,
                    f"must be > the previous entry {t[k - 1]!r} (strictly increasing)",
                )
        for k, x in enumerate(w):
            if not 0 <= x <= 1e5:
                raise _FieldProblem(f"load_values[{k}]", x, "a load in N within [0, 1e5]")
        if max(w) <= 0:
            raise _FieldProblem("load_values", list(w), "at least one load must be > 0 N")
        if abs(self.fe_mean_deg) + self.fe_amplitude_deg > 90:
            raise _FieldProblem(
                "fe_amplitude_deg", self.fe_amplitude_deg,
                f"|fe_mean_deg| + fe_amplitude_deg must be <= 90 (fe_mean_deg = "
                f"{self.fe_mean_deg!r})",
            )
        return self


class Iso14242Gait(_Model):
    """ISO 14242-1 walking: double-peak load, FE/AA/IE ranges (DESIGN.md §3.2).

    The fields mirror :class:`hipwear.gait.ISO14242Gait`: ``valley_load`` (between the peaks)
    and the ``*_peak_fraction`` phases (fraction of the cycle at which each angle is at its
    maximum) are approximations of the standard's curves.
    """

    kind: Literal["iso14242"] = "iso14242"
    period: Real = _f(1.0, **_PERIOD)
    load_frame: _LoadFrame = "cup"
    peak_load: Real = _f(3000.0, gt=0, le=1e5, unit="N")
    swing_load: Real = _f(300.0, ge=0, le=1e5, unit="N")
    valley_load: Real = _f(1500.0, ge=0, le=1e5, unit="N")
    fe_max_deg: Real = _f(25.0, ge=-90, le=90, unit="deg")
    fe_min_deg: Real = _f(-18.0, ge=-90, le=90, unit="deg")
    aa_max_deg: Real = _f(7.0, ge=-90, le=90, unit="deg")
    aa_min_deg: Real = _f(-4.0, ge=-90, le=90, unit="deg")
    ie_max_deg: Real = _f(2.0, ge=-90, le=90, unit="deg")
    ie_min_deg: Real = _f(-11.0, ge=-90, le=90, unit="deg")
    fe_peak_fraction: Real = _f(0.0, ge=0, lt=1)
    aa_peak_fraction: Real = _f(0.65, ge=0, lt=1)
    ie_peak_fraction: Real = _f(0.25, ge=0, lt=1)

    @model_validator(mode="after")
    def _ranges(self) -> Iso14242Gait:
        if self.swing_load >= self.peak_load:
            raise _FieldProblem(
                "swing_load", self.swing_load,
                f"must be < gait.peak_load = {self.peak_load!r} N",
            )
        if not self.swing_load <= self.valley_load <= self.peak_load:
            raise _FieldProblem(
                "valley_load", self.valley_load,
                f"must lie between gait.swing_load = {self.swing_load!r} N and gait.peak_load "
                f"= {self.peak_load!r} N",
            )
        for m in ("fe", "aa", "ie"):
            lo, hi = getattr(self, f"{m}_min_deg"), getattr(self, f"{m}_max_deg")
            if lo > hi:
                raise _FieldProblem(
                    f"{m}_min_deg", lo, f"must be <= gait.{m}_max_deg = {hi!r} deg",
                )
        return self


class ConstantGait(_Model):
    """Constant load along the superior direction and constant rotation about one axis."""

    kind: Literal["constant"] = "constant"
    period: Real = _f(1.0, **_PERIOD)
    load_frame: _LoadFrame = "cup"
    load: Real = _f(3000.0, gt=0, le=1e5, unit="N")
    angular_speed: Real = _f(1.5, ge=0, le=100, unit="rad/s")
    axis: Literal["flexion_extension", "internal_external", "abduction_adduction"] = (
        "flexion_extension"
    )


class CsvGait(_Model):
    """A gait read from a CSV file (see :func:`hipwear.inputs.read_gait_csv`).

    ``period`` is the file's (filled in at load time, so never ``None`` in a validated
    scenario); one given must agree with it.
    """

    kind: Literal["csv"] = "csv"
    period: Real | None = _f(None, **_PERIOD)
    load_frame: _LoadFrame = "cup"
    file: Str = _f(..., description="a path to a gait CSV file (time_s, load_x_N, load_y_N, "
                   "load_z_N, fe_deg, aa_deg, ie_deg), relative to the config file")

    @model_validator(mode="before")
    @classmethod
    def _check_file(cls, data: Any, info: ValidationInfo) -> Any:
        if isinstance(data, dict) and isinstance(data.get("file"), str):
            data, table = _read_checked(data, info, read_gait_csv)
            resolved = data["file"]
            p = data.get("period", _MISSING)
            if not table.period <= _PERIOD["le"]:
                # the period comes from the file: say so, not only "gait.period"
                raise _FieldProblem(
                    "file", resolved,
                    f"its time column spans {table.period!r} s (the period); allowed: at most "
                    f"{_PERIOD['le']!r} s",
                )
            if p is _MISSING:
                data["period"] = table.period
            elif (isinstance(p, numbers.Real) and not isinstance(p, bool) and math.isfinite(p)
                  and not math.isclose(p, table.period, rel_tol=1e-9, abs_tol=0.0)):
                raise _FieldProblem(
                    "period", p,
                    f"the gait file '{resolved}' has a period of {table.period!r} s; omit "
                    "gait.period or give that value",
                )
        return data

    def read(self) -> GaitTable:
        """The gait table (re-read from the file)."""
        return read_gait_csv(self.file)


Gait = Annotated[
    Union[ProsimGait, Iso14242Gait, ConstantGait, CsvGait],  # noqa: UP007
    Field(discriminator="kind"),
    _with_default_kind("prosim"),
]


# --------------------------------------------------------------------------------------------
# wear and numerics

_KW = dict(ge=0, le=1e-12, unit="m^3/(N m)")


class Wear(_Model):
    """Wear law (Eq. 4–6): k_w p |v| (R_a/h)^a where λ = h/R_a < ``lambda_cutoff``.

    ``dry`` mode: Archard with ``dry_wear_coefficient``; optionally a running-in coefficient
    ``dry_running_in_coefficient`` for the first ``dry_running_in_cycles`` cycles (both or
    neither).
    """

    mode: Literal["lubricated", "dry"] = "lubricated"
    wear_coefficient: Real = _f(2e-17, **_KW)
    exponent: Real = _f(2.24, ge=0, le=10)
    roughness: Real = _f(40e-9, gt=0, le=1e-5, unit="m")
    lambda_cutoff: Real = _f(3.0, gt=0, le=100)
    boundary_film: Real = _f(20e-9, gt=0, le=1e-5, unit="m")
    dry_wear_coefficient: Real = _f(2e-17, **_KW)
    dry_running_in_coefficient: Real | None = _f(None, **_KW)
    dry_running_in_cycles: Int | None = _f(None, ge=1, le=10**10, unit="cycles")

    @model_validator(mode="after")
    def _pair(self) -> Wear:
        a, b = self.dry_running_in_coefficient, self.dry_running_in_cycles
        if (a is None) != (b is None):
            name, value, other = (
                ("dry_running_in_coefficient", a, "dry_running_in_cycles") if a is not None
                else ("dry_running_in_cycles", b, "dry_running_in_coefficient")
            )
            raise _FieldProblem(name, value, f"give wear.{other} too (both or neither)")
        return self


class Numerics(_Model):
    """Grid, time steps, wear-update schedule and solver tolerances."""

    n_theta: Int = _f(256, ge=8, le=1024, unit="nodes")
    n_phi: Int = _f(256, ge=8, le=1024, unit="nodes")
    steps_per_cycle: Int = _f(100, ge=4, le=2000)
    cycles_per_update: Int = _f(25_000, ge=1, le=10**10, unit="cycles")
    total_cycles: Int = _f(2_000_000, ge=1, le=10**10, unit="cycles")
    pressure_tolerance: Real = _f(1e-6, gt=0, lt=0.1)
    load_tolerance: Real = _f(1e-4, gt=0, lt=0.1)
    periodicity_tolerance: Real = _f(1e-3, gt=0, lt=1)
    max_iterations: Int = _f(200, ge=1, le=10**7)
    max_cycles: Int = _f(10, ge=1, le=1000)
    couette_scheme: Int = _f(
        2, ge=1, le=2,
        description="the film on the cell faces in the Couette term of Eq. 13: 1 = first-order "
                    "upwind, 2 = second-order upwind with the minmod limiter (1 or 2)")
    local_newton: Bool = _f(
        True,
        description="solve a step's Newton systems only on the cells whose residual is not "
                    "negligible, with a preconditioner factorised there afresh (the same "
                    "tolerances; fewer Krylov products and factorisations); true or false")
    cycle_segments: Int = _f(
        2, ge=1, le=64,
        description="a wear update's cycle is marched in this many ranges of steps at once, "
                    "each from its own start film, and re-run where the ranges' ends and "
                    "starts differ by more than the periodicity tolerance (one process per "
                    "range in hipwear run and study; the same result in one process); "
                    "1 = one march of the whole cycle")

    @model_validator(mode="after")
    def _schedule(self) -> Numerics:
        if 2 * self.cycle_segments > self.steps_per_cycle and (
                "cycle_segments" in self.model_fields_set):
            raise _FieldProblem(
                "cycle_segments", self.cycle_segments,
                f"must be <= numerics.steps_per_cycle / 2 = {self.steps_per_cycle // 2!r} "
                "(two steps per range at least)",
            )
        if self.total_cycles < self.cycles_per_update:
            raise _FieldProblem(
                "total_cycles", self.total_cycles,
                f"must be >= numerics.cycles_per_update = {self.cycles_per_update!r}",
            )
        return self

    @property
    def update_cycles(self) -> tuple[int, ...]:
        """Cycles covered by each wear update: full ones, then a partial remainder if any."""
        q, r = divmod(self.total_cycles, self.cycles_per_update)
        return (self.cycles_per_update,) * q + ((r,) if r else ())

    @property
    def n_updates(self) -> int:
        return len(self.update_cycles)

    @property
    def segments(self) -> int:
        """The ranges a cycle is marched in: ``cycle_segments``, at most one per two steps
        (the default on a cycle of fewer steps)."""
        return max(1, min(self.cycle_segments, self.steps_per_cycle // 2))


# --------------------------------------------------------------------------------------------
# the scenario


class Scenario(_Model):
    """A complete, validated and frozen description of one simulation."""

    name: Str | None = _f(None, max_length=200)
    bearing: Bearing = Field(default_factory=Bearing)
    materials: Materials = Field(default_factory=Materials)
    fluid: Fluid = Field(default_factory=Fluid)
    gait: Gait = Field(default_factory=ProsimGait)
    wear: Wear = Field(default_factory=Wear)
    numerics: Numerics = Field(default_factory=Numerics)

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        c = self.radial_clearance
        if self.wear.boundary_film >= c:
            raise _FieldProblem(
                "wear.boundary_film", self.wear.boundary_film,
                f"must be < the radial clearance {c!r} m",
            )
        return self

    @property
    def cup_radius(self) -> float:
        """Cup radius (m), given or head radius + radial clearance."""
        return self.bearing.resolved_cup_radius

    @property
    def radial_clearance(self) -> float:
        """Radial clearance c (m), given or cup radius − head radius."""
        return self.bearing.resolved_clearance


# --------------------------------------------------------------------------------------------
# error translation


def _strip(ann: Any) -> Any:
    """Remove Annotated and Optional wrappers."""
    while True:
        origin = typing.get_origin(ann)
        if origin is Annotated:
            ann = typing.get_args(ann)[0]
        elif origin in (Union, types.UnionType):
            args = [a for a in typing.get_args(ann) if a is not type(None)]
            if len(args) == 1:
                ann = args[0]
            else:
                return ann
        else:
            return ann


def _is_model(ann: Any) -> bool:
    return isinstance(ann, type) and issubclass(ann, BaseModel)


def _union_members(ann: Any) -> dict[str, type[BaseModel]] | None:
    if typing.get_origin(ann) not in (Union, types.UnionType):
        return None
    members = {}
    for m in typing.get_args(ann):
        m = _strip(m)
        if not (_is_model(m) and "kind" in m.model_fields):
            return None
        members[typing.get_args(m.model_fields["kind"].annotation)[0]] = m
    return members


def field_unit(key: str) -> str | None:
    """The unit of the scenario field at the dotted ``key`` as the schema states it ("m",
    "deg", ...; "" where it states none, e.g. a count or a ratio), or None where ``key``
    names no field. A key inside the cup shape is looked up in every shape kind."""
    ann: Any = Scenario
    info = None
    for part in key.split("."):
        ann = _strip(ann)
        members = _union_members(ann)
        if members is not None:
            ann = next((m for m in members.values() if part in m.model_fields), None)
        if ann is None or not _is_model(ann) or part not in ann.model_fields:
            return None
        info = ann.model_fields[part]
        ann = info.annotation
    extra = info.json_schema_extra if info is not None else None
    return str(extra.get("unit", "")) if isinstance(extra, dict) else ""


def _walk(loc: tuple) -> tuple[str, Any, Any]:
    """Dotted path of a pydantic ``loc``, the field's FieldInfo and its owner (or None)."""
    path = ""
    ann: Any = Scenario
    info = None
    owner: Any = None
    for key in loc:
        ann = _strip(ann)
        members = _union_members(ann)
        if members is not None and key in members:
            ann = members[key]  # the discriminated union's tag is not a config key
            continue
        if _is_model(ann) and isinstance(key, str):
            owner = ann
            info = ann.model_fields.get(key)
            ann = info.annotation if info is not None else None
            path = f"{path}.{key}" if path else key
            continue
        if isinstance(key, int):
            args = typing.get_args(ann) if ann is not None else ()
            ann = args[0] if args else None
            info = None
            owner = None
            path = f"{path}[{key}]"
            continue
        ann, info, owner = None, None, None
        path = f"{path}.{key}" if path else str(key)
    return path, info, owner


def _fmt(x: Any) -> str:
    return f"{x:g}" if isinstance(x, float) else repr(x)


def _describe_ann(ann: Any) -> str:
    ann = _strip(ann)
    origin = typing.get_origin(ann)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(ann))
    members = _union_members(ann)
    if members is not None:
        return "a table with kind = " + " | ".join(repr(k) for k in members)
    if _is_model(ann):
        return f"a table with keys: {', '.join(ann.model_fields)}"
    if origin in (tuple, list):
        return "a list"
    if ann is float:
        return "a finite number"
    if ann is int:
        return "an integer"
    if ann is str:
        return "a string"
    return "a valid value"


def _describe(info: Any, ann: Any = None) -> str:
    """What a field allows, from its annotation, constraints and unit."""
    if info is None:
        return _describe_ann(ann) if ann is not None else "a valid value"
    if info.description:
        return info.description
    text = _describe_ann(info.annotation)
    bounds = []
    for m in info.metadata:
        if isinstance(m, at.Gt):
            bounds.append(f"> {_fmt(m.gt)}")
        elif isinstance(m, at.Ge):
            bounds.append(f">= {_fmt(m.ge)}")
        elif isinstance(m, at.Lt):
            bounds.append(f"< {_fmt(m.lt)}")
        elif isinstance(m, at.Le):
            bounds.append(f"<= {_fmt(m.le)}")
        elif isinstance(m, (at.MaxLen, at.MinLen)):
            what = "characters" if text == "a string" else "entries"
            if isinstance(m, at.MaxLen):
                bounds.append(f"of at most {m.max_length} {what}")
            else:
                bounds.append(f"of at least {m.min_length} {what}")
    if bounds:
        text += " " + " and ".join(bounds)
    unit = (info.json_schema_extra or {}).get("unit") if isinstance(
        info.json_schema_extra, dict) else None
    if unit:
        text += f" ({unit})"
    return text


def _short(value: Any) -> str:
    r = repr(value)
    return r if len(r) <= 120 else r[:117] + "..."


def _join(path: str, field: str) -> str:
    if not path:
        return field
    return f"{path}{field}" if field.startswith("[") else f"{path}.{field}"


def _problem_line(err: Mapping[str, Any]) -> str:
    typ = err["type"]
    loc = tuple(err["loc"])
    value = err.get("input")
    ctx = err.get("ctx") or {}
    path, info, owner = _walk(loc)
    if typ == "value_error" and isinstance(ctx.get("error"), _FieldProblem):
        p = ctx["error"]
        return f"{_join(path, p.field)} = {_short(p.value)}: {p.allowed}"
    if typ == "extra_forbidden":
        parent, _, key = path.rpartition(".")
        allowed = list(owner.model_fields) if owner is not None else []
        close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
        hint = f"did you mean {close[0]!r}? " if close else ""
        where = f"[{parent}]" if parent else "the top level"
        kind = ""
        if owner is not None and "kind" in owner.model_fields:
            kind = f" (kind = {owner.model_fields['kind'].default!r})"
        return (f"{path} = {_short(value)}: unknown key in {where}{kind}; {hint}"
                f"allowed keys: {', '.join(allowed)}")
    if typ == "invalid_key":
        return f"key {_short(value)}: keys must be strings"
    if typ == "missing":
        return f"{path}: missing; required: {_describe(info)}"
    if typ in ("union_tag_invalid", "union_tag_not_found"):
        tag = value.get("kind") if isinstance(value, dict) else value
        members = _union_members(_strip(info.annotation)) if info is not None else None
        kinds = ", ".join(repr(k) for k in members) if members else ctx.get("expected_tags")
        return f"{path}.kind = {_short(tag)}: unknown kind; allowed kinds: {kinds}"
    if typ in ("model_type", "model_attributes_type", "dict_type"):
        return f"{path} = {_short(value)}: must be a table (a [{path}] section); " + (
            _describe(info) if info is not None else _describe_ann(_walk_ann(loc)))
    if typ in ("tuple_type", "list_type"):
        return f"{path} = {_short(value)}: must be a list; allowed: {_describe(info)}"
    if info is None:
        # an element of a list: describe the element type
        return f"{path} = {_short(value)}: must be {_describe_ann(_walk_ann(loc))}"
    return f"{path} = {_short(value)}: {_describe(info)}"


def _walk_ann(loc: tuple) -> Any:
    """The annotation at ``loc`` (for list elements, which have no FieldInfo)."""
    ann: Any = Scenario
    for key in loc:
        ann = _strip(ann)
        members = _union_members(ann)
        if members is not None and key in members:
            ann = members[key]
        elif _is_model(ann) and isinstance(key, str) and key in ann.model_fields:
            ann = ann.model_fields[key].annotation
        elif isinstance(key, int):
            args = typing.get_args(ann)
            ann = args[0] if args else None
        else:
            return None
    return ann


def _translate(exc: ValidationError, source: str | None) -> ConfigError:
    lines = []
    for err in exc.errors(include_url=False):
        line = _problem_line(err)
        if line not in lines:
            lines.append(line)
    return _error(lines, source)


def _error(lines: list[str], source: str | None) -> ConfigError:
    prefix = f"{source}: " if source else ""
    if len(lines) == 1:
        return ConfigError(prefix + lines[0])
    head = prefix or "configuration: "
    return ConfigError(f"{head}{len(lines)} problems:\n" + "\n".join("  " + s for s in lines))


def _validate(data: Any, base_dir: Path | None, source: str | None) -> Scenario:
    if not isinstance(data, Mapping):
        raise _error([f"<scenario> = {_short(data)}: must be a table (a mapping of sections)"],
                     source)
    try:
        return Scenario.model_validate(dict(data), context={"base_dir": base_dir})
    except ValidationError as exc:
        raise _translate(exc, source) from None
    except RecursionError:
        raise _error(["<scenario>: nested too deeply"], source) from None


# --------------------------------------------------------------------------------------------
# merging and overrides


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge of TOML-like tables (see the module notes for the special rules)."""
    if "kind" in over and "kind" in base and over["kind"] != base["kind"]:
        return copy.deepcopy(dict(over))
    out = copy.deepcopy(dict(base))
    for a, b in (("radial_clearance", "cup_radius"), ("cup_radius", "radial_clearance")):
        if a in over and b not in over:
            out.pop(b, None)
    if "file" in over and "period" not in over:
        out.pop("period", None)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _split_key(key: str) -> list[str | int]:
    tokens: list[str | int] = []
    for part in key.split("."):
        if not part:
            raise ConfigError(f"override {key!r}: empty component; use dotted keys like "
                              "'numerics.n_theta'")
        m = re.fullmatch(r"([^\[\]]+)((?:\[\d+\])*)", part)
        if m is None:
            raise ConfigError(f"override {key!r}: cannot parse {part!r}; use dotted keys like "
                              "'materials.support[0].thickness'")
        tokens.append(m.group(1))
        tokens.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return tokens


def _apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"overrides = {_short(overrides)}: must be a mapping of dotted keys "
                          "to values")
    # the plain dotted keys are merged as one table, so that keys of one table meet the
    # merging rules together (radial_clearance with cup_radius is an error, as in a file)
    # and a key inside a table that another override replaces by a value is an error
    nested: dict[str, Any] = {}
    owner: dict[tuple, str] = {}  # path of a value or table in ``nested`` -> the key that set it
    indexed = []
    for key, value in overrides.items():
        if not isinstance(key, str):
            raise ConfigError(f"override key {key!r}: must be a string such as "
                              "'numerics.n_theta'")
        tokens = _split_key(key)
        if any(isinstance(t, int) for t in tokens):
            indexed.append((key, tokens, value))
            continue
        cur = nested
        for depth, t in enumerate(tokens):
            path = tuple(tokens[:depth + 1])
            last = depth == len(tokens) - 1
            if t in cur and (last or not isinstance(cur[t], dict) or path in owner):
                other = owner.get(path) or next(k for p, k in owner.items()
                                                if p[:len(path)] == path)
                raise ConfigError(f"overrides {other!r} and {key!r}: one sets "
                                  f"{'.'.join(map(str, path))!r} as a whole and the other "
                                  "a key inside it; give one of them")
            if last:
                cur[t] = value
                owner[path] = key
            else:
                cur = cur.setdefault(t, {})
    if nested:
        data = _merge(data, nested)
    for key, tokens, value in indexed:
        data = copy.deepcopy(data)
        cur: Any = data
        for depth, t in enumerate(tokens[:-1]):
            nxt = tokens[depth + 1]
            if isinstance(t, int):
                if not isinstance(cur, list) or t >= len(cur):
                    raise ConfigError(f"override {key!r}: no element [{t}] to override")
                cur = cur[t]
            else:
                if not isinstance(cur, dict):
                    raise ConfigError(f"override {key!r}: {t!r} is inside a value, not a table")
                if t not in cur:
                    if isinstance(nxt, int):
                        raise ConfigError(f"override {key!r}: {t!r} has no element [{nxt}]")
                    cur[t] = {}
                cur = cur[t]
        last = tokens[-1]
        if isinstance(last, int):
            if not isinstance(cur, list) or last >= len(cur):
                raise ConfigError(f"override {key!r}: no element [{last}] to override")
            cur[last] = copy.deepcopy(value)
        elif isinstance(cur, dict):
            cur[last] = copy.deepcopy(value)
        else:
            raise ConfigError(f"override {key!r}: {last!r} is inside a value, not a table")
    return data


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings (e.g. from a command line) into an overrides mapping.

    ``VALUE`` is read as a TOML value (``64``, ``2.5e-5``, ``"x"``, ``[0.1, 0.2]``); text that
    is not a TOML value is taken as a plain string (``gait.kind=constant``).
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key, raw = key.strip(), raw.strip()
        if not sep or not key:
            raise ConfigError(f"override {item!r}: expected KEY=VALUE, e.g. numerics.n_theta=64")
        try:
            out[key] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = raw
    return out


# --------------------------------------------------------------------------------------------
# reading and writing


def _read_toml(path: Path, what: str = "config file") -> dict[str, Any]:
    """The TOML file ``path`` as data; errors name it as ``what`` (e.g. "sweep spec")."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{what} '{path}': not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{what} '{path}': is a directory, not a TOML file") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{what} '{path}': cannot be read ({exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{what} '{path}', line {line}: not valid UTF-8 text; a TOML "
                          "file must be UTF-8") from None
    try:
        return tomllib.loads(text)
    except RecursionError:
        raise ConfigError(f"{what} '{path}': not valid TOML: nested too deeply") from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        src = text.splitlines()
        m = re.search(r"line (\d+)", msg)
        n = int(m.group(1)) if m else (len(src) if "end of document" in msg else 0)
        shown = ""
        if 1 <= n <= len(src):
            where = " (the end of the file, truncated?)" if not m else ""
            shown = f"; line {n}{where} reads {src[n - 1].strip()[:100]!r}"
        raise ConfigError(f"{what} '{path}': not valid TOML: {msg}{shown}") from None


@functools.cache
def _preset_data(name: str) -> dict[str, Any]:
    if name not in PRESETS:
        close = difflib.get_close_matches(str(name), PRESETS, n=1, cutoff=0.5)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(f"preset = {name!r}: unknown preset; {hint}allowed: "
                          + ", ".join(repr(p) for p in PRESETS))
    text = (resources.files("hipwear") / "presets" / f"{name}.toml").read_text("utf-8")
    return tomllib.loads(text)


def preset(name: str) -> Scenario:
    """A named preset: ``paper`` (the reference study) or ``quick`` (coarse numerics)."""
    if not isinstance(name, str):
        raise ConfigError(f"preset = {name!r}: must be a string; allowed: "
                          + ", ".join(repr(p) for p in PRESETS))
    return _validate(copy.deepcopy(_preset_data(name)), None, f"preset {name!r}")


def scenario_from_dict(data: Mapping[str, Any], base_dir: Path | None = None) -> Scenario:
    """Validate a TOML-like mapping into a :class:`Scenario` (file paths relative to
    ``base_dir``, or to the current directory when ``None``)."""
    return _validate(data, Path(base_dir) if base_dir is not None else None, None)


def load_scenario(
    path: str | Path, preset: str | None = None, overrides: Mapping[str, Any] | None = None
) -> Scenario:
    """Load a TOML config: ``preset`` as the base, the file on top, then ``overrides``.

    ``overrides`` maps dotted keys (``"numerics.n_theta"``, ``"materials.support[0].thickness"``)
    to values. Relative file paths, in the file or the overrides, are resolved against the
    config file's directory.
    """
    path = Path(path)
    data = _read_toml(path)
    if preset is not None:
        if not isinstance(preset, str):
            raise ConfigError(f"preset = {preset!r}: must be a string; allowed: "
                              + ", ".join(repr(p) for p in PRESETS))
        data = _merge(_preset_data(preset), data)
    if overrides:
        data = _apply_overrides(data, overrides)
    return _validate(data, path.parent, f"config file '{path}'")


def override_scenario(s: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """A new scenario: ``s`` with dotted-key ``overrides`` applied and everything revalidated
    (relative file paths in ``overrides`` are resolved against the current directory)."""
    return _validate(_apply_overrides(_to_data(s), overrides), None, None)


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def _to_data(s: Scenario) -> dict[str, Any]:
    return _plain(s.model_dump(mode="python", exclude_none=True))


def dump_scenario(s: Scenario) -> str:
    """Canonical TOML text of a scenario (every field, in schema order); reloads to ``s``."""
    if not isinstance(s, Scenario):
        raise ConfigError(f"scenario = {_short(s)}: must be a hipwear.config.Scenario")
    return tomli_w.dumps(_to_data(s))


def save_scenario(s: Scenario, path: str | Path) -> None:
    """Write :func:`dump_scenario` to ``path`` (UTF-8), atomically: a kill while it writes
    leaves the old file or the new one, never an empty one (which would load as the
    ``paper`` preset)."""
    from .results import atomic_write_text

    text = dump_scenario(s)
    try:
        if not Path(path).parent.is_dir():  # atomic_write would make it: a plain write fails
            raise FileNotFoundError(2, "No such file or directory", str(path))
        atomic_write_text(path, text, encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"config file '{path}': cannot be written ({exc.strerror})") from None


def _data_files(data: Any) -> list[str]:
    """The data-file paths (``file`` keys: a ``csv`` gait, a ``measured`` cup) in a dump's
    data, in schema order."""
    if isinstance(data, dict):
        out = []
        for key, val in data.items():
            if key == "file" and isinstance(val, str):
                out.append(val)
            else:
                out.extend(_data_files(val))
        return out
    if isinstance(data, list):
        return [f for v in data for f in _data_files(v)]
    return []


def scenario_hash(s: Scenario) -> str:
    """SHA-256 (hex) of the canonical dump: equal scenarios hash equal, in any process.

    A scenario that reads data files (a ``csv`` gait, a ``measured`` cup) also hashes their
    contents as they are now, so that a file edited in place changes the hash (the key of
    reused study and sweep runs and of checkpoints); an unreadable file hashes as missing. A
    scenario without data files hashes as the SHA-256 of its dump alone.
    """
    h = hashlib.sha256(dump_scenario(s).encode("utf-8"))
    for f in _data_files(_to_data(s)):
        try:
            digest = hashlib.sha256(Path(f).read_bytes()).hexdigest()
        except OSError:
            digest = "missing"
        h.update(f"\n{f}\t{digest}".encode())
    return h.hexdigest()
