"""Wear evolution loop: checkpoints, resume after SIGKILL, dry baseline, k_w × cycles."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from hipwear.config import scenario_from_dict, scenario_hash
from hipwear.model import build_model
from hipwear.simulation import (
    CheckpointError,
    Simulation,
    UpdateTooDeepError,
    load_checkpoint,
    save_checkpoint,
)

EXAMPLE_GAIT = Path(__file__).parents[1] / "examples" / "gait_example.csv"
TINY = {
    "name": "tiny",
    "numerics": {"n_theta": 16, "n_phi": 16, "steps_per_cycle": 8,
                 "cycles_per_update": 250_000, "total_cycles": 1_500_000},
}


def _scenario(extra=None):
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in TINY.items()}
    for key, val in (extra or {}).items():
        d.setdefault(key, {}).update(val)
    return scenario_from_dict(d)


@pytest.fixture(scope="module")
def tiny_run():
    sc = _scenario()
    sim = Simulation(build_model(sc))
    return sc, sim, sim.run()


def test_run_records_every_update_and_volumes_accumulate(tiny_run):
    sc, sim, st = tiny_run
    assert st.updates_done == len(sc.numerics.update_cycles) == 6
    vols = np.array([r["cup_volume"] + r["head_volume"] for r in st.records])
    rates = np.array([(r["cup_rate"] + r["head_rate"]) * r["update_cycles"] for r in st.records])
    # Eq. 10–11: each update adds exactly its cycles × the cycle's wear volume
    assert np.allclose(np.diff(np.concatenate([[0.0], vols])), rates, rtol=1e-9)
    assert np.all(np.isfinite(st.w_cup)) and st.w_cup.min() >= 0 and st.w_head.min() >= 0
    assert st.finished


def test_result_dataset_names_every_field_and_its_units(tiny_run):
    from hipwear.results import history_csv, simulation_dataset

    sc, sim, st = tiny_run
    ds = simulation_dataset(sim.model, st, sim.cup_sampler)
    for name, var in {**ds.data_vars, **ds.coords}.items():
        if name in ds.dims and name not in ("update", "map_update"):
            continue  # plain index coordinates (step, peak: see their own entries)
        assert var.attrs.get("units") and var.attrs.get("long_name"), name
    assert ds["cup_rate"].attrs["units"] == "m3/cycle" == ds["total_rate"].attrs["units"]
    # λ statistics per update (Eq. 4: λ = h / R_a)
    ra = sc.wear.roughness
    assert np.array_equal(ds["lambda_min"].values, ds["h_min"].values / ra)
    assert np.all(ds["lambda_min"].values <= ds["lambda_load_mean"].values)
    assert np.all((ds["low_lambda_fraction"] >= 0) & (ds["low_lambda_fraction"] <= 1))
    for v in ds.data_vars.values():
        if v.dims == ("update",):
            assert np.all(np.isfinite(v.values)), v.name
    assert "lambda_load_mean" in history_csv(ds).splitlines()[0].split(",")
    assert "date_created" in ds.attrs and ds.attrs["run_seconds"] > 0


def test_checkpoint_round_trip_and_wrong_scenario(tmp_path, tiny_run):
    sc, sim, st = tiny_run
    path = save_checkpoint(st, tmp_path / "checkpoint.npz", scenario_hash(sc))
    back = load_checkpoint(path, scenario_hash(sc))
    assert back.updates_done == st.updates_done and back.records == st.records
    assert np.array_equal(back.w_cup, st.w_cup) and np.array_equal(back.warm_p, st.warm_p)
    assert st.warm_prev_p is not None and np.array_equal(back.warm_prev_h, st.warm_prev_h)
    with pytest.raises(CheckpointError, match="another scenario"):
        load_checkpoint(path, "0" * 64)
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_checkpoint(tmp_path / "bad.npz")


def test_checkpoint_refuses_a_scenario_whose_data_file_changed(tmp_path, tiny_run):
    # a csv gait edited in place after the checkpoint: resuming would mix two gaits
    _, _, st = tiny_run
    gait = tmp_path / "g.csv"
    gait.write_text(EXAMPLE_GAIT.read_text())
    sc = scenario_from_dict({**TINY, "gait": {"kind": "csv", "file": str(gait)}})
    path = save_checkpoint(st, tmp_path / "checkpoint.npz", scenario_hash(sc))
    assert load_checkpoint(path, scenario_hash(sc)).updates_done == st.updates_done
    gait.write_text(gait.read_text().replace("-2121.3, 2121.3", "-2200.0, 2200.0"))
    with pytest.raises(CheckpointError, match="a data file it reads"):
        load_checkpoint(path, scenario_hash(sc))


def _same_preconditioners(a, b):
    assert a is not None and b is not None and sorted(a) == sorted(b)
    for slot in a:
        assert sorted(a[slot]) == sorted(b[slot])
        for key in a[slot]:
            assert np.array_equal(a[slot][key], b[slot][key]), (slot, key)


def test_preconditioners_are_carried_and_a_restored_state_steps_exactly_alike(tmp_path,
                                                                               tiny_run):
    sc, sim, st = tiny_run
    assert st.finished and st.preconditioners is None  # no update follows: none kept
    n_steps = sc.numerics.steps_per_cycle
    # ... which the checkpoint keeps exactly
    h = scenario_hash(sc)
    sc2 = _scenario({"numerics": {"total_cycles": 2_000_000}})  # two updates more to go
    sim2 = Simulation(build_model(sc2))
    s1 = sim2.step(sim2.step(sim2.initial_state()))
    # every lubricated update leaves one preconditioner per instant of the cycle in the state
    assert s1.preconditioners is not None and sorted(s1.preconditioners) == list(range(n_steps))
    # with the iterations of their first solves (the aging rule's baselines, which a resumed
    # run needs to refresh where the uninterrupted one does; one refreshed after its last
    # solve has none yet: with the cycle's two segments re-run in rounds, three of eight here)
    assert sum("baseline" in d for d in s1.preconditioners.values()) >= n_steps // 2
    path = save_checkpoint(s1, tmp_path / "checkpoint.npz", h)
    back = load_checkpoint(path, h)
    _same_preconditioners(back.preconditioners, s1.preconditioners)
    # the next update in this process (live factorisations) and in a fresh one that
    # refactorises the stored matrices (a resumed run) agree bit for bit
    live = sim2.step(s1)
    sim3 = Simulation(build_model(sc2))
    f0 = sim3.model.solver.factorizations
    sim3.prepare(back)
    assert sim3.model.solver.factorizations - f0 == n_steps  # all refactorised
    resumed = sim3.step(back)
    assert np.array_equal(resumed.w_cup, live.w_cup)
    assert np.array_equal(resumed.w_head, live.w_head)
    assert np.array_equal(resumed.warm_h, live.warm_h)
    _same_preconditioners(resumed.preconditioners, live.preconditioners)
    # carrying them changes the answer only within the cycle's tolerances: each step is
    # solved to 1e-6 in pressure and the cycle to a periodicity of 1e-3 in film, and the
    # λ-law wear goes as h^-2.24, so the update's wear may differ by ≈ 2.24e-3 at most
    fresh = Simulation(build_model(sc2), keep_preconditioners=False)
    f0 = fresh.model.solver.factorizations
    plain = fresh.step(back)
    assert plain.preconditioners is None
    assert fresh.model.solver.factorizations - f0 >= n_steps  # factorised afresh
    d_live = live.records[-1]["cup_volume"] - s1.records[-1]["cup_volume"]
    d_plain = plain.records[-1]["cup_volume"] - s1.records[-1]["cup_volume"]
    assert d_plain == pytest.approx(d_live, rel=2.5e-3)


def test_a_resumed_update_with_local_newton_steps_equals_the_live_one(tmp_path):
    # local Newton steps factorise from the current iterate and keep nothing, so a resumed
    # update equals the live one bit for bit; at 40² with the paper's physics they are taken
    # (the tiny meshes above fall back to the global solve)
    from hipwear.config import override_scenario, preset

    sc = override_scenario(preset("paper"), {
        "numerics.n_theta": 40, "numerics.n_phi": 40, "numerics.steps_per_cycle": 16,
        "numerics.cycles_per_update": 250_000, "numerics.total_cycles": 1_000_000})
    h = scenario_hash(sc)
    sim = Simulation(build_model(sc))
    s1 = sim.step(sim.step(sim.initial_state()))
    back = load_checkpoint(save_checkpoint(s1, tmp_path / "checkpoint.npz", h), h)
    l0 = sim.model.solver.local_factorizations
    live = sim.step(s1)
    assert sim.model.solver.local_factorizations > l0
    again = Simulation(build_model(sc))
    resumed = again.step(back)
    assert again.model.solver.local_factorizations == sim.model.solver.local_factorizations - l0
    for name in ("w_cup", "w_head", "warm_h"):
        assert np.array_equal(getattr(resumed, name), getattr(live, name)), name


def test_coarse_to_fine_start_of_the_first_update_agrees_with_the_cold_start(monkeypatch):
    from hipwear.simulation import coarse_start_cycle

    sc = _scenario({"numerics": {"n_theta": 32, "n_phi": 32}})
    cold = Simulation(build_model(sc), coarse_start=0)
    ref = cold.step(cold.initial_state())
    sim = Simulation(build_model(sc), coarse_start=16)
    colds = []
    real = sim.model.solver.solve_cold
    monkeypatch.setattr(sim.model.solver, "solve_cold", lambda *a, **k: colds.append(1)
                        or real(*a, **k))
    got = sim.step(sim.initial_state())
    assert colds == []  # the 32² cycle started from the 16² one, not from a cold solve
    # both periodic to 1e-3 in film, each step to 1e-6 in pressure; wear ∝ h^-2.24
    for key in ("cup_rate", "head_rate"):
        assert got.records[-1][key] == pytest.approx(ref.records[-1][key], rel=2.5e-3)
    assert got.records[-1]["h_min"] == pytest.approx(ref.records[-1]["h_min"], rel=2.5e-3)
    # no coarser mesh below the limit, or for an odd mesh
    assert coarse_start_cycle(sim.model, 17) is None
    odd = build_model(_scenario({"numerics": {"n_theta": 33, "n_phi": 32}}))
    assert coarse_start_cycle(odd, 8) is None


def test_first_cycle_reports_every_mesh_and_matches_the_cold_cycle():
    # the start `hipwear cycle` and a run's first update use: 24² from the 12² cycle
    from hipwear.simulation import first_cycle

    sc = _scenario({"numerics": {"n_theta": 24, "n_phi": 24}})
    seen = []
    got = first_cycle(build_model(sc), coarsest=12,
                      progress=lambda mesh, k, n: seen.append((mesh, k, n)))
    meshes = [m for m, _, _ in seen]
    assert meshes[0] == "12×12" and meshes[-1] == "24×24"
    assert meshes == sorted(meshes, key=lambda m: int(m.split("×")[0]))  # coarse, then fine
    assert seen[-1][1:] == (got.n_steps, got.n_steps)
    cold = first_cycle(build_model(sc), coarsest=0)
    # the fine march starts near its periodic state: the first cycle changes the film by
    # ≈ 1 (relative), against ≈ 30 from the cold start-up (measured)
    assert got.history[0] < 0.1 * cold.history[0]
    # both periodic to 1e-3 in film, each step solved to 1e-6 in pressure
    assert np.allclose(got.h, cold.h, rtol=2e-3, atol=0)
    assert np.allclose(got.h_min, cold.h_min, rtol=2e-3)


def test_cycle_command_starts_from_the_coarse_cycle(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import hipwear.simulation as simulation
    from hipwear.cli import app

    calls = []
    real = simulation.first_cycle
    monkeypatch.setattr(simulation, "first_cycle",
                        lambda model, **kw: calls.append(model.grid.shape) or real(model, **kw))
    cfg = tmp_path / "c.toml"
    cfg.write_text("[numerics]\nn_theta = 16\nn_phi = 16\nsteps_per_cycle = 8\n")
    res = CliRunner().invoke(app, ["cycle", str(cfg), "-o", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert calls == [(16, 16)]


def test_crash_while_writing_keeps_the_last_checkpoint(tmp_path, tiny_run, monkeypatch):
    sc, sim, st = tiny_run
    path = tmp_path / "checkpoint.npz"
    save_checkpoint(st, path, scenario_hash(sc))
    before = path.read_bytes()

    def boom(*a, **k):
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(st, path, scenario_hash(sc))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.npz"]  # no temporary left


def test_sigkill_then_resume_equals_uninterrupted(tmp_path, tiny_run):
    sc, sim, ref = tiny_run
    cfg = tmp_path / "tiny.toml"
    from hipwear.config import save_scenario

    save_scenario(sc, cfg)
    out = tmp_path / "run"
    exe = [sys.executable, "-m", "hipwear.cli"]
    proc = subprocess.Popen(exe + ["run", str(cfg), "-o", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ck = out / "checkpoint.npz"
    deadline = time.time() + 600  # against a hang only: the loop ends with the kill
    killed_at = None
    while time.time() < deadline and proc.poll() is None:
        if ck.exists():
            try:
                done = load_checkpoint(ck).updates_done
            except CheckpointError:
                done = 0
            if done >= 2:
                os.kill(proc.pid, signal.SIGKILL)
                killed_at = done
                break
        time.sleep(0.02)
    proc.wait(timeout=30)
    assert killed_at is not None and killed_at < 6, "the run was not killed mid-way"
    assert not (out / "result.nc").exists()
    # re-running into the directory refuses without --overwrite
    again = subprocess.run(exe + ["run", str(cfg), "-o", str(out)], capture_output=True,
                           text=True)
    assert again.returncode == 2 and "hipwear resume" in again.stderr
    res = subprocess.run(exe + ["resume", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    with xr.open_dataset(out / "result.nc", engine="h5netcdf") as ds:
        got_cup = ds["cup_depth"].values[-1]
        got_head = ds["head_depth"].values[-1]
        vols = ds["total_volume"].values
    assert np.array_equal(got_cup, ref.w_cup)
    assert np.array_equal(got_head, ref.w_head)
    ref_vols = [r["cup_volume"] + r["head_volume"] for r in ref.records]
    assert np.array_equal(vols, ref_vols)
    # a finished run is not redone
    res2 = subprocess.run(exe + ["resume", str(out)], capture_output=True, text=True)
    assert res2.returncode == 0 and "already finished" in res2.stdout
    # a run stopped while it wrote its outputs: resume writes them again from the finished
    # checkpoint (and clears the temporaries a kill leaves)
    (out / "history.csv").unlink()
    (out / "fig5_wear_maps.png").unlink()
    stale, live = out / ".checkpoint.npz.x1y2z3.tmp", out / ".result.nc.a1b2c3.tmp"
    stale.write_bytes(b"")
    live.write_bytes(b"")  # as if another process were writing it now: left alone
    hour_ago = time.time() - 3600
    os.utime(stale, (hour_ago, hour_ago))
    res3 = subprocess.run(exe + ["resume", str(out)], capture_output=True, text=True)
    assert res3.returncode == 0, res3.stderr
    assert "lacks history.csv, fig5_wear_maps.png" in res3.stderr
    assert (out / "history.csv").exists() and (out / "fig5_wear_maps.png").exists()
    assert not stale.exists() and live.exists()
    with xr.open_dataset(out / "result.nc", engine="h5netcdf") as ds:
        assert np.array_equal(ds["total_volume"].values, ref_vols)


def test_a_run_s_result_file_is_written_last(tmp_path, tiny_run, monkeypatch):
    # a directory with result.nc holds all of a finished run's outputs (runs.py)
    import hipwear.plots as plots
    from hipwear.runs import finish_run, missing_outputs

    sc, sim, st = tiny_run

    def boom(*a, **k):
        raise KeyboardInterrupt("killed while drawing")

    monkeypatch.setattr(plots, "plot_step_wear", boom)
    with pytest.raises(KeyboardInterrupt):
        finish_run(sim.model, sim, st, tmp_path)
    assert (tmp_path / "history.csv").exists() and not (tmp_path / "result.nc").exists()
    assert "result.nc" in missing_outputs(tmp_path)
    monkeypatch.undo()
    finish_run(sim.model, sim, st, tmp_path)
    assert missing_outputs(tmp_path) == []


def test_an_update_that_wears_deeper_than_the_clearance_is_an_error():
    # a roughness of 10 µm puts (R_a/h)^a on the 20 nm boundary film at ≈ 4e7: metres of
    # wear in one update, which must not become a result (nor the next update's geometry)
    sim = Simulation(build_model(_scenario({"wear": {"roughness": 1e-5}})), processes=False)
    try:
        with pytest.raises(UpdateTooDeepError, match=r"update 1 of 6: its 250000 cycles wear "
                           r"the (cup|head) .* µm deep, more than the radial clearance \(25 µm"):
            sim.step(sim.initial_state())
    finally:
        sim.close()


def test_a_failed_update_says_which():
    from hipwear.lubrication.ehl import ConvergenceError

    sim = Simulation(build_model(_scenario({"numerics": {"max_iterations": 1}})),
                     processes=False)
    try:
        with pytest.raises(ConvergenceError, match=r"^update 1 of 6 \(after 0 cycles\): "):
            sim.step(sim.initial_state())
    finally:
        sim.close()


def test_dry_archard_rate_is_nearly_constant_and_lubricated_runs_in(tiny_run):
    dry_sim = Simulation(build_model(_scenario({"wear": {"mode": "dry"},
                                                "numerics": {"n_theta": 24, "n_phi": 24}})))
    dry = dry_sim.run()
    rate = np.array([r["cup_rate"] + r["head_rate"] for r in dry.records])
    # Archard with a fixed load: ∫ p |v| dA changes only as the contact spreads and moves
    # over the worn cup (8.2 % across the six updates measured; its size is
    # test_coupling's k · W · sliding distance)
    assert np.ptp(rate) / rate.mean() < 0.15
    # dry wear: cup and head volumes agree closely (same p, v, no steep film law; 0.16 %
    # measured, the head's wear sampled on its own mesh)
    r = dry.records[-1]
    assert abs(r["cup_volume"] / r["head_volume"] - 1) < 0.02
    # the lubricated run wears in: its first update's rate is the highest, 3.0× the last's
    # measured (16², six updates of 250 000 cycles), where the dry rate moves by 8 %
    lub = np.array([r["cup_rate"] + r["head_rate"] for r in tiny_run[2].records])
    assert lub.argmax() == 0 and lub[0] > 2.0 * lub[-1]
    # a dry run's result has no film columns (rather than NaN ones)
    from hipwear.results import simulation_dataset

    ds = simulation_dataset(dry_sim.model, dry)
    assert "h_min" not in ds and "lambda_min" not in ds and "steps_solved" not in ds
    assert all(np.all(np.isfinite(v.values)) for v in ds.data_vars.values())


def test_results_depend_on_kw_times_cycles_only():
    a = _scenario({"wear": {"wear_coefficient": 2e-17}})
    b = _scenario({"wear": {"wear_coefficient": 4e-17},
                   "numerics": {"cycles_per_update": 125_000, "total_cycles": 750_000}})
    sa = Simulation(build_model(a)).run()
    sb = Simulation(build_model(b)).run()
    # ×2 and ÷2 are exact in binary: the surfaces agree to round-off
    assert np.allclose(sa.w_cup, sb.w_cup, rtol=1e-12, atol=1e-22)
    assert np.allclose(sa.w_head, sb.w_head, rtol=1e-12, atol=1e-22)


def test_convergence_study_reports_changes_to_the_finer_value(tmp_path):
    from hipwear.runs import run_in_directory
    from hipwear.studies import convergence_study

    base = _scenario({"numerics": {"total_cycles": 500_000}})
    rows = convergence_study(base, tmp_path, lambda sc, d: run_in_directory(sc, d,
                             progress=False), update_cycles=(250_000, 125_000), log=lambda s: None)
    assert [r["value"] for r in rows] == [250_000, 125_000]
    coarse, fine = rows
    assert fine["change_to_finer"] is None
    expect = abs(coarse["total_volume"] - fine["total_volume"]) / fine["total_volume"]
    assert coarse["change_to_finer"] == pytest.approx(expect)
    assert (tmp_path / "convergence.csv").read_text().count("\n") == 3


def test_dry_contact_solves_run_on_one_blas_thread(monkeypatch):
    # with OpenBLAS's default threads and a busy second core the dense contact-set solves
    # slowed the quick study's dry baseline 18× (11 min 42 s against 38 s, session 13)
    import threadpoolctl

    from hipwear.lubrication.ehl import StepInput

    m = build_model(_scenario({"wear": {"mode": "dry"}}))
    seen, solve = [], np.linalg.solve

    def spy(a, b):
        seen.append({i["num_threads"] for i in threadpoolctl.threadpool_info()
                     if i["user_api"] == "blas"})
        return solve(a, b)

    monkeypatch.setattr(np.linalg, "solve", spy)
    s = m.samples
    k = int(np.argmax(np.linalg.norm(s.load, axis=1)))
    sol = m.solver.solve_dry(StepInput(load=s.load[k], omega=np.zeros(3),
                                       h_static=m.h_static()))
    assert seen and all(t == {1} for t in seen)
    assert sol.load_residual < 1e-4


def test_a_running_in_update_from_the_halved_mesh_agrees_with_the_extrapolated_start(
        monkeypatch):
    # the second update (the first on worn surfaces) starts from its periodic cycle on the
    # 16² mesh (coarse_worn_cycle); the 32² cycle from there is solved and tested as any
    # other, so it agrees with the march from the extrapolated start within the tolerances.
    # Here without the first update's coarse cycle in the state, so the start is the halved
    # mesh's cycle itself (the test below: the corrected start, where there is one)
    from dataclasses import replace

    from hipwear.simulation import coarse_worn_cycle

    sc = _scenario({"numerics": {"n_theta": 32, "n_phi": 32}})
    sim = Simulation(build_model(sc), coarse_start=16, precycle_coarsest=16)
    st1 = sim.step(sim.initial_state())
    assert st1.coarse_h is not None and st1.coarse_h.shape == (8, 16, 16)
    st1 = replace(st1, coarse_p=None, coarse_e=None, coarse_h=None)
    assert sim.precycle_due(st1)
    # not where the halved mesh is under the limit (the default's 64 cells)
    assert not Simulation(build_model(sc), coarse_start=16).precycle_due(st1)
    pre = sim.step(st1)
    off = Simulation(build_model(sc), coarse_start=16, precycle_coarsest=16)
    monkeypatch.setattr(off, "precycle_due", lambda state: False)
    ref = off.step(st1)
    got, want = pre.records[-1], ref.records[-1]
    assert got["coarse_steps"] > 0 and want["coarse_steps"] == 0
    # both periodic to 1e-3 in film, each step to 1e-6 in pressure; wear ∝ h^-2.24
    for key in ("cup_rate", "head_rate", "h_min"):
        assert got[key] == pytest.approx(want[key], rel=2.5e-3), key
    assert np.allclose(pre.warm_h, ref.warm_h, rtol=2e-3, atol=0)
    # the start error is measured against the periodic films: equal within their tolerance
    assert abs(got["start_error"] - want["start_error"]) <= 2e-3 * (1 + want["start_error"])
    # a function of the state: a fresh process repeats it bit for bit (fresh coarse solver)
    again = Simulation(build_model(sc), coarse_start=16, precycle_coarsest=16).step(st1)
    for name in ("w_cup", "w_head", "warm_h"):
        assert np.array_equal(getattr(again, name), getattr(pre, name)), name
    # the rule: the second update, then while the extrapolated start was ≥ the threshold off
    last = dict(pre.records[-1])
    assert sim.precycle_due(replace(pre, records=pre.records[:-1] + (
        {**last, "start_error": sim.precycle_error},))) is True
    assert sim.precycle_due(replace(pre, records=pre.records[:-1] + (
        {**last, "start_error": 0.5 * sim.precycle_error},))) is False
    assert Simulation(build_model(sc), coarse_start=0,
                      precycle_coarsest=16).precycle_due(st1) is False
    assert sim.precycle_due(sim.initial_state()) is False  # the first update: first_cycle
    # no halved mesh below the limit, or for an odd mesh
    hs = sim.h_static(st1)
    assert coarse_worn_cycle(sim.model, hs, sim._warm_start(st1), 17) is None
    odd = build_model(_scenario({"numerics": {"n_theta": 33, "n_phi": 32}}))
    assert coarse_worn_cycle(odd, odd.h_static()[None], sim._warm_start(st1), 8) is None


def test_a_running_in_start_corrected_by_the_halved_mesh_is_nearer_and_resumes_exactly(
        tmp_path, monkeypatch):
    # with the first update's 16² cycle in the state, the second update starts from the
    # first update's 32² cycle moved by the exact static-film change and the 16² cycle's
    # change (simulation._corrected_start), not from the 16² cycle itself
    from dataclasses import replace

    from hipwear.lubrication.cycle import run_periodic_cycle
    from hipwear.model import cycle_settings
    from hipwear.simulation import _WarmCycle, coarse_worn_cycle

    sc = _scenario({"numerics": {"n_theta": 32, "n_phi": 32}})
    sim = Simulation(build_model(sc), coarse_start=16, precycle_coarsest=16)
    m, s = sim.model, sim.model.samples
    st1 = sim.step(sim.initial_state())
    assert np.array_equal(st1.warm_w_cup, np.zeros(m.grid.shape))  # solved on unworn ones
    hs = sim.h_static(st1)
    prev = sim._warm_start(st1)
    ref, ref_static = sim._reference(st1)
    assert np.array_equal(ref_static, sim.h_static(sim.initial_state()))
    fixed, _ = coarse_worn_cycle(m, hs, prev, 16, sim._coarse_model, ref, ref_static)
    plain, _ = coarse_worn_cycle(m, hs, prev, 16, sim._coarse_model)
    # the periodic cycle on these surfaces, converged far past the run's tolerance (with a
    # solver of its own: the run's keeps the state's preconditioners)
    tight = replace(cycle_settings(sc), periodicity_tolerance=1e-6, max_cycles=40)
    true = run_periodic_cycle(build_model(sc).solver, s.load, s.omega, s.dt, hs, m.cold, plain,
                              tight)
    at = [k0 - 1 for k0, _ in sim.bounds]  # the segments' start films decide the rounds

    def worst(start):
        return (np.abs(start.h[at] - true.h[at]) / true.h[at]).max(axis=(1, 2))

    # nearer in the worst cell of every segment start. On this tiny, fast-wearing scenario
    # every start is far (measured: 29 / 14 against 53 / 54 times the film; the 128² figures,
    # where the start is within 1e-2 in all but ≈ 150–650 cells, are in NOTES.md, session 31)
    assert np.all(worst(fixed) < 0.7 * worst(plain))
    # the update: its start is the corrected one, and the cycle from it is solved and tested
    # as any other, so the wear agrees with the extrapolated start's as in the test above
    pre = sim.step(st1)
    assert pre.records[-1]["coarse_steps"] > 0 and pre.coarse_h is not None
    off_sim = Simulation(build_model(sc), coarse_start=16, precycle_coarsest=16)
    monkeypatch.setattr(off_sim, "precycle_due", lambda state: False)
    want = off_sim.step(st1).records[-1]
    for key in ("cup_rate", "head_rate", "h_min"):
        assert pre.records[-1][key] == pytest.approx(want[key], rel=2.5e-3), key
    # the state carries what the next pre-cycle needs, through a checkpoint, and a fresh
    # process repeats the update from it bit for bit
    h = scenario_hash(sc)
    back = load_checkpoint(save_checkpoint(st1, tmp_path / "c.npz", h), h)
    for name in ("coarse_p", "coarse_e", "coarse_h", "warm_w_cup", "warm_w_head"):
        assert np.array_equal(getattr(back, name), getattr(st1, name)), name
    again = Simulation(build_model(sc), coarse_start=16, precycle_coarsest=16).step(back)
    for name in ("w_cup", "w_head", "warm_h", "coarse_h"):
        assert np.array_equal(getattr(again, name), getattr(pre, name)), name
    # an update that is not pre-cycled keeps no coarse cycle (the next one would be stale)
    later = off_sim.step(pre)
    assert later.coarse_h is None and sim._reference(later) == (None, None)
    assert isinstance(ref, _WarmCycle) and ref.coarse is not None
    # from CORRECTED_BELOW cells on the halved mesh (256² in a run) the halved mesh's cycle
    # is the start itself, and none is kept
    import hipwear.simulation as simulation

    monkeypatch.setattr(simulation, "CORRECTED_BELOW", 16)
    fine = Simulation(build_model(sc), coarse_start=16, precycle_coarsest=16)
    assert fine._reference(st1) == (None, None)
    assert fine.step(fine.initial_state()).coarse_h is None


def test_the_corrected_start_takes_the_static_change_exactly_and_the_coarse_change_smoothly():
    # simulation._corrected_start on hand-made cycles (32² from 16²): a coarse change that is
    # only the static film's change (restricted) moves the film by exactly that change and
    # leaves p and e; a coarse pressure and load change linear in (θ, φ) is interpolated
    # exactly in the interior; the pressure is clipped at 0 and the film floored at half
    from hipwear.simulation import _corrected_start, _WarmCycle, halved_model

    m = build_model(_scenario({"numerics": {"n_theta": 32, "n_phi": 32}}))
    c = halved_model(m)
    n = 3
    rng = np.random.default_rng(1)
    f_h = 1e-7 * (1 + rng.random((n, 32, 32)))
    f_p = 1e6 * rng.random((n, 32, 32))
    f_e = rng.random((n, 3)) * 1e-6
    o_h = 1e-7 * (1 + rng.random((n, 16, 16)))
    o_p = 1e6 * rng.random((n, 16, 16))
    o_e = rng.random((n, 3)) * 1e-6
    ref = _WarmCycle(f_p, f_e, f_h, coarse=_WarmCycle(o_p, o_e, o_h))
    dhs = 2e-8 * rng.random((n, 32, 32))  # the wear's sharp change, cell by cell
    r_dhs = dhs.reshape(n, 16, 2, 16, 2).mean(axis=(2, 4))
    got = _corrected_start(c, m, ref, dhs, _WarmCycle(o_p, o_e, o_h + r_dhs))
    assert np.allclose(got.h, f_h + dhs, rtol=1e-12, atol=0)
    assert np.allclose(got.p, f_p, rtol=0, atol=1e-6) and np.array_equal(got.e, f_e)
    assert got.coarse.h is not None and got.coarse.h.shape == (n, 16, 16)
    # a pressure change linear in (θ, φ), and a load change
    th_c, ph_c = c.grid.mesh()
    th, ph = m.grid.mesh()
    lin_c = 3e5 * th_c + 1e5 * ph_c
    de = np.array([1e-7, -2e-7, 3e-7])
    got = _corrected_start(c, m, ref, np.zeros_like(dhs),
                           _WarmCycle(o_p + lin_c, o_e + de, o_h))
    inner = (slice(None), slice(1, -1), slice(1, -1))  # bilinear is exact between centres
    want = np.maximum(f_p + 3e5 * th + 1e5 * ph, 0.0)
    assert np.allclose(got.p[inner], want[inner], rtol=1e-12, atol=1e-6)
    assert np.allclose(got.e, f_e + de, rtol=1e-12, atol=0)
    assert np.allclose(got.h, f_h, rtol=1e-12, atol=0)
    # clipping: a coarse pressure fall larger than the pressure, a film fall past half
    got = _corrected_start(c, m, ref, np.zeros_like(dhs),
                           _WarmCycle(o_p - 1e7, o_e, o_h - 1e-6))
    assert np.all(got.p == 0.0) and np.array_equal(got.h, 0.5 * f_h)


def test_a_stamp_is_rewritten_only_when_it_changes(tmp_path, monkeypatch):
    # studies and sweep cases share results.write_stamp: atomic, and untouched when equal
    import hipwear.results as results

    stamp = tmp_path / "scenario.hash"
    writes = []
    real = results.atomic_write_text
    monkeypatch.setattr(results, "atomic_write_text",
                        lambda p, text, **k: writes.append(text) or real(p, text, **k))
    results.write_stamp(stamp, "abc")
    results.write_stamp(stamp, "abc")
    assert writes == ["abc\n"] and stamp.read_text() == "abc\n"
    results.write_stamp(stamp, "def")
    assert writes == ["abc\n", "def\n"] and stamp.read_text() == "def\n"
    assert [p.name for p in tmp_path.iterdir()] == ["scenario.hash"]  # no temporary left
