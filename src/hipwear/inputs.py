"""Readers for the data files a scenario may name: a gait table and a measured cup map.

Both are plain comma-separated text files with one header row. Blank lines and lines whose
first non-blank character is ``#`` are ignored anywhere (so a file can carry a note of its
origin). Text is read as UTF-8 (a byte-order mark is tolerated). Every problem raises
:class:`ConfigError` (a :class:`ValueError`) naming the file, the line, the column and the
offending value; nothing else escapes these readers.

Gait table (:func:`read_gait_csv`)
    Columns ``time_s, load_x_N, load_y_N, load_z_N, fe_deg, aa_deg, ie_deg`` in any order
    (names must match exactly; surrounding blanks are ignored). ``load_*`` are the components
    (N) of the load the fluid must carry, in the cup frame at rest (DESIGN.md §2: x completes
    the right-handed set, y along the cup axis toward the dome, z anterior–posterior); they
    are stored exactly as given. ``fe/aa/ie`` are the flexion–extension,
    abduction–adduction and internal–external angles (degrees in the file, radians in the
    returned table). At least 4 rows, strictly increasing finite times, finite values,
    ``|load component| <= 1e5 N`` and ``|angle| <= 180°``.

    Period: the table describes one cycle. If the last row repeats the first (all six values
    equal to within 1e-9 relative), the table is *closed* and the period is
    ``t_last − t_first``. Otherwise it is *open*: the samples are taken to cover
    ``[t_first, t_first + T)`` with the cycle closing one mean sample spacing after the last
    row, ``T = (t_last − t_first) · n / (n − 1)`` (exact for uniformly spaced samples; close
    a non-uniform table explicitly by repeating its first row). :meth:`GaitTable.closed`
    returns the table with the closing row appended, ready for periodic interpolation.

Measured cup map (:func:`read_departure_map`)
    Columns ``theta_deg, phi_deg, departure_m`` (any order) on a full rectangular grid: every
    θ with every φ exactly once, rows in any order, at least 2 distinct values of each angle,
    ``θ, φ ∈ [0°, 180°]`` (the cup mesh of :mod:`hipwear.grid`), finite departures (m,
    positive = deeper, as ``f_cup`` in Eq. 16) with ``|departure| <= 1e-3 m`` (a guard
    against files written in µm or mm).
"""

from __future__ import annotations

import csv
import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "ConfigError",
    "GaitTable",
    "DepartureMap",
    "GAIT_COLUMNS",
    "MAP_COLUMNS",
    "read_gait_csv",
    "read_departure_map",
]


class ConfigError(ValueError):
    """A configuration or input-file problem, with a message naming field, value and rule.

    Re-exported (and documented) as :class:`hipwear.config.ConfigError`; it lives here, in the
    lower of the two modules, so that :mod:`hipwear.config` can import this one.
    """


GAIT_COLUMNS: tuple[str, ...] = (
    "time_s", "load_x_N", "load_y_N", "load_z_N", "fe_deg", "aa_deg", "ie_deg",
)
MAP_COLUMNS: tuple[str, ...] = ("theta_deg", "phi_deg", "departure_m")

MIN_GAIT_ROWS = 4
MAX_LOAD_N = 1e5
MAX_ANGLE_DEG = 180.0
MAX_DEPARTURE_M = 1e-3
_CLOSE_RTOL = 1e-9


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class GaitTable:
    """One gait cycle as read from a file, in SI units (s, N, rad).

    ``time`` (n,), ``load`` (n, 3) in the cup frame at rest, ``fe``, ``aa``, ``ie`` (n,);
    ``period`` (s) and ``is_closed`` (last row repeats the first) as in the module notes.
    """

    time: np.ndarray
    load: np.ndarray
    fe: np.ndarray
    aa: np.ndarray
    ie: np.ndarray
    period: float
    is_closed: bool
    source: str = ""

    def closed(self) -> GaitTable:
        """The same cycle with a last row equal to the first at ``time[0] + period``."""
        if self.is_closed:
            return self
        t = np.append(self.time, self.time[0] + self.period)
        return GaitTable(
            time=_readonly(t),
            load=_readonly(np.vstack([self.load, self.load[:1]])),
            fe=_readonly(np.append(self.fe, self.fe[0])),
            aa=_readonly(np.append(self.aa, self.aa[0])),
            ie=_readonly(np.append(self.ie, self.ie[0])),
            period=self.period,
            is_closed=True,
            source=self.source,
        )


@dataclass(frozen=True, eq=False)
class DepartureMap:
    """A measured cup departure from the sphere (m, positive = deeper) on a (θ, φ) grid.

    ``theta`` (nθ,) and ``phi`` (nφ,) in radians, strictly increasing; ``departure``
    (nθ, nφ) indexed ``[i_theta, j_phi]`` like every field of :mod:`hipwear.grid`.
    """

    theta: np.ndarray
    phi: np.ndarray
    departure: np.ndarray
    source: str = ""


