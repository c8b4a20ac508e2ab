"""Figures: estimation errors against time, one panel per quantity (Gao & Gu's Fig. 2 layout)."""
from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .atomic import atomic_path  # noqa: E402
from .evaluation import TrajectoryErrors  # noqa: E402

PANELS = [("v_x error", "m/s"), ("v_y error", "m/s"), ("v_z error", "m/s"),
          ("roll error", "deg"), ("pitch error", "deg"), ("heading error", "deg"), ("position error", "m")]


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
    handles, labels = axes[0].get_legend_handles_labels()
    rows = -(-len(labels) // 4)
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1.0 - 0.035 * (title.count("\n") + 1)),
               fontsize=8, ncol=min(4, len(labels)))
    if title:
        fig.suptitle(title, fontsize=10, y=0.995)
    fig.tight_layout(rect=(0, 0, 1, 1.0 - 0.035 * (title.count("\n") + 1) - 0.022 * rows))
    _save(fig, path)
    plt.close(fig)
    return path


def plot_study(curves: dict[str, np.ndarray], t: np.ndarray, path: str | Path, title: str = "",
               align_s: float | None = None) -> Path:
    """A Monte Carlo study in Gao & Gu's Fig. 2 layout, one panel per quantity: per estimator the
    RMS over the trials of the error at each time (line, log scale) and the 10-90 % range of
    |error| over the trials (band). curves maps a legend label to (trials, G, 7) errors on the
    grid t (s)."""
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(9, 14), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    floor = [1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-3]
    for c, (label, x) in enumerate(curves.items()):
        with warnings.catch_warnings():           # grid times before an estimator's first output
            warnings.simplefilter("ignore", RuntimeWarning)
            rms = np.sqrt(np.nanmean(x ** 2, axis=0))
            lo, hi = np.nanpercentile(np.abs(x), [10, 90], axis=0)
        col = colors[c % len(colors)]
        for k, ax in enumerate(axes):
            ax.plot(t, np.maximum(rms[:, k], floor[k]), color=col, lw=1.3, label=f"{label} (n={x.shape[0]})")
            ax.fill_between(t, np.maximum(lo[:, k], floor[k]), np.maximum(hi[:, k], floor[k]), color=col,
                            alpha=0.12, lw=0)
    for k, (ax, (name, unit)) in enumerate(zip(axes, PANELS)):
        extra = f", aligned at {align_s:g} s" if k == len(PANELS) - 1 and align_s is not None else ""
        ax.set_ylabel(f"|{name}|{extra}\n[{unit}]", fontsize=9)
        ax.set_yscale("log")
        ax.set_ylim(bottom=floor[k])
        ax.grid(True, which="both", alpha=0.25)
    axes[-1].set_xlabel("time [s]")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.965), fontsize=8, ncol=2)
    fig.suptitle((title + "\n" if title else "") + "RMS over trials (line) and 10-90 % of |error| (band)",
                 fontsize=10, y=0.995)
    fig.tight_layout(rect=(0, 0, 1, 0.915))
    _save(fig, path)
    plt.close(fig)
    return path


def plot_crosscheck(cc, path: str | Path, title: str = "") -> Path:
    """The cross-check's trajectories (displacement from cc.t_align): top and side views, and the
    pairs' displacement differences against time (crosscheck.CrossCheck)."""
    from .crosscheck import LABELS, PAIRS
    fig = plt.figure(figsize=(11, 9))
    top, side, diff = fig.add_subplot(2, 2, 1), fig.add_subplot(2, 2, 2), fig.add_subplot(2, 1, 2)
    for name, d in cc.displacement.items():
        style = "--" if name.startswith("gtsam") else "-"
        top.plot(d[:, 0], d[:, 1], style, lw=1.2, label=LABELS[name])
        side.plot(d[:, 0], d[:, 2], style, lw=1.2)
    top.set(xlabel="x [m]", ylabel="y [m]", title="top view")
    side.set(xlabel="x [m]", ylabel="z [m]", title="side view (climb)")
    for ax in (top, side):
        ax.grid(alpha=0.3)
    side.set_aspect("equal", adjustable="datalim")
    for a, b in PAIRS:
        diff.plot(cc.t_grid, np.linalg.norm(cc.difference(a, b), axis=1), lw=1.0, label=f"{a} vs {b}")
    diff.set(xlabel="time [s]", ylabel="|difference| [m]",
             title=f"difference of the displacements from t = {cc.t_align:.2f} s")
    diff.grid(alpha=0.3)
    diff.legend(fontsize=8, ncol=2)
    fig.suptitle(title, y=0.99)
    fig.legend(*top.get_legend_handles_labels(), loc="upper center", bbox_to_anchor=(0.5, 0.965), ncol=3,
               fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    _save(fig, path)
    plt.close(fig)
    return Path(path)


def _save(fig, path) -> None:
    """The figure as a PNG, written whole or not at all (atomic.py)."""
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
