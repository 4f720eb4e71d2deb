"""Design optimisation with Optuna: the cup shape (family and parameters) of least wear.

An optimisation specification is a TOML file::

    [optimize]
    preset = "quick"              # and/or base = "prosim.toml" (relative to this file)
    name = "preworn-cup"          # the Optuna study name (default: the file's stem)
    objective = "total_volume"    # the metric to minimise (see OBJECTIVES)
    direction = "minimize"        # or "maximize"
    cycles = 1_000_000            # numerics.total_cycles of every trial (the cycle count at
                                  # which the objective is taken); default: the base's
    trials = 20                   # total trials of the study (a resumed study runs the rest)
    in_flight = 2                 # trials evaluated at once on the cluster
    sampler = "tpe"               # "tpe" or "random"
    seed = 0
    figures = false               # per-trial figures in its case directory (Figs. 3-7)

    [base]                        # overrides of the base scenario (dotted keys allowed)
    "numerics.n_theta" = 32

    [cup_shape]                   # the cup shape family, a categorical parameter "cup_shape"
    families = ["sphere", "gaussian"]

    [cup_shape.gaussian]          # each family's parameters (Optuna names "gaussian.depth", ...)
    depth = { low = 0.25e-6, high = 3e-6, log = true }     # Eq. 3: d (m)
    sigma_deg = { low = 5.0, high = 30.0 }                  # Eq. 3: sigma
    phi0_deg = { low = 120.0, high = 150.0 }                # Eq. 3: phi_0
    theta0_deg = { low = 75.0, high = 105.0 }               # Eq. 3: theta_0

    [parameters]                  # any other scenario field (dotted keys)
    "bearing.radial_clearance" = { low = 20e-6, high = 40e-6 }
    "wear.roughness" = { choices = [20e-9, 40e-9] }
    "numerics.n_theta" = { low = 16, high = 32, int = true, step = 8 }

A distribution is ``{ low, high }`` (floats; ``log = true`` for log-uniform, ``step`` for a
grid, ``int = true`` for integers) or ``{ choices = [...] }`` (numbers, strings or booleans).
With a single family the ``cup_shape`` choice is left out. A family's parameters not in the
space keep the base's values when the base has that family (e.g. ``phi0_deg`` defaults to the
contact centre, 90° + inclination).

Each trial is one case of :func:`hipwear.sweep.run_case`, in ``DIR/cases/<hash12>/`` (so a
design met twice runs once); trials are asked for and told with Optuna's ask/tell interface,
``in_flight`` at a time, on the same Dask cluster as sweeps. The study lives in
``sqlite:///DIR/optuna.db`` by default (any SQLAlchemy URL): stopping and re-running resumes it
(``load_if_exists``), and trials that were still running when it stopped are evaluated again
(finished cases are read back). One driver per study at a time.

Outputs in ``DIR``: ``best_scenario.toml`` and ``best.json`` (the best design), ``trials.csv``
(the trial history), ``importances.json`` and the figures ``fig_history.png`` and
``fig_importances.png``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import numbers
import re
import textwrap
import uuid
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .config import ConfigError, Scenario, dump_scenario, override_scenario, scenario_hash
from .sweep import (
    METRICS,
    _register,
    _resolve_files,
    _short,
    _spec_section,
    _write_json,
    case_directory,
    load_base,
    read_case_record,
    run_case,
    sweep_client,
)

__all__ = [
    "OBJECTIVES",
    "FAMILIES",
    "FloatDist",
    "IntDist",
    "ChoiceDist",
    "OptimizeSpec",
    "OptimizeProgress",
    "OptimizeResult",
    "load_optimize_spec",
    "optimize_spec_from_dict",
    "run_optimization",
    "default_storage",
    "param_importances",
    "trials_csv",
    "plot_history",
    "plot_importances",
]

#: Metrics that can be the objective (scalars of :func:`hipwear.sweep.case_metrics`).
OBJECTIVES: tuple[str, ...] = (
    "total_volume", "cup_volume", "head_volume", "steady_rate", "running_in_rate",
    "cup_max_depth", "head_max_depth", "transition_cycles",
)
#: Cup shape families that can be searched (a measured map has no parameters to search).
FAMILIES: tuple[str, ...] = ("sphere", "gaussian", "alparabola", "ellipsoid", "conchoid")

_OPT_KEYS = ("base", "preset", "name", "objective", "direction", "cycles", "trials",
             "in_flight", "sampler", "seed", "figures")
_TOP_KEYS = ("optimize", "base", "cup_shape", "parameters")
_SAMPLERS = ("tpe", "random")
#: Fewer completed trials than this: no importances (they would be noise).
MIN_TRIALS_FOR_IMPORTANCE = 4


# --------------------------------------------------------------------------------------------
# the search space


def _num(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class FloatDist:
    low: float
    high: float
    log: bool = False
    step: float | None = None

    def suggest(self, trial, name: str) -> float:
        return trial.suggest_float(name, self.low, self.high, log=self.log, step=self.step)

    def probe(self) -> float:
        if self.log:
            return math.sqrt(self.low * self.high)
        if self.step:
            return self.low + self.step * math.floor((self.high - self.low) / self.step / 2)
        return 0.5 * (self.low + self.high)

    def ends(self) -> tuple[float, ...]:
        """The extreme values a trial can draw (checked before anything runs)."""
        if self.step:
            return (self.low, self.low + self.step * math.floor((self.high - self.low)
                                                                / self.step))
        return (self.low, self.high)


@dataclass(frozen=True)
class IntDist:
    low: int
    high: int
    log: bool = False
    step: int = 1

    def suggest(self, trial, name: str) -> int:
        return trial.suggest_int(name, self.low, self.high, log=self.log, step=self.step)

    def probe(self) -> int:
        return self.low + self.step * ((self.high - self.low) // self.step // 2)

    def ends(self) -> tuple[int, ...]:
        return (self.low, self.low + self.step * ((self.high - self.low) // self.step))


@dataclass(frozen=True)
class ChoiceDist:
    choices: tuple

    def suggest(self, trial, name: str) -> Any:
        return trial.suggest_categorical(name, list(self.choices))

    def probe(self) -> Any:
        return self.choices[0]

    def ends(self) -> tuple:
        return tuple(self.choices)


Dist = FloatDist | IntDist | ChoiceDist


def _dist(spec: Any, name: str, where: str) -> Dist:
    if not isinstance(spec, Mapping):
        raise ConfigError(f"{where}: {name} = {_short(spec)}: must be a table "
                          "{ low = .., high = .. } or { choices = [...] }")
    if "choices" in spec:
        extra = sorted(set(spec) - {"choices"})
        if extra:
            raise ConfigError(f"{where}: {name}.{extra[0]} = {_short(spec[extra[0]])}: unknown "
                              "key; a choice has only 'choices'")
        ch = spec["choices"]
        if not isinstance(ch, list) or not ch:
            raise ConfigError(f"{where}: {name}.choices = {_short(ch)}: must be a non-empty list")
        for i, c in enumerate(ch):
            if not (isinstance(c, (str, bool)) or _num(c)):
                raise ConfigError(f"{where}: {name}.choices[{i}] = {_short(c)}: must be a "
                                  "number, a string or a boolean")
        if len({json.dumps(c) for c in ch}) != len(ch):
            raise ConfigError(f"{where}: {name}.choices = {_short(ch)}: repeated entries")
        return ChoiceDist(tuple(ch))
    allowed = ("low", "high", "log", "step", "int")
    unknown = sorted(set(spec) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: {name}.{unknown[0]} = {_short(spec[unknown[0]])}: unknown "
                          f"key; allowed: {', '.join(allowed)} (or choices)")
    for k in ("low", "high"):
        if k not in spec:
            raise ConfigError(f"{where}: {name}: missing '{k}'; a range is "
                              "{ low = .., high = .. }")
        if not _num(spec[k]):
            raise ConfigError(f"{where}: {name}.{k} = {_short(spec[k])}: must be a finite number")
    low, high = spec["low"], spec["high"]
    log, step, is_int = spec.get("log", False), spec.get("step"), spec.get("int", False)
    for k, v in (("log", log), ("int", is_int)):
        if not isinstance(v, bool):
            raise ConfigError(f"{where}: {name}.{k} = {_short(v)}: must be true or false")
    if not low < high:
        raise ConfigError(f"{where}: {name}.high = {high!r}: must be > low = {low!r}")
    if log and low <= 0:
        raise ConfigError(f"{where}: {name}.low = {low!r}: log = true needs low > 0")
    if step is not None:
        if not _num(step) or step <= 0:
            raise ConfigError(f"{where}: {name}.step = {_short(step)}: must be a number > 0")
        if log:
            raise ConfigError(f"{where}: {name}.step = {step!r}: cannot be combined with "
                              "log = true")
    if is_int:
        for k, v in (("low", low), ("high", high), ("step", step if step is not None else 1)):
            if float(v) != int(v):
                raise ConfigError(f"{where}: {name}.{k} = {v!r}: must be an integer "
                                  "(int = true)")
        return IntDist(int(low), int(high), log, int(step) if step is not None else 1)
    return FloatDist(float(low), float(high), log, float(step) if step is not None else None)


@dataclass(frozen=True, eq=False)
class OptimizeSpec:
    """A validated optimisation: base scenario, objective, and the search space."""

    base: Scenario
    name: str
    objective: str = "total_volume"
    direction: str = "minimize"
    trials: int = 20
    in_flight: int = 2
    sampler: str = "tpe"
    seed: int | None = None
    figures: bool = False
    families: tuple[str, ...] = ()
    family_space: dict[str, dict[str, Dist]] = field(default_factory=dict)
    parameters: dict[str, Dist] = field(default_factory=dict)
    source: Path | None = None
    base_dir: Path | None = None

    # --- the Optuna side ---------------------------------------------------------------------
    def suggest(self, trial) -> dict[str, Any]:
        """Draw a design from ``trial`` (define-by-run): Optuna name -> value."""
        params: dict[str, Any] = {}
        fam = None
        if len(self.families) > 1:
            fam = params["cup_shape"] = trial.suggest_categorical("cup_shape",
                                                                  list(self.families))
        elif self.families:
            fam = self.families[0]
        if fam is not None:
            for k, d in self.family_space.get(fam, {}).items():
                params[f"{fam}.{k}"] = d.suggest(trial, f"{fam}.{k}")
        for k, d in self.parameters.items():
            params[k] = d.suggest(trial, k)
        return params

    def overrides(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The scenario overrides of a design (``params`` as from :meth:`suggest`)."""
        over: dict[str, Any] = {}
        fam = params.get("cup_shape", self.families[0] if len(self.families) == 1 else None)
        if fam is not None:
            shape: dict[str, Any] = {"kind": fam}
            for k in self.family_space.get(fam, {}):
                shape[k] = params[f"{fam}.{k}"]
            over["bearing.cup_shape"] = shape
        for k in self.parameters:
            over[k] = _resolve_files(k, params[k], self.base_dir)
        return over

    def scenario(self, params: Mapping[str, Any]) -> Scenario:
        """The validated scenario of a design (raises :class:`ConfigError`)."""
        return override_scenario(self.base, self.overrides(params))

    def signature(self) -> str:
        """What a stored study must agree with to be resumed: objective, direction, base hash,
        search space."""
        space = {
            "families": list(self.families),
            "family_space": {f: {k: repr(d) for k, d in s.items()}
                             for f, s in self.family_space.items()},
            "parameters": {k: repr(d) for k, d in self.parameters.items()},
        }
        return json.dumps({"objective": self.objective, "direction": self.direction,
                           "base": scenario_hash(self.base), "space": space}, sort_keys=True)


