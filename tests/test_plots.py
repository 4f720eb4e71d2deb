"""The pre-worn study end to end on a tiny mesh, and what its figures show (hipwear.plots)."""

import json
import re

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

import hipwear.plots as plots
from hipwear.cli import app
from hipwear.studies import PAPER_VALUES

# a 32² mesh, 16 steps a cycle, two updates of 250 000 cycles: ≈ 10 s of solving for the
# three runs; its numbers are not the study's, only its plumbing and figures are tested
TINY = """
[numerics]
n_theta = 32
n_phi = 32
steps_per_cycle = 16
cycles_per_update = 250000
total_cycles = 500000
periodicity_tolerance = 1e-2
couette_scheme = 1
local_newton = false
cycle_segments = 1
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    cfg = root / "tiny.toml"
    cfg.write_text(TINY)
    out = root / "out"
    res = CliRunner().invoke(app, ["study", "--config", str(cfg), "--serial", "--no-verify",
                                   "-o", str(out)])
    assert res.exit_code == 0, res.output
    return cfg, out


def _datasets(out):
    return {name: xr.load_dataset(out / name / "result.nc")
            for name in ("spherical", "preworn", "dry")}


def test_the_study_writes_its_summary_figures_and_report_and_reads_them_back(study):
    cfg, out = study
    summary = json.loads((out / "summary.json").read_text())
    # the runs are keyed by their directories, as the paper block is; the label is inside
    assert set(summary["runs"]) == {"spherical", "preworn", "dry"}
    assert all((out / k / "result.nc").exists() for k in summary["runs"])
    assert {k: v["label"] for k, v in summary["runs"].items()} == {
        "spherical": "spherical", "preworn": "pre-worn", "dry": "dry Archard"}
    assert {"spherical", "preworn"} <= set(summary["paper"]) == set(PAPER_VALUES)
    sph, pre = summary["runs"]["spherical"], summary["runs"]["preworn"]
    assert summary["reductions"]["total"] == pytest.approx(
        1.0 - pre["total_volume"] / sph["total_volume"], rel=1e-12)
    assert summary["failed_runs"] == {}
    for name in ("fig2_gait", "fig3_volumes", "fig4_wear_rate", "fig5_wear_spherical",
                 "fig6_wear_preworn", "fig7_step_wear", "fig8_peak_films", "fig9_ml_section"):
        assert (out / f"{name}.png").stat().st_size > 10_000, name
    text = re.sub(r"<[^>]+>", " ", (out / "report.html").read_text())
    assert "dry Archard: the spherical joint's surfaces" in text
    assert f"{100 * summary['reductions']['total']:.0f} %" in text
    # a second call reads the finished runs back: the same summary, no run made again
    before = {k: (out / k / "result.nc").stat().st_mtime_ns for k in summary["runs"]}
    res = CliRunner().invoke(app, ["study", "--config", str(cfg), "--serial", "--no-verify",
                                   "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "summary.json").read_text()) == summary
    assert {k: (out / k / "result.nc").stat().st_mtime_ns for k in summary["runs"]} == before


def test_the_rate_axis_is_logarithmic_only_for_runs_far_apart():
    # two lubricated joints (medians 0.25 and 0.07) share a linear axis; the dry baseline
    # beside a lubricated run (medians 1.55 and 0.075, 21×) needs a log one
    assert not plots._rate_axis_is_log([np.array([0.4, 0.1]), np.array([0.09, 0.05])])
    assert plots._rate_axis_is_log([np.array([0.4, 0.1, 0.05, 0.05]), np.array([1.5, 1.6])])
    # one run's own running in, however steep, keeps the paper's linear axis
    assert not plots._rate_axis_is_log([np.array([0.43, 0.1, 0.05, 0.038])])
    # a zero rate (a run that wore nothing) keeps the linear axis from 0
    assert not plots._rate_axis_is_log([np.array([0.0, 1.0]), np.array([100.0])])
    assert not plots._rate_axis_is_log([])


@pytest.fixture
def drawn(monkeypatch):
    """The figures the plots draw, kept open instead of saved."""
    figs = []

    def keep(fig, path):
        figs.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    yield figs
    plots.plt.close("all")


def test_what_the_study_figures_show(study, drawn):
    _, out = study
    ds = _datasets(out)
    lub = [ds["spherical"], ds["preworn"]]
    # Fig. 4: on this coarse mesh the dry baseline wears only ≈ 1.6× the lubricated runs,
    # so all three share a linear axis from 0; runs 20× apart (below) get a log one with
    # plain labels at 1, 2, 5
    plots.plot_wear_rate(list(ds.values()), list(ds), "f4.png")
    assert drawn[-1].axes[0].get_yscale() == "linear" and drawn[-1].axes[0].get_ylim()[0] == 0
    fake = [xr.Dataset({"total_rate": ("update", r), "cycles": ("update", [1e5, 2e5, 3e5]),
                        "update_cycles": ("update", [1e5, 1e5, 1e5])})
            for r in ([4e-16, 5e-17, 5e-17], [1.5e-15, 1.6e-15, 1.6e-15])]
    plots.plot_wear_rate(fake, ["lubricated", "dry"], "f4.png")
    ax = drawn[-1].axes[0]
    assert ax.get_yscale() == "log"
    assert ax.get_ylim() == pytest.approx((0.05, 2.0), rel=1e-9)  # 0.05–1.6 to 1-2-5 ends
    ax.figure.canvas.draw()
    labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    assert {"0.05", "0.1", "0.2", "0.5", "1"} <= set(labels), labels
    # Figs. 5–6: cup and head maps on one colour scale, topped by the deeper of the two
    plots.plot_wear_maps(ds["spherical"], "f5.png", title="spherical")
    fig = drawn[-1]
    tops = [c.levels[-1] for a in fig.axes[:4] for c in a.collections if hasattr(c, "levels")]
    deepest = 1e6 * max(float(ds["spherical"]["cup_depth"].values[-1].max()),
                        float(ds["spherical"]["head_depth"].values[-1].max()))
    assert len(tops) == 2 and tops[0] == tops[1] == pytest.approx(deepest, rel=1e-12)
    assert fig.get_suptitle() == "spherical"
    assert fig.axes[2].get_ylim() == fig.axes[3].get_ylim()  # the sections' depth axes
    assert fig.axes[2].get_ylim()[1] >= max(max(ln.get_ydata().max() for ln in a.get_lines())
                                            for a in fig.axes[2:4])
    # Fig. 7: red dots on the cup's share at the last cycle's two load peaks (Fig. 8's steps)
    plots.plot_step_wear_runs(lub, ["spherical", "pre-worn"], "f7.png")
    ax = drawn[-1].axes[3]  # pre-worn, last cycle
    dots = [ln for ln in ax.get_lines() if ln.get_color() == "red"]
    assert len(dots) == 1
    d = ds["preworn"]
    k = d["last_cycle_peak_step"].values.astype(int)
    t = d["step_time"].values
    cup = d["last_cycle_cup_step_volume"].values
    share = 100 * cup / (cup.sum() + d["last_cycle_head_step_volume"].values.sum())
    np.testing.assert_allclose(dots[0].get_xdata(), 100 * t[k] / (t[1] * len(t)), rtol=1e-12)
    np.testing.assert_allclose(dots[0].get_ydata(), share[k], rtol=1e-12)
    # Fig. 9: the log film axis labelled between the decades too
    plots.plot_ml_sections(lub, ["spherical", "pre-worn"], "f9.png")
    ax = drawn[-1].axes[2]
    ax.figure.canvas.draw()
    labels = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    assert any(s.startswith(("2", "5")) for s in labels), labels


def test_a_run_s_own_figures_carry_its_name(study, drawn, monkeypatch, tmp_path):
    import hipwear.results as results
    from hipwear.config import load_scenario
    from hipwear.model import build_model
    from hipwear.runs import finish_run

    # finish_run draws a run's figures (from its dataset, here the finished run's, read
    # back): its maps and its per-step wear say which run they are
    d = study[1] / "preworn"
    sc = load_scenario(d / "scenario.toml")
    ds = xr.load_dataset(d / "result.nc")
    monkeypatch.setattr(results, "simulation_dataset", lambda model, state, sampler: ds)
    monkeypatch.setattr(results, "write_dataset", lambda ds, path: path)

    class _Sim:
        cup_sampler = None

    finish_run(build_model(sc), _Sim(), None, tmp_path)
    assert sc.name == "pre-worn"
    assert [f.get_suptitle() for f in drawn].count("pre-worn") == 2


def test_the_readme_lists_the_history_columns_with_their_units(study):
    # history.csv's header is the per-update variables of result.nc; the README's table
    # gives each one's units, which must be the result file's
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    table = dict(re.findall(r"^\| `(\w+)` \| ([^|]+?) \|", readme, flags=re.M))
    out = study[1]
    for run in ("spherical", "dry"):
        header = (out / run / "history.csv").read_text().splitlines()[0].split(",")
        ds = xr.load_dataset(out / run / "result.nc")
        assert header[0] == "update" and set(header) <= set(table), run
        for k in header[1:]:
            assert table[k] == ds[k].attrs["units"], k
    full = (out / "spherical" / "history.csv").read_text().splitlines()[0].split(",")
    assert [k for k in table if k in full] == full  # the README's order, none missing


def test_the_reproduction_page_is_the_script_s_output(tmp_path):
    # docs/reproduction.md is generated from the stored studies (old summaries keyed their
    # runs by label, the quick study's by directory): the preamble's command rebuilds it
    import shlex
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    pre = (root / "docs" / "src" / "reproduction-preamble.md").read_text()
    cmd = re.search(r"```bash\n(python scripts/reproduction_report\.py.*?)```", pre, re.S)
    args = shlex.split(cmd.group(1).replace("\\\n", " "))
    res = subprocess.run([sys.executable, *args[1:], "--out", str(tmp_path / "r.md")],
                         cwd=root, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "r.md").read_text() == (root / "docs" / "reproduction.md").read_text()
