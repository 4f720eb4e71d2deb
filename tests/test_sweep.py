"""Sweeps and optimisation on Dask: spec validation, a real two-worker LocalCluster, equality
with serial runs, failures kept per case, resume after an interruption, an Optuna study that
is stored, reloaded and continued."""

import csv
import io
import json
import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from hipwear.config import ConfigError, dump_scenario, load_scenario, scenario_hash
from hipwear.sweep import (
    METRICS,
    load_sweep_spec,
    read_case_record,
    run_case,
    run_sweep,
    sweep_client,
    sweep_dataset,
    sweep_spec_from_dict,
)

ROOT = Path(__file__).resolve().parents[1]

# a tiny wear run: 16 x 16 mesh, 8 steps per cycle, 2 wear updates (about 1.5 s on one core)
TINY = {
    "numerics.n_theta": 16,
    "numerics.n_phi": 16,
    "numerics.steps_per_cycle": 8,
    # 500 000 cycles an update wear ≈ 25 µm at 16², the radial clearance (UpdateTooDeepError)
    "numerics.cycles_per_update": 250_000,
    "numerics.total_cycles": 500_000,
}


def _spec(parameters, mode="grid", **sweep):
    return {"sweep": {"preset": "quick", "mode": mode, **sweep}, "base": dict(TINY),
            "parameters": parameters}


def _csv_rows(path):
    return list(csv.DictReader(io.StringIO(Path(path).read_text())))


# --------------------------------------------------------------------------------------------
# the specification (no cluster)


def test_grid_zip_and_ranges_expand_in_order(tmp_path):
    spec = sweep_spec_from_dict(_spec({
        "bearing.radial_clearance": [20e-6, 30e-6],
        "bearing.inclination_deg": {"start": 40.0, "stop": 50.0, "num": 3},
    }))
    assert spec.shape == (2, 3) and spec.n_cases == 6
    cases = spec.cases()
    # row-major: the first parameter varies slowest
    got = [(c.values["bearing.radial_clearance"], c.values["bearing.inclination_deg"])
           for c in cases]
    assert got == [(20e-6, 40.0), (20e-6, 45.0), (20e-6, 50.0),
                   (30e-6, 40.0), (30e-6, 45.0), (30e-6, 50.0)]
    for c in cases:
        assert c.valid and c.scenario.bearing.radial_clearance == c.values[
            "bearing.radial_clearance"]
        assert c.scenario.bearing.inclination_deg == c.values["bearing.inclination_deg"]
        assert c.scenario.numerics.n_theta == 16  # the [base] overrides
    assert len({c.hash for c in cases}) == 6 and all(len(c.key) == 12 for c in cases)

    # zip; integer and log ranges; { values = [...] }; unquoted dotted keys (nested tables)
    text = """
[sweep]
preset = "quick"
mode = "zip"
[parameters]
numerics.n_theta = { start = 16, stop = 32, num = 3 }
"wear.wear_coefficient" = { start = 1e-17, stop = 4e-17, num = 3, log = true }
"wear.roughness" = { values = [20e-9, 30e-9, 40e-9] }
"""
    z = sweep_spec_from_dict(tomllib.loads(text))
    assert z.shape == (3,)
    assert z.parameters["numerics.n_theta"] == (16, 24, 32)
    assert all(isinstance(v, int) for v in z.parameters["numerics.n_theta"])
    # geometric spacing: 1, 2, 4 x 1e-17 (to rounding of numpy.geomspace)
    assert np.allclose(z.parameters["wear.wear_coefficient"], [1e-17, 2e-17, 4e-17],
                       rtol=1e-12, atol=0)
    c = z.cases()[1]
    assert (c.scenario.numerics.n_theta, c.scenario.wear.roughness) == (24, 30e-9)


def test_base_file_relative_to_the_spec_with_preset(tmp_path):
    (tmp_path / "base.toml").write_text('name = "b"\n[bearing]\ninclination_deg = 40.0\n')
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('[sweep]\nbase = "base.toml"\npreset = "quick"\n'
                         '[parameters]\n"wear.roughness" = [30e-9, 40e-9]\n')
    spec = load_sweep_spec(spec_file)
    assert spec.name == "s"
    assert spec.base.name == "b" and spec.base.bearing.inclination_deg == 40.0
    assert spec.base.numerics.n_theta == 48  # the quick preset under the file
    assert spec.base == load_scenario(tmp_path / "base.toml", preset="quick")


