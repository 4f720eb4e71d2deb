"""Gait cycles: load, joint angles, orientations and relative angular velocities (DESIGN §2, §3.2).

Frames (DESIGN.md §2). Everything is expressed in the **cup frame at rest** (the cup's
orientation at zero flexion and zero abduction): ``z`` anterior–posterior, ``y`` along the
cup axis toward the dome, ``x`` completing a right-handed set. With the cup inclination ``β``
the three anatomical axes are

* ``V = (−sin β, cos β, 0)``: the global vertical (superior); a load along it centres the
  contact at ``φ = 90° + β``;
* ``M = (cos β, sin β, 0)``: the medial–lateral (flexion) axis;
* ``A = (0, 0, 1)``: the anterior–posterior axis (abduction–adduction).

``M × V = A``, so ``(M, V, A)`` is a right-handed orthonormal set.

Kinematics. The angles are applied as right-handed rotations of the two components, each in
the frame at rest (this is the ProSim arrangement of the reference paper: flexion–extension
on the cup, internal–external rotation on the head):

* cup orientation ``C(t) = Rot(M, FE(t)) · Rot(A, AA(t))`` (AA about the cup's flexed A axis);
* head orientation ``H(t) = Rot(V, IE(t))``.

A head-fixed point ``x_h`` then sits at ``x_c = C(t)ᵀ H(t) x_h`` in the (moving) cup frame, and
the head's orientation relative to the cup is

``Q(t) = C(t)ᵀ H(t) · (C(0)ᵀ H(0))ᵀ``,

normalised so that ``Q(0) = I``: at ``t = 0`` the head-fixed mesh coincides with the cup mesh.
``Q`` maps head-fixed coordinates to cup-frame coordinates. The angular velocity of the head
relative to the cup, in the cup frame, is defined by ``skew(ω) = Q̇ Qᵀ``; analytically

``ω_rel = C(t)ᵀ (ω_H − ω_C)``,  ``ω_C = FE′ M + AA′ Rot(M, FE) A``,  ``ω_H = IE′ V``,

(``ω_C``, ``ω_H`` are the components' angular velocities in the frame at rest). The sliding
velocity of the head surface over the cup at the cup-frame direction ``n`` is
``v = ω_rel × R n`` (Eq. 7–8 are its tangential components for ``ω = (ω_x, ω_y, 0)``).

Where the angles act on the other component (e.g. flexion of the femoral head against a fixed
cup in an anatomical ISO 14242-1 simulator) the relative motion is the same up to the sign of
that angle; only the relative motion and the load in the cup frame enter the lubrication and
wear model.

Load. ``W(t)`` is the force the fluid must carry, ``∫ p n dA = W`` (Eq. 18–19), in the cup
frame. By default (``load_frame="cup"``, ISO 14242-1 and the paper) it acts along a line fixed
to the cup, ``W = |W(t)| V``. With ``load_frame="space"`` it stays along the global vertical
while the cup turns: the cup's axes at time ``t`` are ``C(t)`` applied to the axes at rest, so
the cup-frame components of the space-fixed vector ``|W| V`` are ``W_cup(t) = C(t)ᵀ (|W| V)``
(for pure flexion ``W_cup = |W| (cos FE · V − sin FE · A)``). The inclination ``β`` is
defined at the neutral position ``FE = AA = 0``.

Time sampling (``sample_gait``). The solver's time levels are ``t_k = k T / n``,
``k = 0 … n−1``; the backward-Euler step ``k`` goes from ``t_{k−1}`` to ``t_k`` (with
``t_{−1} = t_{n−1} − T``, the cycle being periodic) and uses the load, the velocity and the
orientation **at its end** ``t_k``.

Units: SI (s, N, rad, rad/s). Gait parameters given in degrees carry a ``_deg`` suffix and are
converted to radians inside.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator

from hipwear.grid import rotation_matrix

__all__ = [
    "MOTION_AXES",
    "LOAD_FRAMES",
    "anatomical_axes",
    "vertical_direction",
    "skew",
    "unskew",
    "Gait",
    "Kinematics",
    "ProSimGait",
    "ISO14242Gait",
    "ConstantGait",
    "TableGait",
    "PeriodicInterpolant",
    "periodic_interpolant",
    "GaitSamples",
    "relative_motion",
    "sample_gait",
    "sliding_velocity",
    "sliding_speed",
    "sliding_components",
]

#: Axis names of :class:`ConstantGait` and the anatomical axis each one means (M, V, A).
MOTION_AXES = ("flexion_extension", "internal_external", "abduction_adduction")
#: Allowed values of ``load_frame``.
LOAD_FRAMES = ("cup", "space")


# --------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------
def anatomical_axes(inclination: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(M, V, A)`` in the cup frame at rest for a cup inclination ``β`` (rad).

    ``M = (cos β, sin β, 0)`` medial–lateral (flexion axis), ``V = (−sin β, cos β, 0)`` global
    vertical, ``A = (0, 0, 1)`` anterior–posterior; ``M × V = A``.
    """
    b = float(inclination)
    m = np.array([math.cos(b), math.sin(b), 0.0])
    v = np.array([-math.sin(b), math.cos(b), 0.0])
    a = np.array([0.0, 0.0, 1.0])
    return m, v, a


