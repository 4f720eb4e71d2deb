"""A wear run in a directory: scenario file, checkpoints, result file, history and figures.

The file side of :mod:`hipwear.simulation` (which stays free of files): used by
``hipwear run``, ``hipwear resume`` and the studies. Layout of a run directory::

    run.json         the options the run was started with (``hipwear run --map-every``)
    scenario.toml    the validated scenario (written before the first update, after run.json)
    checkpoint.npz   the state after the last finished update
    history.csv      the scalar history per update
    fig*.png         Figs. 3, 4, 5–6 and 7 of the run
    result.nc        the result dataset (NetCDF4), written last when the run finishes

Every file but the figures is written atomically (:func:`~hipwear.results.atomic_write`), and
the result file comes last: a directory with ``result.nc`` holds all of a finished run's
outputs, and one killed while finishing has none, so ``hipwear resume`` writes them again
from the finished checkpoint (:func:`missing_outputs`). The temporaries a kill leaves behind
(``.NAME.*.tmp``) are removed by the next ``run --overwrite`` or ``resume``
(:func:`remove_stale_temporaries`).
"""

from __future__ import annotations

from pathlib import Path

from .config import Scenario, scenario_hash

__all__ = ["RUN_FIGURES", "RUN_FILES", "finish_run", "load_run_options", "missing_outputs",
           "remove_stale_temporaries", "run_in_directory", "RunFileError", "save_run_options"]

RUN_FILES = ("scenario.toml", "checkpoint.npz", "result.nc", "history.csv", "run.json")
RUN_FIGURES = ("fig3_volumes.png", "fig4_wear_rate.png", "fig5_wear_maps.png",
               "fig7_step_wear.png")


def save_run_options(out: Path, **options) -> None:
    """Write the options a run was started with to ``out/run.json`` (read by resume)."""
    import json

    from .results import atomic_write_text

    atomic_write_text(Path(out) / "run.json", json.dumps(options, sort_keys=True) + "\n")


def load_run_options(out: Path) -> dict:
    """The options of ``out/run.json``; {} for a run written before the file existed."""
    import json

    path = Path(out) / "run.json"
    if not path.exists():
        return {}
    try:
        options = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise RunFileError(f"{path}: unreadable ({exc}); delete it to resume with the "
                           f"defaults") from exc
    if not isinstance(options, dict):
        raise RunFileError(f"{path}: expected a JSON object, got {type(options).__name__}")
    m = options.get("map_every", 1)
    if isinstance(m, bool) or not isinstance(m, int) or m < 1:
        raise RunFileError(f"{path}: map_every = {m!r}: must be an integer ≥ 1")
    return options


class RunFileError(ValueError):
    """A run directory's own file is damaged."""


def missing_outputs(out: Path) -> list[str]:
    """The outputs of a finished run (``result.nc``, ``history.csv``, the figures) that
    ``out`` lacks."""
    return [name for name in ("result.nc", "history.csv", *RUN_FIGURES)
            if not (Path(out) / name).exists()]


#: a temporary untouched this long is a killed process's (a checkpoint is written in seconds)
STALE_AFTER_S = 600.0


def remove_stale_temporaries(out: Path, older_than: float = STALE_AFTER_S) -> list[str]:
    """Remove the temporaries of :func:`~hipwear.results.atomic_write` (``.NAME.*.tmp``, for
    the run's own files) that a killed process left in ``out``: those not modified for
    ``older_than`` seconds, so that a write in progress in another process is left alone.
    Returns their names."""
    import time

    now = time.time()
    gone = []
    for name in RUN_FILES + RUN_FIGURES:
        for tmp in Path(out).glob(f".{name}.*.tmp"):
            try:
                if now - tmp.stat().st_mtime < older_than:
                    continue
                tmp.unlink()
            except FileNotFoundError:  # its writer moved it into place meanwhile
                continue
            gone.append(tmp.name)
    return gone


def finish_run(model, sim, state, out: Path) -> Path:
    """Write the scalar history, the figures and, last, the result file of a finished run
    (module docstring: a directory with ``result.nc`` holds them all)."""
    from .plots import plot_step_wear, plot_volumes, plot_wear_maps, plot_wear_rate
    from .results import atomic_write_text, history_csv, simulation_dataset, write_dataset

    ds = simulation_dataset(model, state, sim.cup_sampler)
    atomic_write_text(out / "history.csv", history_csv(ds))
    label = model.scenario.name or "run"
    plot_volumes([ds], [label], out / RUN_FIGURES[0])
    plot_wear_rate([ds], [label], out / RUN_FIGURES[1])
    plot_wear_maps(ds, out / RUN_FIGURES[2],
                   section_phi_deg=90.0 + model.scenario.bearing.inclination_deg, title=label)
    plot_step_wear(ds, out / RUN_FIGURES[3], title=label)
    path = write_dataset(ds, out / "result.nc")
    return path


def _progress(sim, state, label: str):
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from .progress import LoggedProgress

    prog = LoggedProgress(
        TextColumn(f"[bold]{label}" + " update {task.completed}/{task.total}"), BarColumn(),
        TextColumn("{task.fields[cycles]}"), TextColumn("{task.fields[rate]}"),
        TextColumn("elapsed"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    return prog


def _fields(st) -> dict:
    from .wear import to_mm3_per_mc

    if not st.records:
        return dict(cycles="0 cycles", rate="")
    r = st.records[-1]
    return dict(cycles=f"{st.cycles_done / 1e6:.3f} Mc",
                rate=f"{to_mm3_per_mc(r['cup_rate'] + r['head_rate']):.4f} mm³/Mc")


def run_in_directory(scenario: Scenario, out: Path, state=None, map_every: int = 1,
                     resume: bool = True, progress: bool = True, label: str | None = None,
                     processes: bool = True):
    """Run ``scenario`` in ``out`` to the end, checkpointing after every update.

    With ``resume`` and no ``state`` given, a checkpoint of the same scenario in ``out`` is
    continued. With ``processes``, segments 1.. of each update's cycle
    (``numerics.cycle_segments``) are marched in processes of their own (the same result).
    Returns the final :class:`~hipwear.simulation.SimulationState`.
    """
    from .model import build_model
    from .simulation import Simulation, load_checkpoint, save_checkpoint

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    h = scenario_hash(scenario)
    model = build_model(scenario)
    sim = Simulation(model, map_every=map_every, processes=processes)
    ck = out / "checkpoint.npz"
    if state is None and resume and ck.exists():
        state = load_checkpoint(ck, h)
    state = state or sim.initial_state()

    def save(st):
        save_checkpoint(st, ck, h)

    if progress:
        prog = _progress(sim, state, label or (scenario.name or "run"))
        with prog:
            task = prog.add_task("run", total=sim.n_updates, completed=state.updates_done,
                                 **_fields(state))

            def on_update(st):
                save(st)
                prog.update(task, completed=st.updates_done, **_fields(st))

            state = sim.run(state, on_update)
    else:
        state = sim.run(state, save)
    finish_run(model, sim, state, out)
    return state
