"""Design sweeps: a base scenario, parameters to vary, every case a task on Dask distributed.

A sweep specification is a TOML file::

    [sweep]
    preset = "quick"              # and/or base = "prosim.toml" (relative to this file)
    mode = "grid"                 # "grid" (every combination) or "zip" (i-th with i-th)
    name = "clearance-study"      # optional (default: the file's stem)
    figures = false               # per-case figures (Figs. 3, 4, 5-6, 7); default false
    map_every = 1                 # store the wear maps every N updates (the final one always)

    [base]                        # optional overrides of the base scenario (dotted keys allowed)
    "numerics.total_cycles" = 1_000_000

    [parameters]                  # dotted scenario keys, as in `override_scenario`
    "bearing.radial_clearance" = [20e-6, 25e-6, 30e-6]               # a list of values
    "bearing.inclination_deg" = { start = 35.0, stop = 55.0, num = 3 } # linspace (log = true:
                                                                       #  geometric spacing)
    "wear.roughness" = { values = [20e-9, 40e-9] }                    # a list, as a table

The base is the preset (default ``paper``) with the file ``base`` on top (as
:func:`hipwear.config.load_scenario` merges them), then the ``[base]`` table. Every case is the
base with its parameter values applied through :func:`hipwear.config.override_scenario`, so
every case is validated before anything runs: a combination that the schema rejects becomes an
``invalid`` case with the validation message (naming the key) and the others go on; a spec
where every case is invalid is an error. Relative file paths among the parameter values (keys
ending in ``file``) are resolved against the spec's directory.

Layout of a sweep directory ``DIR``::

    DIR/cases/<hash12>/   one run directory per distinct scenario (the first 12 hex digits of
                          :func:`hipwear.config.scenario_hash`): scenario.toml, scenario.hash,
                          checkpoint.npz, result.nc, history.csv, metrics.json (the finished
                          record) or error.json (the failure record)
    DIR/sweep.nc          the gathered dataset: dimensions = the swept parameters (grid mode) or
                          ``case`` with the parameters as coordinates (zip mode)
    DIR/summary.csv       one row per case: parameters, status, error, metrics
    DIR/sweep.json        the spec as run (mode, parameters, base hash) and the counts
    DIR/base_scenario.toml

Re-running the same spec in the same ``DIR`` skips every case whose ``metrics.json`` matches
its scenario hash (finished cases' files are not touched); an unfinished case continues from
its checkpoint. Cases that failed are retried unless told otherwise.

Execution: :func:`run_case` is the task (a top-level function taking the scenario as TOML
text, so tasks are picklable and hash-stable); it never raises into Dask, it returns either the
metrics record or an error record. :func:`sweep_client` opens a ``LocalCluster`` (worker
processes with one thread each, BLAS/OpenMP/numba pinned to one thread) or connects to a
running scheduler. Nothing here prints: progress goes to a callback.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import functools
import io
import itertools
import json
import logging
import math
import numbers
import os
import socket
import time
import tomllib
import traceback
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import (
    PRESETS,
    ConfigError,
    Scenario,
    dump_scenario,
    load_scenario,
    override_scenario,
    scenario_from_dict,
    scenario_hash,
)
from .config import preset as preset_scenario

__all__ = [
    "WORKER_ENV",
    "METRICS",
    "Case",
    "SweepSpec",
    "SweepProgress",
    "SweepResult",
    "load_sweep_spec",
    "sweep_spec_from_dict",
    "load_base",
    "run_case",
    "case_metrics",
    "read_case_record",
    "case_directory",
    "sweep_client",
    "PinThreads",
    "run_sweep",
    "sweep_dataset",
    "summary_csv",
]

#: The environment of every worker process: one thread for BLAS, OpenMP and numba, so that a
#: sweep scales with the number of workers instead of oversubscribing the cores.
WORKER_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}

#: The scalar metrics gathered from every case: name -> (units, description).
METRICS: dict[str, tuple[str, str]] = {
    "total_volume": ("m3", "cup + head wear volume at the end of the run"),
    "cup_volume": ("m3", "cup wear volume at the end of the run"),
    "head_volume": ("m3", "head wear volume at the end of the run"),
    "running_in_rate": ("m3/cycle", "total wear per cycle during the first update"),
    "steady_rate": ("m3/cycle", "mean total wear per cycle over the last quarter of the "
                    "updates"),
    "transition_cycles": ("1", "cycles after which every rate stays within 15 % of steady"),
    "cup_max_depth": ("m", "maximum linear wear of the cup"),
    "head_max_depth": ("m", "maximum linear wear of the head"),
    "cup_to_head_volume": ("1", "cup over head wear volume"),
    "contact_theta_deg": ("degree", "wear-weighted mean theta of the cup wear"),
    "contact_phi_deg": ("degree", "wear-weighted mean phi of the cup wear"),
    "h_min": ("m", "smallest film over all updates (lubricated mode)"),
    "h_min_last": ("m", "smallest film during the last update's cycle"),
    "h_min_mean_last": ("m", "cycle mean of the step minimum film, last update"),
    "p_max": ("Pa", "largest pressure over all updates"),
    "low_lambda_fraction_last": ("1", "loaded area fraction with lambda < cutoff, last update"),
    "total_cycles": ("1", "cycles of the run"),
    "run_seconds": ("s", "compute time of the simulation"),
}

_SWEEP_KEYS = ("base", "preset", "mode", "name", "figures", "map_every")
_TOP_KEYS = ("sweep", "base", "parameters")
_RANGE_KEYS = ("start", "stop", "num", "log")
_MODES = ("grid", "zip")
_STATUS = ("ok", "failed", "invalid", "pending")


# --------------------------------------------------------------------------------------------
# the specification


@dataclass(frozen=True, eq=False)
class Case:
    """One case of a sweep: its position, parameter values and validated scenario.

    ``scenario`` is ``None`` (and ``error`` holds the validation message) for an invalid
    combination.
    """

    index: int
    values: dict[str, Any]
    scenario: Scenario | None
    error: str | None = None

    @property
    def valid(self) -> bool:
        return self.scenario is not None

    @functools.cached_property
    def hash(self) -> str | None:
        """The scenario hash (SHA-256 hex), ``None`` for an invalid case."""
        return scenario_hash(self.scenario) if self.scenario is not None else None

    @property
    def key(self) -> str | None:
        """The first 12 hex digits of the scenario hash (the case directory's name)."""
        h = self.hash
        return h[:12] if h else None


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated sweep: base scenario, mode and the values of each swept parameter."""

    base: Scenario
    parameters: dict[str, tuple]
    mode: str = "grid"
    name: str = "sweep"
    figures: bool = False
    map_every: int = 1
    source: Path | None = None
    base_dir: Path | None = None

    @property
    def shape(self) -> tuple[int, ...]:
        if self.mode == "zip":
            return (len(next(iter(self.parameters.values()))),)
        return tuple(len(v) for v in self.parameters.values())

    @property
    def n_cases(self) -> int:
        return math.prod(self.shape)

    def combinations(self) -> list[dict[str, Any]]:
        """The parameter values of every case, in case order (grid: row-major, the first
        parameter varying slowest)."""
        keys = list(self.parameters)
        if self.mode == "zip":
            rows = zip(*self.parameters.values())
        else:
            rows = itertools.product(*self.parameters.values())
        return [dict(zip(keys, row)) for row in rows]

    def cases(self) -> list[Case]:
        """Every case, validated (see :func:`override_scenario`; and its gait's loads
        against the cup, :func:`hipwear.model.check_loads`)."""
        from .model import check_loads

        out = []
        for i, values in enumerate(self.combinations()):
            over = {k: _resolve_files(k, v, self.base_dir) for k, v in values.items()}
            try:
                sc = override_scenario(self.base, over)
                check_loads(sc)
            except ConfigError as exc:
                out.append(Case(i, values, None, str(exc)))
            else:
                out.append(Case(i, values, sc))
        return out


def _where(source: str | Path | None) -> str:
    return f"sweep spec '{source}'" if source is not None else "sweep spec"


def _short(v: Any) -> str:
    r = repr(v)
    return r if len(r) <= 120 else r[:117] + "..."


def _spec_section(where: str, data: Any, top_keys: tuple[str, ...], section: str,
                  section_keys: tuple[str, ...]) -> Mapping[str, Any]:
    """Check a spec's top-level keys and its ``[section]`` table (unknown keys named, with a
    "did you mean" when close); return the section (empty when absent)."""
    import difflib

    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: must be a table")
    for k in data:
        if k not in top_keys:
            raise ConfigError(f"{where}: {k} = {_short(data[k])}: unknown key at the top level; "
                              f"allowed: {', '.join(top_keys)}")
    table = data.get(section, {})
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: {section} = {_short(table)}: must be a table "
                          f"([{section}])")
    for k in table:
        if k not in section_keys:
            close = difflib.get_close_matches(str(k), section_keys, n=1, cutoff=0.6)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(f"{where}: {section}.{k} = {_short(table[k])}: unknown key in "
                              f"[{section}]; {hint}allowed: {', '.join(section_keys)}")
    return table


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _resolve_files(key: str, value: Any, base_dir: Path | None) -> Any:
    """Make relative ``...file`` values (also inside tables) absolute against ``base_dir``."""
    if base_dir is None:
        return value
    if isinstance(value, str) and key.rsplit(".", 1)[-1] == "file":
        p = Path(value)
        return value if p.is_absolute() else str((base_dir / p).resolve())
    if isinstance(value, Mapping):
        return {k: _resolve_files(k, v, base_dir) for k, v in value.items()}
    return value


def _canonical(v: Any) -> str:
    return json.dumps(v, sort_keys=True, default=str)


def _parameter_values(key: str, spec: Any, where: str) -> tuple:
    name = f"parameters.{json.dumps(key)}"
    if isinstance(spec, Mapping) and "values" in spec:
        extra = sorted(set(spec) - {"values"})
        if extra:
            raise ConfigError(f"{where}: {name}.{extra[0]} = {_short(spec[extra[0]])}: unknown "
                              "key; a table of values has only 'values'")
        spec = spec["values"]
        name += ".values"
    if isinstance(spec, Mapping):
        unknown = sorted(set(spec) - set(_RANGE_KEYS))
        if unknown:
            raise ConfigError(
                f"{where}: {name}.{unknown[0]} = {_short(spec[unknown[0]])}: unknown key; a range "
                "has start, stop, num (and optionally log = true); a list has { values = [...] }")
        for k in ("start", "stop", "num"):
            if k not in spec:
                raise ConfigError(f"{where}: {name}: missing '{k}'; a range is "
                                  "{ start = .., stop = .., num = .. }")
        start, stop, num, log = spec["start"], spec["stop"], spec["num"], spec.get("log", False)
        for k, v in (("start", start), ("stop", stop)):
            if not _is_number(v) or not math.isfinite(v):
                raise ConfigError(f"{where}: {name}.{k} = {_short(v)}: must be a finite number")
        if isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= 10_000:
            raise ConfigError(f"{where}: {name}.num = {_short(num)}: must be an integer from 1 "
                              "to 10000")
        if not isinstance(log, bool):
            raise ConfigError(f"{where}: {name}.log = {_short(log)}: must be true or false")
        if num > 1 and start == stop:
            raise ConfigError(f"{where}: {name}: start = stop = {start!r} with num = {num} "
                              "gives repeated values")
        if log:
            if start <= 0 or stop <= 0:
                raise ConfigError(f"{where}: {name}: log = true needs start > 0 and stop > 0 "
                                  f"(start = {start!r}, stop = {stop!r})")
            arr = np.geomspace(start, stop, num)
        else:
            arr = np.linspace(start, stop, num)
        vals = [float(x) for x in arr]
        vals[0] = float(start)
        if num > 1:
            vals[-1] = float(stop)
        if isinstance(start, int) and isinstance(stop, int) and all(
                x.is_integer() for x in vals):
            vals = [int(x) for x in vals]
        return tuple(vals)
    if not isinstance(spec, list):
        raise ConfigError(
            f"{where}: {name} = {_short(spec)}: must be a list of values, "
            "{ values = [...] } or { start = .., stop = .., num = .. }")
    if not spec:
        raise ConfigError(f"{where}: {name} = []: give at least one value")
    seen: dict[str, int] = {}
    for i, v in enumerate(spec):
        c = _canonical(v)
        if c in seen:
            raise ConfigError(f"{where}: {name}[{i}] = {_short(v)}: repeats entry "
                              f"[{seen[c]}]; every value must be distinct")
        seen[c] = i
    return tuple(copy.deepcopy(spec))


def _flatten_parameters(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Unquoted dotted keys in TOML make nested tables: flatten them back to dotted keys (a
    table with ``values`` or range keys is a leaf)."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping) and v and not (set(v) & ({"values"} | set(_RANGE_KEYS))):
            out.update(_flatten_parameters(v, key))
        else:
            out[key] = v
    return out


def load_base(sweep: Mapping[str, Any], overrides: Mapping[str, Any] | None,
              base_dir: Path | None, where: str, table: str = "sweep") -> Scenario:
    """The base scenario of a sweep or optimisation spec: ``preset`` (default ``paper``), the
    ``base`` file on top (relative to ``base_dir``), then the ``[base]`` overrides."""
    base_file, preset = sweep.get("base"), sweep.get("preset")
    if base_file is not None and not isinstance(base_file, str):
        raise ConfigError(f"{where}: {table}.base = {_short(base_file)}: must be a path (a "
                          "string) to a scenario TOML file, relative to the spec")
    if preset is not None and (not isinstance(preset, str) or preset not in PRESETS):
        raise ConfigError(f"{where}: {table}.preset = {_short(preset)}: allowed: "
                          + ", ".join(repr(p) for p in PRESETS))
    if overrides is not None and not isinstance(overrides, Mapping):
        raise ConfigError(f"{where}: base = {_short(overrides)}: must be a table ([base]) of "
                          "scenario overrides")
    try:
        if base_file is not None:
            p = Path(base_file)
            if not p.is_absolute():
                p = (base_dir or Path.cwd()) / p
            return load_scenario(p, preset=preset, overrides=overrides or None)
        sc = preset_scenario(preset or "paper")
        if overrides:
            over = {k: _resolve_files(k, v, base_dir) for k, v in overrides.items()}
            sc = override_scenario(sc, over)
        return sc
    except ConfigError as exc:
        raise ConfigError(f"{where}: the base scenario: {exc}") from None


def sweep_spec_from_dict(data: Mapping[str, Any], base_dir: Path | None = None,
                         source: str | Path | None = None, name: str | None = None
                         ) -> SweepSpec:
    """Validate a sweep specification (a TOML-like mapping); see the module notes."""
    where = _where(source)
    sweep = _spec_section(where, data, _TOP_KEYS, "sweep", _SWEEP_KEYS)
    mode = sweep.get("mode", "grid")
    if mode not in _MODES:
        raise ConfigError(f"{where}: sweep.mode = {_short(mode)}: allowed: 'grid' (every "
                          "combination) or 'zip' (the i-th value of every parameter together)")
    figures = sweep.get("figures", False)
    if not isinstance(figures, bool):
        raise ConfigError(f"{where}: sweep.figures = {_short(figures)}: must be true or false")
    map_every = sweep.get("map_every", 1)
    if isinstance(map_every, bool) or not isinstance(map_every, int) or map_every < 1:
        raise ConfigError(f"{where}: sweep.map_every = {_short(map_every)}: must be an integer "
                          ">= 1")
    sname = sweep.get("name", name or "sweep")
    if not isinstance(sname, str) or not sname.strip() or len(sname) > 200:
        raise ConfigError(f"{where}: sweep.name = {_short(sname)}: must be a non-empty string "
                          "of at most 200 characters")
    params = data.get("parameters")
    if params is None:
        raise ConfigError(f"{where}: parameters: missing; give a [parameters] table of dotted "
                          "scenario keys and their values, e.g. "
                          "\"bearing.radial_clearance\" = [20e-6, 25e-6]")
    if not isinstance(params, Mapping) or not params:
        raise ConfigError(f"{where}: parameters = {_short(params)}: must be a non-empty table")
    flat = _flatten_parameters(params)
    values = {k: _parameter_values(k, v, where) for k, v in flat.items()}
    if mode == "zip":
        lengths = {k: len(v) for k, v in values.items()}
        if len(set(lengths.values())) > 1:
            desc = ", ".join(f"{json.dumps(k)}: {n}" for k, n in lengths.items())
            raise ConfigError(f"{where}: parameters: mode = 'zip' needs as many values for every "
                              f"parameter; got {desc}")
    n = math.prod(len(v) for v in values.values()) if mode == "grid" else len(
        next(iter(values.values())))
    if n > 100_000:
        raise ConfigError(f"{where}: parameters: {n} cases; at most 100000")
    base = load_base(sweep, data.get("base"), base_dir, where)
    spec = SweepSpec(base=base, parameters=values, mode=mode, name=sname.strip(),
                     figures=figures, map_every=map_every,
                     source=Path(source) if source is not None else None, base_dir=base_dir)
    cases = spec.cases()
    if not any(c.valid for c in cases):
        msgs = list(dict.fromkeys(c.error for c in cases))
        more = f"\n  ... and {len(msgs) - 5} more" if len(msgs) > 5 else ""
        raise ConfigError(f"{where}: every case is invalid:\n"
                          + "\n".join("  " + m.replace("\n", "\n  ") for m in msgs[:5]) + more)
    return spec


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep specification TOML file."""
    from .config import _read_toml

    path = Path(path)
    data = _read_toml(path, "sweep spec")
    return sweep_spec_from_dict(data, base_dir=path.parent.resolve(), source=path,
                                name=path.stem)