def vertical_direction(inclination: float) -> np.ndarray:
    """The global vertical ``V = (−sin β, cos β, 0)`` in the cup frame (contact at φ = 90° + β)."""
    return anatomical_axes(inclination)[1]


def skew(w: np.ndarray) -> np.ndarray:
    """The matrix ``[w]ₓ`` with ``[w]ₓ u = w × u``; ``w`` of shape ``(..., 3)``."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def unskew(s: np.ndarray) -> np.ndarray:
    """The axial vector of (the antisymmetric part of) ``s`` of shape ``(..., 3, 3)``."""
    s = np.asarray(s, dtype=float)
    return 0.5 * np.stack(
        [s[..., 2, 1] - s[..., 1, 2], s[..., 0, 2] - s[..., 2, 0], s[..., 1, 0] - s[..., 0, 1]],
        axis=-1,
    )


# --------------------------------------------------------------------------------------
# periodic interpolation
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PeriodicInterpolant:
    """A periodic, C¹ (PCHIP) or C² (cubic spline) interpolant ``y(t)`` of period ``period``.

    Built by :func:`periodic_interpolant`; ``y`` may be vector valued (trailing axes).
    """

    period: float
    start: float
    _f: Callable[[np.ndarray], np.ndarray] = field(repr=False)
    _df: Callable[[np.ndarray], np.ndarray] = field(repr=False)

    def _wrap(self, t: np.ndarray) -> np.ndarray:
        return self.start + np.mod(np.asarray(t, dtype=float) - self.start, self.period)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return self._f(self._wrap(t))

    def derivative(self, t: np.ndarray) -> np.ndarray:
        return self._df(self._wrap(t))


def periodic_interpolant(
    times: np.ndarray, values: np.ndarray, period: float, method: str = "pchip"
) -> PeriodicInterpolant:
    """Periodic interpolant through ``(times[k], values[k])`` repeating with ``period``.

    ``times`` strictly increasing with ``times[-1] < times[0] + period`` (one cycle, the closing
    point not repeated). ``method="pchip"``: shape-preserving cubic Hermite (no overshoot, the
    extremes of the data are the extremes of the curve), made periodic by wrapping three control
    points on each side so that every node's slope sees its periodic neighbours (the result is
    exactly periodic and C¹). ``method="spline"``: periodic cubic spline (C²).
    """
    t = np.asarray(times, dtype=float)
    y = np.asarray(values, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"periodic interpolant: times must be a non-empty 1-D array, got {t!r}")
    if y.shape[0] != t.size:
        raise ValueError(
            f"periodic interpolant: {y.shape[0]} values for {t.size} times; they must match"
        )
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"periodic interpolant: period = {period!r}; must be a positive number")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ValueError("periodic interpolant: times and values must be finite")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError(f"periodic interpolant: times must be strictly increasing, got {t}")
    if t[-1] >= t[0] + period:
        raise ValueError(
            f"periodic interpolant: times span {t[-1] - t[0]!r} >= period {period!r}; give one"
            " cycle without repeating the closing point"
        )
    if method not in ("pchip", "spline"):
        raise ValueError(f"periodic interpolant: method = {method!r}; allowed: 'pchip', 'spline'")
    if t.size == 1:  # a constant
        c = y[0]

        def f(s: np.ndarray) -> np.ndarray:
            return np.broadcast_to(c, np.shape(s) + np.shape(c)).copy()

        def df(s: np.ndarray) -> np.ndarray:
            return np.zeros(np.shape(s) + np.shape(c))

        return PeriodicInterpolant(float(period), float(t[0]), f, df)
    if method == "spline":
        if t.size < 3:
            raise ValueError(
                f"periodic interpolant: a periodic spline needs >= 3 points per cycle, got {t.size}"
            )
        tt = np.append(t, t[0] + period)
        yy = np.concatenate([y, y[:1]], axis=0)
        cs = CubicSpline(tt, yy, bc_type="periodic", axis=0)
        dcs = cs.derivative()
        return PeriodicInterpolant(float(period), float(t[0]), cs, dcs)
    n = t.size
    k = min(3, n)
    tt = np.concatenate([t[n - k :] - period, t, t[:k] + period])
    yy = np.concatenate([y[n - k :], y, y[:k]], axis=0)
    pc = PchipInterpolator(tt, yy, axis=0, extrapolate=False)
    dpc = pc.derivative()
    return PeriodicInterpolant(float(period), float(t[0]), pc, dpc)


# --------------------------------------------------------------------------------------
# gaits
# --------------------------------------------------------------------------------------
class Kinematics(NamedTuple):
    """Orientations and angular velocities of cup and head in the frame at rest.

    ``cup``, ``head``: ``(n, 3, 3)`` rotations ``C(t)``, ``H(t)``; ``omega_cup``,
    ``omega_head``: ``(n, 3)`` their angular velocities (rad/s), ``Ċ Cᵀ = skew(ω_C)``.
    """

    cup: np.ndarray
    head: np.ndarray
    omega_cup: np.ndarray
    omega_head: np.ndarray


@runtime_checkable
class Gait(Protocol):
    """What :func:`sample_gait` needs from a gait definition."""

    period: float

    def angles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(FE, AA, IE)`` (rad) at times ``t`` (s)."""
        ...

    def kinematics(self, t: np.ndarray, inclination: float) -> Kinematics: ...

    def load_reference(self, t: np.ndarray, inclination: float) -> np.ndarray:
        """``(n, 3)`` load (N) in the cup frame at rest (before any ``load_frame`` rotation)."""
        ...


