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
    return sorted(peaks[:count])


def _grid_coords(grid) -> dict:
    return {
        "theta": ("theta", grid.theta, {"units": "rad", "long_name": "polar angle (cup frame)"}),
        "phi": ("phi", grid.phi, {"units": "rad", "long_name": "azimuth (cup frame)"}),
        "theta_deg": ("theta", np.degrees(grid.theta), {"units": "degree"}),
        "phi_deg": ("phi", np.degrees(grid.phi), {"units": "degree"}),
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
                                                     "long_name": "film at the contact centre (load axis)"}),
            "p_max": ("step", cycle.p_max, {"units": "Pa", "long_name": "maximum pressure"}),
            "eccentricity": (("step", "component"), cycle.e, {"units": "m"}),
            "load": (("step", "component"), np.asarray(samples.load), {"units": "N"}),
            "omega": (("step", "component"), np.asarray(samples.omega), {"units": "rad/s"}),
            "load_residual": ("step", cycle.load_residual, {"units": "1"}),
            "iterations": ("step", cycle.iterations),
            "linear_iterations": ("step", cycle.linear_iterations),
            "matvecs": ("step", cycle.matvecs),
            "contact_fraction": ("step", cycle.contact_fraction, {"units": "1"}),
            "solve_seconds": ("step", cycle.seconds, {"units": "s"}),
            "pressure": (("field_step", "theta", "phi"), cycle.p[field_steps], {"units": "Pa"}),
            "film": (("field_step", "theta", "phi"), cycle.h[field_steps], {"units": "m"}),
            "ml_pressure_mean": ("phi", ml_section(grid, cycle.p.mean(axis=0)), {"units": "Pa"}),
            "ml_film_mean": ("phi", ml_section(grid, cycle.h.mean(axis=0)), {"units": "m"}),
        },
        coords={
            "step": ("step", np.arange(n)),
            "time": ("step", np.asarray(samples.time), {"units": "s"}),
            "component": ("component", xyz),
            "field_step": ("field_step", field_steps),
            "field_time": ("field_step", np.asarray(samples.time)[field_steps], {"units": "s"}),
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


def write_dataset(ds: xr.Dataset, path: str | Path) -> Path:
    """Write ``ds`` to NetCDF4 (h5netcdf) atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        ds.to_netcdf(tmp, engine="h5netcdf")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def read_dataset(path: str | Path) -> xr.Dataset:
    """Open a result file fully into memory (the file is closed on return)."""
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()