@pytest.mark.parametrize("data, expected", [
    ({"sweep": {"mdoe": "grid"}, "parameters": {"wear.roughness": [1e-8]}},
     ["sweep.mdoe", "did you mean 'mode'"]),
    ({"sweep": {"mode": "cartesian"}, "parameters": {"wear.roughness": [1e-8]}},
     ["sweep.mode = 'cartesian'", "'grid'", "'zip'"]),
    ({"sweep": {}}, ["parameters: missing"]),
    ({"parameters": {"wear.roughness": 3e-8}}, ['parameters."wear.roughness" = 3e-08',
                                                "must be a list"]),
    ({"parameters": {"wear.roughness": []}}, ['parameters."wear.roughness"', "at least one"]),
    ({"parameters": {"wear.roughness": [1e-8, 2e-8, 1e-8]}},
     ['parameters."wear.roughness"[2]', "repeats entry [0]"]),
    ({"parameters": {"wear.roughness": {"start": 1e-8, "stop": 2e-8}}},
     ['parameters."wear.roughness"', "missing 'num'"]),
    ({"parameters": {"wear.roughness": {"start": 1e-8, "stop": 2e-8, "num": 2, "step": 1}}},
     ['parameters."wear.roughness".step', "unknown key"]),
    ({"parameters": {"wear.roughness": {"start": -1e-8, "stop": 2e-8, "num": 2, "log": True}}},
     ['parameters."wear.roughness"', "log = true needs start > 0"]),
    ({"sweep": {"mode": "zip"}, "parameters": {"wear.roughness": [1e-8, 2e-8],
                                               "bearing.inclination_deg": [40.0]}},
     ["mode = 'zip'", '"wear.roughness": 2', '"bearing.inclination_deg": 1']),
    ({"parameters": {"bearing.radial_clearence": [2e-5, 3e-5]}},
     ["every case is invalid", "bearing.radial_clearence", "did you mean 'radial_clearance'"]),
    ({"sweep": {"preset": "fast"}, "parameters": {"wear.roughness": [1e-8]}},
     ["sweep.preset = 'fast'", "'quick'"]),
    ({"sweep": {"base": "nowhere.toml"}, "parameters": {"wear.roughness": [1e-8]}},
     ["the base scenario", "nowhere.toml", "not found"]),
    ({"base": {"numerics.n_theta": 3}, "parameters": {"wear.roughness": [1e-8]}},
     ["the base scenario", "numerics.n_theta = 3", ">= 8"]),
    ({"cases": [], "parameters": {"wear.roughness": [1e-8]}},
     ["cases = []", "unknown key at the top level"]),
])
def test_spec_errors_name_the_key(tmp_path, data, expected):
    with pytest.raises(ConfigError) as err:
        sweep_spec_from_dict(data, base_dir=tmp_path, source="s.toml")
    msg = str(err.value)
    assert msg.startswith("sweep spec 's.toml'")
    for part in expected:
        assert part in msg, msg
    assert "Traceback" not in msg and "pydantic" not in msg


def test_invalid_combination_is_reported_per_case():
    spec = sweep_spec_from_dict(_spec({"bearing.radial_clearance": [25e-6, 1e-8]}))
    ok, bad = spec.cases()
    assert ok.valid and ok.error is None
    # the boundary film (20 nm) must be thinner than the clearance: only this case is invalid
    assert not bad.valid and bad.hash is None
    assert "wear.boundary_film" in bad.error and "radial clearance 1e-08" in bad.error


def test_parameters_that_overlap_are_an_error_not_a_silent_choice():
    # clearance and cup radius are one quantity: a file may give only one, and so may a sweep
    with pytest.raises(ConfigError, match="(?s)every case is invalid.*not both"):
        sweep_spec_from_dict(_spec({"bearing.radial_clearance": [20e-6, 25e-6],
                                    "bearing.cup_radius": [0.0182, 0.0183]}))
    # a section given a value beside a key inside it would reset the section's base values
    with pytest.raises(ConfigError, match="one sets 'numerics' as a whole"):
        sweep_spec_from_dict(_spec({"numerics": [1, 2], "numerics.max_cycles": [5]}))