def _times(t: np.ndarray | float) -> np.ndarray:
    return np.atleast_1d(np.asarray(t, dtype=float))


def _angle_kinematics(
    fe: np.ndarray, aa: np.ndarray, ie: np.ndarray,
    dfe: np.ndarray, daa: np.ndarray, die: np.ndarray, inclination: float,
) -> Kinematics:
    """``C = Rot(M, FE) Rot(A, AA)``, ``H = Rot(V, IE)`` and their angular velocities."""
    m, v, a = anatomical_axes(inclination)
    r1 = rotation_matrix(m, fe)
    r2 = rotation_matrix(a, aa)
    cup = r1 @ r2
    head = rotation_matrix(v, ie)
    omega_cup = dfe[:, None] * m + daa[:, None] * (r1 @ a)
    omega_head = die[:, None] * v
    return Kinematics(cup, head, omega_cup, omega_head)


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _check_positive(name: str, value: float) -> None:
    if not (_is_real(value) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r}; must be a positive finite number")


def _check_finite(name: str, value: float) -> None:
    if not (_is_real(value) and math.isfinite(value)):
        raise ValueError(f"{name} = {value!r}; must be a finite number")


def _check_nonneg(name: str, value: float) -> None:
    _check_finite(name, value)
    if value < 0:
        raise ValueError(f"{name} = {value!r}; must be >= 0")


def _check_fraction(name: str, value: float) -> None:
    _check_finite(name, value)
    if not 0.0 <= value < 1.0:
        raise ValueError(f"{name} = {value!r}; must be a fraction of the cycle in [0, 1)")


def _check_control_points(owner: str, times: Sequence[float], values: Sequence[float]) -> None:
    t = np.asarray(times, dtype=float)
    y = np.asarray(values, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"{owner}.load_times = {times!r}; must be a non-empty list of fractions")
    if y.shape != t.shape:
        raise ValueError(
            f"{owner}.load_values has {y.size} entries and load_times {t.size}; they must match"
        )
    if not np.all(np.isfinite(t)) or np.any(t < 0) or np.any(t >= 1):
        raise ValueError(
            f"{owner}.load_times = {list(times)!r}; each must be a cycle fraction in [0, 1)"
        )
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError(f"{owner}.load_times = {list(times)!r}; must be strictly increasing")
    if not np.all(np.isfinite(y)) or np.any(y < 0):
        raise ValueError(
            f"{owner}.load_values = {list(values)!r}; each must be a finite load >= 0 N"
        )


