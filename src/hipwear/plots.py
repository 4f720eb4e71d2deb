"""Figures (matplotlib, Agg backend). Units on every axis; SI inside, display units here."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import (  # noqa: E402
    FuncFormatter,
    LogLocator,
    MaxNLocator,
    NullFormatter,
)

if TYPE_CHECKING:  # pragma: no cover
    from hipwear.gait import GaitSamples

__all__ = ["plot_gait", "plot_cycle", "plot_film_contours", "plot_ml_section", "plot_volumes",
           "plot_wear_rate", "plot_wear_maps", "plot_step_wear"]


def plot_gait(samples: GaitSamples, path: str | Path, title: str | None = None) -> Path:
    """The gait cycle as the solver sees it (the paper's Fig. 2): load, angular velocity, angles.

    Three panels over the cycle (% of the period): the load components in the cup frame and its
    magnitude (kN); the components of the head's angular velocity relative to the cup, cup frame
    (rad/s); the joint angles FE, AA, IE (deg). Writes ``path`` (format from its suffix) and
    returns it.
    """
    path = Path(path)
    cycle = 100.0 * np.asarray(samples.time) / samples.period
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True, constrained_layout=True)

    ax = axes[0]
    for k, name in enumerate(("x", "y", "z")):
        ax.plot(cycle, samples.load[:, k] / 1e3, lw=1.2, label=f"$W_{name}$")
    ax.plot(cycle, samples.load_magnitude / 1e3, "k-", lw=2.0, label="$|W|$")
    ax.set_ylabel("load (kN)")
    ax.legend(loc="upper right", ncol=4, fontsize=8)
    ax.grid(alpha=0.3)

    ax = axes[1]
    for k, name in enumerate(("x", "y", "z")):
        ax.plot(cycle, samples.omega[:, k], lw=1.2, label=rf"$\omega_{name}$")
    ax.plot(cycle, np.linalg.norm(samples.omega, axis=1), "k--", lw=1.0, label=r"$|\omega|$")
    ax.set_ylabel("relative angular velocity (rad/s)")
    ax.legend(loc="upper right", ncol=4, fontsize=8)
    ax.grid(alpha=0.3)

    ax = axes[2]
    for arr, name in ((samples.fe, "FE"), (samples.aa, "AA"), (samples.ie, "IE")):
        ax.plot(cycle, np.degrees(arr), lw=1.2, label=name)
    ax.set_ylabel("angle (deg)")
    ax.set_xlabel("time (% of cycle)")
    ax.set_xlim(0.0, 100.0)
    ax.legend(loc="upper right", ncol=3, fontsize=8)
    ax.grid(alpha=0.3)

    fig.suptitle(title or f"gait cycle, T = {samples.period:g} s, {samples.n_steps} steps; "
                 "cup frame")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def plot_cycle(ds, path: str | Path, title: str | None = None) -> Path:
    """Minimum film, maximum pressure and eccentricity over one cycle (from a cycle dataset)."""
    t = 100.0 * ds["time"].values / (ds["time"].values[1] * ds.sizes["step"])
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True, constrained_layout=True)
    axes[0].plot(t, ds["h_min"].values * 1e9, "k-", label="$h_{min}$")
    axes[0].plot(t, ds["h_central"].values * 1e9, "C0--", label="$h_c$ (contact centre)")
    axes[0].set_ylabel("film (nm)")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, ds["p_max"].values / 1e6, "C3-")
    axes[1].set_ylabel("maximum pressure (MPa)")
    e = ds["eccentricity"].values * 1e6
    for k, name in enumerate(("x", "y", "z")):
        axes[2].plot(t, e[:, k], label=f"$e_{name}$")
    axes[2].plot(t, np.linalg.norm(e, axis=1), "k-", lw=2, label="$|e|$")
    axes[2].set_ylabel("eccentricity (µm)")
    axes[2].set_xlabel("gait cycle (%)")
    axes[2].legend(fontsize=8, ncol=4)
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def _loaded_window(films, th, ph):
    """Index slices of the box where any of the films (nm) is below 1 µm, padded."""
    near = np.any([f < 1000.0 for f in films], axis=0)
    ii, jj = np.nonzero(near) if near.any() else (np.arange(len(th)), np.arange(len(ph)))
    pad = max(2, len(th) // 32)
    return (slice(max(ii.min() - pad, 0), min(ii.max() + pad + 1, len(th))),
            slice(max(jj.min() - pad, 0), min(jj.max() + pad + 1, len(ph))))


def _film_panel(fig, ax, ph, th, h, window, roughness: float, title: str) -> None:
    """Film contours (nm) on (φ, θ) in degrees with the λ = 3 line in white."""
    si, sj = window
    top = 4 * 3 * roughness * 1e9
    cs = ax.contourf(ph[sj], th[si], np.minimum(h[si, sj], top),
                     levels=np.linspace(0.0, top, 25), cmap="viridis", extend="max")
    ax.contour(ph[sj], th[si], h[si, sj], levels=[3 * roughness * 1e9], colors="w",
               linewidths=1.0)
    fig.colorbar(cs, ax=ax, label="film thickness (nm)")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("φ (degree)")
    ax.set_ylabel("θ (degree)")
    ax.set_aspect("equal")


def plot_film_contours(ds, path: str | Path, steps=None, roughness: float = 40e-9,
                       title: str | None = None) -> Path:
    """Film-thickness contours at chosen instants (the paper's Fig. 8), with the λ = 3 line."""
    steps = list(ds["field_step"].values if steps is None else steps)
    n = len(steps)
    fig, axes = plt.subplots(1, n, figsize=(5.0 * n, 4.4), constrained_layout=True, squeeze=False)
    th = ds["theta_deg"].values
    ph = ds["phi_deg"].values
    period = ds["time"].values[1] * ds.sizes["step"]
    films = [ds["film"].sel(field_step=k).values * 1e9 for k in steps]
    window = _loaded_window(films, th, ph)
    for ax, k, h in zip(axes[0], steps, films):
        tk = float(ds["time"].values[k])
        _film_panel(fig, ax, ph, th, h, window, roughness,
                    f"t = {100 * tk / period:.0f} % of the cycle, min {np.nanmin(h):.1f} nm "
                    "(white: λ = 3)")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_ml_section(ds_list, labels, path: str | Path, title: str | None = None) -> Path:
    """Cycle-averaged pressure and film on the medial–lateral section θ = 90° (Fig. 9)."""
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 6.0), sharex=True, constrained_layout=True)
    for ds, lab in zip(ds_list, labels):
        ph = ds["phi_deg"].values
        axes[0].plot(ph, ds["ml_pressure_mean"].values / 1e6, label=lab)
        axes[1].plot(ph, ds["ml_film_mean"].values * 1e9, label=lab)
    axes[0].set_ylabel("mean pressure (MPa)")
    axes[1].set_ylabel("mean film (nm)")
    axes[1].set_yscale("log")
    _plain_log_ticks(axes[1].yaxis)
    axes[1].set_xlabel("φ on θ = 90° (degree)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


MC = 1e6  # cycles per million cycles
MM3 = 1e9  # mm³ per m³


def plot_volumes(datasets, labels, path: str | Path, title: str | None = None) -> Path:
    """Accumulated wear volume of cup and head against cycles (the paper's Fig. 3)."""
    fig, axes = plt.subplots(1, len(datasets), figsize=(5.5 * len(datasets), 4.2),
                             constrained_layout=True, squeeze=False)
    tops = [float(ds["total_volume"].values.max()) * MM3 for ds in datasets]
    for ax, ds, lab, top in zip(axes[0], datasets, labels, tops):
        c = np.concatenate([[0.0], ds["cycles"].values]) / MC
        # cup and head wear nearly the same volume in a lubricated run: hollow markers for
        # the cup under a dashed head line, so that neither hides the other
        styles = {"cup_volume": dict(ls="-", marker="o", ms=4, mfc="none", color="C0"),
                  "head_volume": dict(ls="--", color="C1"),
                  "total_volume": dict(ls="-", color="k")}
        for key, name in (("cup_volume", "cup"), ("head_volume", "head"),
                          ("total_volume", "total")):
            v = np.concatenate([[0.0], ds[key].values]) * MM3
            ax.plot(c, v, label=name, **styles[key])
        ax.set_xlabel("cycles (million)")
        ax.set_ylabel("accumulated wear volume (mm³)")
        ax.set_title(lab)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        # panels of comparable wear share a scale (spherical and pre-worn); a run that wears
        # far more (the dry baseline, ~15× here) gets its own, or the others would be flat
        peers = [t for t in tops if top / 5.0 <= t <= 5.0 * top]
        ax.set_ylim(0.0, 1.05 * max(peers) if max(peers) > 0 else 1.0)
        if len(peers) == 1 and len(tops) > 1:
            ax.set_title(f"{lab} (own scale)")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_wear_rate(datasets, labels, path: str | Path, title: str | None = None) -> Path:
    """Total (cup + head) wear rate per update against cycles (the paper's Fig. 4)."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2), constrained_layout=True)
    rates = []
    for ds, lab in zip(datasets, labels):
        c_end = ds["cycles"].values
        c_start = c_end - ds["update_cycles"].values
        mid = 0.5 * (c_start + c_end) / MC
        rate = ds["total_rate"].values * MM3 * MC
        rates.append(rate)
        ax.plot(mid, rate, "-o", ms=3, label=lab)
    ax.set_xlabel("cycles (million)")
    ax.set_ylabel("wear rate, cup + head (mm³/Mc)")
    if _rate_axis_is_log(rates):
        # a run far above the others (the dry baseline, ~20–50× the lubricated runs) would
        # press them flat on a linear axis: a log axis, its ticks in plain numbers
        ax.set_yscale("log")
        _plain_log_ticks(ax.yaxis)
        values = np.concatenate([np.ravel(r) for r in rates])
        values = values[np.isfinite(values)]
        ax.set_ylim(_one_two_five(values.min(), down=True), _one_two_five(values.max()))
    else:
        ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return _save(fig, path)


def _rate_axis_is_log(rates, spread: float = 10.0) -> bool:
    """Whether Fig. 4 needs a log axis: the runs' median rates more than ``spread`` apart
    (one run would be a tenth of the axis's height at best on a linear axis from 0: the dry
    baseline beside lubricated runs), every rate positive. One run's own running in (11× at
    256²) keeps the paper's linear axis."""
    runs = [np.ravel(r)[np.isfinite(np.ravel(r))] for r in rates]
    runs = [r for r in runs if r.size]
    if len(runs) < 2 or min(float(r.min()) for r in runs) <= 0:
        return False
    medians = [float(np.median(r)) for r in runs]
    return max(medians) > spread * min(medians)