def test_a_case_whose_load_the_cup_cannot_carry_is_invalid():
    # checked with the spec (hipwear.model.check_loads), not found by a failing run
    cases = sweep_spec_from_dict(_spec({"bearing.inclination_deg": [45.0, 90.0]})).cases()
    assert [c.valid for c in cases] == [True, False]
    assert "along its rim" in cases[1].error


def test_optimize_spec_checks_every_end_of_its_ranges():
    from hipwear.optimize import optimize_spec_from_dict

    def spec(gaussian=None, parameters=None):
        data = {"optimize": {"preset": "quick", "trials": 4}, "base": dict(TINY),
                "cup_shape": {"families": ["gaussian"],
                              "gaussian": gaussian or {"depth": {"low": 1e-6, "high": 2e-6}}}}
        if parameters:
            data["parameters"] = parameters
        return optimize_spec_from_dict(data, source="o.toml")

    assert spec().family_space["gaussian"]["depth"].ends() == (1e-6, 2e-6)
    # the middle (1e-6) is valid; the low end is not
    with pytest.raises(ConfigError, match=r"gaussian.depth = -1e-06, an end of the range"):
        spec({"depth": {"low": -1e-6, "high": 3e-6}})
    with pytest.raises(ConfigError, match=r"bearing.radial_clearance = -2e-05.*"
                                          r"bearing.radial_clearance = -2e-05: a finite"):
        spec(parameters={"bearing.radial_clearance": {"low": -20e-6, "high": 40e-6}})
    with pytest.raises(ConfigError, match=r"wear.roughness = 'x', a choice"):
        spec(parameters={"wear.roughness": {"choices": [20e-9, "x"]}})
    # a middle out of bounds too: the end the spec wrote is named, not the midpoint
    with pytest.raises(ConfigError, match=r"bearing.radial_clearance = -3e-05, an end of the "
                                          r"range \(low\)"):
        spec(parameters={"bearing.radial_clearance": {"low": -30e-6, "high": 20e-6}})
    with pytest.raises(ConfigError, match=r"bearing.radial_clearance = 0.005, an end of the "
                                          r"range \(high\)"):
        spec(parameters={"bearing.radial_clearance": {"low": 20e-6, "high": 5e-3}})
    # a stepped range ends on its last step: named with the high the spec wrote
    with pytest.raises(ConfigError, match=r"radial_clearance = 0.00402, an end of the range "
                                          r"\(its last step, below high = 0.005\)"):
        spec(parameters={"bearing.radial_clearance": {"low": 20e-6, "high": 5e-3,
                                                      "step": 1e-3}})


def test_gathering_synthetic_records_with_table_values():
    spec = sweep_spec_from_dict(_spec({"bearing.cup_shape": [
        {"kind": "sphere"}, {"kind": "gaussian", "depth": 1e-6, "sigma_deg": 15.0}]},
        mode="zip"))
    cases = spec.cases()
    recs = [{"status": "ok", "hash": cases[0].hash, "metrics": {"total_volume": 2.5e-9}},
            {"status": "failed", "hash": cases[1].hash, "error_type": "ConvergenceError",
             "error": "no convergence", "metrics": {}}]
    ds = sweep_dataset(spec, cases, recs)
    assert ds["total_volume"].dims == ("case",)
    assert list(ds["bearing.cup_shape"].values) == ["kind=sphere",
                                                    "kind=gaussian, depth=1e-06, sigma_deg=15.0"]
    assert ds["total_volume"].values[0] == 2.5e-9 and math.isnan(ds["total_volume"].values[1])
    assert list(ds["status"].values) == ["ok", "failed"]
    assert ds["error"].values[1] == "ConvergenceError: no convergence"
    assert set(METRICS) <= set(ds.data_vars)


def test_run_case_never_raises(tmp_path):
    rec = run_case("this is = not [valid toml", str(tmp_path / "x"))
    assert rec["status"] == "failed" and rec["error_type"] == "TOMLDecodeError"
    rec = run_case('[numerics]\nn_theta = 3\n', str(tmp_path / "y"))
    assert rec["status"] == "failed" and "numerics.n_theta" in rec["error"]


def test_examples_are_valid():
    spec = load_sweep_spec(ROOT / "examples" / "sweep_quick.toml")
    assert spec.n_cases >= 4 and all(c.valid for c in spec.cases())
    from hipwear.optimize import load_optimize_spec

    opt = load_optimize_spec(ROOT / "examples" / "optimize_quick.toml")
    assert {"depth", "sigma_deg", "phi0_deg", "theta0_deg"} <= set(opt.family_space["gaussian"])
    assert opt.families == ("sphere", "gaussian")


