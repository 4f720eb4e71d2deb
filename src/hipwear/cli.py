"""The ``hipwear`` command line (the only module that prints for users)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="hipwear: lubricated wear of hip-replacement bearings (EHL + film-dependent "
         "Archard wear).",
)
plot_app = typer.Typer(no_args_is_help=True, help="Draw figures.")
app.add_typer(plot_app, name="plot")


@app.callback()
def _main() -> None:
    """hipwear: lubricated wear of hip-replacement bearings (EHL + film-dependent Archard
    wear)."""
    # one BLAS thread in this process and the ones it starts, unless the user set the
    # threads (OPENBLAS_NUM_THREADS and the like): the runs' parallelism is their processes
    from ._blas import pin_one_thread

    pin_one_thread()


_CONFIG_HELP = "Scenario TOML (built-in paper defaults if omitted)."
_PRESET_HELP = "Preset under the config: paper | quick."


def _fail(message: str, code: int = 2) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _out_dir(out: Path, option: str = "-o", create: bool = True) -> Path:
    """``out`` as an output directory, created now unless not ``create`` (before any
    computing): a clean error when it is a file, cannot be made or cannot be written."""
    if out.exists() and not out.is_dir():
        _fail(f"{option} {out}: exists and is not a directory; give a directory")
    if create:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            _fail(f"{option} {out}: cannot create the directory ({exc.strerror})")
    _writable(out, option)
    return out


def _writable(out: Path, option: str) -> None:
    """Fail cleanly unless a file can be made in the directory ``out`` (or, where it does
    not exist yet, in the nearest folder above it that does, where it would be made):
    what permission bits alone do not tell (another owner, a read-only file system)."""
    import tempfile

    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        what = "the directory" if probe == out else f"{probe}, where it would be made,"
        _fail(f"{option} {out}: {what} cannot be written ({exc.strerror or exc})")


def _loads_checked(scenario) -> None:
    """The gait's loads against the cup (:func:`hipwear.model.check_loads`), before any
    directory is touched or any work begins."""
    from .config import ConfigError
    from .model import check_loads

    try:
        check_loads(scenario)
    except ConfigError as exc:
        _fail(str(exc))


def _load(config: Path | None, preset: str | None):
    from .config import ConfigError, load_scenario
    from .config import preset as preset_scenario

    try:
        if config is None:
            return preset_scenario(preset or "paper")
        return load_scenario(config, preset=preset)
    except ConfigError as exc:
        _fail(str(exc))


@app.command()
def verify(
    json_out: bool = typer.Option(False, "--json", help="Print the table as a JSON list."),
    select: str | None = typer.Option(None, "--select", "-k",
                                      help="Only cases whose name, or label in the "
                                      "table's case column, contains this."),
) -> None:
    """Run the verification ladder (DESIGN §5) and print case, quantity, reference, value,
    relative error, tolerance and pass. Exit status 1 when any case fails."""
    from .verification import case_label, case_names, rows_to_table, run_all, selected

    if select and not any(selected(name, select) for name in case_names()):
        _fail(f"-k {select!r}: no verification case's name or label contains it; the cases: "
              + ", ".join(name if case_label(name) == name else f"{name} ({case_label(name)})"
                          for name in case_names()))
    rows = run_all(select)
    if json_out:
        typer.echo(json.dumps([r.to_dict() for r in rows], indent=1, default=float))
    else:
        from rich.console import Console
        from rich.table import Table

        table = Table(title="hipwear verification")
        header, *body = rows_to_table(rows)
        for h in header:
            table.add_column(h, overflow="fold")
        for r in body:
            table.add_row(*r, style=None if r[-1] == "yes" else "bold red")
        Console(width=160).print(table)
        n_fail = sum(not r.passed for r in rows)
        typer.echo(f"{len(rows) - n_fail} passed, {n_fail} failed")
    if not rows or any(not r.passed for r in rows):
        raise typer.Exit(1)


@plot_app.command("gait")
def plot_gait_cmd(
    config: Path | None = typer.Argument(None, help=_CONFIG_HELP),
    out: Path = typer.Option(Path("."), "-o", "--out", help="Output directory."),
    preset: str | None = typer.Option(None, "--preset", help=_PRESET_HELP),
) -> None:
    """Draw the gait of a scenario: load and angular velocities over one cycle (Fig. 2)."""
    from .model import gait_samples
    from .plots import plot_gait

    scenario = _load(config, preset)
    samples = gait_samples(scenario)
    _out_dir(out)
    path = out / "gait.png"
    plot_gait(samples, path)
    typer.echo(f"wrote {path}")


def _progress_bar(total: int, label: str):
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

    from .progress import LoggedProgress

    prog = LoggedProgress(TextColumn("[bold]{task.description}"), BarColumn(),
                          TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                          transient=False)
    task = prog.add_task(label, total=total)
    return prog, task


@app.command()
def cycle(
    config: Path | None = typer.Argument(None, help=_CONFIG_HELP),
    out: Path = typer.Option(Path("cycle"), "-o", "--out", help="Output directory."),
    preset: str | None = typer.Option(None, "--preset", help=_PRESET_HELP),
) -> None:
    """One periodic transient lubrication cycle: NetCDF file and figures (Figs. 8–9).

    A constant gait makes it a steady solve (e.g. examples/steady.toml). On meshes of 96
    cells per direction and more, the cycle starts from the periodic cycle of the mesh halved
    (itself started so), as the first update of a wear run does."""
    from .config import ConfigError
    from .lubrication.ehl import ConvergenceError
    from .model import build_model
    from .plots import plot_cycle, plot_film_contours, plot_gait, plot_ml_section
    from .results import cycle_dataset, load_peaks, write_dataset
    from .simulation import first_cycle

    scenario = _load(config, preset)
    if scenario.wear.mode == "dry":
        _fail("wear.mode = 'dry': `hipwear cycle` solves the lubricated cycle (its film and "
              "pressure, Figs. 8–9), which a dry contact has not; run the dry Archard "
              "baseline with `hipwear run`, or drop wear.mode for the lubricated cycle")
    _loads_checked(scenario)
    _out_dir(out)
    try:
        model = build_model(scenario)
    except ConfigError as exc:
        _fail(str(exc))
    s = model.samples
    prog, task = _progress_bar(s.n_steps, "cycle steps")
    done: dict[str, int] = {}

    def progress(mesh, k, n):
        done[mesh] = done.get(mesh, 0) + 1
        prog.update(task, completed=k,
                    description=f"cycle steps, {mesh} (pass {1 + (done[mesh] - 1) // n})")

    try:
        with prog:
            cyc = first_cycle(model, progress=progress)
    except ConvergenceError as exc:
        _fail(str(exc), 3)
    ds = cycle_dataset(model, cyc)
    path = write_dataset(ds, out / "cycle.nc")
    from .config import save_scenario

    save_scenario(scenario, out / "scenario.toml")
    plot_gait(s, out / "gait.png")
    name = scenario.name or None  # the figures say which scenario they are
    plot_cycle(ds, out / "cycle.png", title=name)
    plot_film_contours(ds, out / "film_contours.png", steps=load_peaks(s.load),
                       roughness=scenario.wear.roughness, title=name)
    plot_ml_section([ds], ["cycle mean"], out / "ml_section.png", title=name)
    typer.echo(
        f"periodic after {cyc.cycles} cycle(s); h_min over the cycle "
        f"{cyc.h_min.min() * 1e9:.2f} nm, "
        f"p_max {cyc.p_max.max() / 1e6:.2f} MPa; wrote {path} and figures in {out}"
    )


@app.command()
def run(
    config: Path | None = typer.Argument(None, help=_CONFIG_HELP),
    out: Path = typer.Option(Path("run"), "-o", "--out", help="Run directory."),
    preset: str | None = typer.Option(None, "--preset", help=_PRESET_HELP),
    overwrite: bool = typer.Option(False, "--overwrite",
                                   help="Replace a run already in the directory."),
    map_every: int = typer.Option(1, "--map-every", min=1, help="Store wear maps every N updates."),
    serial: bool = typer.Option(False, "--serial",
                                help="March a cycle's segments (numerics.cycle_segments) one "
                                     "after the other in this process (the same result)."),
) -> None:
    """A wear simulation to the total cycles (Eq. 4–12): checkpoints after every update, then
    the result file (NetCDF), the scalar history (CSV) and Figs. 3, 4, 5–6 and 7."""
    from .config import save_scenario
    from .runs import RUN_FIGURES, RUN_FILES, remove_stale_temporaries, save_run_options

    scenario = _load(config, preset)
    _loads_checked(scenario)
    _out_dir(out, create=False)
    held = [name for name in RUN_FILES if (out / name).exists()]
    if held == ["run.json"]:
        held = []  # a run stopped before it wrote its scenario: nothing to keep
    if held and not overwrite:
        finished = (out / "result.nc").exists()
        _fail(f"{out} already holds {'a finished' if finished else 'an unfinished'} run "
              f"({', '.join(held)}); "
              + ("" if finished else f"continue it with `hipwear resume {out}`, or ")
              + "pass --overwrite to start again, or choose another -o directory")
    _out_dir(out)
    for name in RUN_FILES + RUN_FIGURES:
        if (out / name).exists():
            (out / name).unlink()
    remove_stale_temporaries(out)
    # run.json first: a directory with scenario.toml and no run.json is one written before
    # run.json existed, which resume takes as --map-every 1 (runs.py)
    save_run_options(out, map_every=map_every)
    save_scenario(scenario, out / "scenario.toml")
    _execute(scenario, out, map_every=map_every, serial=serial)


def _execute(scenario, out: Path, state=None, map_every: int = 1, serial: bool = False) -> None:
    from .config import ConfigError
    from .lubrication.ehl import ConvergenceError
    from .runs import run_in_directory

    try:
        state = run_in_directory(scenario, out, state=state, map_every=map_every,
                                 processes=not serial)
    except ConfigError as exc:  # what only the built model can tell (model.build_model)
        _fail(str(exc))
    except ConvergenceError as exc:
        ck = out / "checkpoint.npz"
        _fail(f"{exc}\n" + (f"The finished updates are kept in {ck}." if ck.exists()
                            else "No update finished."), 3)
    r = state.records[-1]
    typer.echo(f"done: {state.cycles_done} cycles in {state.seconds:.1f} s; total wear "
               f"{(r['cup_volume'] + r['head_volume']) * 1e9:.4f} mm³ (cup "
               f"{r['cup_volume'] * 1e9:.4f}, head {r['head_volume'] * 1e9:.4f}); wrote "
               f"{out / 'result.nc'}")


@app.command()
def resume(
    run_dir: Path = typer.Argument(..., help="A run directory written by `hipwear run`."),
    map_every: int | None = typer.Option(None, "--map-every", min=1,
                                         help="Store wear maps every N updates (default: "
                                              "what the run was started with)."),
    serial: bool = typer.Option(False, "--serial",
                                help="March a cycle's segments (numerics.cycle_segments) one "
                                     "after the other in this process (the same result)."),
) -> None:
    """Continue a run that was stopped or killed, from its last checkpoint."""
    from .config import scenario_hash
    from .simulation import CheckpointError, load_checkpoint

    cfg = run_dir / "scenario.toml"
    if not run_dir.exists():
        _fail(f"{run_dir}: no such directory")
    if not run_dir.is_dir():
        _fail(f"{run_dir}: not a directory; give a run directory written by `hipwear run`")
    if not cfg.exists():
        if (run_dir / "run.json").exists():
            _fail(f"{run_dir} holds no scenario.toml: its run was stopped before it began; "
                  f"start it again with `hipwear run CONFIG -o {run_dir}`")
        _fail(f"{run_dir} is not a run directory (no scenario.toml)")
    scenario = _load(cfg, None)
    from .runs import RunFileError, load_run_options, missing_outputs, remove_stale_temporaries

    try:
        started = load_run_options(run_dir).get("map_every")
    except RunFileError as exc:
        _fail(str(exc))
    if started is None:  # a run directory older than run.json, or a study's run: as given
        map_every = map_every or 1
    elif map_every is not None and map_every != started:
        _fail(f"--map-every {map_every}: the run in {run_dir} was started with --map-every "
              f"{started}; resume it with that value (or leave the option out)")
    else:
        map_every = started
    ck = run_dir / "checkpoint.npz"
    if not ck.exists():
        if not ((run_dir / "run.json").exists() or (run_dir / "scenario.hash").exists()):
            # not begun by `hipwear run` (which writes run.json first) nor by a study (its
            # scenario.hash): another command's output with a scenario beside it, which
            # must not turn into a run unasked
            what = (" (cycle.nc: the output of `hipwear cycle`)"
                    if (run_dir / "cycle.nc").exists() else "")
            _fail(f"{run_dir} holds no checkpoint and no run.json: not a run begun by "
                  f"`hipwear run`{what}; start one with `hipwear run CONFIG -o DIR`")
        typer.echo(f"{run_dir}: no checkpoint yet; starting from the beginning", err=True)
        state = None
    else:
        try:
            state = load_checkpoint(ck, scenario_hash(scenario))
        except CheckpointError as exc:
            _fail(str(exc) + (f"; it is damaged: start the run again with `hipwear run "
                              f"CONFIG -o {run_dir} --overwrite`" if exc.damaged else ""))
        if state.finished:
            missing = missing_outputs(run_dir)
            if not missing:
                typer.echo(f"{run_dir}: the run is already finished ({state.cycles_done} "
                           "cycles)")
                return
            # stopped while it wrote its outputs: they are written again from the checkpoint
            typer.echo(f"{run_dir}: the run is finished but lacks {', '.join(missing)}; "
                       "writing its outputs", err=True)
    _loads_checked(scenario)
    _writable(run_dir, "resume")  # only now: a finished run on a read-only disk says so above
    remove_stale_temporaries(run_dir)
    _execute(scenario, run_dir, state, map_every=map_every, serial=serial)


@app.command()
def study(
    preset: str | None = typer.Option(None, "--preset", help="paper | quick (default quick)."),
    config: Path | None = typer.Option(None, "--config", help="Any scenario TOML; a "
                                          "non-spherical cup_shape in it is compared too."),
    out: Path = typer.Option(Path("study"), "-o", "--out", help="Output directory."),
    dry: bool = typer.Option(True, "--dry/--no-dry", help="Also run the dry Archard baseline."),
    verify_table: bool = typer.Option(True, "--verify/--no-verify",
                                      help="Put the verification table in the report."),
    serial: bool = typer.Option(False, "--serial",
                                help="March a cycle's segments (numerics.cycle_segments) one "
                                     "after the other in this process (the same result)."),
) -> None:
    """The pre-worn cup study: spherical run, Gaussian fit (Eq. 3), pre-worn run, comparison.

    Writes both NetCDF result files, fit.json, summary.json, the figures and report.html.
    A stopped study resumes: finished runs are read back, an unfinished one continues."""
    from .config import ConfigError, dump_scenario
    from .lubrication.ehl import ConvergenceError
    from .model import gait_samples
    from .plots import (
        plot_gait,
        plot_ml_sections,
        plot_peak_films,
        plot_step_wear_runs,
        plot_volumes,
        plot_wear_maps,
        plot_wear_rate,
    )
    from .report import study_report
    from .runs import run_in_directory
    from .studies import preworn_study

    base = _load(config, preset or (None if config else "quick"))
    _loads_checked(base)
    _out_dir(out)

    def runner(sc, d):
        run_in_directory(sc, d, label=sc.name or "run", processes=not serial)

    try:
        res = preworn_study(base, out, runner, with_dry=dry, log=typer.echo)
    except ConfigError as exc:
        _fail(str(exc))
    except ConvergenceError as exc:
        _fail(f"{exc}\nFinished runs and checkpoints are kept in {out}; rerun to continue.", 3)
    runs = res["runs"]
    lub = [r for r in runs if r.scenario.wear.mode == "lubricated"]
    dsets = [r.dataset for r in lub]
    labels = [r.label for r in lub]
    figs = {}
    figs["Fig. 2 – gait (load and angular velocities)"] = plot_gait(
        gait_samples(base), out / "fig2_gait.png")
    figs["Fig. 3 – accumulated wear of cup and head"] = plot_volumes(
        [r.dataset for r in runs], [r.label for r in runs], out / "fig3_volumes.png")
    figs["Fig. 4 – wear rate (cup + head)"] = plot_wear_rate(
        [r.dataset for r in runs], [r.label for r in runs], out / "fig4_wear_rate.png")
    phi_c = 90.0 + base.bearing.inclination_deg
    for r, tag in zip(lub, ("fig5", "fig6", "fig6b", "fig6c")):
        figs[f"{'Fig. 5' if tag == 'fig5' else 'Fig. 6'} – wear of the {r.label} joint"] = \
            plot_wear_maps(r.dataset, out / f"{tag}_wear_{r.directory.name}.png", phi_c,
                           title=r.label)
    figs["Fig. 7 – share of the cycle's wear per time step"] = plot_step_wear_runs(
        dsets, labels, out / "fig7_step_wear.png")
    figs["Fig. 8 – film at the two load peaks of the last cycle"] = plot_peak_films(
        dsets, labels, out / "fig8_peak_films.png", roughness=base.wear.roughness)
    figs["Fig. 9 – cycle-averaged pressure and film, medial–lateral section"] = \
        plot_ml_sections(dsets, labels, out / "fig9_ml_section.png")
    rows = None
    if verify_table:
        from .verification import run_all

        typer.echo("verification table …")
        rows = run_all()
    path = study_report(res["summary"], figs, dump_scenario(base), rows, out / "report.html")
    red = res["summary"]["reductions"]
    fit = res["fit"]
    typer.echo(f"fit d = {fit.depth * 1e6:.3f} µm, σ = {fit.sigma_deg:.2f}°; pre-worn cup: "
               f"{100 * red['total']:.0f} % less total wear, {100 * red['steady']:.0f} % lower "
               f"steady-state rate; report: {path}")


BAR_WIDTH = 12


def _fit_counts(prog, label: str, total: int, counts: str) -> str:
    """``counts`` cut (with "…") to the width a live bar's other columns leave on the
    terminal; whole where the progress prints plain lines (a log file)."""
    if prog.plain:
        return counts
    # label, bar, "k/N finished", "elapsed h:mm:ss", "ETA h:mm:ss" and the spaces between
    other = len(label) + BAR_WIDTH + 2 * len(str(total)) + 10 + 15 + 11 + 6
    room = max(prog.console.width - other - 1, 8)
    return counts if len(counts) <= room else counts[:room - 1] + "…"


def _counts(*pairs) -> str:
    """"2 ok, 1 running" from (count, what) pairs; zero counts left out (the first kept)."""
    kept = [f"{n} {what}" for i, (n, what) in enumerate(pairs) if n or i == 0]
    return ", ".join(kept)


def _sweep_progress(total: int, label: str):
    # the ETA is rich's: the speed over the last SPEED_WINDOW seconds of finished cases or
    # trials, the first sample of the window being only its reference point, so the cases
    # reused and the trials of earlier runs (all counted in the first update) never shorten it
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from .progress import LoggedProgress

    # a short bar, counts without zeros and cut to what the terminal leaves them
    # (:func:`_fit_counts`): on an 80-column terminal a line too wide made rich drop the bar
    # and the times
    prog = LoggedProgress(TextColumn(f"[bold]{label}"), BarColumn(bar_width=BAR_WIDTH),
                          TextColumn("{task.completed}/{task.total} finished"),
                          TextColumn("{task.fields[counts]}"), TextColumn("elapsed"),
                          TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                          transient=False)
    task = prog.add_task(label, total=total, counts="")
    return prog, task


@app.command()
def sweep(
    spec: Path = typer.Argument(..., help="Sweep specification TOML (e.g. "
                                "examples/sweep_quick.toml)."),
    out: Path = typer.Option(Path("sweep"), "-o", "--out",
                             help="Sweep directory (cases/, sweep.nc, summary.csv)."),
    workers: int = typer.Option(2, "--workers", "-w", min=1,
                                help="Worker processes of the local cluster (one thread each)."),
    scheduler: str | None = typer.Option(None, "--scheduler",
                                         help="Address of a running Dask scheduler (e.g. "
                                         "tcp://host:8786) instead of a local cluster."),
    retry_failed: bool = typer.Option(True, "--retry-failed/--keep-failed",
                                      help="Run cases that failed before again, or keep "
                                      "their error."),
    figures: bool | None = typer.Option(None, "--figures/--no-figures",
                                        help="Per-case figures of the cases run now "
                                        "(default: the spec's sweep.figures); finished "
                                        "cases are read back, not drawn again."),
    dry_run: bool = typer.Option(False, "--dry-run",
                                 help="Validate the spec and list the cases; run nothing."),
) -> None:
    """Run every case of a sweep on Dask (a LocalCluster here, or --scheduler ADDRESS).

    Gathers one NetCDF dataset whose dimensions are the swept parameters (sweep.nc) and a CSV
    summary (one row per case); each case runs in DIR/cases/<hash12>/. Re-running the same
    spec skips finished cases. Exit status 1 when a case failed or was invalid (with
    --dry-run: when a case is invalid)."""
    from .config import ConfigError
    from .sweep import load_sweep_spec, run_sweep

    try:
        sp = load_sweep_spec(spec)
    except ConfigError as exc:
        _fail(str(exc))
    cases = sp.cases()
    bad = [c for c in cases if not c.valid]
    shape = " x ".join(str(n) for n in sp.shape)
    typer.echo(f"sweep {sp.name!r}: {len(cases)} cases ({sp.mode} {shape} of "
               f"{', '.join(sp.parameters)}), {len(bad)} invalid")
    for c in bad:
        vals = ", ".join(f"{k} = {v!r}" for k, v in c.values.items())
        typer.echo(f"  invalid case {c.index} ({vals}): {c.error}", err=True)
    if dry_run:
        for c in cases:
            vals = ", ".join(f"{k} = {v!r}" for k, v in c.values.items())
            typer.echo(f"  case {c.index}: {c.key or 'invalid'}  {vals}")
        if bad:  # as the sweep itself would end
            raise typer.Exit(1)
        return
    _out_dir(out)
    prog, task = _sweep_progress(len(cases), "cases")

    def show(p) -> None:
        prog.update(task, completed=p.finished, counts=_fit_counts(prog, "cases", p.total, _counts(
            (p.done, "ok" + (f" ({p.reused} reused)" if p.reused else "")),
            (p.running, "running"), (p.failed, "failed"), (p.invalid, "invalid"))))

    try:
        with prog:
            res = run_sweep(sp, out, workers=workers, scheduler=scheduler,
                            retry_failed=retry_failed, figures=figures, progress=show)
    except ConnectionError as exc:
        _fail(str(exc))
    except KeyboardInterrupt:
        _fail(f"interrupted; finished cases are kept in {out / 'cases'}: run the same command "
              "again to continue", 130)
    for c, r in zip(res.cases, res.records):
        if r["status"] == "failed":
            typer.echo(f"  case {c.index} ({r['hash'][:12]}) failed: {r['error_type']}: "
                       f"{r['error'].splitlines()[0] if r['error'] else ''}", err=True)
    n_ok, n_fail, n_inv = res.count("ok"), res.count("failed"), res.count("invalid")
    # "read back": finished before, ok or (with --keep-failed) failed
    typer.echo(f"{n_ok} ok, {n_fail} failed, {n_inv} invalid ({res.ran} run now, "
               f"{res.reused} read back); wrote {res.files['dataset']} and "
               f"{res.files['summary']}")
    if n_fail or n_inv:
        raise typer.Exit(1)


@app.command()
def optimize(
    spec: Path = typer.Argument(..., help="Optimisation specification TOML (e.g. "
                                "examples/optimize_quick.toml)."),
    out: Path = typer.Option(Path("optimize"), "-o", "--out",
                             help="Output directory (study, cases/, best design, figures)."),
    trials: int | None = typer.Option(None, "--trials", "-n", min=1,
                                      help="Total trials of the study (default: the spec's "
                                      "optimize.trials)."),
    in_flight: int | None = typer.Option(None, "--in-flight", min=1,
                                         help="Trials evaluated at once (default: the spec's "
                                         "optimize.in_flight)."),
    workers: int = typer.Option(2, "--workers", "-w", min=1,
                                help="Worker processes of the local cluster (one thread each)."),
    scheduler: str | None = typer.Option(None, "--scheduler",
                                         help="Address of a running Dask scheduler instead of "
                                         "a local cluster."),
    storage: str | None = typer.Option(None, "--storage",
                                       help="Optuna storage, any SQLAlchemy URL (default "
                                       "sqlite:///DIR/optuna.db)."),
    study_name: str | None = typer.Option(None, "--study-name",
                                          help="Study name (default: the spec's "
                                          "optimize.name)."),
) -> None:
    """Search the design space of a spec (cup shape family and parameters, any scenario field)
    for the least wear with Optuna, trials evaluated on Dask. A stopped study resumes.

    Writes study.json (the directory's study), best_scenario.toml, best.json, trials.csv,
    importances.json, fig_history.png and fig_importances.png. Exit status 1 when no trial
    has completed; failed trials (a design the solver cannot run is a finding of the
    search) are counted on stderr and listed in trials.csv."""
    import optuna

    from .config import ConfigError
    from .optimize import load_optimize_spec, run_optimization

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        sp = load_optimize_spec(spec)
    except ConfigError as exc:
        _fail(str(exc))
    target = trials or sp.trials
    _out_dir(out)
    prog, task = _sweep_progress(target, "trials")

    def show(p) -> None:
        best = "" if p.best_value is None else f", best {p.best_value:.4g}"
        prog.update(task, completed=min(p.finished, target), counts=_fit_counts(
            prog, "trials", target, _counts((p.complete, "complete"), (p.running, "running"),
                                            (p.failed, "failed")) + best))

    try:
        with prog:
            res = run_optimization(sp, out, storage=storage, study_name=study_name,
                                   trials=trials, in_flight=in_flight, workers=workers,
                                   scheduler=scheduler, progress=show)
    except (ConfigError, ConnectionError) as exc:
        _fail(str(exc))
    except KeyboardInterrupt:
        _fail("interrupted; the study is stored: run the same command again to continue", 130)
    except ImportError as exc:
        _fail(f"the storage needs a database driver that is not installed: {exc}")
    except Exception as exc:
        # a storage URL that SQLAlchemy cannot parse or open (its own exception types)
        if type(exc).__module__.split(".")[0] != "sqlalchemy":
            raise
        _fail(f"--storage {storage or 'sqlite:///' + str(out / 'optuna.db')!r}: "
              f"{str(exc).splitlines()[0]}")
    typer.echo(f"study {res.study.study_name!r} in {res.storage}: {len(res.study.trials)} "
               f"trials ({res.new_trials} new)")
    failed = [t for t in res.study.trials if t.state == optuna.trial.TrialState.FAIL]
    if failed:
        errors = list(dict.fromkeys(t.user_attrs.get("error") or "(no message)"
                                    for t in failed))
        typer.echo(f"{len(failed)} of {len(res.study.trials)} trials failed (see trials.csv); "
                   + "; ".join(e.splitlines()[0] for e in errors[:3])
                   + (f"; and {len(errors) - 3} other errors" if len(errors) > 3 else ""),
                   err=True)
    if res.best is None:
        typer.echo("no completed trial yet", err=True)
        raise typer.Exit(1)
    b = res.best
    params = ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v!r}"
                       for k, v in b["params"].items())
    typer.echo(f"best: trial {b['trial']}, {b['objective']} = {b['value']:.6g} ({params})")
    if res.importances:
        imp = ", ".join(f"{k} {v:.2f}" for k, v in res.importances.items())
        typer.echo(f"importances: {imp}")
    else:
        typer.echo(f"importances: none ({res.importance_note})")
    typer.echo("wrote " + ", ".join(str(p) for p in res.files.values()))


@app.command()
def convergence(
    config: Path | None = typer.Argument(None, help="Base scenario (default: the quick preset)."),
    preset: str | None = typer.Option(None, "--preset"),
    out: Path = typer.Option(Path("convergence"), "-o", "--out"),
    grid: str = typer.Option("", "--grid", help="Mesh nodes per direction, e.g. 32,48,64."),
    steps: str = typer.Option("", "--steps", help="Steps per cycle, e.g. 16,32,64."),
    update_cycles: str = typer.Option("", "--update-cycles",
                                      help="Cycles per update, e.g. 200000,100000,50000."),
) -> None:
    """Numerical convergence of the wear volume at the total cycles: one parameter varied at
    a time (mesh, steps per cycle, cycles per update); writes convergence.csv/json."""
    from .config import ConfigError
    from .lubrication.ehl import ConvergenceError
    from .runs import run_in_directory
    from .studies import convergence_study

    def ints(text: str, name: str) -> tuple[int, ...]:
        vals = []
        for v in (v.strip() for v in text.split(",")):
            if not v:
                continue
            try:
                x = float(v)
            except ValueError:
                x = math.nan
            if not (math.isfinite(x) and x == int(x)):
                _fail(f"--{name} {text!r}: {v!r} is not an integer; expected comma-separated "
                      "integers, e.g. 32,48,64")
            if int(x) in vals:
                _fail(f"--{name} {text!r}: {int(x)} is given twice; give distinct values "
                      "(a repeated one would show a change of 0 %)")
            vals.append(int(x))
        if text.strip() and not vals:
            _fail(f"--{name} {text!r}: no values; expected comma-separated integers, e.g. "
                  "32,48,64")
        return tuple(vals)

    base = _load(config, preset or (None if config else "quick"))
    plan = dict(grids=ints(grid, "grid"), steps=ints(steps, "steps"),
                update_cycles=ints(update_cycles, "update-cycles"))
    if not any(plan.values()):
        _fail("give at least one of --grid, --steps, --update-cycles")
    _out_dir(out, create=False)  # made by the study once its whole plan is valid
    try:
        rows = convergence_study(base, out, lambda sc, d: run_in_directory(sc, d),
                                 log=typer.echo, **plan)
    except ConfigError as exc:
        _fail(str(exc))
    except ConvergenceError as exc:
        _fail(str(exc), 3)
    for r in rows:
        ch = "" if r["change_to_finer"] is None else f"  change to finer {r['change_to_finer']:.2%}"
        typer.echo(f"{r['parameter']:>18} = {r['value']:>8}: total wear "
                   f"{r['total_volume'] * 1e9:.4f} mm³{ch}")


@app.command("config-reference")
def config_reference_cmd(
    out: Path | None = typer.Option(None, "-o", "--out", help="Write to this file."),
) -> None:
    """Print the scenario configuration reference (Markdown), generated from the schema."""
    from .schema_doc import config_reference

    text = config_reference()
    if out is None:
        typer.echo(text, nl=False)
    else:
        try:
            out.write_text(text, encoding="utf-8")
        except OSError as exc:
            _fail(f"-o {out}: cannot be written ({exc.strerror})")
        typer.echo(f"wrote {out}")


@app.command("write-config")
def write_config(
    preset: str = typer.Argument("paper", help="paper | quick"),
    out: Path = typer.Option(Path("scenario.toml"), "-o", "--out"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing file."),
) -> None:
    """Write a preset as a TOML file to start a scenario from."""
    from .config import ConfigError, save_scenario

    scenario = _load(None, preset)
    if out.is_dir():
        _fail(f"-o {out}: is a directory; give a file name, e.g. {out / 'scenario.toml'}")
    if out.exists() and not overwrite:
        # a scenario file is the user's own work: not replaced unasked
        _fail(f"-o {out}: exists; pass --overwrite to replace it, or choose another file")
    try:
        save_scenario(scenario, out)
    except ConfigError as exc:
        _fail(str(exc))
    typer.echo(f"wrote {out}")


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
