"""Fig. 8 (minimum distance vs accepted gap) and Fig. 9 (t_des, v_m, a_m, j_m vs accepted gap)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from bmpc.io import atomic_path

STYLE = {"bmpc": ("B-MPC", "tab:blue", "o"), "baseline": ("baseline", "tab:orange", "s")}


def _scatter(ax, frame: pd.DataFrame, metric: str) -> None:
    crossings = frame[frame["crossed"]]
    for c, (label, color, marker) in STYLE.items():
        f = crossings[crossings["controller"] == c]
        ax.scatter(f["accepted_gap"], f[metric], s=14, alpha=0.6, color=color, marker=marker, label=label)
    hit = crossings[crossings["collisions"] > 0]
    if len(hit):
        ax.scatter(hit["accepted_gap"], hit[metric], s=90, color="red", marker="+", linewidths=2, label="collision")
    ax.set_xlabel("accepted gap [s]")
    ax.grid(alpha=0.3)


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)


def fig8(frame: pd.DataFrame, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    _scatter(ax, frame, "d_ped")
    ax.set_ylabel("minimum distance to the pedestrian d_ped [m]")
    ax.set_title("Fig. 8: minimum distance vs accepted gap (crossing pedestrians)")
    ax.legend()
    _save(fig, path)


def fig9(frame: pd.DataFrame, path: Path) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    for ax, (metric, label) in zip(
        axes.ravel(),
        [
            ("t_des", "time to destination t_des [s]"),
            ("v_m", "mean speed v_m [m/s]"),
            ("a_m", "mean acceleration a_m [m/s^2]"),
            ("j_m", "mean |jerk| j_m [m/s^3]"),
        ],
        strict=True,
    ):
        _scatter(ax, frame, metric)
        ax.set_ylabel(label)
    axes[0, 0].legend()
    fig.suptitle("Fig. 9: performance during the interaction vs accepted gap (crossing pedestrians)")
    fig.tight_layout()
    _save(fig, path)