# --------------------------------------------------------------------------------------------
# on a real LocalCluster of two worker processes


@pytest.fixture(scope="module")
def client():
    with sweep_client(workers=2) as cl:
        yield cl


def test_workers_are_separate_processes_pinned_to_one_thread(client):
    assert sorted(client.nthreads().values()) == [1, 1]
    env = client.run(lambda: (os.getpid(), os.environ.get("OMP_NUM_THREADS"),
                              os.environ.get("OPENBLAS_NUM_THREADS"),
                              os.environ.get("MKL_NUM_THREADS"),
                              os.environ.get("NUMBA_NUM_THREADS")))
    pids = {v[0] for v in env.values()}
    assert len(pids) == 2 and os.getpid() not in pids
    assert all(v[1:] == ("1", "1", "1", "1") for v in env.values())


def test_a_worker_writes_its_result_file_without_the_scheduler(client, tmp_path):
    # a case writes result.nc inside a Dask worker: xarray must not take a distributed lock
    # (through a client of the scheduler) for it, or a write while the scheduler shuts down
    # (Ctrl-C of a sweep) fails a finished case with "ConnectionPool is closed"
    def write_with_the_scheduler_gone(path):
        import distributed

        from hipwear.results import read_dataset, write_dataset

        acquire = distributed.Lock.acquire

        def gone(self, *args, **kwargs):
            raise RuntimeError("ConnectionPool is closed")

        distributed.Lock.acquire = gone
        try:
            write_dataset(xr.Dataset({"x": ("i", np.arange(3.0))}), path)
        finally:
            distributed.Lock.acquire = acquire
        return read_dataset(path)["x"].values.tolist()

    path = str(tmp_path / "r.nc")
    assert client.submit(write_with_the_scheduler_gone, path, pure=False).result() == [0, 1, 2]


def test_a_case_whose_worker_dies_is_recorded_and_kept(tmp_path, monkeypatch):
    # a worker that dies with its case (killed for memory, say) fails the task with
    # KilledWorker once the scheduler gives up (here at the first death): the driver writes
    # the case's error.json, as run_case does for its own failures, so --keep-failed keeps it
    import dask

    import hipwear.sweep as sweep_module

    def die(*args, **kwargs):
        os._exit(3)

    monkeypatch.setattr(sweep_module, "run_case", die)  # a closure: pickled by value
    spec = sweep_spec_from_dict(_spec({"bearing.radial_clearance": [25e-6]}))
    out = tmp_path / "sw"
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            sweep_client(workers=1) as cl:
        res = run_sweep(spec, out, cl)
    rec = res.records[0]
    assert rec["status"] == "failed" and rec["error_type"] == "KilledWorker", rec
    assert read_case_record(rec["case_dir"], rec["hash"])["error_type"] == "KilledWorker"
    kept = run_sweep(spec, out, retry_failed=False)  # nothing to run: no cluster started
    assert kept.records[0]["error_type"] == "KilledWorker" and kept.ran == 0