# --------------------------------------------------------------------------------------------
# shared CSV machinery


def _read_text(path: Path, what: str) -> str:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{what} file '{path}': not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{what} file '{path}': is a directory, not a file") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{what} file '{path}': cannot be read ({exc})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{what} file '{path}', line {line}: byte {data[exc.start]:#04x} is not valid "
            "UTF-8; expected a plain-text CSV file"
        ) from None


def _rows(text: str, what: str, path: Path) -> list[tuple[int, list[str]]]:
    """Non-blank, non-comment lines as (line number, stripped fields)."""
    out = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        try:
            fields = next(csv.reader([s], skipinitialspace=True, strict=True))
        except csv.Error as exc:
            raise ConfigError(
                f"{what} file '{path}', line {lineno}: row = {s[:60]!r} is not valid CSV "
                f"({exc}); expected comma-separated numbers"
            ) from None
        out.append((lineno, [f.strip() for f in fields]))
    return out


def _header(
    rows: list[tuple[int, list[str]]], expected: tuple[str, ...], what: str, path: Path
) -> dict[str, int]:
    """Validate the header row; return the column index of each expected name."""
    if not rows:
        raise ConfigError(
            f"{what} file '{path}': empty (no header and no data); expected a header row "
            f"'{', '.join(expected)}' followed by data rows"
        )
    lineno, names = rows[0]
    where = f"{what} file '{path}', line {lineno}"
    if all(_is_float(n) for n in names):
        raise ConfigError(
            f"{where}: header = {', '.join(names)!r} looks like data; the first row must be the "
            f"header '{', '.join(expected)}'"
        )
    index: dict[str, int] = {}
    for k, name in enumerate(names):
        if name in index:
            raise ConfigError(f"{where}, column {k + 1}: header name {name!r} appears twice")
        if name not in expected:
            close = difflib.get_close_matches(name, expected, n=1, cutoff=0.6)
            hint = f"did you mean {close[0]!r}? " if close else ""
            if any(sep in name for sep in (";", "\t", "|")) and len(names) == 1:
                hint = "columns must be separated by commas; "
            raise ConfigError(
                f"{where}, column {k + 1}: header name {name!r} is not allowed; {hint}"
                f"allowed columns: {', '.join(expected)}"
            )
        index[name] = k
    missing = [c for c in expected if c not in index]
    if missing:
        raise ConfigError(
            f"{where}: header = {', '.join(names)!r} lacks column(s) {', '.join(missing)}; "
            f"required columns: {', '.join(expected)}"
        )
    return index


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _numbers(
    rows: list[tuple[int, list[str]]], index: dict[str, int], what: str, path: Path
) -> tuple[np.ndarray, list[int]]:
    """Parse the data rows into an array with columns in ``index``'s key order."""
    names = list(index)
    width = len(names)
    values = np.empty((len(rows), width))
    lines = []
    for r, (lineno, fields) in enumerate(rows):
        where = f"{what} file '{path}', line {lineno}"
        if len(fields) != width:
            raise ConfigError(
                f"{where}: row = {', '.join(fields)!r} has {len(fields)} field(s); every row "
                f"must have {width} (one per header column: {', '.join(names)})"
            )
        for c, name in enumerate(names):
            raw = fields[index[name]]
            try:
                v = float(raw)
            except ValueError:
                raise ConfigError(
                    f"{where}, column '{name}': value {raw!r} is not a number; allowed: a "
                    "finite number"
                ) from None
            if not math.isfinite(v):
                raise ConfigError(
                    f"{where}, column '{name}': value {raw!r} is not finite; allowed: a "
                    "finite number"
                )
            values[r, c] = v
        lines.append(lineno)
    return values, lines


def _check_bound(
    col: np.ndarray, lines: list[int], name: str, lo: float, hi: float, what: str, path: Path,
    rule: str,
) -> None:
    bad = np.flatnonzero((col < lo) | (col > hi))
    if bad.size:
        k = int(bad[0])
        raise ConfigError(
            f"{what} file '{path}', line {lines[k]}, column '{name}': value "
            f"{float(col[k])!r} is out of range; allowed: {rule}"
        )


# --------------------------------------------------------------------------------------------
# gait table