# --------------------------------------------------------------------------------------------
# one case (the Dask task)


def case_directory(out: str | Path, h: str) -> Path:
    """The run directory of the scenario with hash ``h`` in the sweep directory ``out``."""
    return Path(out) / "cases" / h[:12]


def _write_json(path: Path, obj: Any) -> None:
    """``obj`` as JSON (numpy values as numbers), atomically (results.atomic_write_text)."""
    from .results import atomic_write_text

    atomic_write_text(path, json.dumps(obj, indent=1, default=_json_default, allow_nan=True))


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def read_case_record(case_dir: str | Path, h: str | None = None) -> dict | None:
    """The stored record of a case directory: the finished record (``metrics.json``, when its
    result file exists) or else the failure record (``error.json``); ``None`` if neither (or
    the record is of another scenario than ``h``)."""
    d = Path(case_dir)
    for name in ("metrics.json", "error.json"):
        p = d / name
        if not p.exists():
            continue
        try:
            rec = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(rec, dict) or (h is not None and rec.get("hash") != h):
            continue
        if rec.get("status") == "ok" and not (d / "result.nc").exists():
            continue
        return rec
    return None


@contextlib.contextmanager
def _case_lock(d: Path) -> Iterator[None]:
    """An exclusive lock on a case directory (a second task of the same case waits, then finds
    it finished). Best effort: without ``fcntl`` (or on a file system without locks) no lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    fh = open(d / ".lock", "a+")  # noqa: SIM115
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        except OSError:  # pragma: no cover - e.g. a file system without locks
            pass
        yield
    finally:
        with contextlib.suppress(OSError):
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        fh.close()


def case_metrics(ds, scenario: Scenario) -> dict:
    """The metrics of a finished case: :func:`hipwear.studies.run_metrics` plus film and
    pressure extremes (SI units; rates in m³ per cycle)."""
    from .studies import run_metrics

    m = run_metrics(ds, scenario.bearing.inclination_deg)

    def last(name: str, how=None) -> float:
        if name not in ds:
            return math.nan
        v = np.asarray(ds[name].values, dtype=float)
        if v.size == 0:
            return math.nan
        if how is None:
            return float(v[-1])
        ok = v[np.isfinite(v)]
        return float(how(ok)) if ok.size else math.nan

    m["h_min"] = last("h_min", np.min)
    m["h_min_last"] = last("h_min")
    m["h_min_mean_last"] = last("h_min_mean")
    m["p_max"] = last("p_max", np.max)
    m["low_lambda_fraction_last"] = last("low_lambda_fraction")
    m["run_seconds"] = float(ds.attrs.get("run_seconds", math.nan))
    m["n_updates"] = int(ds.sizes.get("update", 0))
    return m


def _simulate(sc: Scenario, d: Path, h: str, figures: bool, map_every: int) -> None:
    """Run ``sc`` in ``d`` to the end (continuing a checkpoint of the same scenario)."""
    if figures:
        from .runs import run_in_directory

        # one process per sweep point: the worker's cores are the sweep's
        run_in_directory(sc, d, map_every=map_every, progress=False, processes=False)
        return
    from .model import build_model
    from .results import atomic_write_text, history_csv, simulation_dataset, write_dataset
    from .simulation import CheckpointError, Simulation, load_checkpoint, save_checkpoint

    model = build_model(sc)
    sim = Simulation(model, map_every=map_every)
    ck = d / "checkpoint.npz"
    state = None
    if ck.exists():
        try:
            state = load_checkpoint(ck, h)
        except CheckpointError:
            ck.unlink()
    state = sim.run(state or sim.initial_state(), lambda st: save_checkpoint(st, ck, h))
    ds = simulation_dataset(model, state, sim.cup_sampler)
    atomic_write_text(d / "history.csv", history_csv(ds))
    write_dataset(ds, d / "result.nc")  # last, as runs.finish_run


def run_case(scenario_toml_text: str, case_dir: str, figures: bool = False,
             map_every: int = 1) -> dict:
    """Run one case in ``case_dir`` and return its record; never raises.

    The record: ``status`` ("ok" or "failed"), ``hash`` (the scenario hash), ``case_dir``,
    ``error_type``/``error`` (empty when ok), ``metrics`` (:func:`case_metrics`, empty when
    failed), ``seconds`` (wall time of this call), ``reused`` (true when the case had finished
    before and nothing was run), ``host`` and ``pid``. A finished case is recognised by its
    ``metrics.json`` (same scenario hash) and returned as it is; an unfinished one continues
    from its checkpoint; a failure writes ``error.json`` (keeping the checkpoint).
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {
        "status": "failed", "hash": "", "case_dir": str(case_dir), "error_type": "",
        "error": "", "metrics": {}, "seconds": 0.0, "reused": False,
        "host": socket.gethostname(), "pid": os.getpid(),
    }
    d = Path(case_dir)
    try:
        sc = scenario_from_dict(tomllib.loads(scenario_toml_text))
        h = scenario_hash(sc)
        rec["hash"] = h
        d.mkdir(parents=True, exist_ok=True)
        with _case_lock(d):
            old = read_case_record(d, h)
            if old is not None and old.get("status") == "ok":
                old.update(reused=True, seconds=time.perf_counter() - t0)
                return old
            stamp = d / "scenario.hash"
            if stamp.exists() and stamp.read_text().strip() != h:
                for name in ("checkpoint.npz", "result.nc", "metrics.json", "error.json"):
                    with contextlib.suppress(FileNotFoundError):
                        (d / name).unlink()
            from .results import atomic_write_text, write_stamp

            atomic_write_text(d / "scenario.toml", dump_scenario(sc), encoding="utf-8")
            write_stamp(stamp, h)
            try:
                _simulate(sc, d, h, figures, map_every)
                from .results import read_dataset

                metrics = case_metrics(read_dataset(d / "result.nc"), sc)
            except Exception as exc:  # noqa: BLE001 - recorded, never raised into Dask
                rec.update(error_type=type(exc).__name__, error=str(exc) or repr(exc),
                           seconds=time.perf_counter() - t0,
                           traceback="".join(traceback.format_exception(exc))[-4000:])
                with contextlib.suppress(FileNotFoundError):
                    (d / "metrics.json").unlink()
                _write_json(d / "error.json", rec)
                return rec
            rec.update(status="ok", metrics=metrics, seconds=time.perf_counter() - t0)
            _write_json(d / "metrics.json", rec)
            with contextlib.suppress(FileNotFoundError):
                (d / "error.json").unlink()
            return rec
    except Exception as exc:  # noqa: BLE001 - e.g. unreadable scenario text, unwritable dir
        rec.update(error_type=type(exc).__name__, error=str(exc) or repr(exc),
                   seconds=time.perf_counter() - t0)
        return rec