def test_sweep_equals_serial_runs_and_failures_stay_per_case(client, tmp_path):
    spec = sweep_spec_from_dict(_spec({
        "bearing.radial_clearance": [25e-6, 30e-6, 1e-8],
        # one iteration cannot converge: a convergence failure in the solver
        "numerics.max_iterations": [200, 1],
    }))
    res = run_sweep(spec, tmp_path / "sw", client)
    status = [r["status"] for r in res.records]
    assert status == ["ok", "failed", "ok", "failed", "invalid", "invalid"]
    for r in res.records:
        if r["status"] == "failed":
            assert r["error_type"] == "ConvergenceError" and r["error"]
            assert (Path(r["case_dir"]) / "error.json").exists()
        if r["status"] == "invalid":
            assert "wear.boundary_film" in r["error"]

    ds = xr.open_dataset(tmp_path / "sw" / "sweep.nc", engine="h5netcdf").load()
    assert ds["total_volume"].dims == ("bearing.radial_clearance", "numerics.max_iterations")
    assert list(ds["bearing.radial_clearance"].values) == [25e-6, 30e-6, 1e-8]
    # units as result.nc's: the schema's for the swept fields, per cycle for the rates
    assert ds["bearing.radial_clearance"].attrs["units"] == "m"
    assert ds["numerics.max_iterations"].attrs["units"] == "1"
    assert ds["steady_rate"].attrs["units"] == ds["running_in_rate"].attrs["units"] == "m3/cycle"
    assert ds["total_volume"].attrs["units"] == "m3" and ds.attrs["date_created"].endswith("Z")
    assert ds["status"].sel({"bearing.radial_clearance": 30e-6,
                             "numerics.max_iterations": 1}).item() == "failed"
    assert np.isnan(ds["total_volume"].values[:, 1]).all()
    rows = _csv_rows(tmp_path / "sw" / "summary.csv")
    assert [r["status"] for r in rows] == status
    assert "ConvergenceError" in rows[1]["error_type"] and "boundary_film" in rows[4]["error"]
    # a case that did not finish has no metric values (not "nan")
    assert all((r["total_volume"] == "") == (r["status"] != "ok") for r in rows)

    # the same cases run serially in this process give exactly the same numbers (the solver
    # is deterministic and a worker's one thread changes no summation order). This needs the
    # same FFT plans in every process: at 16 x 16 FFTW_MEASURE settles on one plan (checked
    # with 6 concurrent processes); at 32 x 32 and up its timing-based choice can differ
    # between processes and move the volumes by ~1e-12 relative.
    for case, rec in zip(res.cases, res.records):
        if rec["status"] != "ok":
            continue
        ser = run_case(dump_scenario(case.scenario), str(tmp_path / "serial" / case.key))
        assert ser["status"] == "ok" and not ser["reused"]
        for k in ("total_volume", "cup_volume", "head_volume", "steady_rate",
                  "running_in_rate", "cup_max_depth", "head_max_depth", "h_min"):
            assert ser["metrics"][k] == rec["metrics"][k], k
        assert ds["total_volume"].values.flat[case.index] == ser["metrics"]["total_volume"]
        a = xr.open_dataset(Path(rec["case_dir"]) / "result.nc", engine="h5netcdf").load()
        b = xr.open_dataset(tmp_path / "serial" / case.key / "result.nc",
                            engine="h5netcdf").load()
        assert np.array_equal(a["cup_depth"].values, b["cup_depth"].values)
        assert np.array_equal(a["head_depth"].values, b["head_depth"].values)


def test_interrupted_sweep_resumes_without_recomputing(client, tmp_path):
    # six cases on two workers: interrupted after the first finishes, at most the two then
    # running (and one a worker may already have taken) finish on their own, so some never
    # start (with four, a busy machine let all four finish before the interrupt: flaky)
    values = [22e-6, 25e-6, 28e-6, 31e-6, 34e-6, 37e-6]
    spec = sweep_spec_from_dict(_spec({"bearing.radial_clearance": values}, mode="zip"))
    out = tmp_path / "sw"

    def interrupt(p):
        if p.done >= 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, client, progress=interrupt)
    # the summary written on the way out marks what did not finish
    rows = _csv_rows(out / "summary.csv")
    assert "pending" in [r["status"] for r in rows]
    # a pending case says whether it had begun (its checkpoint kept) or never ran
    assert {r["error"] for r in rows if r["status"] == "pending"} <= {
        "not run (the sweep was interrupted)",
        "interrupted while it ran (its checkpoint is kept: the next run continues it)"}
    cases = spec.cases()
    finished, stamps = set(), {}
    for c in cases:
        d = out / "cases" / c.key
        if read_case_record(d, c.hash) is not None:
            finished.add(c.index)
            stamps[c.index] = [(d / n).stat().st_mtime_ns for n in ("result.nc",
                                                                     "metrics.json")]
    assert 1 <= len(finished) < len(cases)

    res = run_sweep(spec, out, client)
    assert [r["status"] for r in res.records] == ["ok"] * len(values)
    for c, r in zip(res.cases, res.records):
        d = out / "cases" / c.key
        if c.index in finished:
            assert r["reused"]
            assert [(d / n).stat().st_mtime_ns for n in ("result.nc", "metrics.json")] == \
                stamps[c.index]
        elif not r["reused"]:
            assert c.index not in finished
    # only missing cases ran (a case still running at the interruption finished on its own
    # and is read back): at least one had never started
    assert 1 <= res.ran <= len(cases) - len(finished)
    ds = res.dataset
    assert ds["total_volume"].dims == ("case",)
    assert list(ds["bearing.radial_clearance"].values) == values
    assert np.all(np.isfinite(ds["total_volume"].values))
    # and once more: nothing runs at all
    again = run_sweep(spec, out, client)
    assert again.ran == 0 and again.reused == len(values)
    assert np.array_equal(again.dataset["total_volume"].values, ds["total_volume"].values)


