"""Tests of hipwear.inputs: the gait-table and measured-map readers.

Values are compared exactly (or to 1 ulp-level tolerance) because the readers only parse and
convert units; there is no discretisation error anywhere here.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hipwear.config import ConfigError
from hipwear.inputs import (
    GAIT_COLUMNS,
    DepartureMap,
    GaitTable,
    read_departure_map,
    read_gait_csv,
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_CSV = ROOT / "examples" / "gait_example.csv"
MALFORMED = Path(__file__).resolve().parent / "data" / "malformed"
EXPECTED = tomllib.loads(
    (Path(__file__).resolve().parent / "data" / "malformed_expected.toml").read_text("utf-8")
)
DEG = math.pi / 180.0


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# --------------------------------------------------------------------------------------------
# gait tables


def test_example_gait_is_closed_with_unit_period():
    g = read_gait_csv(EXAMPLE_CSV)
    assert isinstance(g, GaitTable)
    assert g.time.shape == (21,) and g.load.shape == (21, 3)
    assert g.is_closed
    assert g.period == 1.0
    # hand-read first data row: 0.0, -212.1, 212.1, 0.0, 30.0, 0.0, 0.0
    np.testing.assert_array_equal(g.load[0], [-212.1, 212.1, 0.0])
    assert g.fe[0] == pytest.approx(math.radians(30.0), rel=1e-15)
    # row at t = 0.25: FE = 7.5 deg, IE = 10 deg
    k = int(np.flatnonzero(g.time == 0.25)[0])
    assert g.fe[k] == pytest.approx(math.radians(7.5), rel=1e-15)
    assert g.ie[k] == pytest.approx(math.radians(10.0), rel=1e-15)
    # the example's load is along V = (-sin 45, cos 45, 0): no z component, |x| == |y|
    np.testing.assert_array_equal(g.load[:, 2], 0.0)
    np.testing.assert_array_equal(g.load[:, 0], -g.load[:, 1])
    assert g.closed() is g


def test_columns_in_any_order_comments_blanks_bom_and_spaces(tmp_path):
    text = (
        "\ufeff# a note about the data\n"
        "\n"
        "  ie_deg , time_s,fe_deg, aa_deg, load_z_N, load_y_N, load_x_N\n"
        "1.0, 0.0, 10.0, -2.0, 3.0, 2.0, 1.0\n"
        "# a comment between rows\n"
        "2.0, 0.1, 20.0, -4.0, 6.0, 4.0, 2.0\n"
        "\n"
        "3.0, 0.3, 30.0, -6.0, 9.0, 6.0, 3.0\n"
        "4.0, 0.6, 40.0, -8.0, 12.0, 8.0, 4.0\n"
    )
    g = read_gait_csv(_write(tmp_path, "g.csv", text))
    np.testing.assert_array_equal(g.time, [0.0, 0.1, 0.3, 0.6])
    np.testing.assert_array_equal(g.load[:, 0], [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(g.load[:, 1], [2.0, 4.0, 6.0, 8.0])
    np.testing.assert_array_equal(g.load[:, 2], [3.0, 6.0, 9.0, 12.0])
    np.testing.assert_allclose(g.fe, np.array([10.0, 20, 30, 40]) * DEG, rtol=1e-15)
    np.testing.assert_allclose(g.aa, np.array([-2.0, -4, -6, -8]) * DEG, rtol=1e-15)
    np.testing.assert_allclose(g.ie, np.array([1.0, 2, 3, 4]) * DEG, rtol=1e-15)
    # open and non-uniform: T = span * n / (n - 1) = 0.6 * 4 / 3 = 0.8 s
    assert not g.is_closed
    assert g.period == pytest.approx(0.8, rel=1e-15)


def test_open_uniform_table_period_and_closing_row(tmp_path):
    rows = [f"{t}, {w}, 0.0, 0.0, {fe}, 0.0, 0.0" for t, w, fe in
            ((0.0, 100.0, 5.0), (0.25, 200.0, 6.0), (0.5, 300.0, 7.0), (0.75, 400.0, 8.0))]
    g = read_gait_csv(_write(tmp_path, "g.csv", ", ".join(GAIT_COLUMNS) + "\n"
                             + "\n".join(rows) + "\n"))
    assert not g.is_closed
    assert g.period == 1.0  # uniform spacing 0.25: the cycle closes at t = 1.0
    c = g.closed()
    assert c.is_closed and c.period == 1.0
    np.testing.assert_array_equal(c.time, [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_array_equal(c.load[-1], c.load[0])
    assert c.fe[-1] == c.fe[0]
    assert c.aa.shape == c.ie.shape == (5,)


def test_closing_row_must_repeat_the_first_row(tmp_path):
    head = ", ".join(GAIT_COLUMNS) + "\n"
    body = ("0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0\n"
            "0.4, 7.0, 2.0, 3.0, 4.0, 5.0, 6.0\n"
            "0.7, 8.0, 2.0, 3.0, 4.0, 5.0, 6.0\n")
    closed = read_gait_csv(_write(tmp_path, "c.csv",
                                  head + body + "1.2, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0\n"))
    assert closed.is_closed and closed.period == pytest.approx(1.2, rel=1e-15)
    # a difference of 1e-6 (far above the 1e-9 relative tolerance) makes it open
    near = read_gait_csv(_write(tmp_path, "n.csv",
                                head + body + "1.2, 1.0, 2.0, 3.0, 4.0, 5.0, 6.000001\n"))
    assert not near.is_closed
    assert near.period == pytest.approx(1.2 * 4 / 3, rel=1e-15)


def test_arrays_are_read_only():
    g = read_gait_csv(EXAMPLE_CSV)
    for a in (g.time, g.load, g.fe, g.aa, g.ie):
        with pytest.raises(ValueError):
            a[0] = 1.0


_finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
_angle = st.floats(min_value=-180, max_value=180, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(
    steps=st.lists(st.floats(min_value=1e-3, max_value=10.0), min_size=4, max_size=12),
    data=st.data(),
)
def test_gait_values_round_trip_exactly(tmp_path_factory, steps, data):
    n = len(steps)
    t = np.cumsum(steps)
    loads = [data.draw(st.tuples(_finite, _finite, _finite)) for _ in range(n)]
    angles = [data.draw(st.tuples(_angle, _angle, _angle)) for _ in range(n)]
    assume(np.any(np.array(loads)))  # an all-zero gait is rejected (test_malformed_csv_...)
    assert np.all(np.diff(t) > 0)  # steps >= 1e-3 s are far above the ulp of t <= 120 s
    lines = [", ".join(GAIT_COLUMNS)]
    for k in range(n):
        lines.append(", ".join(repr(float(x)) for x in (t[k], *loads[k], *angles[k])))
    p = tmp_path_factory.mktemp("g") / "g.csv"
    p.write_text("\n".join(lines) + "\n")
    g = read_gait_csv(p)
    np.testing.assert_array_equal(g.time, t)
    np.testing.assert_array_equal(g.load, np.array(loads))
    a = np.array(angles)
    np.testing.assert_array_equal(g.fe, a[:, 0] * DEG)
    np.testing.assert_array_equal(g.aa, a[:, 1] * DEG)
    np.testing.assert_array_equal(g.ie, a[:, 2] * DEG)


# --------------------------------------------------------------------------------------------
# measured maps


def _departure(th_deg: float, ph_deg: float) -> float:
    """A smooth test surface (m) with distinct values at every grid point."""
    return 1e-6 * math.exp(-((th_deg - 90) ** 2 + (ph_deg - 135) ** 2) / 450.0) + 1e-9 * th_deg


def test_departure_map_any_row_order(tmp_path):
    thetas = [60.0, 75.0, 90.0, 105.0, 120.0]
    phis = [100.0, 120.0, 135.0, 150.0]
    pts = [(a, b) for a in thetas for b in phis]
    rng = np.random.default_rng(7)
    order = rng.permutation(len(pts))
    lines = ["phi_deg, departure_m, theta_deg"]
    for k in order:
        a, b = pts[k]
        lines.append(f"{b!r}, {_departure(a, b)!r}, {a!r}")
    m = read_departure_map(_write(tmp_path, "m.csv", "\n".join(lines) + "\n"))
    assert isinstance(m, DepartureMap)
    np.testing.assert_allclose(m.theta, np.array(thetas) * DEG, rtol=1e-15)
    np.testing.assert_allclose(m.phi, np.array(phis) * DEG, rtol=1e-15)
    assert m.departure.shape == (5, 4)
    for i, a in enumerate(thetas):
        for j, b in enumerate(phis):
            assert m.departure[i, j] == _departure(a, b)
    assert not m.departure.flags.writeable


def test_departure_map_accepts_the_grid_edges(tmp_path):
    lines = ["theta_deg, phi_deg, departure_m"]
    lines += [f"{a}, {b}, 0.0" for a in (0.0, 180.0) for b in (0.0, 180.0)]
    m = read_departure_map(_write(tmp_path, "m.csv", "\n".join(lines) + "\n"))
    np.testing.assert_array_equal(m.theta, [0.0, math.pi])
    np.testing.assert_array_equal(m.phi, [0.0, math.pi])


# --------------------------------------------------------------------------------------------
# malformed files, read directly (the same corpus also goes through the config loader in
# test_config.py)

_CSVS = sorted(p.name for p in MALFORMED.glob("*.csv"))


@pytest.mark.parametrize("name", _CSVS)
def test_malformed_csv_rejected_by_reader(name):
    path = MALFORMED / name
    reader = read_gait_csv if name.startswith("gait_") else read_departure_map
    with pytest.raises(ConfigError) as info:
        reader(path)
    msg = str(info.value)
    assert str(path) in msg  # names the file
    for fragment in EXPECTED[name]:
        assert fragment in msg, f"{fragment!r} not in {msg!r}"


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        read_gait_csv(tmp_path / "nope.csv")
    with pytest.raises(ConfigError, match="is a directory"):
        read_departure_map(tmp_path)
