"""``bmpc figure``: the paper's Fig. 7 for any episode, from its recording.

At a few instants (default: when the interacting AV starts slowing, when it starts accelerating
again, when it passes the pedestrian) the figure draws the interacting AV's footprint and its
planned centres over the horizon (every 0.5 s), the pedestrian's true path so far and their
position, and the retained predicted rectangles (keep: blue, cross: orange), on the road drawn to
scale and framed by ``view.*``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from bmpc.analysis.definitions import SLOW_ACCEL, interactions
from bmpc.analysis.figures import _save
from bmpc.errors import InputError
from bmpc.record import CROSS_COLOR, KEEP_COLOR, Recording, read, read_geometry

COLORS = ("tab:purple", "tab:green", "tab:red", "tab:brown", "tab:olive", "tab:cyan")


@dataclass
class Fig7:
    figure: Figure
    times: list[float]
    av: int
    ped: int
    rectangles: int  # predicted rectangles drawn


def default_times(rec: Recording, av: int, ped_x: float, half_length: float) -> list[float]:
    """When the AV starts slowing (a < SLOW_ACCEL), starts accelerating after that, and passes x = ped_x
    (its rear, ``half_length`` behind its centre, beyond it)."""
    steps = rec.avs[rec.avs["av"] == av].sort_values("t")
    t, a, x = steps["t"].to_numpy(), steps["a"].to_numpy(), steps["x"].to_numpy()
    out = []
    slow = t[a < SLOW_ACCEL]
    if len(slow):
        out.append(float(slow[0]))
        acc = t[(t > slow[0]) & (a > 0.1)]
        if len(acc):
            out.append(float(acc[0]))
    passed = t[x + half_length < ped_x]
    if len(passed):
        out.append(float(passed[0]))
    return out or [float(t[len(t) // 2])]


def draw(path: Path, times: list[float] | None = None) -> Fig7:
    rec = read(path)
    cfg = rec.config
    rows = interactions(cfg, rec)
    row = next((r for r in rows if r["crossed"]), rows[0])
    if "av" not in row:
        raise InputError(f"{path}: no AV met the pedestrian; nothing to draw")
    av, ped = int(row["av"]), int(row["ped"])
    track = rec.pedestrian[rec.pedestrian["ped"] == ped].sort_values("t")
    pt, px, py = track["t"].to_numpy(), track["x"].to_numpy(), track["y"].to_numpy()
    end = float(pt[-1])
    ped_x = float(px[np.argmin(np.abs(pt - row["walk_start"]))]) if row["crossed"] else 0.0
    times = times if times is not None else default_times(rec, av, ped_x, cfg.vehicle.length / 2)
    bad = [t for t in times if not 0 <= t <= end]
    if bad:
        raise InputError(f"--times {bad[0]:g}: outside the episode (0 to {end:g} s)")
    geo = read_geometry(path)
    fig = Figure(figsize=(11, 4.2))
    ax = fig.subplots()
    road, veh = cfg.road, cfg.vehicle
    ax.add_patch(
        Rectangle((cfg.view.x_min, road.near_curb_y), cfg.view.x_max - cfg.view.x_min, road.far_curb_y - road.near_curb_y, color="0.85")
    )
    for y in (road.near_curb_y, road.near_curb_y + road.lane_width, road.far_curb_y):
        ax.axhline(y, color="0.5", linewidth=0.8)
    cw = road.crosswalk_width / 2
    ax.add_patch(
        Rectangle((-cw, road.near_curb_y), 2 * cw, road.far_curb_y - road.near_curb_y, facecolor="none", hatch="//", edgecolor="0.6")
    )
    steps = rec.avs[rec.avs["av"] == av].sort_values("t")
    n_rects = 0
    for i, t in enumerate(times):
        color = COLORS[i % len(COLORS)]
        k = int(np.argmin(np.abs(pt - t)))
        ax.plot(px[: k + 1], py[: k + 1], color=color, linewidth=1.2, alpha=0.7)
        ax.plot(px[k], py[k], "o", color=color, markersize=6)
        s = steps.iloc[int(np.argmin(np.abs(steps["t"].to_numpy() - t)))]
        ax.add_patch(
            Rectangle(
                (s["x"] - veh.length / 2, road.lane_center_y - veh.width / 2),
                veh.length,
                veh.width,
                facecolor="none",
                edgecolor=color,
                linewidth=2,
            )
        )
        if av in geo.plans:
            ts, xs = geo.plans[av]
            plan = xs[int(np.argmin(np.abs(ts - t)))]
            ax.plot(plan, np.full(len(plan), road.lane_center_y), "x", color=color, markersize=6)
        if ped in geo.rects:
            ts, rects, cross = geo.rects[ped]
            j = int(np.argmin(np.abs(ts - t)))
            for r, c in zip(rects[j], cross[j], strict=True):
                edge = np.array(CROSS_COLOR if c else KEEP_COLOR) / 255
                ax.add_patch(
                    Rectangle(
                        (r[0], r[2]), r[1] - r[0], r[3] - r[2], facecolor="none", edgecolor=edge, linewidth=0.8, alpha=0.8, gid="prediction"
                    )
                )
                n_rects += 1
        ax.plot([], [], color=color, marker="o", label=f"t = {t:.1f} s: AV {av} (box, planned centres x), pedestrian (o, path)")
    ax.plot([], [], color=np.array(KEEP_COLOR) / 255, label="predicted rectangle, keep mode")
    ax.plot([], [], color=np.array(CROSS_COLOR) / 255, label="predicted rectangle, cross mode")
    ax.set_xlim(cfg.view.x_min, cfg.view.x_max)
    ax.set_ylim(cfg.view.y_min, cfg.view.y_max)
    ax.set_xlabel("x [m] (AVs drive toward -x)")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Fig. 7: {rec.meta['controller']} episode {rec.meta['index']}, pedestrian {ped}, AV {av}")
    ax.legend(loc="upper left", fontsize=7, ncol=1, framealpha=0.9)
    return Fig7(fig, list(times), av, ped, n_rects)


def write(path: Path, out: Path, times: list[float] | None = None) -> Fig7:
    result = draw(path, times)
    _save(result.figure, out)
    return result