def test_optimization_stores_reloads_and_continues_its_study(client, tmp_path):
    import optuna

    from hipwear.optimize import optimize_spec_from_dict, run_optimization

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    data = {
        "optimize": {"preset": "quick", "name": "t", "trials": 3, "in_flight": 2, "seed": 0,
                     "cycles": 1_000_000},
        "base": dict(TINY),
        "cup_shape": {"families": ["sphere", "gaussian"],
                      "gaussian": {"depth": {"low": 0.3e-6, "high": 3e-6, "log": True},
                                   "sigma_deg": {"low": 8.0, "high": 25.0}}},
    }
    spec = optimize_spec_from_dict(data)
    out = tmp_path / "opt"
    res = run_optimization(spec, out, client)
    db = out / "optuna.db"
    assert db.exists() and res.storage == f"sqlite:///{db}"
    study = optuna.load_study(study_name="t", storage=res.storage)
    assert len(study.trials) == 3 and res.new_trials == 3
    values = {t.number: t.value for t in study.trials}
    best = json.loads((out / "best.json").read_text())
    assert best["value"] == min(v for v in values.values() if v is not None)
    assert best["trial"] == study.best_trial.number
    # the best design's TOML reloads to the scenario of the trial's case
    sc = load_scenario(out / "best_scenario.toml")
    assert scenario_hash(sc) == best["scenario_hash"]
    rec = read_case_record(out / "cases" / best["scenario_hash"][:12], best["scenario_hash"])
    assert rec["metrics"]["total_volume"] == best["value"]
    assert len(_csv_rows(out / "trials.csv")) == 3
    imp = json.loads((out / "importances.json").read_text())
    assert imp["importances"] == {} and "too few completed trials" in imp["note"]
    for name in ("fig_history.png", "fig_importances.png"):
        assert (out / name).stat().st_size > 1000

    # a run stopped with a trial in flight leaves it RUNNING in the storage: resuming to 4
    # trials evaluates that trial (same design) rather than asking for a new one, and keeps
    # the stored ones as they were
    stale = study.ask()
    stale_params = spec.suggest(stale)
    seen = []
    res2 = run_optimization(spec, out, client, trials=4,
                            progress=lambda p: seen.append((p.finished, p.complete)))
    # the first progress counts the three trials of the first run, before any runs now
    assert seen[0] == (3, 3) and seen[-1] == (4, 4)
    study = optuna.load_study(study_name="t", storage=res2.storage)
    assert len(study.trials) == 4 and res2.new_trials == 1
    assert {t.number: t.value for t in study.trials if t.number < 3} == values
    t3 = study.trials[3]
    assert t3.number == stale.number and t3.state.name == "COMPLETE"
    assert t3.params == stale_params and t3.user_attrs["status"] == "ok"
    assert len(_csv_rows(out / "trials.csv")) == 4
    # a study made for another objective is not silently mixed in
    other = optimize_spec_from_dict({**data, "optimize": {**data["optimize"],
                                                          "objective": "steady_rate"}})
    with pytest.raises(ConfigError, match=r"another objective \('total_volume', now "
                                          r"'steady_rate'\);"):
        run_optimization(other, out, client)
    flipped = optimize_spec_from_dict({**data, "optimize": {**data["optimize"],
                                                            "direction": "maximize"}})
    with pytest.raises(ConfigError, match=r"another direction \('minimize', now 'maximize'\)"):
        run_optimization(flipped, out, client)
    # another study into the same directory would overwrite this one's outputs: refused,
    # before anything is written
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    with pytest.raises(ConfigError, match="holds the outputs of study 't'"):
        run_optimization(spec, out, client, study_name="other")
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    # study.json says whose directory it is even where no trial completed (no best.json)
    (out / "best.json").unlink()
    with pytest.raises(ConfigError, match="holds the outputs of study 't'"):
        run_optimization(spec, out, client, study_name="other")
    # a finished study only writes its outputs again: no scheduler needed (none reachable)
    again = run_optimization(spec, out, scheduler="tcp://127.0.0.1:9", trials=4)
    assert again.new_trials == 0 and (out / "best.json").exists()


