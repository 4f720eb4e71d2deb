"""The command line: verify, config reference, cycle on a tiny grid, clear errors."""

import json
from pathlib import Path

import xarray as xr
from typer.testing import CliRunner

from hipwear.cli import app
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
        # a constant gait is a steady solve: every step has the same film
        assert abs(h.max() - h.min()) <= 1e-6 * h.max()
        # the boundary film (20 nm) binds in the side lobes at 3 kN (docs/verification.md)
        assert 19.9e-9 <= h.min() <= 30e-9
