"""Collision avoidance, eq. (4)-(5): when an obstacle row is active and what each side demands.

Row k of an obstacle (its rectangle at t + (k+1) dt) is *active* when its y-range overlaps the
AV's band [y_v - W/2 - dy_v, y_v + W/2 + dy_v] (eq. 5 fails, so eq. 4 must hold). A *window* is a
maximal run of consecutive active rows; each window gets one side:

- "yield": the AV stays behind, x_{k+1} - L/2 - dx_v >= x_max,k;
- "pass":  the AV is beyond,    x_{k+1} + L/2 + dx_v <= x_min,k.

(dx_v, dy_v: the AV's own position uncertainty, the set V of Fig. 4.)

With every predicted mode an obstacle (risk budget 0), windows multiply: one per cross mode.
Side-fixed mode solves one QP per combination of sides, so ``merge`` first joins windows that must
share a side (both active at a common row with x-ranges so close that "pass one, yield to the other"
asks x >= x_max + r and x <= x_min - r at once: the modes of one pedestrian all cover the same
crosswalk, so this is the usual case, and nothing feasible is lost), then, while more than
``mpc.max_side_combinations`` remain, joins the two windows nearest in time. A joined window takes
one side for all its parts: every constraint still holds (safe), but a combination such as "pass
the first crossing, yield to a later one" is no longer offered (conservative; the mixed-integer
mode has no such limit).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from bmpc.config import Config


@dataclass(frozen=True)
class Window:
    """One side choice: the active rows of one or more obstacles (``parts``: (obstacle, rows))."""

    parts: tuple[tuple[int, np.ndarray], ...]

    @property
    def obstacles(self) -> tuple[int, ...]:
        return tuple(i for i, _ in self.parts)

    @property
    def first(self) -> int:
        return min(int(r[0]) for _, r in self.parts)

    @property
    def last(self) -> int:
        return max(int(r[-1]) for _, r in self.parts)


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
            out.append(Window(((i, np.arange(start, stop)),)))
    return out


def _join(a: Window, b: Window) -> Window:
    return Window(a.parts + b.parts)


def must_share_side(cfg: Config, obstacles: list[np.ndarray], a: Window, b: Window) -> bool:
    """True when no plan can pass one window and yield to the other: at some row both are active,
    and their x-ranges are within 2 (L/2 + dx_v) of each other, so "pass a, yield to b" asks
    x >= x_max,b + r and x <= x_min,a - r at once (and symmetrically)."""
    r2 = 2 * (cfg.vehicle.length / 2 + cfg.vehicle.dx_uncertainty)
    for i, rows_i in a.parts:
        for j, rows_j in b.parts:
            common = np.intersect1d(rows_i, rows_j, assume_unique=True)
            if len(common) == 0:
                continue
            ri, rj = obstacles[i][common], obstacles[j][common]
            if ((rj[:, 1] + r2 > ri[:, 0]) & (ri[:, 1] + r2 > rj[:, 0])).any():
                return True
    return False


def merge(cfg: Config, obstacles: list[np.ndarray], wins: list[Window], max_combinations: int) -> list[Window]:
    """Windows that must share a side joined (exact), then the two nearest in time joined until
    2^len <= max_combinations (conservative); see the module docstring."""
    out = sorted(wins, key=lambda w: (w.first, w.last))
    joined = True
    while joined:
        joined = False
        for i, j in itertools.combinations(range(len(out)), 2):
            if must_share_side(cfg, obstacles, out[i], out[j]):
                out[i] = _join(out[i], out[j])
                del out[j]
                joined = True
                break
    out.sort(key=lambda w: (w.first, w.last))
    while len(out) > 1 and 2 ** len(out) > max_combinations:
        i = int(np.argmin([b.first - a.last for a, b in itertools.pairwise(out)]))
        out[i : i + 2] = [_join(out[i], out[i + 1])]
    return out


def side_bounds(
    cfg: Config, obstacles: list[np.ndarray], wins: list[Window], sides: tuple[str, ...], big: float
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds on x_{k+1}, k = 0..N-1, for one side per window."""
    n = cfg.horizon_steps
    reach = cfg.vehicle.length / 2 + cfg.vehicle.dx_uncertainty
    lo, hi = np.full(n, -big), np.full(n, big)
    for w, side in zip(wins, sides, strict=True):
        for i, rows in w.parts:
            rect = obstacles[i]
            if side == "yield":
                lo[rows] = np.maximum(lo[rows], rect[rows, 1] + reach)
            else:
                hi[rows] = np.minimum(hi[rows], rect[rows, 0] - reach)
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
