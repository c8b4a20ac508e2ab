"""Figures: estimation errors against time, one panel per quantity (the seed's Fig. 2 layout)."""
from __future__ import annotations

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


def plot_errors(errors: dict[str, TrajectoryErrors], path: str | Path, title: str = "") -> Path:
    """Error vs time per estimator; `errors` maps a legend label to its errors."""
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(8, 12), sharex=True)
    for label, err in errors.items():
        for ax, y in zip(axes, _series(err)):
            ax.plot(err.t, y, lw=1.0, label=label)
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