@dataclass(frozen=True)
class ProSimGait:
    """The ProSim walking cycle of the reference paper (its Fig. 2): a documented RECONSTRUCTION.

    The paper's Fig. 2 is not available in the text. This stand-in follows DESIGN §3.2:

    * vertical load ``|W|(t)``: periodic PCHIP through control points ``(load_times·T,
      load_values)``; the defaults give twin peaks of 3000 N at 20 % and 40 % of the cycle, a
      valley of 1800 N at 30 %, rising from 300 N at heel strike (0 %) through 1500 N at 10 %,
      falling through 1500 N at 50 % to 300 N at 60 % and staying at 300 N through the swing
      (60–100 %). PCHIP does not overshoot: the peaks, the valley and the swing plateau are
      exactly the control values;
    * flexion–extension on the cup, ``FE = fe_mean + fe_amplitude · cos(2πt/T)`` (defaults
      7.5° and 22.5°: flexion +30° at 0 %, extension −15° at 50 %);
    * internal–external rotation on the head, ``IE = ie_amplitude · sin(2πt/T)`` (±10°).

    Angles are given in degrees (``*_deg``), converted to radians inside; ``period`` in s.
    """

    period: float = 1.0
    load_times: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8)
    load_values: tuple[float, ...] = (300.0, 1500.0, 3000.0, 1800.0, 3000.0, 1500.0, 300.0, 300.0)
    fe_mean_deg: float = 7.5
    fe_amplitude_deg: float = 22.5
    ie_amplitude_deg: float = 10.0

    def __post_init__(self) -> None:
        _check_positive("ProSimGait.period", self.period)
        for name in ("fe_mean_deg", "fe_amplitude_deg", "ie_amplitude_deg"):
            _check_finite(f"ProSimGait.{name}", getattr(self, name))
        object.__setattr__(self, "load_times", tuple(float(x) for x in self.load_times))
        object.__setattr__(self, "load_values", tuple(float(x) for x in self.load_values))
        _check_control_points("ProSimGait", self.load_times, self.load_values)
        interp = periodic_interpolant(
            np.asarray(self.load_times) * self.period, np.asarray(self.load_values),
            self.period, "pchip",
        )
        object.__setattr__(self, "_load", interp)

    def load_magnitude(self, t: np.ndarray) -> np.ndarray:
        """``|W|(t)`` (N)."""
        return self._load(_times(t))

    def angles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = 2 * np.pi * _times(t) / self.period
        fe = np.radians(self.fe_mean_deg) + np.radians(self.fe_amplitude_deg) * np.cos(s)
        ie = np.radians(self.ie_amplitude_deg) * np.sin(s)
        return fe, np.zeros_like(s), ie

    def angle_rates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Analytic ``(FE′, AA′, IE′)`` (rad/s)."""
        w = 2 * np.pi / self.period
        s = w * _times(t)
        dfe = -w * np.radians(self.fe_amplitude_deg) * np.sin(s)
        die = w * np.radians(self.ie_amplitude_deg) * np.cos(s)
        return dfe, np.zeros_like(s), die

    def kinematics(self, t: np.ndarray, inclination: float) -> Kinematics:
        return _angle_kinematics(*self.angles(t), *self.angle_rates(t), inclination)

    def load_reference(self, t: np.ndarray, inclination: float) -> np.ndarray:
        return self.load_magnitude(t)[:, None] * vertical_direction(inclination)


def _cosine_between(t: np.ndarray, period: float, vmax: float, vmin: float,
                    peak: float) -> tuple[np.ndarray, np.ndarray]:
    """``mid + amp cos(2π(t/T − peak))`` reaching ``vmax`` at ``peak·T`` and ``vmin`` half a
    cycle later; returns the value and its time derivative."""
    mid, amp = 0.5 * (vmax + vmin), 0.5 * (vmax - vmin)
    w = 2 * np.pi / period
    s = w * t - 2 * np.pi * peak
    return mid + amp * np.cos(s), -w * amp * np.sin(s)


@dataclass(frozen=True)
class ISO14242Gait:
    """ISO 14242-1 walking, an APPROXIMATION of the standard's curves (smooth, periodic).

    * Load ``|W|(t)``: periodic PCHIP (no overshoot, C¹) through
      ``swing_load`` at 0 %, ``peak_load`` at 12 %, ``valley_load`` at 31 %, ``peak_load`` at
      50 %, ``swing_load`` at 62 % and 80 % (flat swing to 100 %). The peaks and the swing level
      are exactly the given values. The standard's valley between the peaks is not one of the
      parameters the brief fixes: ``valley_load`` (default 1500 N) is an approximation.
    * Angles: cosines between the given extremes,
      ``X(t) = (max+min)/2 + (max−min)/2 · cos 2π(t/T − x_peak)`` (maximum at ``x_peak·T``,
      minimum half a cycle later). Defaults: FE +25° (flexion) at 0 %, −18° at 50 %; AA +7° at
      65 %, −4° at 15 %; IE +2° at 25 %, −11° at 75 %. The phases are a judgement (the
      standard's curves are not sinusoids); they are parameters.
    * Application: FE and AA on the cup (``C = Rot(M, FE) Rot(A, AA)``), IE on the head, as for
      the ProSim gait; the load is fixed to the cup (the standard). Applying FE and AA to the
      femoral head instead gives the same relative motion with the signs of FE and AA reversed.

    Angles in degrees (``*_deg``), converted inside; loads in N; ``period`` in s (1 Hz default).
    """

    period: float = 1.0
    peak_load: float = 3000.0
    swing_load: float = 300.0
    valley_load: float = 1500.0
    fe_max_deg: float = 25.0
    fe_min_deg: float = -18.0
    aa_max_deg: float = 7.0
    aa_min_deg: float = -4.0
    ie_max_deg: float = 2.0
    ie_min_deg: float = -11.0
    fe_peak_fraction: float = 0.0
    aa_peak_fraction: float = 0.65
    ie_peak_fraction: float = 0.25

    #: control-point times (fractions of the cycle) of the load curve
    LOAD_TIMES = (0.0, 0.12, 0.31, 0.50, 0.62, 0.80)

    def __post_init__(self) -> None:
        _check_positive("ISO14242Gait.period", self.period)
        for name in ("peak_load", "swing_load", "valley_load"):
            _check_nonneg(f"ISO14242Gait.{name}", getattr(self, name))
        for ang in ("fe", "aa", "ie"):
            hi, lo = getattr(self, f"{ang}_max_deg"), getattr(self, f"{ang}_min_deg")
            _check_finite(f"ISO14242Gait.{ang}_max_deg", hi)
            _check_finite(f"ISO14242Gait.{ang}_min_deg", lo)
            if hi < lo:
                raise ValueError(
                    f"ISO14242Gait.{ang}_max_deg = {hi!r} < {ang}_min_deg = {lo!r};"
                    " the maximum must not be below the minimum"
                )
            _check_fraction(f"ISO14242Gait.{ang}_peak_fraction",
                            getattr(self, f"{ang}_peak_fraction"))
        vals = (self.swing_load, self.peak_load, self.valley_load, self.peak_load,
                self.swing_load, self.swing_load)
        interp = periodic_interpolant(
            np.asarray(self.LOAD_TIMES) * self.period, np.asarray(vals), self.period, "pchip"
        )
        object.__setattr__(self, "_load", interp)

    def load_magnitude(self, t: np.ndarray) -> np.ndarray:
        """``|W|(t)`` (N)."""
        return self._load(_times(t))

    def _angles_and_rates(self, t: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        t = _times(t)
        return [
            _cosine_between(t, self.period, math.radians(getattr(self, f"{a}_max_deg")),
                            math.radians(getattr(self, f"{a}_min_deg")),
                            getattr(self, f"{a}_peak_fraction"))
            for a in ("fe", "aa", "ie")
        ]

    def angles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        (fe, _), (aa, _), (ie, _) = self._angles_and_rates(t)
        return fe, aa, ie

    def angle_rates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Analytic ``(FE′, AA′, IE′)`` (rad/s)."""
        (_, dfe), (_, daa), (_, die) = self._angles_and_rates(t)
        return dfe, daa, die

    def kinematics(self, t: np.ndarray, inclination: float) -> Kinematics:
        return _angle_kinematics(*self.angles(t), *self.angle_rates(t), inclination)

    def load_reference(self, t: np.ndarray, inclination: float) -> np.ndarray:
        return self.load_magnitude(t)[:, None] * vertical_direction(inclination)


@dataclass(frozen=True)
class ConstantGait:
    """Constant load along ``V`` and a constant relative rotation (steady verification).

    The head turns relative to the (fixed) cup at ``angular_speed`` (rad/s) about ``axis``:
    ``"flexion_extension"`` → ``M``, ``"internal_external"`` → ``V``, ``"abduction_adduction"``
    → ``A``; so ``ω_rel = angular_speed · axis`` and ``Q(t) = Rot(axis, angular_speed · t)``.
    ``load`` in N; ``period`` (s) is only the length of the sampled "cycle". For plots the
    rotation angle ``angular_speed · t`` is reported on the channel of its axis.
    """

    load: float = 3000.0
    angular_speed: float = 1.5
    axis: str = "flexion_extension"
    period: float = 1.0

    def __post_init__(self) -> None:
        _check_nonneg("ConstantGait.load", self.load)
        _check_finite("ConstantGait.angular_speed", self.angular_speed)
        _check_positive("ConstantGait.period", self.period)
        if self.axis not in MOTION_AXES:
            raise ValueError(
                f"ConstantGait.axis = {self.axis!r}; allowed: {', '.join(MOTION_AXES)}"
            )

    def _axis_vector(self, inclination: float) -> np.ndarray:
        return anatomical_axes(inclination)[MOTION_AXES.index(self.axis)]

    def load_magnitude(self, t: np.ndarray) -> np.ndarray:
        return np.full(_times(t).shape, float(self.load))

    def angles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = _times(t)
        ang = [np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)]  # fe, aa, ie
        ang[{"flexion_extension": 0, "abduction_adduction": 1,
             "internal_external": 2}[self.axis]] = self.angular_speed * t
        return ang[0], ang[1], ang[2]

    def kinematics(self, t: np.ndarray, inclination: float) -> Kinematics:
        t = _times(t)
        ax = self._axis_vector(inclination)
        cup = np.broadcast_to(np.eye(3), (t.size, 3, 3)).copy()
        head = rotation_matrix(ax, self.angular_speed * t)
        zero = np.zeros((t.size, 3))
        return Kinematics(cup, head, zero, zero + self.angular_speed * ax)

    def load_reference(self, t: np.ndarray, inclination: float) -> np.ndarray:
        return self.load_magnitude(t)[:, None] * vertical_direction(inclination)