def _plain_log_ticks(axis) -> None:
    """Label a log axis at 1, 2 and 5 of each decade in plain numbers (0.05, 0.2, 100), not
    only at the decades."""
    axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.6g}"))
    axis.set_minor_locator(LogLocator(base=10.0, subs=(3.0, 4.0, 6.0, 7.0, 8.0, 9.0)))
    axis.set_minor_formatter(NullFormatter())


def _one_two_five(v: float, down: bool = False) -> float:
    """The nearest of 1, 2, 5 × 10ⁿ at or below (``down``) or at or above ``v`` > 0, so that
    a log axis ends on labelled ticks."""
    e = np.floor(np.log10(v))
    steps = [m * 10.0 ** k for k in (e - 1, e, e + 1) for m in (1.0, 2.0, 5.0)]
    return max(x for x in steps if x <= v * (1 + 1e-12)) if down else min(
        x for x in steps if x >= v * (1 - 1e-12))


def _mc(mc: float) -> str:
    """Millions of cycles to at most three decimals, without trailing zeros (0.025, 2)."""
    return f"{mc:.3f}".rstrip("0").rstrip(".")


def _section_index(values_deg: np.ndarray, target: float) -> int:
    return int(np.argmin(np.abs(values_deg - target)))


def plot_wear_maps(ds, path: str | Path, section_phi_deg: float = 135.0,
                   title: str | None = None) -> Path:
    """Wear contours of cup and head after the run and the depth development on the section
    φ = 135° (the paper's Figs. 5–6). The head map is on the head mesh (head frame, which
    coincides with the cup frame at t = 0); both maps share one colour scale, both sections
    one depth axis."""
    fig, axes = plt.subplots(2, 2, figsize=(11.0, 8.5), constrained_layout=True)
    th = ds["theta_deg"].values
    ph = ds["phi_deg"].values
    thh = ds["theta_head_deg"].values
    phh = ds["phi_head_deg"].values
    cup = ds["cup_depth"].values * 1e6
    head = ds["head_depth"].values * 1e6
    cycles = ds["map_cycles"].values / MC
    # the section is the mesh column nearest section_phi_deg: drawn and labelled where it is
    jc = _section_index(ph, section_phi_deg)
    jh = _section_index(phh, section_phi_deg)
    # one colour scale for cup and head, so that their depths compare at a glance
    top = max(float(cup[-1].max()), float(head[-1].max()), 1e-12)
    for ax, field, t, p, j, name in ((axes[0][0], cup[-1], th, ph, jc, "cup"),
                                     (axes[0][1], head[-1], thh, phh, jh, "head")):
        cs = ax.contourf(p, t, field, levels=np.linspace(0, top, 21), cmap="magma_r")
        fig.colorbar(cs, ax=ax, label="linear wear (µm)", ticks=MaxNLocator(6))
        ax.axvline(p[j], color="k", ls="--", lw=0.8)
        ax.set_title(f"{name} after {_mc(cycles[-1])} Mc (max {float(field.max()):.3f} µm)")
        ax.set_xlabel("φ (degree)")
        ax.set_ylabel("θ (degree)")
        if name == "head":
            ax.set_xlim(max(0, ph.min()), min(360, phh.max()))
    pick = np.unique(np.linspace(0, len(cycles) - 1, min(6, len(cycles))).round().astype(int))
    for ax, field, t, p, j, name in ((axes[1][0], cup, th, ph, jc, "cup"),
                                     (axes[1][1], head, thh, phh, jh, "head")):
        for i in pick:
            ax.plot(t, field[i][:, j], label=f"{_mc(cycles[i])} Mc")
        ax.set_xlabel(f"θ (degree) on φ = {p[j]:.1f}° (the mesh column nearest "
                      f"{section_phi_deg:.0f}°)")
        ax.set_ylabel(f"{name} linear wear (µm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    # the sections on one depth axis too, as the maps share their colour scale
    lo = min(ax.get_ylim()[0] for ax in axes[1])
    hi = max(ax.get_ylim()[1] for ax in axes[1])
    for ax in axes[1]:
        ax.set_ylim(lo, hi)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def _step_wear_panel(ax, ds, tag: str, title: str) -> None:
    """One cycle's share of wear per time step, head stacked on cup (%), with red dots on the
    cup's share at the cycle's two load peaks (the instants of Fig. 8, as in the paper's
    Fig. 7b) where the dataset has them."""
    t = ds["step_time"].values
    period = t[1] * len(t)
    cup = ds[f"{tag}_cycle_cup_step_volume"].values
    head = ds[f"{tag}_cycle_head_step_volume"].values
    total = max(float(cup.sum() + head.sum()), 1e-300)
    x = 100 * t / period
    width = 100.0 / len(t)
    ax.bar(x, 100 * cup / total, width=width, label="cup", color="C0")
    ax.bar(x, 100 * head / total, width=width, bottom=100 * cup / total, label="head",
           color="C1")
    if f"{tag}_cycle_peak_step" in ds:
        k = ds[f"{tag}_cycle_peak_step"].values.astype(int)
        ax.plot(x[k], 100 * cup[k] / total, "o", color="red", ms=5, zorder=3,
                label="cup at the load peaks (Fig. 8)")
    ax.set_xlabel("gait cycle (%)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)


def plot_step_wear(ds, path: str | Path, title: str | None = None) -> Path:
    """Share of the cycle's wear produced at each time step, head stacked on cup, for the first
    and the last cycle (the paper's Fig. 7)."""
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.0), constrained_layout=True, sharey=True)
    for ax, tag in zip(axes, ("first", "last")):
        _step_wear_panel(ax, ds, tag, f"{tag} cycle")
    axes[0].set_ylabel("share of the cycle's wear (%)")
    axes[0].legend(fontsize=8)
    axes[0].set_ylim(bottom=0.0)  # after every bar: the axes share y
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_peak_films(datasets, labels, path: str | Path, roughness: float = 40e-9,
                    cycle: str = "last", title: str | None = None) -> Path:
    """Film contours at the two load peaks of the first or last cycle of each run (Fig. 8),
    with the λ = 3 line; one row per run."""
    rows = len(datasets)
    fig, axes = plt.subplots(rows, 2, figsize=(10.0, 4.2 * rows), constrained_layout=True,
                             squeeze=False)
    for r, (ds, lab) in enumerate(zip(datasets, labels)):
        films = ds[f"{cycle}_cycle_peak_film"].values * 1e9
        steps = ds[f"{cycle}_cycle_peak_step"].values
        th = ds["theta_deg"].values
        ph = ds["phi_deg"].values
        window = _loaded_window(films, th, ph)
        t = ds["step_time"].values
        period = t[1] * len(t)
        for c, (h, k) in enumerate(zip(films, steps)):
            _film_panel(fig, axes[r][c], ph, th, h, window, roughness,
                        f"{lab}: {100 * t[int(k)] / period:.0f} % of the {cycle} cycle, "
                        f"min {h.min():.1f} nm")
    fig.suptitle(title or "film thickness at the load peaks (white line: λ = h / R_a = 3; "
                 "wear only where the film is thinner, λ < 3)")
    return _save(fig, path)


