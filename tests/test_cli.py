"""The command line: verify, config reference, cycle on a tiny grid, clear errors."""

import json
from pathlib import Path

import xarray as xr
from typer.testing import CliRunner

from hipwear.cli import app
from hipwear.config import load_scenario
from hipwear.model import build_model
from hipwear.schema_doc import config_reference

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]


def test_config_reference_is_up_to_date():
    # docs/config-reference.md is generated: regenerate with `hipwear config-reference -o ...`
    assert (ROOT / "docs" / "config-reference.md").read_text() == config_reference()


def test_verify_json_selected_cases():
    res = runner.invoke(app, ["verify", "--json", "-k", "model"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.output)
    assert rows and {"case", "quantity", "reference", "value", "rel_error", "tolerance",
                     "pass"} == set(rows[0])
    assert all(r["pass"] for r in rows)


def test_verify_selects_by_the_label_the_table_shows():
    # the table's case column carries a case's label where it has one ("cycle segments"
    # for "a ProSim cycle marched in segments"): -k takes either
    from hipwear.verification import case_label, case_names, selected

    names = case_names()
    seg = "a ProSim cycle marched in segments"
    assert seg in names and case_label(seg) == "cycle segments"
    assert [n for n in names if selected(n, "cycle segments")] == [seg]
    assert [n for n in names if selected(n, "coarse worn start")] == [
        "a worn ProSim cycle started from the halved mesh"]
    assert case_label("elastic/dcfft") == "elastic/dcfft"
    assert all(selected(n, None) for n in names)
    # the rows carry the case's label, and the label selects them (a cheap labelled case)
    couette = "Couette term: order of accuracy"
    assert case_label(couette) == "Couette term"
    res = runner.invoke(app, ["verify", "--json", "-k", "Couette term"])
    assert res.exit_code == 0, res.output
    assert {r["case"] for r in json.loads(res.output)} == {"Couette term"}


def test_a_load_that_pulls_the_head_out_is_a_clean_error(tmp_path):
    # the example gait with its x and y loads negated points out of the cup at every step:
    # no pressure p ≥ 0 can carry it (model._check_loads_push), said before any solve
    lines = []
    for ln in (ROOT / "examples" / "gait_example.csv").read_text().splitlines():
        if ln and ln[0].isdigit():
            f = ln.split(",")
            f[1], f[2] = repr(-float(f[1])), repr(-float(f[2]))
            ln = ",".join(f)
        lines.append(ln)
    (tmp_path / "pull.csv").write_text("\n".join(lines) + "\n")
    cfg = tmp_path / "pull.toml"
    cfg.write_text('[gait]\nkind = "csv"\nfile = "pull.csv"\n'
                   "[numerics]\nn_theta = 16\nn_phi = 16\nsteps_per_cycle = 8\n")
    for cmd in ("cycle", "run"):
        res = runner.invoke(app, [cmd, str(cfg), "--preset", "quick", "-o",
                                  str(tmp_path / cmd)])
        _clean_error(res, "points out of the cup", "must be at least", "gait.load_frame")
        assert not (tmp_path / cmd).exists()  # refused before any directory is touched
    # nor does --overwrite remove the run a directory holds before refusing
    held = tmp_path / "held"
    held.mkdir()
    (held / "result.nc").write_text("a result")
    res = runner.invoke(app, ["run", str(cfg), "--preset", "quick", "-o", str(held),
                              "--overwrite"])
    _clean_error(res, "points out of the cup")
    assert (held / "result.nc").read_text() == "a result"


def test_cycle_of_a_dry_scenario_is_refused(tmp_path):
    # `cycle` is the lubricated cycle: a dry scenario's would silently be another model
    cfg = tmp_path / "dry.toml"
    cfg.write_text('[wear]\nmode = "dry"\n')
    res = runner.invoke(app, ["cycle", str(cfg), "--preset", "quick", "-o", str(tmp_path / "c")])
    _clean_error(res, "wear.mode = 'dry'", "hipwear run")
    assert not (tmp_path / "c").exists()


def test_loads_the_fluid_cannot_carry_are_named():
    import pytest

    from hipwear.config import ConfigError, override_scenario, preset
    from hipwear.model import check_loads

    tiny = {"numerics.n_theta": 16, "numerics.n_phi": 16}
    for inc in (0.0, 45.0, 89.0):
        check_loads(override_scenario(preset("quick"), {**tiny, "bearing.inclination_deg": inc}))
    # at 90° the load lies in the rim plane (its axial part is rounding): no p ≥ 0 carries it
    with pytest.raises(ConfigError, match="along its rim"):
        check_loads(override_scenario(preset("quick"), {**tiny, "bearing.inclination_deg": 90}))
    # the ISO gait allows a swing load of 0, which no film can carry
    zero = override_scenario(preset("quick"), {**tiny, "gait.kind": "iso14242",
                                               "gait.swing_load": 0.0})
    with pytest.raises(ConfigError, match=r"the load is zero"):
        check_loads(zero)


def test_bad_config_gives_one_clear_message(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[bearing]\nradial_clearance = -1e-6\n")
    res = runner.invoke(app, ["cycle", str(cfg), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "bearing.radial_clearance" in res.output and "Traceback" not in res.output


def test_cycle_command_writes_netcdf_and_figures(tmp_path, monkeypatch):
    import hipwear.plots as plots

    titles = {}
    save = plots._save

    def keep(fig, path):  # saved as ever; what each figure's title says is kept
        titles[Path(path).name] = fig.get_suptitle()
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    cfg = tmp_path / "c.toml"
    cfg.write_text('name = "trial cup"\n'
                   "[numerics]\nn_theta = 24\nn_phi = 24\nsteps_per_cycle = 8\n")
    out = tmp_path / "cyc"
    res = runner.invoke(app, ["cycle", str(cfg), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert titles == {k: "trial cup" for k in ("cycle.png", "film_contours.png",
                                               "ml_section.png")}
    with xr.open_dataset(out / "cycle.nc", engine="h5netcdf") as ds:
        assert ds.sizes["step"] == 8
        assert float(ds["load_residual"].max()) <= 1e-4
        assert "scenario" in ds.attrs and ds["h_min"].attrs["units"] == "m"
        for name, var in {**ds.data_vars, **ds.coords}.items():
            assert var.attrs.get("long_name"), name
            assert name == "component" or var.attrs.get("units"), name
    for name in ("cycle.png", "film_contours.png", "ml_section.png", "gait.png"):
        assert (out / name).stat().st_size > 1000


def test_plot_gait_for_every_example(tmp_path):
    for name in ("prosim", "iso14242", "csv_gait", "steady"):
        out = tmp_path / name
        res = runner.invoke(app, ["plot", "gait", str(ROOT / "examples" / f"{name}.toml"),
                                  "-o", str(out)])
        assert res.exit_code == 0, res.output
        assert (out / "gait.png").stat().st_size > 1000


def test_steady_example_is_a_hamrock_dowson_case(tmp_path):
    res = runner.invoke(app, ["cycle", str(ROOT / "examples" / "steady.toml"), "-o",
                              str(tmp_path)])
    assert res.exit_code == 0, res.output
    with xr.open_dataset(tmp_path / "cycle.nc", engine="h5netcdf") as ds:
        h = ds["h_min"].values
        p_max = float(ds["p_max"].max())
    scenario = load_scenario(ROOT / "examples" / "steady.toml")
    # the boundary film (20 nm) binds in the side lobes at 3 kN (docs/verification.md): there a
    # contact row's residual is (h − h_b) / K₀₀ (K₀₀ the self-influence coefficient), so a
    # solution that meets |Φ| ≤ tol·p_ref has |h − h_b| ≤ tol·p_ref·K₀₀. p_ref is the largest
    # pressure of the step's iterates, ≥ its p_max, so the bound with p_max is the stricter
    # one: 1.7e-13 m (4.6e-14 measured)
    row_bound = scenario.numerics.pressure_tolerance * p_max * build_model(scenario).solver.k_self
    assert abs(h - scenario.wear.boundary_film).max() <= row_bound
    # a constant gait is a steady solve: every step has the same film, to what two solutions
    # of that tolerance can differ by there
    assert h.max() - h.min() <= 2.0 * row_bound


def _clean_error(res, *fragments):
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and res.exception is None or isinstance(
        res.exception, SystemExit), res.output
    for f in fragments:
        assert f in res.output, res.output


def test_an_output_path_that_is_a_file_is_refused_before_computing(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    cfg = tmp_path / "c.toml"
    cfg.write_text("[numerics]\nn_theta = 16\nn_phi = 16\nsteps_per_cycle = 8\n")
    for args in (["run", str(cfg)], ["cycle", str(cfg)], ["study", "--config", str(cfg)],
                 ["plot", "gait", str(cfg)], ["convergence", str(cfg), "--grid", "16"],
                 ["sweep", str(ROOT / "examples" / "sweep_quick.toml")],
                 ["optimize", str(ROOT / "examples" / "optimize_quick.toml")]):
        res = runner.invoke(app, args + ["-o", str(afile)])
        _clean_error(res, "exists and is not a directory")
    assert afile.read_text() == "x"


def test_convergence_checks_its_whole_plan_first(tmp_path):
    out = tmp_path / "conv"
    for args, fragments in ((["--grid", "16,3"], ["numerics.n_theta = 3", ">= 8"]),
                            (["--steps", "1"], ["numerics.steps_per_cycle = 1"]),
                            (["--grid", "48.7"], ["'48.7' is not an integer"]),
                            (["--grid", "inf"], ["'inf' is not an integer"])):
        res = runner.invoke(app, ["convergence", "--preset", "quick", "-o", str(out)] + args)
        _clean_error(res, *fragments)
        assert not out.exists()  # nothing ran, nothing was written


def test_unwritable_outputs_and_unknown_cases_are_clean_errors(tmp_path):
    res = runner.invoke(app, ["config-reference", "-o", str(tmp_path / "no" / "x.md")])
    _clean_error(res, "cannot be written")
    res = runner.invoke(app, ["write-config", "quick", "-o", str(tmp_path / "no" / "x.toml")])
    _clean_error(res, "cannot be written")
    res = runner.invoke(app, ["verify", "-k", "no-such-case"])
    _clean_error(res, "no verification case", "elastic/dcfft",
                 "a ProSim cycle marched in segments (cycle segments)")


def test_run_and_resume_keep_to_what_the_directory_holds(tmp_path):
    from hipwear.config import preset, save_scenario
    from hipwear.runs import load_run_options, save_run_options

    # a finished result without its checkpoint is still not overwritten unasked
    done = tmp_path / "done"
    done.mkdir()
    (done / "result.nc").write_text("a result")
    res = runner.invoke(app, ["run", "--preset", "quick", "-o", str(done)])
    _clean_error(res, "already holds a finished run (result.nc)", "--overwrite")
    assert (done / "result.nc").read_text() == "a result"
    # resume keeps the run's --map-every and refuses another
    half = tmp_path / "half"
    half.mkdir()
    save_scenario(preset("quick"), half / "scenario.toml")
    save_run_options(half, map_every=2)
    assert load_run_options(half) == {"map_every": 2}
    res = runner.invoke(app, ["resume", str(half), "--map-every", "3"])
    _clean_error(res, "--map-every 3", "started with --map-every 2")
    (half / "run.json").write_text('{"map_every": 0}')
    res = runner.invoke(app, ["resume", str(half)])
    _clean_error(res, "run.json", "map_every = 0")
    res = runner.invoke(app, ["resume", str(tmp_path / "nowhere")])
    _clean_error(res, "no such directory")
    # `run` writes run.json before scenario.toml: stopped between the two, the directory says
    # how to start again (and is never taken for an old one, which resumes with --map-every 1)
    early = tmp_path / "early"
    early.mkdir()
    save_run_options(early, map_every=3)
    res = runner.invoke(app, ["resume", str(early)])
    _clean_error(res, "holds no scenario.toml", f"hipwear run CONFIG -o {early}")
    # ... and `run` takes such a directory as empty (no --overwrite needed)
    import hipwear.cli

    started = []
    monkey_execute = hipwear.cli._execute
    hipwear.cli._execute = lambda sc, out, **kw: started.append(out)
    try:
        res = runner.invoke(app, ["run", "--preset", "quick", "-o", str(early)])
    finally:
        hipwear.cli._execute = monkey_execute
    assert res.exit_code == 0, res.output
    assert started == [early] and (early / "scenario.toml").exists()


def test_outputs_that_cannot_be_written_are_refused_before_any_work(tmp_path, monkeypatch):
    # as root chmod does not stop a write: the probe file's creation is made to fail instead
    import tempfile

    real = tempfile.TemporaryFile

    def denied(*a, dir=None, **k):
        if dir is not None and Path(dir).resolve().is_relative_to(tmp_path / "ro"):
            raise PermissionError(13, "Permission denied")
        return real(*a, dir=dir, **k)

    from hipwear.config import preset, save_scenario
    from hipwear.runs import save_run_options

    ro = tmp_path / "ro"
    ro.mkdir()
    monkeypatch.setattr(tempfile, "TemporaryFile", denied)
    for args in (["run", "--preset", "quick", "-o", str(ro)],
                 ["cycle", "--preset", "quick", "-o", str(ro)],
                 ["convergence", "--grid", "16", "-o", str(ro / "c")]):
        res = runner.invoke(app, args)
        _clean_error(res, "cannot be written (Permission denied)")
    assert list(ro.iterdir()) == []
    # a run begun there: resume says so before it computes (a finished one would only say
    # it is finished, which needs no write)
    save_scenario(preset("quick"), ro / "scenario.toml")
    save_run_options(ro, map_every=1)
    res = runner.invoke(app, ["resume", str(ro)])
    _clean_error(res, "cannot be written (Permission denied)")
    assert sorted(p.name for p in ro.iterdir()) == ["run.json", "scenario.toml"]


def test_resume_takes_only_what_hipwear_run_began(tmp_path):
    from hipwear.config import preset, save_scenario
    from hipwear.runs import save_run_options

    # another command's output with a scenario beside it is not turned into a run
    cyc = tmp_path / "cyc"
    cyc.mkdir()
    save_scenario(preset("quick"), cyc / "scenario.toml")
    (cyc / "cycle.nc").write_bytes(b"")
    res = runner.invoke(app, ["resume", str(cyc)])
    _clean_error(res, "not a run begun by `hipwear run`", "hipwear cycle")
    assert not (cyc / "checkpoint.npz").exists()
    # a checkpoint that is not one: said so, with the way out (not numpy's pickle advice)
    bad = tmp_path / "bad"
    bad.mkdir()
    save_scenario(preset("quick"), bad / "scenario.toml")
    save_run_options(bad, map_every=1)
    (bad / "checkpoint.npz").write_bytes(bytes(range(256)) * 40)
    res = runner.invoke(app, ["resume", str(bad)])
    _clean_error(res, "is not a checkpoint (not an .npz archive)", "--overwrite")
    assert "pickle" not in res.output


def test_a_failed_first_update_says_none_finished(tmp_path, monkeypatch):
    import hipwear.runs
    from hipwear.lubrication.ehl import ConvergenceError

    def fails(*a, **k):
        raise ConvergenceError("EHL step did not converge", [1.0, 0.5], {})

    monkeypatch.setattr(hipwear.runs, "run_in_directory", fails)
    res = runner.invoke(app, ["run", "--preset", "quick", "-o", str(tmp_path / "r")])
    assert res.exit_code == 3 and "No update finished." in res.output
    assert "finished updates are kept" not in res.output


def test_convergence_lists_and_write_config_refuse_what_would_mislead(tmp_path):
    out = tmp_path / "conv"
    for args, fragments in ((["--grid", "16,16"], ["16 is given twice", "distinct"]),
                            (["--steps", "8,16,8"], ["8 is given twice"]),
                            (["--grid", ",,"], ["--grid ',,': no values"])):
        res = runner.invoke(app, ["convergence", "--preset", "quick", "-o", str(out)] + args)
        _clean_error(res, *fragments)
        assert not out.exists()
    cfg = tmp_path / "mine.toml"
    cfg.write_text("# my own scenario\n")
    res = runner.invoke(app, ["write-config", "quick", "-o", str(cfg)])
    _clean_error(res, "exists", "--overwrite")
    assert cfg.read_text() == "# my own scenario\n"
    res = runner.invoke(app, ["write-config", "quick", "-o", str(cfg), "--overwrite"])
    from hipwear.config import preset

    assert res.exit_code == 0 and load_scenario(cfg) == preset("quick")


def test_a_sweep_dry_run_with_an_invalid_case_exits_1(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\npreset = "quick"\n[parameters]\n'
                    '"bearing.radial_clearance" = [20e-6, -25e-6]\n')
    res = runner.invoke(app, ["sweep", str(spec), "--dry-run"])
    assert res.exit_code == 1 and "1 invalid" in res.output
    spec.write_text('[sweep]\npreset = "quick"\n[parameters]\n'
                    '"bearing.radial_clearance" = [20e-6, 25e-6]\n')
    res = runner.invoke(app, ["sweep", str(spec), "--dry-run"])
    assert res.exit_code == 0 and "0 invalid" in res.output
