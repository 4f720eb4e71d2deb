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
    # the rows of the cheap cases carry their case's label
    res = runner.invoke(app, ["verify", "--json", "-k", "model: grid"])
    assert res.exit_code == 0, res.output
    assert {r["case"] for r in json.loads(res.output)} == {case_label("model: grid")}


def test_bad_config_gives_one_clear_message(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[bearing]\nradial_clearance = -1e-6\n")
    res = runner.invoke(app, ["cycle", str(cfg), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "bearing.radial_clearance" in res.output and "Traceback" not in res.output


def test_cycle_command_writes_netcdf_and_figures(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[numerics]\nn_theta = 24\nn_phi = 24\nsteps_per_cycle = 8\n")
    out = tmp_path / "cyc"
    res = runner.invoke(app, ["cycle", str(cfg), "-o", str(out)])
    assert res.exit_code == 0, res.output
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
    _clean_error(res, "holds no scenario.toml", "--overwrite")