# --------------------------------------------------------------------------------------------
# the cluster


try:  # pragma: no cover - the import always works with distributed installed
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover
    _WorkerPlugin = object


class PinThreads(_WorkerPlugin):
    """A worker plugin that pins the worker's numerical libraries to one thread.

    It sets :data:`WORKER_ENV` in the worker's environment (for libraries loaded later and for
    child processes) and limits the thread pools already loaded (``threadpoolctl``).
    Variables read when a library loads (OpenBLAS, OpenMP) only take full effect when the
    worker process starts with them: a ``LocalCluster`` from :func:`sweep_client` does; for
    workers started by hand see docs/cluster.md.
    """

    name = "hipwear-pin-threads"

    def setup(self, worker=None) -> None:  # noqa: D401 - the plugin hook
        os.environ.update(WORKER_ENV)
        with contextlib.suppress(Exception):
            import threadpoolctl

            threadpoolctl.threadpool_limits(1)
        # a Ctrl-C of the sweep cancels the running tasks, which this logger reports as
        # warnings, one per task; the worker's other warnings (memory) still show
        logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)


def _register(client) -> None:
    """Register :class:`PinThreads` on ``client``'s workers (and on any that join later)."""
    plugin = PinThreads()
    reg = getattr(client, "register_plugin", None)
    if reg is not None:
        reg(plugin, name=PinThreads.name)
    else:  # pragma: no cover - distributed < 2023.9
        client.register_worker_plugin(plugin, name=PinThreads.name)


