"""Result datasets (xarray) and their NetCDF files.

Layout: SI units everywhere, each variable with a ``units`` attribute; angles as coordinates in
radians (``theta``, ``phi``) with the degree values as extra coordinates for plotting. The
validated scenario is stored as its TOML text in the ``scenario`` attribute, with the hipwear
version, so a result file documents how it was made. Files are written atomically (a temporary
file in the same folder, then ``os.replace``), so a crash never leaves a half-written file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from . import __version__

__all__ = [
    "ml_section",
    "load_peaks",
    "cycle_dataset",
    "write_dataset",
    "read_dataset",
]


def ml_section(grid, field: np.ndarray) -> np.ndarray:
    """A field on the medial–lateral section θ = 90° (Fig. 9): the mean of the two cell rows
    either side of the equator (exact at the equator for a linear variation), shape (..., nφ)."""
    nt = grid.n_theta
    if nt % 2 == 0:
        return 0.5 * (field[..., nt // 2 - 1, :] + field[..., nt // 2, :])
    return field[..., nt // 2, :]


def load_peaks(load: np.ndarray, count: int = 2) -> list[int]:
    """Indices of the ``count`` largest local maxima of |W| over a periodic cycle, in time order."""
    w = np.linalg.norm(np.asarray(load, float), axis=1)
    n = len(w)
    peaks = [k for k in range(n) if w[k] >= w[k - 1] and w[k] > w[(k + 1) % n]]
    peaks.sort(key=lambda k: -w[k])
    if not peaks:  # a constant load: the first step stands for all
        peaks = [int(np.argmax(w))]
    return sorted(peaks[:count])


def _grid_coords(grid) -> dict:
    return {
        "theta": ("theta", grid.theta, {"units": "rad", "long_name": "polar angle (cup frame)"}),
        "phi": ("phi", grid.phi, {"units": "rad", "long_name": "azimuth (cup frame)"}),
        "theta_deg": ("theta", np.degrees(grid.theta),
                      {"units": "degree", "long_name": "polar angle (cup frame)"}),
        "phi_deg": ("phi", np.degrees(grid.phi),
                    {"units": "degree", "long_name": "azimuth (cup frame)"}),
    }


def cycle_dataset(model, cycle, field_steps: list[int] | None = None) -> xr.Dataset:
    """The dataset of one transient cycle: per-step scalars, fields at chosen steps, and the
    cycle-averaged pressure and film on the medial–lateral section (Fig. 9)."""
    from .config import dump_scenario

    samples = model.samples
    grid = model.grid
    n = cycle.n_steps
    if field_steps is None:
        field_steps = sorted(set(load_peaks(samples.load)) | {0})
    field_steps = [int(k) for k in field_steps]
    xyz = ["x", "y", "z"]
    ds = xr.Dataset(
        {
            "h_min": ("step", cycle.h_min, {"units": "m", "long_name": "minimum film"}),
            "h_central": ("step", cycle.h_central, {"units": "m",
                                                     "long_name": "film at the contact centre"}),
            "p_max": ("step", cycle.p_max, {"units": "Pa", "long_name": "maximum pressure"}),
            "eccentricity": (("step", "component"), cycle.e, {
                "units": "m", "long_name": "head centre's offset from the cup centre, e"}),
            "load": (("step", "component"), np.asarray(samples.load),
                     {"units": "N", "long_name": "joint load W (cup frame)"}),
            "omega": (("step", "component"), np.asarray(samples.omega),
                      {"units": "rad/s", "long_name": "head's angular velocity (cup frame)"}),
            "load_residual": ("step", cycle.load_residual, {
                "units": "1", "long_name": "|∫ p n dA − W| / |W| (Eq. 18–19)"}),
            "iterations": ("step", cycle.iterations,
                           {"units": "1", "long_name": "Newton iterations of the step"}),
            "linear_iterations": ("step", cycle.linear_iterations,
                                  {"units": "1", "long_name": "Krylov iterations of the step"}),
            "matvecs": ("step", cycle.matvecs,
                        {"units": "1", "long_name": "Jacobian products of the step"}),
            "contact_fraction": ("step", cycle.contact_fraction, {
                "units": "1", "long_name": "loaded area fraction on the boundary film"}),
            "solve_seconds": ("step", cycle.seconds,
                              {"units": "s", "long_name": "wall time of the step's solve"}),
            "pressure": (("field_step", "theta", "phi"), cycle.p[field_steps],
                         {"units": "Pa", "long_name": "pressure at the field steps"}),
            "film": (("field_step", "theta", "phi"), cycle.h[field_steps],
                     {"units": "m", "long_name": "film at the field steps (Eq. 16)"}),
            "ml_pressure_mean": ("phi", ml_section(grid, cycle.p.mean(axis=0)), {
                "units": "Pa", "long_name": _SECTION_FIELDS[0][2] + " (Fig. 9)"}),
            "ml_film_mean": ("phi", ml_section(grid, cycle.h.mean(axis=0)), {
                "units": "m", "long_name": _SECTION_FIELDS[1][2] + " (Fig. 9)"}),
        },
        coords={
            "step": ("step", np.arange(n), {"units": "1", "long_name": "time step of the cycle"}),
            "time": ("step", np.asarray(samples.time),
                     {"units": "s", "long_name": "time of the step in the cycle"}),
            "component": ("component", xyz, {"long_name": "cup-frame axis"}),
            "field_step": ("field_step", field_steps,
                           {"units": "1", "long_name": "step whose fields are stored"}),
            "field_time": ("field_step", np.asarray(samples.time)[field_steps],
                           {"units": "s", "long_name": "time of the stored fields"}),
            **_grid_coords(grid),
        },
        attrs={
            "title": "hipwear transient lubrication cycle",
            "hipwear_version": __version__,
            "scenario": dump_scenario(model.scenario),
            "cycles_to_periodic": int(cycle.cycles),
            "periodicity_change": float(cycle.periodicity_change),
            "frame": "cup frame: z anterior-posterior, y cup axis (dome), x right-handed",
        },
    )
    return ds


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, flush it to disk and move
    it over ``path`` with ``os.replace``: a crash never leaves a half-written ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    # mkstemp makes the file private (0600); give it the mode a plain open() would
    os.chmod(tmp, 0o666 & ~_umask())
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | Path, text: str, encoding: str | None = None) -> Path:
    """:func:`atomic_write` of a text file."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding=encoding))


