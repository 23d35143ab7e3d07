"""Fig. 8 (minimum distance vs accepted gap), Fig. 9 (t_des, v_m, a_m, j_m vs accepted gap), the gaps offered and accepted."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from bmpc.controllers import REGISTRY
from bmpc.io import atomic_path

STYLE = {c.name: (c.label, c.colour, c.marker) for c in REGISTRY.values()}  # label, colour, marker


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


def fig8(frame: pd.DataFrame, path: Path) -> None:
    fig = Figure(figsize=(7, 4.5))
    ax = fig.subplots()
    _scatter(ax, frame, "d_ped")
    ax.set_ylabel("minimum distance to the pedestrian d_ped [m]")
    ax.set_title("Fig. 8: minimum distance vs accepted gap (crossing pedestrians)")
    ax.legend()
    _save(fig, path)


def fig9(frame: pd.DataFrame, path: Path) -> None:
    fig = Figure(figsize=(11, 7.5))
    axes = fig.subplots(2, 2)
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


def fig_gaps(decisions: pd.DataFrame, path: Path, t_min: float | None = None) -> None:
    """Histograms of the gaps offered to deciding pedestrians and of those accepted, per controller."""
    import numpy as np

    fig = Figure(figsize=(11, 4))
    axes = fig.subplots(1, 2, sharey=True)
    bins = np.arange(0.0, 20.5, 0.5)
    for ax, (c, (label, color, _)) in zip(axes, STYLE.items(), strict=True):
        d = decisions[decisions["controller"] == c]
        ax.hist(d["gap"], bins=bins, color=color, alpha=0.35, label=f"offered ({len(d)})")
        acc = d[d["accepted"].astype(bool)]
        ax.hist(acc["gap"], bins=bins, color=color, alpha=0.9, histtype="step", linewidth=2, label=f"accepted ({len(acc)})")
        if t_min is not None:
            ax.axvline(t_min, color="k", linestyle="--", linewidth=1, label=f"t_min = {t_min:g} s")
        ax.set_title(label)
        ax.set_xlabel("gap [s]")
        ax.grid(alpha=0.3)
        ax.legend()
    axes[0].set_ylabel("decisions")
    fig.suptitle("Gaps offered to pedestrians deciding in the zone, and those accepted")
    fig.tight_layout()
    _save(fig, path)


def sweep_figure(table: pd.DataFrame, claim_names: pd.DataFrame, path: Path) -> None:
    """Each claim's paired estimate [95 % CI] against the setting; marker colour by verdict."""
    import numpy as np

    colors = {"reproduced": "tab:green", "contradicted": "tab:red", "inconclusive": "tab:gray"}
    keys = list(claim_names["key"])
    ncols = 3
    nrows = int(np.ceil(len(keys) / ncols))
    fig = Figure(figsize=(5 * ncols, 3.6 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    xs = np.arange(len(table))
    for ax, key, name in zip(axes.ravel(), keys, claim_names["claim"], strict=False):
        est = table[f"{key}_estimate"].to_numpy(dtype=float)
        lo = table[f"{key}_lo"].to_numpy(dtype=float)
        hi = table[f"{key}_hi"].to_numpy(dtype=float)
        for x, e, a, b, v in zip(xs, est, lo, hi, table[f"{key}_verdict"], strict=True):
            yerr = None if not (np.isfinite(a) and np.isfinite(b)) else [[e - a], [b - e]]
            ax.errorbar([x], [e], yerr=yerr, fmt="o", color=colors.get(v, "k"), capsize=3)
        ax.axhline(0.5 if key == "slows_before_walk" else 0.0, color="k", linewidth=0.8, linestyle="--")
        ax.set_title(name, fontsize=9)
        ax.set_xticks(xs)
        ax.set_xticklabels(table["setting"], rotation=40, ha="right", fontsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(keys) :]:
        ax.axis("off")
    fig.suptitle("bmpc sweep: each claim's estimate [95 % CI] per setting (green reproduced, red contradicted, grey inconclusive)")
    fig.tight_layout()
    _save(fig, path)


def fig_acceptance(bins: list[dict], path: Path, title: str) -> None:
    """Acceptance against the gap (``gap_model.acceptance_bins``): the observed share accepted per
    gap bin with its 95 % binomial interval, the model's mean prediction and, where known, the mean
    exact probability p_true."""
    import numpy as np

    frame = pd.DataFrame(bins)
    mid = (frame["gap_lo"] + frame["gap_hi"]) / 2
    fig = Figure(figsize=(7, 4.5))
    ax = fig.subplots()
    err = np.vstack([frame["share"] - frame["share_lo"], frame["share_hi"] - frame["share"]])
    ax.errorbar(mid, frame["share"], yerr=err, fmt="o", color="k", capsize=3, label="observed share accepted [95 % CI]")
    ax.plot(mid, frame["model_mean"], "s-", color="tab:blue", label="model: mean predicted")
    if "p_true_mean" in frame:
        ax.plot(mid, frame["p_true_mean"], "^--", color="tab:green", label="ground truth: mean p_true")
    if "synthetic_mean" in frame:
        ax.plot(mid, frame["synthetic_mean"], "v:", color="tab:purple", label="bmpc's synthetic behaviour: mean p_accept_true")
    for x, n in zip(mid, frame["count"], strict=True):
        ax.annotate(str(int(n)), (x, 1.02), ha="center", fontsize=7, color="gray", annotation_clip=False)
    ax.set_xlabel("gap [s] (bin; decisions per bin above)")
    ax.set_ylabel("P(accept)")
    ax.set_ylim(-0.02, 1.08)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(title, pad=16)
    _save(fig, path)