#: Seconds to wait for a scheduler given by address (a TCP connect takes milliseconds; a
#: scheduler that is down used to cost the 30 s of distributed's default)
CONNECT_TIMEOUT = 10.0


@contextlib.contextmanager
def sweep_client(scheduler: str | None = None, workers: int = 2,
                 dashboard_address: str | None = ":0", timeout: float | None = None):
    """A Dask client for sweeps: connected to ``scheduler`` (an address such as
    ``tcp://host:8786``), or to a ``LocalCluster`` of ``workers`` processes with one thread
    each and :data:`WORKER_ENV` set, closed on exit. Raises :class:`ConnectionError` when the
    scheduler cannot be reached."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT if timeout is None else timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConnectionError(f"cannot connect to the Dask scheduler at {scheduler!r}: "
                                  f"{exc}") from None
        try:
            _register(client)
            yield client
        finally:
            client.close()
        return
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r}: must be an integer >= 1")
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      env=dict(WORKER_ENV), dashboard_address=dashboard_address) as cluster, \
            Client(cluster) as client:
        _register(client)
        yield client


# --------------------------------------------------------------------------------------------
# running a sweep


@dataclass
class SweepProgress:
    """Counts of a sweep in progress (passed to the progress callback after every event)."""

    total: int
    done: int = 0  # finished ok (run now or before)
    failed: int = 0
    invalid: int = 0
    reused: int = 0  # finished before (skipped)
    running: int = 0  # an estimate: min(pending, worker threads)
    pending: int = 0
    last: dict | None = None

    @property
    def finished(self) -> int:
        return self.done + self.failed + self.invalid


@dataclass(frozen=True, eq=False)
class SweepResult:
    spec: SweepSpec
    cases: list[Case]
    records: list[dict]  # one per case, in case order
    dataset: Any  # xarray.Dataset
    directory: Path
    files: dict[str, Path] = field(default_factory=dict)

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.records)

    @property
    def ran(self) -> int:
        """Cases computed by this call (not reused)."""
        return sum(r["status"] in ("ok", "failed") and not r.get("reused") for r in self.records)

    @property
    def reused(self) -> int:
        return sum(bool(r.get("reused")) for r in self.records)


def _invalid_record(case: Case) -> dict:
    return {"status": "invalid", "hash": "", "case_dir": "", "error_type": "ConfigError",
            "error": case.error or "", "metrics": {}, "seconds": 0.0, "reused": False}


def _pending_record(case: Case, d: Path) -> dict:
    started = (d / "checkpoint.npz").exists()
    why = ("interrupted while it ran (its checkpoint is kept: the next run continues it)"
           if started else "not run (the sweep was interrupted)")
    return {"status": "pending", "hash": case.hash or "", "case_dir": str(d), "error_type": "",
            "error": why, "metrics": {}, "seconds": 0.0, "reused": False}


def _lost_record(h: str, d: Path, exc: BaseException) -> dict:
    return {"status": "failed", "hash": h, "case_dir": str(d), "error_type": type(exc).__name__,
            "error": f"the task was lost: {exc}", "metrics": {}, "seconds": 0.0, "reused": False}


def run_sweep(spec: SweepSpec, out: str | Path, client=None, *, workers: int = 2,
              scheduler: str | None = None, retry_failed: bool = True,
              figures: bool | None = None,
              progress: Callable[[SweepProgress], None] | None = None) -> SweepResult:
    """Run every case of ``spec`` in ``out`` on Dask and gather the results.

    ``client``: an existing :class:`distributed.Client`; otherwise one from
    :func:`sweep_client` (``scheduler`` or a LocalCluster of ``workers``). Finished cases are
    skipped (by scenario hash); failed ones are run again if ``retry_failed``; distinct cases
    with the same scenario run once. ``progress(SweepProgress)`` is called after submission
    and after every finished case (an exception it raises, e.g. ``KeyboardInterrupt``, stops
    the sweep: pending tasks are cancelled and the summary so far is written).
    """
    out = Path(out).resolve()
    figs = spec.figures if figures is None else bool(figures)
    cases = spec.cases()
    by_hash: dict[str, list[Case]] = {}
    for c in cases:
        if c.valid:
            by_hash.setdefault(c.hash, []).append(c)
    records: dict[int, dict] = {c.index: _invalid_record(c) for c in cases if not c.valid}
    prog = SweepProgress(total=len(cases), invalid=len(records))

    def assign(h: str, rec: dict) -> None:
        for c in by_hash[h]:
            records[c.index] = rec
            if rec["status"] == "ok":
                prog.done += 1
                prog.reused += bool(rec.get("reused"))
            else:
                prog.failed += 1
        prog.last = rec

    todo: dict[str, Scenario] = {}
    for h, cs in by_hash.items():
        old = read_case_record(case_directory(out, h), h)
        if old is not None and (old["status"] == "ok" or not retry_failed):
            assign(h, {**old, "reused": True})
        else:
            todo[h] = cs[0].scenario

    base_h = scenario_hash(spec.base)

    def prepare() -> None:  # only once a cluster is there (or nothing needs one)
        (out / "cases").mkdir(parents=True, exist_ok=True)
        (out / "base_scenario.toml").write_text(dump_scenario(spec.base), encoding="utf-8")

    def finish() -> SweepResult:
        recs = [records.get(c.index) or _pending_record(c, case_directory(out, c.hash))
                for c in cases]
        return _write_outputs(spec, cases, recs, out, base_h)

    if not todo:
        prepare()
        if progress is not None:
            progress(prog)
        return finish()

    owns = client is None
    ctx = sweep_client(scheduler, workers) if owns else contextlib.nullcontext(client)
    with ctx as cl:  # a scheduler that cannot be reached raises here, before any file
        prepare()
        if not owns:
            _register(cl)
        nthreads = max(1, sum(cl.nthreads().values()))
        futures = {}
        for h, sc in todo.items():
            fut = cl.submit(run_case, dump_scenario(sc), str(case_directory(out, h)), figs,
                            spec.map_every, key=f"hipwear-case-{h[:12]}-{uuid.uuid4().hex[:8]}",
                            pure=False)
            futures[fut] = h
        prog.pending = len(futures)
        prog.running = min(prog.pending, nthreads)
        try:
            if progress is not None:
                progress(prog)
            from distributed import as_completed

            for fut in as_completed(list(futures)):
                h = futures[fut]
                try:
                    rec = fut.result()
                except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker
                    rec = _lost_record(h, case_directory(out, h), exc)
                    # the worker died with the case: its error is recorded here, as
                    # run_case records its own, so that --keep-failed keeps it too
                    d = case_directory(out, h)
                    with contextlib.suppress(OSError):
                        if not (d / "metrics.json").exists():
                            d.mkdir(parents=True, exist_ok=True)
                            _write_json(d / "error.json", rec)
                fut.release()
                assign(h, rec)
                prog.pending -= 1
                prog.running = min(prog.pending, nthreads)
                if progress is not None:
                    progress(prog)
        except BaseException:
            with contextlib.suppress(Exception):
                cl.cancel(list(futures))
            with contextlib.suppress(Exception):
                finish()
            raise
    return finish()


# --------------------------------------------------------------------------------------------
# gathering


def _label(v: Any) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, Mapping):
        return ", ".join(f"{k}={_label(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_label(x) for x in v) + "]"
    return repr(v)


def _coord_values(vals: Sequence[Any]) -> np.ndarray:
    if all(isinstance(v, bool) for v in vals):
        return np.array(vals, dtype=bool)
    if all(_is_number(v) for v in vals):
        if all(isinstance(v, int) for v in vals):
            return np.array(vals, dtype=np.int64)
        return np.array(vals, dtype=float)
    return np.array([_label(v) for v in vals], dtype=object)


def _flat_row(case: Case, rec: dict) -> dict:
    m = rec.get("metrics") or {}
    row = {"case": case.index}
    for k, v in case.values.items():
        row[k] = v if _is_number(v) or isinstance(v, (bool, str)) else _label(v)
    row.update(status=rec["status"], hash12=(rec.get("hash") or "")[:12],
               reused=bool(rec.get("reused")), seconds=float(rec.get("seconds") or 0.0))
    for name in METRICS:
        v = m.get(name, math.nan)
        row[name] = float(v) if _is_number(v) else math.nan
    row["error_type"] = rec.get("error_type", "")
    row["error"] = rec.get("error", "")
    return row


def summary_csv(cases: Sequence[Case], records: Sequence[dict]) -> str:
    """One CSV row per case: index, parameters, status, hash12, reused, seconds, metrics
    (SI units), error type and message. A metric a case does not have (it did not finish, or
    the metric is not defined for it, e.g. a dry case's film) is an empty cell: no value
    rather than a NaN that reads as a result."""
    rows = [_flat_row(c, r) for c, r in zip(cases, records)]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ((f"{v:.12g}" if math.isfinite(v) else "") if isinstance(v, float)
                        else v) for k, v in r.items()})
    return buf.getvalue()


def sweep_dataset(spec: SweepSpec, cases: Sequence[Case], records: Sequence[dict]):
    """The gathered dataset: every metric of :data:`METRICS` plus ``status``, ``error``,
    ``hash`` and ``case_index``; dimensions = the swept parameters (grid) or ``case`` with the
    parameters as coordinates (zip). Cases that did not finish, and metrics a case does not
    define, hold NaN (the declared missing value)."""
    import xarray as xr

    from . import __version__

    keys = list(spec.parameters)
    if spec.mode == "grid":
        dims = tuple(keys)
        shape = spec.shape
        coords: dict[str, Any] = {k: (k, _coord_values(spec.parameters[k])) for k in keys}
    else:
        dims = ("case",)
        shape = (len(cases),)
        coords = {"case": ("case", np.arange(len(cases)))}
        for k in keys:
            coords[k] = ("case", _coord_values(spec.parameters[k]))
    data: dict[str, Any] = {}
    arrays = {name: np.full(shape, np.nan) for name in METRICS}
    status = np.full(shape, "pending", dtype=object)
    error = np.full(shape, "", dtype=object)
    hashes = np.full(shape, "", dtype=object)
    index = np.zeros(shape, dtype=np.int64)
    for c, r in zip(cases, records):
        at = np.unravel_index(c.index, shape)
        m = r.get("metrics") or {}
        for name in METRICS:
            v = m.get(name)
            if _is_number(v):
                arrays[name][at] = float(v)
        status[at] = r["status"]
        error[at] = (f"{r.get('error_type')}: " if r.get("error_type") else "") + (
            r.get("error") or "")
        hashes[at] = r.get("hash") or ""
        index[at] = c.index
    for name, (units, desc) in METRICS.items():
        # NaN is the declared missing value (CF _FillValue): where ``status`` is not "ok"
        # or the metric is not defined for the case
        data[name] = (dims, arrays[name], {"units": units, "long_name": desc,
                                           "comment": "missing (NaN) where status is not ok "
                                                      "or the metric is not defined"})
    data["status"] = (dims, status, {"long_name": "ok | failed | invalid | pending"})
    data["error"] = (dims, error, {"long_name": "error type and message of a case that did "
                                   "not finish"})
    data["hash"] = (dims, hashes, {"long_name": "scenario hash (SHA-256) of the case"})
    data["case_index"] = (dims, index, {"long_name": "row of summary.csv"})
    from .config import field_unit
    from .results import _utc_now

    for k in keys:
        if k in coords:
            attrs = {"long_name": f"swept scenario parameter {k}"}
            unit = field_unit(k)
            if unit is not None and np.asarray(coords[k][1]).dtype.kind in "iuf":
                attrs["units"] = unit or "1"  # the schema's unit; "1": a count or ratio
            coords[k] = (*coords[k], attrs)
    return xr.Dataset(data, coords=coords, attrs={
        "title": f"hipwear sweep {spec.name}",
        "hipwear_version": __version__,
        "mode": spec.mode,
        "parameters": json.dumps(list(keys)),
        "parameter_values": json.dumps({k: list(v) for k, v in spec.parameters.items()},
                                       default=str),
        "base_scenario": dump_scenario(spec.base),
        "base_scenario_hash": scenario_hash(spec.base),
        "rates": "wear rates are in m3 per cycle",
        "date_created": _utc_now(),
        "n_ok": int(sum(r["status"] == "ok" for r in records)),
        "n_failed": int(sum(r["status"] == "failed" for r in records)),
        "n_invalid": int(sum(r["status"] == "invalid" for r in records)),
    })


def _write_outputs(spec: SweepSpec, cases: list[Case], records: list[dict], out: Path,
                   base_h: str) -> SweepResult:
    from .results import atomic_write_text, write_dataset

    ds = sweep_dataset(spec, cases, records)
    files = {"dataset": write_dataset(ds, out / "sweep.nc")}
    files["summary"] = atomic_write_text(out / "summary.csv", summary_csv(cases, records))
    info = {
        "name": spec.name, "mode": spec.mode, "source": str(spec.source or ""),
        "parameters": {k: list(v) for k, v in spec.parameters.items()},
        "base_scenario_hash": base_h, "n_cases": len(cases),
        "counts": {s: sum(r["status"] == s for r in records) for s in _STATUS},
        "reused": sum(bool(r.get("reused")) for r in records),
        "cases": [{"case": c.index, "status": r["status"], "hash12": (r.get("hash") or "")[:12]}
                  for c, r in zip(cases, records)],
    }
    _write_json(out / "sweep.json", info)
    files["info"] = out / "sweep.json"
    return SweepResult(spec, cases, records, ds, out, files)
