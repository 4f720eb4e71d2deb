"""Figures (matplotlib, Agg backend). Units on every axis; SI inside, display units here."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

if TYPE_CHECKING:  # pragma: no cover
    from hipwear.gait import GaitSamples

__all__ = ["plot_gait"]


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