def _where(source) -> str:
    return f"optimize spec '{source}'" if source is not None else "optimize spec"


def _probe_params(spec: OptimizeSpec, fam: str | None) -> dict[str, Any]:
    p: dict[str, Any] = {}
    if len(spec.families) > 1:
        p["cup_shape"] = fam
    if fam is not None:
        for k, d in spec.family_space.get(fam, {}).items():
            p[f"{fam}.{k}"] = d.probe()
    for k, d in spec.parameters.items():
        p[k] = d.probe()
    return p


def optimize_spec_from_dict(data: Mapping[str, Any], base_dir: Path | None = None,
                            source: str | Path | None = None, name: str | None = None
                            ) -> OptimizeSpec:
    """Validate an optimisation specification (a TOML-like mapping); see the module notes."""
    where = _where(source)
    opt = _spec_section(where, data, _TOP_KEYS, "optimize", _OPT_KEYS)
    sname = opt.get("name", name or "hipwear-optimize")
    if not isinstance(sname, str) or not sname.strip() or len(sname) > 200:
        raise ConfigError(f"{where}: optimize.name = {_short(sname)}: must be a non-empty "
                          "string of at most 200 characters")
    objective = opt.get("objective", "total_volume")
    if objective not in OBJECTIVES:
        raise ConfigError(f"{where}: optimize.objective = {_short(objective)}: allowed: "
                          + ", ".join(OBJECTIVES))
    direction = opt.get("direction", "minimize")
    if direction not in ("minimize", "maximize"):
        raise ConfigError(f"{where}: optimize.direction = {_short(direction)}: allowed: "
                          "'minimize', 'maximize'")

    def integer(key: str, default: Any, lo: int, hi: int) -> Any:
        v = opt.get(key, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ConfigError(f"{where}: optimize.{key} = {_short(v)}: must be an integer from "
                              f"{lo} to {hi}")
        return v

    trials = integer("trials", 20, 1, 100_000)
    in_flight = integer("in_flight", 2, 1, 1024)
    seed = integer("seed", None, 0, 2**32 - 1)
    cycles = integer("cycles", None, 1, 10**10)
    sampler = opt.get("sampler", "tpe")
    if sampler not in _SAMPLERS:
        raise ConfigError(f"{where}: optimize.sampler = {_short(sampler)}: allowed: "
                          + ", ".join(repr(s) for s in _SAMPLERS))
    figures = opt.get("figures", False)
    if not isinstance(figures, bool):
        raise ConfigError(f"{where}: optimize.figures = {_short(figures)}: must be true or false")

    families: tuple[str, ...] = ()
    family_space: dict[str, dict[str, Dist]] = {}
    cs = data.get("cup_shape")
    if cs is not None:
        if not isinstance(cs, Mapping):
            raise ConfigError(f"{where}: cup_shape = {_short(cs)}: must be a table ([cup_shape])")
        fams = cs.get("families")
        if fams is None:
            raise ConfigError(f"{where}: cup_shape.families: missing; e.g. "
                              "families = [\"sphere\", \"gaussian\"]")
        if not isinstance(fams, list) or not fams:
            raise ConfigError(f"{where}: cup_shape.families = {_short(fams)}: must be a "
                              "non-empty list of cup shape kinds")
        for i, f in enumerate(fams):
            if f not in FAMILIES:
                raise ConfigError(f"{where}: cup_shape.families[{i}] = {_short(f)}: allowed: "
                                  + ", ".join(repr(x) for x in FAMILIES))
        if len(set(fams)) != len(fams):
            raise ConfigError(f"{where}: cup_shape.families = {_short(fams)}: repeated entries")
        families = tuple(fams)
        for k, v in cs.items():
            if k == "families":
                continue
            if k not in families:
                raise ConfigError(f"{where}: cup_shape.{k} = {_short(v)}: not one of "
                                  f"cup_shape.families ({', '.join(families)}); give a table "
                                  "[cup_shape.<family>] for each family's parameters")
            if not isinstance(v, Mapping):
                raise ConfigError(f"{where}: cup_shape.{k} = {_short(v)}: must be a table of "
                                  "parameter distributions")
            sub = {}
            for pk, pv in v.items():
                if pk == "kind":
                    raise ConfigError(f"{where}: cup_shape.{k}.kind: the family is given by "
                                      "the table's name; remove 'kind'")
                sub[pk] = _dist(pv, f"cup_shape.{k}.{pk}", where)
            family_space[k] = sub
    parameters: dict[str, Dist] = {}
    ps = data.get("parameters")
    if ps is not None:
        if not isinstance(ps, Mapping):
            raise ConfigError(f"{where}: parameters = {_short(ps)}: must be a table")
        flat = _flatten_space(ps)
        for k, v in flat.items():
            if k == "bearing.cup_shape" or k.startswith("bearing.cup_shape."):
                raise ConfigError(f"{where}: parameters.{json.dumps(k)}: search the cup shape "
                                  "with a [cup_shape] table (families and their parameters)")
            parameters[k] = _dist(v, f"parameters.{json.dumps(k)}", where)
    if not (len(families) > 1 or any(family_space.values()) or parameters):
        raise ConfigError(f"{where}: nothing to search: give [cup_shape] families (and "
                          "[cup_shape.<family>] parameters) and/or a [parameters] table")

    base = load_base(opt, data.get("base"), base_dir, where, table="optimize")
    if cycles is not None:
        over = {"numerics.total_cycles": cycles}
        if base.numerics.cycles_per_update > cycles:
            over["numerics.cycles_per_update"] = cycles
        try:
            base = override_scenario(base, over)
        except ConfigError as exc:
            raise ConfigError(f"{where}: optimize.cycles = {cycles!r}: {exc}") from None
    spec = OptimizeSpec(base=base, name=sname.strip(), objective=objective,
                        direction=direction, trials=trials, in_flight=in_flight,
                        sampler=sampler, seed=seed, figures=figures, families=families,
                        family_space=family_space, parameters=parameters,
                        source=Path(source) if source is not None else None,
                        base_dir=base_dir)
    # a design at the middle of the space of every family must be valid: catches misspelt
    # keys and impossible spaces before anything runs
    for fam in (families or (None,)):
        try:
            spec.scenario(_probe_params(spec, fam))
        except ConfigError as exc:
            # the middle of a range lies out of its field's bounds only if an end does too:
            # name the end the user wrote, not a midpoint they never did
            _check_ends(spec, fam, where, only=str(exc))
            what = f"the {fam!r} family at the middle of its space" if fam else \
                "a design at the middle of the space"
            raise ConfigError(f"{where}: {what} is invalid: {exc}") from None
        _check_ends(spec, fam, where)
    return spec


def _check_ends(spec: OptimizeSpec, fam: str | None, where: str,
                only: str | None = None) -> None:
    """Every end of every range (each choice) with the rest of the design at the middle:
    a value that its own field rejects is an error now, not a failed trial later. (A value
    that fails only with the middle of the others, naming another field, may be valid
    elsewhere in the space: it is left to the trials.) ``only``: the error of the middle
    design; just the ranges of the fields it names are checked."""
    space = [(f"{fam}.{k}", f"bearing.cup_shape.{k}", d)
             for k, d in (spec.family_space.get(fam, {}) if fam else {}).items()]
    space += [(k, k, d) for k, d in spec.parameters.items()]
    if only is not None:
        space = [s for s in space if f"{s[1]} =" in only]
    middle = _probe_params(spec, fam)
    for name, field_key, dist in space:
        for i, value in enumerate(dist.ends()):
            try:
                spec.scenario({**middle, name: value})
            except ConfigError as exc:
                if f"{field_key} =" in str(exc):
                    if isinstance(dist, ChoiceDist):
                        raise ConfigError(f"{where}: {name} = {value!r}, a choice of the "
                                          f"search space, is invalid: {exc}") from None
                    if i == 0:
                        end = "low"
                    elif value == dist.high:
                        end = "high"
                    else:  # a stepped range ends on its last step below high
                        end = f"its last step, below high = {dist.high!r}"
                    raise ConfigError(f"{where}: {name} = {value!r}, an end of the range "
                                      f"({end}), is invalid: {exc}") from None


def _flatten_space(ps: Mapping[str, Any]) -> dict[str, Any]:
    # a distribution table (low/high/choices) is a leaf; other tables are dotted-key nesting
    out: dict[str, Any] = {}
    for k, v in ps.items():
        if isinstance(v, Mapping) and v and not (set(v) & {"low", "high", "choices"}):
            for kk, vv in _flatten_space(v).items():
                out[f"{k}.{kk}"] = vv
        else:
            out[str(k)] = v
    return out


def load_optimize_spec(path: str | Path) -> OptimizeSpec:
    """Read and validate an optimisation specification TOML file."""
    from .config import _read_toml

    path = Path(path)
    return optimize_spec_from_dict(_read_toml(path, "optimize spec"),
                                   base_dir=path.parent.resolve(), source=path, name=path.stem)


# --------------------------------------------------------------------------------------------
# running


def default_storage(out: str | Path) -> str:
    """``sqlite:///<out>/optuna.db`` (absolute)."""
    return f"sqlite:///{(Path(out).resolve() / 'optuna.db').as_posix()}"


@dataclass
class OptimizeProgress:
    target: int
    finished: int = 0  # trials complete or failed (including earlier runs)
    complete: int = 0
    failed: int = 0
    running: int = 0
    best_value: float | None = None
    last: dict | None = None


@dataclass(frozen=True, eq=False)
class OptimizeResult:
    spec: OptimizeSpec
    study: Any  # optuna.Study
    storage: str
    directory: Path
    best: dict | None
    importances: dict[str, float]
    importance_note: str
    files: dict[str, Path]
    new_trials: int  # trials told by this call


def _sampler(spec: OptimizeSpec, n_existing: int):
    import optuna

    # a resumed study must not replay the first run's random draws: offset the seed
    seed = None if spec.seed is None else spec.seed + n_existing
    if spec.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    # constant liar: trials in flight count as bad guesses, so parallel asks spread out
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, max(2, spec.trials
                                                                               // 3)),
                                      constant_liar=spec.in_flight > 1)


def _live_trial(study, frozen):
    """A :class:`optuna.trial.Trial` for a stored RUNNING trial (to set attributes and tell)."""
    import optuna

    return optuna.trial.Trial(study, frozen._trial_id)


def _tell_attrs(rec: dict, objective: str) -> dict[str, Any]:
    m = rec.get("metrics") or {}
    attrs = {"status": rec.get("status", ""), "hash12": (rec.get("hash") or "")[:12],
             "error": (f"{rec.get('error_type')}: " if rec.get("error_type") else "")
             + (rec.get("error") or ""), "seconds": float(rec.get("seconds") or 0.0),
             "reused": bool(rec.get("reused"))}
    for k in ("total_volume", "cup_volume", "head_volume", "steady_rate", "running_in_rate",
              "cup_max_depth", "head_max_depth", "h_min"):
        v = m.get(k)
        if isinstance(v, (int, float)) and math.isfinite(v):
            attrs[k] = float(v)
    return attrs


def _signature_change(stored: str, sig: str) -> str:
    """What differs between two :meth:`OptimizeSpec.signature` s, in words ("objective
    ('total_volume', now 'steady_rate')", "base scenario", "search space")."""
    try:
        old, new = json.loads(stored), json.loads(sig)
    except ValueError:
        return "objective, direction, base scenario or search space"
    words = []
    for key, what in (("objective", "objective"), ("direction", "direction")):
        if old.get(key) != new.get(key):
            words.append(f"{what} ({old.get(key)!r}, now {new.get(key)!r})")
    if old.get("base") != new.get("base"):
        words.append("base scenario")
    if old.get("space") != new.get("space"):
        words.append("search space")
    return " and ".join(words) or "objective, direction, base scenario or search space"


def _outputs_study(out: Path) -> str | None:
    """The study whose outputs are in ``out`` (``study.json``, written before the first
    trial; ``best.json`` of a directory made before session 45), or None."""
    for name in ("study.json", "best.json"):
        try:
            return json.loads((out / name).read_text())["study"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return None


def run_optimization(spec: OptimizeSpec, out: str | Path, client=None, *,
                     storage: str | None = None, study_name: str | None = None,
                     trials: int | None = None, in_flight: int | None = None,
                     workers: int = 2, scheduler: str | None = None,
                     progress: Callable[[OptimizeProgress], None] | None = None
                     ) -> OptimizeResult:
    """Run (or resume) the study of ``spec`` to ``trials`` trials in total, evaluating
    ``in_flight`` trials at once on Dask; write the best design, history, importances and
    figures to ``out``. A study stored with another objective, base scenario or space is an
    error (:class:`ConfigError`), as is an ``out`` that holds another study's outputs.
    ``progress`` is called once with the trials of earlier runs and after every told trial;
    an exception it raises stops the run (pending tasks are cancelled; their trials stay
    RUNNING and are evaluated again on the next run). A ``scheduler`` that cannot be reached
    raises :class:`ConnectionError` before anything is written."""
    kw = dict(storage=storage, study_name=study_name, trials=trials, in_flight=in_flight,
              workers=workers, progress=progress)
    if client is None and scheduler and not _nothing_to_run(spec, out, storage, study_name,
                                                            trials):
        with sweep_client(scheduler, workers) as cl:  # registers the worker plugin
            return _run_optimization(spec, out, cl, registered=True, **kw)
    return _run_optimization(spec, out, client, registered=False, **kw)


def _nothing_to_run(spec: OptimizeSpec, out: str | Path, storage: str | None,
                    study_name: str | None, trials: int | None) -> bool:
    """Whether the stored study already has its trials and none left running (then no
    scheduler is needed: the outputs are only written again). Read only: False where the
    default SQLite file does not exist yet or the storage cannot be read."""
    import optuna
    from optuna.trial import TrialState

    if storage is None and not (Path(out) / "optuna.db").exists():
        return False
    try:
        study = optuna.load_study(study_name=study_name or spec.name,
                                  storage=storage or default_storage(out))
        states = [t.state for t in study.get_trials(deepcopy=False)]
    except Exception:  # noqa: BLE001 - no such study, or a storage the run itself reports
        return False
    target = int(trials if trials is not None else spec.trials)
    done = sum(s in (TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED) for s in states)
    return TrialState.RUNNING not in states and done >= target


def _run_optimization(spec: OptimizeSpec, out: str | Path, client, *, registered: bool,
                      storage: str | None, study_name: str | None, trials: int | None,
                      in_flight: int | None, workers: int,
                      progress: Callable[[OptimizeProgress], None] | None) -> OptimizeResult:
    """:func:`run_optimization` with ``client`` (None: a LocalCluster of ``workers`` when
    there is anything to run; ``registered``: its worker plugin is registered)."""
    import optuna
    from optuna.trial import TrialState

    out = Path(out).resolve()
    name = study_name or spec.name
    other = _outputs_study(out)
    if other is not None and other != name:
        # best.json, trials.csv, the figures: one study's outputs per directory
        raise ConfigError(f"{out} holds the outputs of study {other!r}; write study {name!r} "
                          "to another output directory (-o; both may keep their studies in one "
                          "database with --storage)")
    (out / "cases").mkdir(parents=True, exist_ok=True)
    storage = storage or default_storage(out)
    target = int(trials if trials is not None else spec.trials)
    flight = int(in_flight if in_flight is not None else spec.in_flight)
    if target < 1:
        raise ValueError(f"trials = {target!r}: must be >= 1")
    if flight < 1:
        raise ValueError(f"in_flight = {flight!r}: must be >= 1")
    try:
        existing = optuna.load_study(study_name=name, storage=storage)
        n_existing = len(existing.trials)
    except KeyError:
        n_existing = 0
    study = optuna.create_study(study_name=name, storage=storage, load_if_exists=True,
                                direction=spec.direction, sampler=_sampler(spec, n_existing))
    sig = spec.signature()
    stored = study.user_attrs.get("hipwear_signature")
    if stored is None:
        study.set_user_attr("hipwear_signature", sig)
        study.set_user_attr("objective", spec.objective)
        study.set_user_attr("base_scenario", dump_scenario(spec.base))
    elif stored != sig:
        raise ConfigError(
            f"study {name!r} in {storage} was made with another {_signature_change(stored, sig)}"
            "; run it in another output directory (-o), or under another --study-name "
            "with its own -o")
    if study.direction.name.lower() != spec.direction:
        raise ConfigError(f"study {name!r} in {storage} has direction "
                          f"{study.direction.name.lower()!r}, the spec {spec.direction!r}")

    # the directory's study, before any output: another study is refused here (above)
    # (the name only: a storage URL may hold a password)
    _write_json(out / "study.json", {"study": name})

    def done_states():
        return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.FAIL,
                                                        TrialState.PRUNED))

    prog = OptimizeProgress(target=target)
    finished = done_states()
    prog.finished = len(finished)
    prog.complete = sum(t.state == TrialState.COMPLETE for t in finished)
    prog.failed = prog.finished - prog.complete
    with contextlib.suppress(ValueError):
        prog.best_value = float(study.best_value)
    if progress is not None:  # the trials of earlier runs, before any runs now
        progress(prog)
    stale = list(study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)))
    new_told = 0
    pending: dict[Any, tuple[Any, dict]] = {}

    def tell(trial, params: dict, rec: dict | None, error: str | None = None) -> None:
        nonlocal new_told
        if rec is None:
            rec = {"status": "invalid", "error_type": "ConfigError", "error": error or ""}
        attrs = _tell_attrs(rec, spec.objective)
        for k, v in attrs.items():
            trial.set_user_attr(k, v)
        v = (rec.get("metrics") or {}).get(spec.objective)
        if rec.get("status") == "ok" and isinstance(v, (int, float)) and math.isfinite(v):
            study.tell(trial, float(v))
            prog.complete += 1
        else:
            study.tell(trial, state=TrialState.FAIL)
            prog.failed += 1
        prog.finished += 1
        new_told += 1
        with contextlib.suppress(ValueError):
            prog.best_value = float(study.best_value)
        prog.last = {"number": trial.number, "params": params, **attrs}
        prog.running = len(pending)
        if progress is not None:
            progress(prog)

    if not stale and prog.finished >= target:
        ctx = contextlib.nullcontext(None)  # nothing to run: no cluster
    elif client is None:
        ctx = sweep_client(None, workers)
    else:
        ctx = contextlib.nullcontext(client)
    with ctx as cl:
        from distributed import wait

        if cl is not None and cl is client and not registered:
            _register(cl)

        def submit(trial, params: dict) -> None:
            try:
                sc = spec.scenario(params)
            except ConfigError as exc:
                tell(trial, params, None, str(exc))
                return
            except KeyError as exc:  # a trial stopped between ask and its last suggestion
                tell(trial, params, None, f"incomplete design (no value for {exc})")
                return
            h = scenario_hash(sc)
            fut = cl.submit(run_case, dump_scenario(sc), str(case_directory(out, h)),
                            spec.figures, 1, key=f"hipwear-trial-{trial.number}-{h[:12]}-"
                            f"{uuid.uuid4().hex[:6]}", pure=False)
            pending[fut] = (trial, params)

        try:
            while True:
                while len(pending) < flight and (stale or prog.finished + len(pending) < target):
                    if stale:
                        # a trial left running by an interrupted run: evaluate it again (a
                        # finished case is read back from its directory)
                        ft = stale.pop(0)
                        submit(_live_trial(study, ft), dict(ft.params))
                    else:
                        trial = study.ask()
                        submit(trial, spec.suggest(trial))
                prog.running = len(pending)
                if not pending:
                    break
                done, _ = wait(list(pending), return_when="FIRST_COMPLETED")
                for fut in done:
                    trial, params = pending.pop(fut)
                    try:
                        rec = fut.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker
                        rec = {"status": "failed", "error_type": type(exc).__name__,
                               "error": f"the task was lost: {exc}"}
                    fut.release()
                    tell(trial, params, rec)
        except BaseException:
            with contextlib.suppress(Exception):
                cl.cancel(list(pending))
            with contextlib.suppress(Exception):
                _write_outputs(spec, study, storage, out)
            raise
    res = _write_outputs(spec, study, storage, out)
    return OptimizeResult(spec=spec, study=study, storage=storage, directory=out,
                          best=res["best"], importances=res["importances"],
                          importance_note=res["note"], files=res["files"], new_trials=new_told)