def write_stamp(path: str | Path, scenario_hash: str) -> None:
    """Write a run directory's ``scenario.hash`` stamp, atomically and only when it differs:
    an empty stamp read back after a kill would count as another scenario and discard the
    directory's checkpoint."""
    path = Path(path)
    if not (path.exists() and path.read_text().strip() == scenario_hash):
        atomic_write_text(path, scenario_hash + "\n")


def write_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write ``ds`` to NetCDF4 (h5netcdf) atomically.

    With Dask's synchronous scheduler: inside a Dask worker (a sweep case) xarray would
    otherwise take a distributed lock for the file, through a client of the scheduler, and a
    write while the scheduler shuts down (Ctrl-C of the sweep) failed with "ConnectionPool is
    closed" after the case had finished (session 45). The datasets are in memory; the lock
    of one process is enough."""
    import dask

    with dask.config.set(scheduler="synchronous"):
        return atomic_write(path, lambda tmp: ds.to_netcdf(tmp, engine="h5netcdf"))


def read_dataset(path: str | Path) -> xr.Dataset:
    """Open a result file fully into memory (the file is closed on return)."""
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()


# the per-update columns that only a lubricated run has
_LUBRICATED_ONLY = ("h_min", "h_min_mean", "lambda_min", "lambda_load_mean",
                    "low_lambda_fraction", "cycles_to_periodic", "steps_solved")

# (key, units, long name) of the first and last cycle's per-step fields (Fig. 7) and their
# medial–lateral section means (Fig. 9)
_STEP_FIELDS = (("cup_step_volume", "m3", "cup wear volume of the step (Eq. 9)"),
                ("head_step_volume", "m3", "head wear volume of the step (Eq. 9)"),
                ("h_min", "m", "minimum film of the step"),
                ("p_max", "Pa", "maximum pressure of the step"))
_SECTION_FIELDS = (("ml_pressure_mean", "Pa", "cycle-averaged pressure on the medial–lateral "
                    "section"),
                   ("ml_film_mean", "m", "cycle-averaged film on the medial–lateral section"))


def simulation_dataset(model, state, cup_sampler=None) -> xr.Dataset:
    """The dataset of a wear run (DESIGN §3.8, issue 'results'): cumulative volumes, rates,
    depth maps of cup and head, per-update film statistics, the first and last cycle's per-step
    wear (Fig. 7) and medial–lateral section means (Fig. 9)."""
    from .config import dump_scenario

    recs = state.records
    grid, head = model.grid, model.head
    upd = np.arange(1, len(recs) + 1)

    def col(key, default=np.nan):
        return np.array([r.get(key, default) for r in recs], dtype=float)

    cyc_end = col("cycles_end")

    def per_update(values, units, long_name):
        # ``values``: a record key, or the column itself
        return ("update", col(values) if isinstance(values, str) else values,
                {"units": units, "long_name": long_name})

    data = {
        "cycles": per_update(cyc_end, "1", "cycles done after the update"),
        "update_cycles": per_update("update_cycles", "1", "cycles in the update (Eq. 10)"),
        "cup_volume": per_update("cup_volume", "m3", "cumulative cup wear volume (Eq. 11–12)"),
        "head_volume": per_update("head_volume", "m3", "cumulative head wear volume (Eq. 11–12)"),
        "total_volume": per_update(col("cup_volume") + col("head_volume"), "m3",
                                   "cumulative wear volume of cup and head"),
        "cup_rate": per_update("cup_rate", "m3/cycle", "cup wear per cycle during the update "
                               "(Eq. 9)"),
        "head_rate": per_update("head_rate", "m3/cycle", "head wear per cycle during the "
                                "update (Eq. 9)"),
        "total_rate": per_update(col("cup_rate") + col("head_rate"), "m3/cycle",
                                 "cup and head wear per cycle during the update"),
        "cup_max_depth": per_update("cup_max_depth", "m", "maximum cup linear wear"),
        "head_max_depth": per_update("head_max_depth", "m", "maximum head linear wear"),
        "p_max": per_update("p_max", "Pa", "maximum pressure over the update's cycle"),
        "h_min": per_update("h_min", "m", "minimum film over the update's cycle"),
        "h_min_mean": per_update("h_min_mean", "m", "cycle mean of the step minimum film"),
        "lambda_min": per_update("lambda_min", "1", "minimum film parameter λ = h/R_a over the "
                                 "update's cycle (Eq. 4)"),
        "lambda_load_mean": per_update("lambda_load_mean", "1", "film parameter λ = h/R_a "
                                       "averaged with the load (p dA) over the cycle's steps"),
        "low_lambda_fraction": per_update("low_lambda_fraction", "1", "cycle mean loaded area "
                                          "fraction with λ < cutoff"),
        "cycles_to_periodic": per_update("cycles_to_periodic", "1", "cycles marched until the "
                                         "cycle was periodic"),
        "steps_solved": per_update("steps_solved", "1", "time steps solved for the update's "
                                   "periodic cycle, all cycles"),
        "update_seconds": per_update("seconds", "s", "wall time of the update"),
    }
    if not any("h_min" in r for r in recs):
        # a dry run has no film: its lubricated-only columns are left out, not NaN
        for key in _LUBRICATED_ONLY:
            del data[key]
    coords = {"update": ("update", upd, {"units": "1", "long_name": "wear update"}),
              **_grid_coords(grid),
              "theta_head": ("theta_head", head.theta,
                             {"units": "rad", "long_name": "polar angle (head frame)"}),
              "phi_head": ("phi_head", head.phi,
                           {"units": "rad", "long_name": "azimuth (head frame)"}),
              "theta_head_deg": ("theta_head", np.degrees(head.theta),
                                 {"units": "degree", "long_name": "polar angle (head frame)"}),
              "phi_head_deg": ("phi_head", np.degrees(head.phi),
                               {"units": "degree", "long_name": "azimuth (head frame)"})}
    if state.map_updates:
        coords["map_update"] = ("map_update", np.array(state.map_updates),
                                {"units": "1", "long_name": "update after which a map was kept"})
        coords["map_cycles"] = ("map_update", cyc_end[np.array(state.map_updates) - 1],
                                {"units": "1", "long_name": "cycles done at the map"})
        data["cup_depth"] = (("map_update", "theta", "phi"), np.stack(state.maps_cup),
                             {"units": "m", "long_name": "cup linear wear (cup mesh)"})
        data["head_depth"] = (("map_update", "theta_head", "phi_head"),
                              np.stack(state.maps_head),
                              {"units": "m", "long_name": "head linear wear (head mesh)"})
    if cup_sampler is not None:
        seen = cup_sampler.seen(state.w_head)[0]
        data["total_depth_cup_frame"] = (("theta", "phi"), state.w_cup + seen, {"units": "m",
            "long_name": "cup wear plus head wear seen in the cup frame at t = 0"})
    for tag in ("first", "last"):
        c = getattr(state, f"{tag}_cycle")
        if not c:
            continue
        coords["step_time"] = ("step", np.asarray(c["time"]),
                               {"units": "s", "long_name": "time of the step in the cycle"})
        for key, unit, name in _STEP_FIELDS:
            if key in c:
                data[f"{tag}_cycle_{key}"] = ("step", np.asarray(c[key]), {
                    "units": unit, "long_name": f"{name}, {tag} cycle"})
        for key, unit, name in _SECTION_FIELDS:
            if key in c:
                data[f"{tag}_cycle_{key}"] = ("phi", np.asarray(c[key]), {
                    "units": unit, "long_name": f"{name}, {tag} cycle (Fig. 9)"})
        if "peak_steps" in c:
            coords["peak"] = ("peak", np.arange(len(c["peak_steps"])),
                              {"units": "1", "long_name": "load peak of the cycle"})
            data[f"{tag}_cycle_peak_step"] = ("peak", np.asarray(c["peak_steps"]), {
                "units": "1", "long_name": f"step of the load peak, {tag} cycle"})
            for key, unit, name in (("peak_pressure", "Pa", "pressure at the load peak"),
                                    ("peak_film", "m", "film at the load peak")):
                if key in c:
                    data[f"{tag}_cycle_{key}"] = (("peak", "theta", "phi"), np.asarray(c[key]),
                                                  {"units": unit,
                                                   "long_name": f"{name}, {tag} cycle"})
    sc = model.scenario
    return xr.Dataset(data, coords=coords, attrs={
        "title": "hipwear wear simulation",
        "hipwear_version": __version__,
        "scenario": dump_scenario(sc),
        "wear_mode": sc.wear.mode,
        "wear_coefficient_times_total_cycles": float(
            (sc.wear.wear_coefficient if sc.wear.mode == "lubricated"
             else sc.wear.dry_wear_coefficient) * sc.numerics.total_cycles),
        "note": "lubricated results depend on k_w x cycles only",
        # the updates' wall time, summed over every session of the run (a resumed run
        # adds its own); the file's writing time beside it
        "run_seconds": float(state.seconds),
        "date_created": _utc_now(),
        "finished": int(state.updates_done == len(sc.numerics.update_cycles)),
    })


def _utc_now() -> str:
    import datetime

    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def history_csv(ds: xr.Dataset) -> str:
    """The scalar history per update as CSV text (SI units)."""
    keys = [k for k in ds.data_vars if ds[k].dims == ("update",)]
    lines = [",".join(["update"] + keys)]
    for i, u in enumerate(ds["update"].values):
        lines.append(",".join([str(int(u))] + [f"{float(ds[k].values[i]):.9g}" for k in keys]))
    return "\n".join(lines) + "\n"