def plot_ml_sections(datasets, labels, path: str | Path, title: str | None = None) -> Path:
    """Cycle-averaged pressure and film on the medial–lateral section θ = 90° in the first and
    the last cycle of each run (the paper's Fig. 9)."""
    # one pressure axis and one film axis for all joints, so that they compare at a glance
    fig, axes = plt.subplots(2, len(datasets), figsize=(5.5 * len(datasets), 6.5),
                             constrained_layout=True, squeeze=False, sharex=True, sharey="row")
    for c, (ds, lab) in enumerate(zip(datasets, labels)):
        ph = ds["phi_deg"].values
        for tag, ls in (("first", "--"), ("last", "-")):
            if f"{tag}_cycle_ml_pressure_mean" in ds:
                axes[0][c].plot(ph, ds[f"{tag}_cycle_ml_pressure_mean"].values / 1e6, ls,
                                label=f"{tag} cycle")
            if f"{tag}_cycle_ml_film_mean" in ds:
                axes[1][c].plot(ph, ds[f"{tag}_cycle_ml_film_mean"].values * 1e9, ls,
                                label=f"{tag} cycle")
        axes[0][c].set_title(lab)
        axes[0][c].set_ylabel("mean pressure (MPa)")
        axes[1][c].set_ylabel("mean film (nm)")
        axes[1][c].set_yscale("log")
        _plain_log_ticks(axes[1][c].yaxis)
        axes[1][c].set_xlabel("φ on θ = 90° (degree)")
        for ax in axes[:, c]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_step_wear_runs(datasets, labels, path: str | Path) -> Path:
    """Fig. 7 for several runs: per-step wear share, first and last cycle, one row per run."""
    rows = len(datasets)
    fig, axes = plt.subplots(rows, 2, figsize=(11.0, 3.6 * rows), constrained_layout=True,
                             squeeze=False, sharey=True)
    for r, (ds, lab) in enumerate(zip(datasets, labels)):
        for c, tag in enumerate(("first", "last")):
            _step_wear_panel(axes[r][c], ds, tag, f"{lab}: {tag} cycle")
        axes[r][0].set_ylabel("share of the cycle's wear (%)")
        axes[r][0].legend(fontsize=8)
    axes[0][0].set_ylim(bottom=0.0)  # after every bar: the axes share y
    return _save(fig, path)