@dataclass(frozen=True, eq=False)
class TableGait:
    """A gait from tabulated data (e.g. a CSV of in-vivo OrthoLoad data, read elsewhere).

    ``time`` (n,) s, strictly increasing; ``load`` (n, 3) N, the force the fluid must carry in
    the cup frame at rest (with ``load_frame="space"`` in :func:`sample_gait` it is taken as
    fixed in space and rotated with the cup); ``fe``, ``aa``, ``ie`` (n,) rad, applied as in the
    module docstring (FE, AA on the cup, IE on the head).

    Periodicity: with ``period=None`` the table must close the cycle itself — its last row
    (at ``time[-1]``, the period being ``time[-1] − time[0]``) must repeat the first row;
    otherwise give ``period`` (s, ≥ the span of ``time``), and the first row is repeated at
    ``time[0] + period``. Interpolation: periodic cubic spline (``method="spline"``, C², the
    default) or periodic PCHIP (``"pchip"``, no overshoot); angular velocities are the
    derivatives of the interpolant.
    """

    time: np.ndarray
    load: np.ndarray
    fe: np.ndarray
    aa: np.ndarray
    ie: np.ndarray
    period: float | None = None
    method: str = "spline"

    def __post_init__(self) -> None:
        t = np.asarray(self.time, dtype=float)
        if t.ndim != 1 or t.size < 3:
            raise ValueError(f"TableGait.time: shape {t.shape}; need a 1-D array of >= 3 times")
        if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
            raise ValueError("TableGait.time must be finite and strictly increasing")
        load = np.asarray(self.load, dtype=float)
        if load.shape != (t.size, 3):
            raise ValueError(f"TableGait.load: shape {load.shape}; expected ({t.size}, 3)")
        ang = {}
        for name in ("fe", "aa", "ie"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != t.shape:
                raise ValueError(f"TableGait.{name}: shape {a.shape}; expected ({t.size},)")
            ang[name] = a
        data = np.column_stack([load, ang["fe"], ang["aa"], ang["ie"]])
        if not np.all(np.isfinite(data)):
            raise ValueError("TableGait: load and angles must be finite")
        if self.method not in ("spline", "pchip"):
            raise ValueError(f"TableGait.method = {self.method!r}; allowed: 'spline', 'pchip'")
        span = t[-1] - t[0]
        scale = np.maximum(np.max(np.abs(data), axis=0), 1e-300)
        closes = bool(np.all(np.abs(data[-1] - data[0]) <= 1e-9 * scale))
        if self.period is None:
            if not closes:
                raise ValueError(
                    f"TableGait: the last row (t = {t[-1]:g} s) does not repeat the first"
                    f" (t = {t[0]:g} s), so the table does not close the cycle; give `period`"
                    " (s) to close it with the first row"
                )
            period, keep = float(span), t.size - 1
        else:
            period = self.period
            _check_positive("TableGait.period", period)
            if period < span * (1 - 1e-12):
                raise ValueError(
                    f"TableGait.period = {period!r} s is shorter than the table's span "
                    f"{span!r} s"
                )
            if period <= span * (1 + 1e-12):  # last row is the closing row
                if not closes:
                    raise ValueError(
                        f"TableGait: period = {period!r} s equals the span of `time`, but the "
                        "last row does not repeat the first"
                    )
                keep = t.size - 1
            else:
                keep = t.size
        object.__setattr__(self, "period", float(period))
        object.__setattr__(
            self, "_interp",
            periodic_interpolant(t[:keep], data[:keep], float(period), self.method),
        )
        for name, arr in (("time", t), ("load", load), *ang.items()):
            arr = arr.copy()
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def angles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self._interp(_times(t))
        return d[:, 3], d[:, 4], d[:, 5]

    def angle_rates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self._interp.derivative(_times(t))
        return d[:, 3], d[:, 4], d[:, 5]

    def load_magnitude(self, t: np.ndarray) -> np.ndarray:
        return np.linalg.norm(self.load_reference(t, 0.0), axis=1)

    def kinematics(self, t: np.ndarray, inclination: float) -> Kinematics:
        return _angle_kinematics(*self.angles(t), *self.angle_rates(t), inclination)

    def load_reference(self, t: np.ndarray, inclination: float) -> np.ndarray:
        """The tabulated load vector (independent of the inclination: already in the cup frame)."""
        return self._interp(_times(t))[:, :3]


# --------------------------------------------------------------------------------------
# relative motion and sampling
# --------------------------------------------------------------------------------------
def _relative(kin: Kinematics, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c_t = np.swapaxes(kin.cup, -1, -2)
    q = c_t @ kin.head @ q0.T
    omega = np.einsum("nij,nj->ni", c_t, kin.omega_head - kin.omega_cup)
    return q, omega


def relative_motion(
    gait: Gait, t: np.ndarray | float, inclination: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(Q(t), ω_rel(t))`` at arbitrary times: ``(n, 3, 3)`` and ``(n, 3)`` rad/s, cup frame.

    ``Q(t) = C(t)ᵀ H(t) (C(0)ᵀ H(0))ᵀ`` maps head-fixed to cup-frame coordinates
    (``Q(0) = I``) and ``ω_rel = C(t)ᵀ (ω_H − ω_C)`` satisfies ``skew(ω_rel) = Q̇ Qᵀ``.
    """
    k0 = gait.kinematics(np.zeros(1), inclination)
    q0 = k0.cup[0].T @ k0.head[0]
    return _relative(gait.kinematics(_times(t), inclination), q0)


@dataclass(frozen=True, eq=False)
class GaitSamples:
    """A gait resampled on the solver's time levels (all arrays read-only).

    ``time`` (n,) s: ``t_k = k T / n``, ``k = 0 … n−1``; backward-Euler step ``k`` ends at
    ``t_k`` (it starts at ``t_{k−1}``, periodically ``t_{−1} = t_{n−1} − T``). ``dt = T / n``.
    ``load`` (n, 3) N: the force the fluid must carry, cup frame. ``omega`` (n, 3) rad/s: the
    head's angular velocity relative to the cup, cup frame. ``rotation`` (n, 3, 3): ``Q(t_k)``,
    head-fixed → cup-frame coordinates, ``Q(0) = I``. ``fe``, ``aa``, ``ie`` (n,) rad: the
    joint angles (for plots).
    """

    time: np.ndarray
    dt: float
    load: np.ndarray
    omega: np.ndarray
    rotation: np.ndarray
    fe: np.ndarray
    aa: np.ndarray
    ie: np.ndarray

    def __post_init__(self) -> None:
        for name in ("time", "load", "omega", "rotation", "fe", "aa", "ie"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_steps(self) -> int:
        return int(self.time.size)

    @property
    def period(self) -> float:
        """Cycle length ``T = n · dt`` (s)."""
        return self.dt * self.time.size

    @property
    def load_magnitude(self) -> np.ndarray:
        """``|W(t_k)|`` (N)."""
        return np.linalg.norm(self.load, axis=1)


def sample_gait(
    gait: Gait, steps_per_cycle: int, inclination: float, load_frame: str = "cup"
) -> GaitSamples:
    """Resample ``gait`` on ``t_k = k T / n`` (``n = steps_per_cycle``) in the cup frame.

    ``inclination`` β in rad (in [−π/2, π/2]). ``load_frame``: ``"cup"`` (load along a line
    fixed to the cup, ``W = |W| V`` for the magnitude gaits) or ``"space"`` (load fixed in space,
    ``W_cup(t) = C(t)ᵀ W``). See the module docstring for the kinematics.
    """
    if isinstance(steps_per_cycle, bool) or not isinstance(steps_per_cycle, int | np.integer):
        raise ValueError(f"steps_per_cycle = {steps_per_cycle!r}; must be an integer >= 1")
    if steps_per_cycle < 1:
        raise ValueError(f"steps_per_cycle = {steps_per_cycle!r}; must be an integer >= 1")
    if not (_is_real(inclination) and math.isfinite(inclination)
            and abs(inclination) <= math.pi / 2):
        raise ValueError(
            f"inclination = {inclination!r} rad; must be a finite angle in radians within "
            "[-pi/2, pi/2] (degrees given by mistake?)"
        )
    if load_frame not in LOAD_FRAMES:
        raise ValueError(f"load_frame = {load_frame!r}; allowed: {', '.join(LOAD_FRAMES)}")
    if not isinstance(gait, Gait):
        raise ValueError(f"gait = {gait!r}; expected a gait object (ProSimGait, ISO14242Gait, …)")
    n = int(steps_per_cycle)
    period = float(gait.period)
    t = np.arange(n) * (period / n)
    q, omega = relative_motion(gait, t, float(inclination))
    load = np.asarray(gait.load_reference(t, float(inclination)), dtype=float)
    if load_frame == "space":
        cup = gait.kinematics(t, float(inclination)).cup
        load = np.einsum("nji,nj->ni", cup, load)  # C(t)ᵀ W
    fe, aa, ie = gait.angles(t)
    return GaitSamples(t, period / n, load, omega, q, fe, aa, ie)


# --------------------------------------------------------------------------------------
# sliding velocity (Eq. 7–8)
# --------------------------------------------------------------------------------------
def sliding_velocity(omega: np.ndarray, grid_normals: np.ndarray, radius: float) -> np.ndarray:
    """Velocity of the head surface relative to the cup, ``v = ω × R n`` (m/s).

    ``omega`` (3,) rad/s in the cup frame; ``grid_normals`` (3, ...) unit normals (e.g.
    ``SphereGrid.normals()``); returns (3, ...). Its tangential components are Eq. 8 (for
    ``ω = (ω_x, ω_y, 0)``), its magnitude Eq. 7.
    """
    w = np.asarray(omega, dtype=float)
    if w.shape != (3,):
        raise ValueError(f"sliding_velocity: omega has shape {w.shape}; expected (3,)")
    n = np.asarray(grid_normals, dtype=float)
    if n.shape[0] != 3:
        raise ValueError(f"sliding_velocity: grid_normals shape {n.shape}; expected (3, ...)")
    r = float(radius)
    return r * np.stack([
        w[1] * n[2] - w[2] * n[1],
        w[2] * n[0] - w[0] * n[2],
        w[0] * n[1] - w[1] * n[0],
    ])


def sliding_speed(omega: np.ndarray, grid_normals: np.ndarray, radius: float) -> np.ndarray:
    """``|v| = |ω × R n|`` (m/s), shape ``grid_normals.shape[1:]`` (Eq. 7)."""
    v = sliding_velocity(omega, grid_normals, radius)
    return np.sqrt(np.sum(v * v, axis=0))


def sliding_components(
    omega: np.ndarray, theta: np.ndarray, phi: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(v_θ, v_φ)`` of ``v = ω × R n`` (Eq. 8 extended to ``ω_z``):

    ``v_θ = R(−ω_x sin φ + ω_y cos φ)``,
    ``v_φ = R(−ω_x cos φ cos θ − ω_y sin φ cos θ + ω_z sin θ)``.
    """
    w = np.asarray(omega, dtype=float)
    if w.shape != (3,):
        raise ValueError(f"sliding_components: omega has shape {w.shape}; expected (3,)")
    th = np.asarray(theta, dtype=float)
    ph = np.asarray(phi, dtype=float)
    r = float(radius)
    v_t = r * (-w[0] * np.sin(ph) + w[1] * np.cos(ph))
    v_p = r * (-w[0] * np.cos(ph) * np.cos(th) - w[1] * np.sin(ph) * np.cos(th)
               + w[2] * np.sin(th))
    return v_t, v_p