def read_gait_csv(path: str | Path) -> GaitTable:
    """Read and validate a gait CSV file (see the module notes); SI units out."""
    path = Path(path)
    what = "gait CSV"
    rows = _rows(_read_text(path, what), what, path)
    index = _header(rows, GAIT_COLUMNS, what, path)
    index = {c: index[c] for c in GAIT_COLUMNS}
    data_rows = rows[1:]
    if len(data_rows) < MIN_GAIT_ROWS:
        raise ConfigError(
            f"{what} file '{path}': {len(data_rows)} data row(s); at least {MIN_GAIT_ROWS} "
            "are required (one gait cycle)"
        )
    values, lines = _numbers(data_rows, index, what, path)
    t = values[:, 0]
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise ConfigError(
            f"{what} file '{path}', line {lines[k]}, column 'time_s': value {float(t[k])!r} does "
            f"not follow {float(t[k - 1])!r} (line {lines[k - 1]}); allowed: strictly "
            "increasing times"
        )
    for c, name in enumerate(GAIT_COLUMNS[1:4], start=1):
        _check_bound(values[:, c], lines, name, -MAX_LOAD_N, MAX_LOAD_N, what, path,
                     f"a load component in N with |value| <= {MAX_LOAD_N:g}")
    for c, name in enumerate(GAIT_COLUMNS[4:], start=4):
        _check_bound(values[:, c], lines, name, -MAX_ANGLE_DEG, MAX_ANGLE_DEG, what, path,
                     f"an angle in degrees with |value| <= {MAX_ANGLE_DEG:g}")
    if not np.any(values[:, 1:4]):
        raise ConfigError(
            f"{what} file '{path}', columns 'load_x_N', 'load_y_N', 'load_z_N': every load is 0; "
            "allowed: a gait that loads the joint (at least one load component > 0 N in "
            "magnitude)"
        )
    first, last = values[0, 1:], values[-1, 1:]
    scale = np.maximum(1.0, np.maximum(np.abs(first), np.abs(last)))
    closed = bool(np.all(np.abs(first - last) <= _CLOSE_RTOL * scale))
    n = len(t)
    span = float(t[-1] - t[0])
    period = span if closed else span * n / (n - 1)
    deg = np.pi / 180.0
    return GaitTable(
        time=_readonly(t),
        load=_readonly(values[:, 1:4]),
        fe=_readonly(values[:, 4] * deg),
        aa=_readonly(values[:, 5] * deg),
        ie=_readonly(values[:, 6] * deg),
        period=period,
        is_closed=closed,
        source=str(path),
    )


# --------------------------------------------------------------------------------------------
# measured cup map


def read_departure_map(path: str | Path) -> DepartureMap:
    """Read and validate a measured cup-departure map (see the module notes)."""
    path = Path(path)
    what = "measured map CSV"
    rows = _rows(_read_text(path, what), what, path)
    index = _header(rows, MAP_COLUMNS, what, path)
    index = {c: index[c] for c in MAP_COLUMNS}
    data_rows = rows[1:]
    if len(data_rows) < 4:
        raise ConfigError(
            f"{what} file '{path}': {len(data_rows)} data row(s); at least 4 are required "
            "(a grid of at least 2 θ by 2 φ values)"
        )
    values, lines = _numbers(data_rows, index, what, path)
    for c, name in enumerate(MAP_COLUMNS[:2]):
        _check_bound(values[:, c], lines, name, 0.0, 180.0, what, path,
                     "an angle in degrees within [0, 180] (the cup mesh)")
    _check_bound(values[:, 2], lines, "departure_m", -MAX_DEPARTURE_M, MAX_DEPARTURE_M, what,
                 path, f"a departure in metres with |value| <= {MAX_DEPARTURE_M:g}")
    th_axis = np.unique(values[:, 0])
    ph_axis = np.unique(values[:, 1])
    for axis, name in ((th_axis, "theta_deg"), (ph_axis, "phi_deg")):
        if axis.size < 2:
            raise ConfigError(
                f"{what} file '{path}', column '{name}': only the value {float(axis[0])!r} occurs; "
                "allowed: a grid with at least 2 distinct values of each angle"
            )
    grid = np.full((th_axis.size, ph_axis.size), np.nan)
    seen = np.zeros(grid.shape, dtype=int)
    i = np.searchsorted(th_axis, values[:, 0])
    j = np.searchsorted(ph_axis, values[:, 1])
    for r in range(len(values)):
        if seen[i[r], j[r]]:
            first = lines[seen[i[r], j[r]] - 1]
            raise ConfigError(
                f"{what} file '{path}', line {lines[r]}: point (theta_deg, phi_deg) = "
                f"({float(values[r, 0])!r}, {float(values[r, 1])!r}) repeats line {first}; "
                "allowed: each "
                "grid point exactly once"
            )
        seen[i[r], j[r]] = r + 1
        grid[i[r], j[r]] = values[r, 2]
    holes = np.argwhere(seen == 0)
    if holes.size:
        a, b = holes[0]
        raise ConfigError(
            f"{what} file '{path}': point (theta_deg, phi_deg) = ({float(th_axis[a])!r}, "
            f"{float(ph_axis[b])!r}) is missing ({len(holes)} of {grid.size} grid points missing); "
            f"allowed: a full rectangular grid, every theta_deg with every phi_deg "
            f"({th_axis.size} x {ph_axis.size} here)"
        )
    deg = np.pi / 180.0
    return DepartureMap(
        theta=_readonly(th_axis * deg),
        phi=_readonly(ph_axis * deg),
        departure=_readonly(grid),
        source=str(path),
    )