# --------------------------------------------------------------------------------------------
# outputs


def param_importances(study) -> tuple[dict[str, float], str]:
    """Parameter importances (:func:`optuna.importance.get_param_importances`) and a note.

    Fewer than :data:`MIN_TRIALS_FOR_IMPORTANCE` completed trials, or objective values that do
    not vary, give ``{}`` and a note saying why; Optuna's own warnings (e.g. too few trials for
    its evaluator) are passed on in the note."""
    import optuna
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(done) < MIN_TRIALS_FOR_IMPORTANCE:
        return {}, (f"too few completed trials ({len(done)}) to estimate parameter importances "
                    f"(at least {MIN_TRIALS_FOR_IMPORTANCE} needed)")
    if len({t.value for t in done}) < 2:
        return {}, "every completed trial has the same objective value: no importances"
    if not any(len(t.params) for t in done):
        return {}, "no parameters"
    notes = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            imp = optuna.importance.get_param_importances(study)
        except ImportError as exc:  # the fANOVA evaluator of older Optuna needs scikit-learn
            ped = getattr(optuna.importance, "PedAnovaImportanceEvaluator", None)
            if ped is None:
                return {}, f"importances unavailable: {exc}"
            imp = optuna.importance.get_param_importances(study, evaluator=ped())
            notes.append("PED-ANOVA evaluator (fANOVA needs scikit-learn)")
        except (ValueError, RuntimeError, ZeroDivisionError) as exc:
            return {}, f"importances unavailable: {exc}"
    few = []
    for w in caught:
        if issubclass(w.category, DeprecationWarning):
            continue
        m = re.match(r"Some regimes for parameter `(.+)` have less than", str(w.message))
        if m:
            few.append(m.group(1))
        else:
            notes.append(str(w.message))
    if few:
        notes.append("few trials in some regimes of " + ", ".join(dict.fromkeys(few))
                     + ": these importances may be inaccurate")
    return {k: float(v) for k, v in imp.items()}, "; ".join(dict.fromkeys(notes))


