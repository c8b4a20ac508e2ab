"""Figures: estimation errors against time, one panel per quantity (the seed's Fig. 2 layout)."""
from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .evaluation import TrajectoryErrors  # noqa: E402

PANELS = [("v_x error", "m/s"), ("v_y error", "m/s"), ("v_z error", "m/s"),
          ("roll error", "deg"), ("pitch error", "deg"), ("yaw error", "deg"), ("position drift", "m")]


def _series(err: TrajectoryErrors):
    rpy = np.degrees(err.rpy)
    return [err.dv[:, 0], err.dv[:, 1], err.dv[:, 2], rpy[:, 0], rpy[:, 1], rpy[:, 2],
            np.linalg.norm(err.dp_drift, axis=1)]


def plot_errors(errors: dict[str, TrajectoryErrors], path: str | Path, title: str = "",
                zoom_after_s: float | None = None) -> Path:
    """Error vs time per estimator; `errors` maps a legend label to its errors. With zoom_after_s,
    each panel's y range fits the errors after that time (the initial transient is clipped)."""
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(8, 12), sharex=True)
    peak = np.zeros(len(PANELS))
    for label, err in errors.items():
        for k, (ax, y) in enumerate(zip(axes, _series(err))):
            ax.plot(err.t, y, lw=1.0, label=label)
            if zoom_after_s is not None:
                late = err.t >= err.t[0] + zoom_after_s
                peak[k] = max(peak[k], float(np.nanmax(np.abs(y[late]))) if late.any() else 0.0)
    if zoom_after_s is not None:
        for ax, m in zip(axes, peak):
            if m > 0:
                ax.set_ylim(-1.15 * m, 1.15 * m)
        title = (title + "\n" if title else "") + f"(y ranges fit t > {zoom_after_s:g} s; the initial transient is clipped)"
    for ax, (name, unit) in zip(axes, PANELS):
        ax.set_ylabel(f"{name}\n[{unit}]")
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="k", lw=0.5)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=8, ncol=len(errors))
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_study(curves: dict[str, np.ndarray], t: np.ndarray, path: str | Path, title: str = "") -> Path:
    """The seed's Fig. 2 layout for a Monte Carlo study: per estimator the mean error over
    trials (line) and mean +- one standard deviation (band), one panel per quantity.
    curves maps a legend label to (trials, G, 7) errors on the grid t (s)."""
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(9, 13), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, (label, x) in enumerate(curves.items()):
        with warnings.catch_warnings():           # grid times before an estimator's first output
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, std = np.nanmean(x, axis=0), np.nanstd(x, axis=0)
        n = x.shape[0]
        for k, ax in enumerate(axes):
            col = colors[c % len(colors)]
            ax.plot(t, mean[:, k], color=col, lw=1.2, label=f"{label} (n={n})")
            ax.fill_between(t, mean[:, k] - std[:, k], mean[:, k] + std[:, k], color=col, alpha=0.18, lw=0)
    for ax, (name, unit) in zip(axes, PANELS):
        ax.set_ylabel(f"{name}\n[{unit}]")
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="k", lw=0.5)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[0].set_title((title + "\n" if title else "") + "mean error over trials, band: +-1 std", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
