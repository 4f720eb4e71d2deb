"""Named studies: the pre-worn cup comparison of the reference paper, and its extensions.

The pre-worn study (DESIGN §3.9, §4):

1. run the spherical joint to the total cycles;
2. fit the rotational Gaussian of Eq. 3 to the total worn geometry in the cup frame (cup wear
   plus the head's wear seen by the cup mesh, averaged over the gait cycle);
3. run a fresh joint whose cup has that departure (the head stays spherical);
4. optionally run other cup shapes (the scenario's own non-spherical ``cup_shape``) and the dry
   Archard baseline on the spherical joint;
5. compare: running-in and steady wear rates, transition, total wear, maximum depths, film.

Each run lives in its own sub-directory with its own checkpoint, so a stopped study resumes:
runs that finished (same scenario hash) are read back, not recomputed.
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Scenario, save_scenario, scenario_from_dict, scenario_hash
from .fitting import GaussianFit, fit_gaussian
from .lubrication.ehl import ConvergenceError

__all__ = ["RunOutcome", "run_metrics", "execute_run", "preworn_study", "convergence_study",
           "PAPER_VALUES"]

#: What the reference paper reports (DESIGN §4), SI units; rates in m³ per cycle.
PAPER_VALUES = {
    "spherical": {
        "running_in_rate": (0.08e-9 / 1e6, 0.2e-9 / 1e6),
        "steady_rate": 0.05e-9 / 1e6,
        "transition_cycles": 0.75e6,
        "cup_max_depth": 1.04e-6,
        "head_max_depth": 0.88e-6,
        "cup_to_head_volume": 1.10,
        "contact_phi_deg": 135.0,
        "h_min_peaks": 20e-9,
    },
    "preworn": {
        "running_in_rate": 0.05e-9 / 1e6,
        "steady_rate": 0.03e-9 / 1e6,
        "transition_cycles": 0.25e6,
        "cup_max_depth": 0.51e-6,
        "head_max_depth": 0.27e-6,
    },
    "fit": {"depth": 1.25e-6, "sigma_deg": 15.0},
    "reductions": {"total": 0.50, "steady": 0.40},
    "simulator": {"running_in_rate": 0.35e-9 / 1e6, "steady_rate": 0.17e-9 / 1e6,
                  "reference": "Al-Hajjar et al. 2013 (the paper's Table 2)"},
}


@dataclass(frozen=True, eq=False)
class RunOutcome:
    label: str
    scenario: Scenario
    directory: Path
    dataset: object  # xarray.Dataset
    metrics: dict


def _rates(ds):
    end = ds["cycles"].values.astype(float)
    start = end - ds["update_cycles"].values
    return 0.5 * (start + end), end, ds["total_rate"].values.astype(float)


def run_metrics(ds, inclination_deg: float) -> dict:
    """The study's numbers of one run (SI units; rates in m³ per cycle).

    * running-in rate: the total (cup + head) wear rate of the first update;
    * steady rate: the mean rate over the last quarter of the updates;
    * transition: the end of the first update after which every rate stays within 15 % of
      the steady rate;
    * steady-window change: how much the rate changes across that last quarter, (last −
      first) / steady rate (a rate still falling at the end is not steady: the report says
      so beyond ±5 %);
    * contact centre: the wear-weighted mean (θ, φ) of the cup's wear.
    """
    mid, end, rate = _rates(ds)
    n = len(rate)
    tail = max(1, n // 4)
    steady = float(np.mean(rate[-tail:]))
    within = np.abs(rate - steady) <= 0.15 * steady
    k = n - 1
    while k > 0 and within[k - 1]:
        k -= 1
    transition = float(end[k - 1]) if k > 0 else 0.0
    cup = ds["cup_depth"].values[-1]
    th, ph = np.meshgrid(ds["theta"].values, ds["phi"].values, indexing="ij")
    wsum = max(float(cup.sum()), 1e-300)
    out = {
        "total_cycles": float(end[-1]),
        "running_in_rate": float(rate[0]),
        "steady_rate": steady,
        "steady_window_change": (float(rate[-1] - rate[-tail]) / steady if steady > 0
                                 else 0.0),
        "transition_cycles": transition,
        "total_volume": float(ds["total_volume"].values[-1]),
        "cup_volume": float(ds["cup_volume"].values[-1]),
        "head_volume": float(ds["head_volume"].values[-1]),
        "cup_max_depth": float(ds["cup_max_depth"].values[-1]),
        "head_max_depth": float(ds["head_max_depth"].values[-1]),
        "contact_theta_deg": float(np.degrees(np.sum(th * cup) / wsum)),
        "contact_phi_deg": float(np.degrees(np.sum(ph * cup) / wsum)),
        "inclination_deg": float(inclination_deg),
    }
    hv = out["head_volume"]
    out["cup_to_head_volume"] = out["cup_volume"] / hv if hv > 0 else math.inf
    if "last_cycle_peak_film" in ds:
        films = ds["last_cycle_peak_film"].values
        out["h_min_peaks_last_cycle"] = [float(f.min()) for f in films]
        out["peak_times"] = [float(ds["step_time"].values[int(k)])
                             for k in ds["last_cycle_peak_step"].values]
    if "first_cycle_peak_film" in ds:
        out["h_min_peaks_first_cycle"] = [float(f.min())
                                          for f in ds["first_cycle_peak_film"].values]
    return out


def execute_run(scenario: Scenario, directory: Path, label: str,
                runner: Callable[[Scenario, Path], None]) -> RunOutcome:
    """Run ``scenario`` in ``directory`` (or read it back if it finished there before)."""
    from .results import read_dataset, write_stamp

    directory.mkdir(parents=True, exist_ok=True)
    done = directory / "result.nc"
    stamp = directory / "scenario.hash"
    h = scenario_hash(scenario)
    if not (done.exists() and stamp.exists() and stamp.read_text().strip() == h):
        if stamp.exists() and stamp.read_text().strip() != h:
            for name in ("checkpoint.npz", "result.nc"):
                if (directory / name).exists():
                    (directory / name).unlink()
        save_scenario(scenario, directory / "scenario.toml")
        write_stamp(stamp, h)
        runner(scenario, directory)
    ds = read_dataset(done)
    return RunOutcome(label, scenario, directory, ds,
                      run_metrics(ds, scenario.bearing.inclination_deg))


def _with_shape(scenario: Scenario, shape: dict, name: str) -> Scenario:
    import tomllib

    from .config import dump_scenario

    data = tomllib.loads(dump_scenario(scenario))
    data["bearing"]["cup_shape"] = shape
    data["name"] = name
    return scenario_from_dict(data)


def _with_mode(scenario: Scenario, mode: str, name: str) -> Scenario:
    import tomllib

    from .config import dump_scenario

    data = tomllib.loads(dump_scenario(scenario))
    data["wear"]["mode"] = mode
    data["name"] = name
    return scenario_from_dict(data)


def total_worn_geometry(model, w_cup: np.ndarray, w_head: np.ndarray) -> np.ndarray:
    """Cup wear plus the head wear seen by the cup mesh, averaged over the gait cycle (m)."""
    from .wear import CupSampler

    sampler = CupSampler.build(model.grid, model.head, np.asarray(model.samples.rotation))
    return w_cup + sampler.seen(w_head).mean(axis=0)


def preworn_study(base: Scenario, out: Path, runner: Callable[[Scenario, Path], None],
                  with_dry: bool = True, log: Callable[[str], None] = print) -> dict:
    """The pre-worn comparison (DESIGN §3.9). Returns the summary (also ``summary.json``)."""
    from .model import build_model

    out.mkdir(parents=True, exist_ok=True)
    base_shape = base.bearing.cup_shape
    spherical = _with_shape(base, {"kind": "sphere"}, "spherical")
    log("1/3 spherical joint")
    sph = execute_run(spherical, out / "spherical", "spherical", runner)
    model = build_model(spherical)
    w_cup = sph.dataset["cup_depth"].values[-1]
    w_head = sph.dataset["head_depth"].values[-1]
    worn = total_worn_geometry(model, w_cup, w_head)
    fit: GaussianFit = fit_gaussian(model.grid, worn)
    (out / "fit.json").write_text(json.dumps(fit.to_dict(), indent=1))
    log(f"   fitted d = {fit.depth * 1e6:.3f} µm, σ = {fit.sigma_deg:.2f}°, "
        f"centre (θ, φ) = ({fit.theta0_deg:.1f}°, {fit.phi0_deg:.1f}°), R² = {fit.r_squared:.3f}")
    preworn = _with_shape(base, {"kind": "gaussian", "depth": fit.depth,
                                 "sigma_deg": fit.sigma_deg, "theta0_deg": fit.theta0_deg,
                                 "phi0_deg": fit.phi0_deg}, "pre-worn")
    log("2/3 pre-worn cup (fitted Gaussian, spherical head)")
    pre = execute_run(preworn, out / "preworn", "pre-worn", runner)
    runs = [sph, pre]
    if base_shape.kind not in ("sphere", "gaussian"):
        log(f"   + the configured cup shape: {base_shape.kind}")
        runs.append(execute_run(_with_shape(base, base_shape.model_dump(), base_shape.kind),
                                out / base_shape.kind, base_shape.kind, runner))
    failures = {}
    if with_dry:
        log("3/3 dry-contact Archard baseline (spherical)")
        try:
            runs.append(execute_run(_with_mode(spherical, "dry", "dry Archard"), out / "dry",
                                    "dry Archard", runner))
        except ConvergenceError as exc:  # the baseline is a contrast: report, do not abort
            failures["dry"] = str(exc)
            log(f"   the dry baseline failed and is left out: {str(exc)[:300]}")
    m_s, m_p = sph.metrics, pre.metrics
    summary = {
        "units": "SI (m, m^3, m^3 per cycle, s); angles in degrees where the key says _deg",
        "notes": {
            "fit": "sigma, theta0, phi0 and their _stderr in radians; depth in m",
            "rates": "cup + head wear volume per cycle (m^3); running-in: the first update's; "
                     "steady: the mean over the last quarter of the updates; transition: the "
                     "end of the first update after which every rate stays within 15 % of "
                     "the steady rate (cycles); steady_window_change: (last - first rate of "
                     "that quarter) / steady",
            "reductions": "fractions (0-1) by which the pre-worn cup lowers each quantity",
            "preworn_loses_running_in": "the pre-worn running-in rate is at most 1.25 x its "
                                        "steady rate",
            "wear_coefficient_times_total_cycles": "m^2/N (k_w in m^3/(N m) times cycles)",
            "paper": "the paper's values (DESIGN §4); a [low, high] pair is a range read off "
                     "its figures",
            "runs": "keyed by the run's directory under the study; label: its name in the "
                    "figures and the report",
            "scenario_hash": "SHA-256 of the base scenario the study was given",
        },
        "scenario_hash": scenario_hash(base),
        "wear_coefficient_times_total_cycles": base.wear.wear_coefficient
        * base.numerics.total_cycles,
        "fit": fit.to_dict(),
        # keyed by the run's directory (spherical, preworn, dry, ...), as the paper block is
        "runs": {r.directory.name: {"label": r.label, **r.metrics} for r in runs},
        "reductions": {
            "total": 1.0 - m_p["total_volume"] / m_s["total_volume"],
            "steady": 1.0 - m_p["steady_rate"] / m_s["steady_rate"],
            "running_in": 1.0 - m_p["running_in_rate"] / m_s["running_in_rate"],
        },
        "preworn_loses_running_in": bool(
            m_p["running_in_rate"] <= 1.25 * m_p["steady_rate"]),
        "paper": PAPER_VALUES,
        "failed_runs": failures,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    return {"summary": summary, "runs": runs, "fit": fit, "worn": worn, "model": model}


def convergence_study(base: Scenario, out: Path, runner: Callable[[Scenario, Path], None],
                      grids=(), steps=(), update_cycles=(),
                      log: Callable[[str], None] = print) -> list[dict]:
    """Vary one numerical parameter at a time from ``base`` (mesh nodes per direction, steps
    per cycle, cycles per update) and report the total wear volume at the total cycles of
    each run, with the relative change to the next finer value (issue 4, item 7).

    Returns rows ``{parameter, value, total_volume, cup_volume, head_volume,
    change_to_finer}``; also written to ``convergence.json`` and ``convergence.csv``."""
    from .config import ConfigError, override_scenario

    plan = [("grid", v, {"numerics.n_theta": v, "numerics.n_phi": v}) for v in grids]
    plan += [("steps_per_cycle", v, {"numerics.steps_per_cycle": v}) for v in steps]
    plan += [("cycles_per_update", v, {"numerics.cycles_per_update": v})
             for v in update_cycles]
    # every scenario of the plan is validated before the first run (ConfigError otherwise)
    cases = []
    for name, value, over in plan:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ConfigError(f"convergence {name} = {value!r}: must be an integer")
        try:
            cases.append((name, int(value), override_scenario(base, over)))
        except ConfigError as exc:
            raise ConfigError(f"convergence {name} = {value!r}: {exc}") from None
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, value, sc in cases:
        log(f"{name} = {value}")
        res = execute_run(sc, out / f"{name}_{value}", f"{name}={value}", runner)
        m = res.metrics
        rows.append({"parameter": name, "value": value, "total_volume": m["total_volume"],
                     "cup_volume": m["cup_volume"], "head_volume": m["head_volume"],
                     "steady_rate": m["steady_rate"]})
    finer_first = {"grid": True, "steps_per_cycle": True, "cycles_per_update": False}
    for name in {r["parameter"] for r in rows}:
        group = [r for r in rows if r["parameter"] == name]
        group.sort(key=lambda r: r["value"], reverse=not finer_first[name])
        # ordered coarse → fine; change relative to the next finer value
        for a, b in zip(group, group[1:]):
            a["change_to_finer"] = abs(a["total_volume"] - b["total_volume"]) / b["total_volume"]
        group[-1]["change_to_finer"] = None
    (out / "convergence.json").write_text(json.dumps(rows, indent=1))
    lines = ["parameter,value,total_volume_m3,cup_volume_m3,head_volume_m3,"
             "steady_rate_m3_per_cycle,change_to_finer"]
    for r in rows:
        ch = "" if r["change_to_finer"] is None else f"{r['change_to_finer']:.4g}"
        lines.append(f"{r['parameter']},{r['value']},{r['total_volume']:.6g},"
                     f"{r['cup_volume']:.6g},{r['head_volume']:.6g},{r['steady_rate']:.6g},{ch}")
    (out / "convergence.csv").write_text("\n".join(lines) + "\n")
    return rows