def trials_csv(study) -> str:
    """The trial history: number, state, value, the parameters (``param.<name>``), the
    status/error/hash of the case, its key metrics and the times."""
    trials = study.get_trials(deepcopy=False)
    pnames: list[str] = []
    anames: list[str] = []
    for t in trials:
        for k in t.params:
            if k not in pnames:
                pnames.append(k)
        for k in t.user_attrs:
            if k not in anames:
                anames.append(k)
    head = ["number", "state", "value"] + [f"param.{k}" for k in pnames] + anames + [
        "datetime_start", "datetime_complete", "duration_s"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for t in trials:
        dur = (t.datetime_complete - t.datetime_start).total_seconds() if (
            t.datetime_complete and t.datetime_start) else ""
        row = [t.number, t.state.name, "" if t.value is None else f"{t.value:.12g}"]
        row += [_fmt(t.params.get(k, "")) for k in pnames]
        row += [_fmt(t.user_attrs.get(k, "")) for k in anames]
        row += [t.datetime_start.isoformat() if t.datetime_start else "",
                t.datetime_complete.isoformat() if t.datetime_complete else "",
                f"{dur:.3f}" if dur != "" else ""]
        w.writerow(row)
    return buf.getvalue()


def _fmt(v: Any) -> Any:
    return f"{v:.12g}" if isinstance(v, float) else v


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_history(study, objective: str, path: str | Path) -> Path:
    """Objective per trial (completed trials as dots, failed ones as crosses at the bottom)
    and the best so far."""
    from optuna.trial import TrialState

    plt = _mpl()
    units = METRICS.get(objective, ("", ""))[0]
    display = {"m3": (1e9, "mm³"), "m3/cycle": (1e15, "mm³/Mc"), "m": (1e6, "µm")}
    scale, label = display.get(units, (1, units))
    trials = study.get_trials(deepcopy=False)
    comp = [t for t in trials if t.state == TrialState.COMPLETE]
    fig, ax = plt.subplots(figsize=(7.0, 4.0), constrained_layout=True)
    if comp:
        x = [t.number for t in comp]
        y = [t.value * scale for t in comp]
        ax.plot(x, y, "o", ms=5, label="trial")
        maximize = study.direction.name == "MAXIMIZE"
        best, run = [], None
        for v in y:
            run = v if run is None else (max(run, v) if maximize else min(run, v))
            best.append(run)
        ax.step(x, best, where="post", color="k", lw=1.5, label="best so far")
        failed = [t.number for t in trials if t.state == TrialState.FAIL]
        if failed:
            ax.plot(failed, [min(y)] * len(failed), "x", color="r", label="failed")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no completed trials yet", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_xlabel("trial")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_ylabel(f"{objective} ({label})" if label and label != "1" else objective)
    ax.grid(alpha=0.3)
    ax.set_title(f"optimisation history: {study.study_name}")
    return _save(fig, path)


def plot_importances(importances: Mapping[str, float], note: str, path: str | Path) -> Path:
    """A horizontal bar chart of the parameter importances (or the reason there are none)."""
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(7.0, 0.6 + 0.45 * max(3, len(importances))),
                           constrained_layout=True)
    if importances:
        items = sorted(importances.items(), key=lambda kv: kv[1])
        ax.barh([k for k, _ in items], [v for _, v in items], color="tab:blue")
        ax.set_xlabel("importance (normalised to sum 1)")
        ax.set_xlim(0, 1)
        ax.grid(alpha=0.3, axis="x")
    else:
        ax.set_axis_off()
    title = "parameter importances"
    if note:
        title += "\n" + "\n".join(textwrap.wrap(note, 100)[:4])
    ax.set_title(title, fontsize=8)
    return _save(fig, path)


