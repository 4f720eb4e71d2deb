"""The command line's progress: an ETA for slow updates, plain lines where there is no
terminal (a log file, a batch job)."""

import io

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from typer.testing import CliRunner

from hipwear.cli import app
from hipwear.progress import LoggedProgress


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _columns():
    return (TextColumn("job {task.completed}/{task.total}"), BarColumn(), TextColumn("ETA"),
            TimeRemainingColumn())


def test_the_eta_is_known_when_updates_are_slower_than_rich_s_window():
    # a 256² wear update takes 20–60 s; rich's default 30 s window holds one update at a
    # time and never estimates a speed
    clock = Clock()
    ours = LoggedProgress(*_columns(), get_time=clock, console=Console(file=io.StringIO()))
    rich_default = Progress(*_columns(), get_time=clock, disable=True)
    a, b = ours.add_task("run", total=80), rich_default.add_task("run", total=80)
    for k in (1, 2, 3):
        clock.t += 40.0
        ours.update(a, completed=k)
        rich_default.update(b, completed=k)
    assert str(TimeRemainingColumn().render(rich_default.tasks[0])) == "-:--:--"
    # 77 updates left at 40 s each
    assert str(TimeRemainingColumn().render(ours.tasks[0])) == "0:51:20"


def test_work_done_before_the_run_does_not_shorten_the_eta():
    # a resumed sweep counts its reused cases (an optimisation its earlier trials) in the
    # first update: rich takes that sample as the reference of its speed only. The sweep's
    # own progress (hipwear.cli._sweep_progress), updated as the sweep's callback does.
    from hipwear.cli import _sweep_progress

    clock = Clock()
    prog, task = _sweep_progress(10, "cases")
    prog.get_time = clock
    prog.update(task, completed=6, counts="6 ok (6 reused)")
    for k in (7, 8):
        clock.t += 100.0
        prog.update(task, completed=k, counts="")
    eta = [c for c in prog.columns if isinstance(c, TimeRemainingColumn)]
    assert len(eta) == 1
    # two cases in 200 s, two left: 200 s (the six reused would make it 50 s)
    assert str(eta[0].render(prog.tasks[0])) == "0:03:20"


def test_without_a_terminal_a_plain_line_per_interval_and_the_last():
    clock = Clock()
    out = io.StringIO()
    prog = LoggedProgress(*_columns(), get_time=clock, interval=30.0,
                          console=Console(file=out, width=40))
    assert prog.plain and prog.disable
    with prog:
        task = prog.add_task("run", total=5)
        for k in range(1, 6):
            clock.t += 10.0
            prog.update(task, completed=k)
            prog.update(task, completed=k)  # nothing new: no line
    lines = out.getvalue().splitlines()
    # added at 0 s, 3/5 at 30 s (the first 30 s after the last line), 5/5 at the end
    assert [ln.split()[1] for ln in lines] == ["0/5", "3/5", "5/5"]
    assert lines[-1] == "job 5/5 ETA 0:00:00"  # the bar left out, not wrapped at width 40
    assert all("━" not in ln for ln in lines)


def test_on_a_terminal_or_in_a_notebook_it_is_the_live_bar():
    prog = LoggedProgress(*_columns(), console=Console(file=io.StringIO(), force_terminal=True))
    assert not prog.plain and not prog.disable
    prog = LoggedProgress(*_columns(), console=Console(file=io.StringIO(), force_jupyter=True))
    assert not prog.plain and not prog.disable


def test_a_run_logged_to_a_file_shows_its_updates(tmp_path):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text('name = "tiny"\n[numerics]\nn_theta = 16\nn_phi = 16\nsteps_per_cycle = 8\n'
                   'cycles_per_update = 250000\ntotal_cycles = 500000\n')
    res = CliRunner().invoke(app, ["run", str(cfg), "-o", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if ln.startswith("tiny update")]
    assert lines[0].startswith("tiny update 0/2 0 cycles")
    assert lines[-1].startswith("tiny update 2/2 0.500 Mc")
    assert "mm³/Mc elapsed" in lines[-1] and " ETA " in lines[-1]


def test_the_sweep_bar_fits_an_80_column_terminal():
    # the live bar of `hipwear sweep` on an 80-column terminal keeps its bar, elapsed time
    # and ETA with a failure and an invalid case counted (at rich's default 40-column bar
    # the line was too wide and lost them); counts of zero are left out
    from hipwear.cli import _counts, _fit_counts, _sweep_progress

    clock = Clock()
    prog, task = _sweep_progress(120, "cases")
    prog.get_time = clock
    counts = _counts((30, "ok (10 reused)"), (2, "running"), (1, "failed"), (1, "invalid"))
    assert counts == "30 ok (10 reused), 2 running, 1 failed, 1 invalid"
    assert _counts((0, "ok"), (2, "running"), (0, "failed")) == "0 ok, 2 running"
    assert _fit_counts(prog, "cases", 120, counts) == counts  # not a terminal: a log line
    console = Console(file=io.StringIO(), width=80, force_terminal=True, color_system=None)
    prog.live.console = console
    prog.plain = False
    fitted = _fit_counts(prog, "cases", 120, counts)
    assert fitted.endswith("…") and counts.startswith(fitted[:-1])
    clock.t += 10.0
    prog.update(task, completed=35, counts=fitted)
    console.print(prog.make_tasks_table(prog.tasks))
    line = console.file.getvalue().rstrip("\n")
    assert "\n" not in line and len(line) <= 80, line
    assert "━" in line and "35/120 finished" in line and fitted in line, line
    assert "elapsed 0:00:" in line and line.endswith(("ETA -:--:--", "ETA 0:00:00")), line
    console.width = 200  # a wide terminal: the counts whole
    assert _fit_counts(prog, "cases", 120, counts) == counts