def test_cli_sweep_on_a_running_scheduler(client, tmp_path):
    from hipwear.cli import app

    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\npreset = "quick"\nmode = "zip"\n[base]\n'
                    + "".join(f'"{k}" = {v}\n' for k, v in TINY.items())
                    + '[parameters]\n"wear.roughness" = [30e-9, 45e-9]\n')
    res = CliRunner().invoke(app, ["sweep", str(spec), "-o", str(tmp_path / "o"),
                                   "--scheduler", client.scheduler.address])
    assert res.exit_code == 0, res.output
    assert "2 ok, 0 failed, 0 invalid (2 run now, 0 read back)" in res.output
    # no terminal: plain lines with the elapsed time and the ETA
    lines = [ln for ln in res.output.splitlines() if ln.startswith("cases ")]
    assert lines[-1].startswith("cases 2/2 finished 2 ok")
    assert " elapsed " in lines[-1] and " ETA " in lines[-1]
    assert [r["status"] for r in _csv_rows(tmp_path / "o" / "summary.csv")] == ["ok", "ok"]
    bad = CliRunner().invoke(app, ["sweep", str(tmp_path / "missing.toml")])
    assert bad.exit_code == 2 and "sweep spec '" in bad.output and "not found" in bad.output


def test_param_importances_handles_small_and_flat_studies():
    import optuna

    from hipwear.optimize import param_importances

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    flat = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    flat.optimize(lambda t: 1.0 + 0 * t.suggest_float("x", 0, 1), n_trials=6)
    imp, note = param_importances(flat)
    assert imp == {} and "same objective value" in note
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    study.optimize(lambda t: t.suggest_float("x", 0, 1) ** 2 + 1e-3 * t.suggest_float("y", 0, 1),
                   n_trials=12)
    imp, _ = param_importances(study)
    # importances are normalised: they sum to 1 (to rounding)
    assert set(imp) == {"x", "y"} and abs(sum(imp.values()) - 1.0) < 1e-9


def test_the_optimisation_history_shows_rates_per_million_cycles(monkeypatch):
    # a rate objective is m3 per cycle (METRICS): drawn in mm³/Mc, as Fig. 4 draws rates
    import optuna

    import hipwear.optimize as optimize

    figs = []
    monkeypatch.setattr(optimize, "_save", lambda fig, path: figs.append(fig) or path)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name="rates")
    for v in (4e-17, 3e-17, 5e-17):
        study.add_trial(optuna.trial.create_trial(value=v, params={}, distributions={}))
    optimize.plot_history(study, "steady_rate", "h.png")
    ax = figs[-1].axes[0]
    assert ax.get_ylabel() == "steady_rate (mm³/Mc)"
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), [0.04, 0.03, 0.05], rtol=1e-12)
    optimize.plot_history(study, "total_volume", "h.png")
    assert figs[-1].axes[0].get_ylabel() == "total_volume (mm³)"
    optimize._mpl().close("all")


def test_an_unreachable_scheduler_is_a_clean_error_before_any_file(tmp_path, monkeypatch):
    # a closed port: ConnectionError after the connect timeout (10 s; 1 s here), and neither
    # the sweep nor the optimisation has written a case directory, scenario or database
    import hipwear.sweep as sweep_module
    from hipwear.optimize import optimize_spec_from_dict, run_optimization

    monkeypatch.setattr(sweep_module, "CONNECT_TIMEOUT", 1.0)

    spec = sweep_spec_from_dict(_spec({"bearing.radial_clearance": [25e-6]}))
    with pytest.raises(ConnectionError, match="cannot connect to the Dask scheduler"):
        run_sweep(spec, tmp_path / "sw", scheduler="tcp://127.0.0.1:9")
    opt = optimize_spec_from_dict({"optimize": {"preset": "quick", "trials": 1},
                                   "base": dict(TINY),
                                   "parameters": {"wear.roughness": {"low": 3e-8,
                                                                     "high": 5e-8}}})
    with pytest.raises(ConnectionError, match="cannot connect to the Dask scheduler"):
        run_optimization(opt, tmp_path / "op", scheduler="tcp://127.0.0.1:9")
    assert not (tmp_path / "sw").exists() and not (tmp_path / "op").exists()