def _save(fig, path) -> Path:
    plt = _mpl()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _write_outputs(spec: OptimizeSpec, study, storage: str, out: Path) -> dict:
    from optuna.trial import TrialState

    files: dict[str, Path] = {}
    best = None
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if done:
        bt = study.best_trial
        sc = spec.scenario(bt.params)
        h = scenario_hash(sc)
        rec = read_case_record(case_directory(out, h), h) or {}
        best = {
            "study": study.study_name, "storage": storage, "objective": spec.objective,
            "direction": spec.direction, "value": float(bt.value), "trial": bt.number,
            "params": dict(bt.params), "scenario_hash": h,
            "case_dir": str(case_directory(out, h)),
            "metrics": rec.get("metrics", {}),
            "n_trials": len(study.trials), "n_complete": len(done),
        }
        p = out / "best_scenario.toml"
        p.write_text(f"# best design of study {study.study_name!r} (trial {bt.number}): "
                     f"{spec.objective} = {bt.value:.6g}\n" + dump_scenario(sc),
                     encoding="utf-8")
        files["best_scenario"] = p
        _write_json(out / "best.json", best)
        files["best"] = out / "best.json"
    p = out / "trials.csv"
    p.write_text(trials_csv(study))
    files["trials"] = p
    imp, note = param_importances(study)
    _write_json(out / "importances.json", {"importances": imp, "note": note,
                                           "n_complete": len(done)})
    files["importances"] = out / "importances.json"
    files["fig_history"] = plot_history(study, spec.objective, out / "fig_history.png")
    files["fig_importances"] = plot_importances(imp, note, out / "fig_importances.png")
    return {"best": best, "importances": imp, "note": note, "files": files}
