"""Collision avoidance, eq. (4)-(5): when an obstacle row is active and what each side demands.

Row k of an obstacle (its rectangle at t + (k+1) dt) is *active* when its y-range overlaps the
AV's band [y_v - W/2 - dy_v, y_v + W/2 + dy_v] (eq. 5 fails, so eq. 4 must hold). A *window* is a
maximal run of consecutive active rows; each window gets one side:

- "yield": the AV stays behind, x_{k+1} - L/2 - dx_v >= x_max,k;
- "pass":  the AV is beyond,    x_{k+1} + L/2 + dx_v <= x_min,k.

(dx_v, dy_v: the AV's own position uncertainty, the set V of Fig. 4.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bmpc.config import Config


@dataclass(frozen=True)
class Window:
    obstacle: int
    rows: np.ndarray  # indices k of the active rows


def active_rows(cfg: Config, rect: np.ndarray) -> np.ndarray:
    veh, y = cfg.vehicle, cfg.road.lane_center_y
    half = veh.width / 2 + veh.dy_uncertainty
    return (rect[:, 3] >= y - half) & (rect[:, 2] <= y + half)


def windows(cfg: Config, obstacles: list[np.ndarray]) -> list[Window]:
    out = []
    for i, rect in enumerate(obstacles):
        act = active_rows(cfg, rect)
        if not act.any():
            continue
        edges = np.diff(np.r_[0, act.astype(int), 0])
        for start, stop in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True):
            out.append(Window(i, np.arange(start, stop)))
    return out


def side_bounds(
    cfg: Config, obstacles: list[np.ndarray], wins: list[Window], sides: tuple[str, ...], big: float
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds on x_{k+1}, k = 0..N-1, for one side per window."""
    n = cfg.horizon_steps
    reach = cfg.vehicle.length / 2 + cfg.vehicle.dx_uncertainty
    lo, hi = np.full(n, -big), np.full(n, big)
    for w, side in zip(wins, sides, strict=True):
        rect = obstacles[w.obstacle]
        if side == "yield":
            lo[w.rows] = np.maximum(lo[w.rows], rect[w.rows, 1] + reach)
        else:
            hi[w.rows] = np.minimum(hi[w.rows], rect[w.rows, 0] - reach)
    return lo, hi


def reachable(cfg: Config, x0: float, v0: float, hard: bool) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on x_{k+1} that any plan within the acceleration and speed limits respects (jerk
    ignored, so the true reachable set is smaller): (furthest travelled = lowest x, least = highest x)."""
    veh, n, dt = cfg.vehicle, cfg.horizon_steps, cfg.dt
    a_min = veh.a_min_hard if hard else veh.a_min_comf
    a_max = veh.a_max_hard if hard else veh.a_max_comf
    steps = np.arange(n)
    out = []
    for a in (a_max, a_min):  # constant acceleration until a speed bound, then that bound
        v = np.clip(v0 + dt * a * steps, veh.v_min, veh.v_max)
        out.append(x0 - dt * np.cumsum(v))
    return out[0], out[1]
