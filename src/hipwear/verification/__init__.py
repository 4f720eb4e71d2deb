"""The verification ladder behind ``hipwear verify`` (DESIGN.md §5).

Each case is a function taking no arguments and returning a list of :class:`Row`. Cases are
registered in :data:`CASES` (in the ladder's order) by the modules of this package. A row
compares one computed quantity with its reference (analytic solution, conservation law or an
independent numerical solution) under a tolerance justified by the discretisation error.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

__all__ = ["Row", "CASES", "case_names", "register", "run_all", "rows_to_table"]


@dataclass(frozen=True)
class Row:
    """One verified quantity: ``passed`` is ``rel_error <= tolerance`` (and finite)."""

    case: str
    quantity: str
    reference: float
    value: float
    rel_error: float
    tolerance: float
    passed: bool

    @classmethod
    def compare(
        cls, case: str, quantity: str, reference: float, value: float, tolerance: float,
        scale: float | None = None,
    ) -> Row:
        """Relative error ``|value − reference| / |scale or reference|``."""
        ref = float(reference)
        val = float(value)
        denom = abs(scale) if scale is not None else abs(ref)
        err = abs(val - ref) / denom if denom > 0 else abs(val - ref)
        ok = math.isfinite(err) and err <= tolerance
        return cls(case, quantity, ref, val, err, float(tolerance), bool(ok))

    @classmethod
    def check(cls, case: str, quantity: str, value: float, bound: float) -> Row:
        """An inequality ``value <= bound`` reported as a row (reference 0, error = value)."""
        val = float(value)
        ok = math.isfinite(val) and val <= bound
        return cls(case, quantity, 0.0, val, val, float(bound), bool(ok))

    def to_dict(self) -> dict:
        """The row as JSON-ready keys: case, quantity, reference, value, rel_error,
        tolerance, pass."""
        d = asdict(self)
        d["pass"] = d.pop("passed")
        return d


Case = Callable[[], list[Row]]
CASES: list[tuple[str, Case]] = []


#: the label a case's rows carry in the table's ``case`` column, where it is not its name
LABELS: dict[str, str] = {}


def register(name: str, label: str | None = None) -> Callable[[Case], Case]:
    """Decorator adding a case to the ladder under ``name``; ``label``: the shorter name its
    rows carry in the table (``hipwear verify -k`` selects by either)."""

    def deco(fn: Case) -> Case:
        CASES.append((name, fn))
        if label is not None:
            LABELS[name] = label
        return fn

    return deco


#: Case modules, imported in the order of the ladder (DESIGN.md §5); each registers its cases.
CASE_MODULES = ("elastic", "model", "lubrication", "wear")


_LOADED: set[str] = set()


def _load_cases() -> None:
    import importlib
    import importlib.util

    for name in CASE_MODULES:
        if name in _LOADED:
            continue
        _LOADED.add(name)
        full = f"{__name__}.{name}"
        if full in sys.modules:
            continue  # already imported (and registered) directly
        if importlib.util.find_spec(full) is not None:
            importlib.import_module(full)


def _ordered_cases() -> list:
    """The registered (name, function) pairs, in the ladder's order."""
    _load_cases()
    order = {f"{__name__}.{m}": k for k, m in enumerate(CASE_MODULES)}
    return sorted(CASES, key=lambda c: order.get(c[1].__module__, len(order)))


def case_names() -> list[str]:
    """The registered case names, in the ladder's order."""
    return [name for name, _ in _ordered_cases()]


def case_label(name: str) -> str:
    """What the rows of case ``name`` carry in the table's ``case`` column."""
    return LABELS.get(name, name)


def selected(name: str, select: str | None) -> bool:
    """Whether ``select`` picks case ``name``: it is part of the name or of the case's label
    (the table's ``case`` column)."""
    return not select or select in name or select in case_label(name)


def run_all(select: str | None = None) -> list[Row]:
    """Run every registered case (or those whose name or label contains ``select``)."""
    rows: list[Row] = []
    for name, fn in _ordered_cases():
        if not selected(name, select):
            continue
        label = case_label(name)
        try:
            # every row under its case's label (the one -k also matches), whatever the case
            # function wrote
            rows.extend(r if r.case == label else replace(r, case=label) for r in fn())
        except Exception as exc:  # a crashing case is a failing case, reported as such
            rows.append(Row(label, f"error: {type(exc).__name__}: {exc}", math.nan,
                            math.nan, math.nan, 0.0, False))
    return rows


def rows_to_table(rows: list[Row]) -> list[list[str]]:
    """Rows formatted as strings for a table (header first)."""
    out = [["case", "quantity", "reference", "value", "rel. error", "tolerance", "pass"]]
    for r in rows:
        out.append([r.case, r.quantity, f"{r.reference:.6g}", f"{r.value:.6g}",
                    f"{r.rel_error:.3g}", f"{r.tolerance:.3g}", "yes" if r.passed else "NO"])
    return out
