"""Collision avoidance, eq. (4)-(5): when an obstacle row is active and what each side demands.

Row k of an obstacle (its rectangle at t + (k+1) dt) is *active* when its y-range overlaps the
AV's band [y_v - W/2 - dy_v, y_v + W/2 + dy_v] (eq. 5 fails, so eq. 4 must hold). A *window* is a
maximal run of consecutive active rows; each window gets one side:

- "yield": the AV stays behind, x_{k+1} - L/2 - dx_v >= x_max,k;
- "pass":  the AV is beyond,    x_{k+1} + L/2 + dx_v <= x_min,k.

(dx_v, dy_v: the AV's own position uncertainty, the set V of Fig. 4.)

Two options beyond the paper (off by default, so the defaults are its formulation):

- ``mpc.crosswalk_right_of_way``: a window with a rectangle that touches the crosswalk
  (``road.crosswalk_x``) at an active row (the pedestrian is on the crosswalk in the AV's band, or a
  retained mode predicts them there within the horizon) may only be yielded to (``yield_only``) by
  an AV still wholly behind it (one already level with the pedestrian clears the crosswalk instead).
  A pedestrian waiting on the sidewalk has no active rows, so passing them stays allowed. Those
  rectangles also grow across the road by ``mpc.crosswalk_clearance`` (1 m) while on the road
  (``with_clearance``), so the AV passes behind a pedestrian on the crosswalk no closer;
- ``mpc.clearance_everywhere``: that clearance for every pedestrian on the road, on or off the
  crosswalk, and, for one on the road now, at every row of their rectangles, so it is kept until
  they are that far clear of the AV's band, not only while their centre is on the road (works with
  or without the right of way);
- ``mpc.pass_margin_s``: "pass" holds from that long before the window's first row
  (``pass_rows``, against the rectangles of those rows): the AV clears the pedestrian's predicted
  x-range at least that long before they are predicted in its band.

Both apply to the obstacles of the pedestrian's present course only (``Mode.on_course``: keep, or
crossing into the gap open now), not to a crossing at a gap an AV has yet to open by passing them:
that mode *assumes* the AV passes first, starting the moment its rear passes the pedestrian, so
yielding to it waits for a gap only passing opens, and no pass can clear it by a margin.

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

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bmpc.config import Config
from bmpc.jit import kernel


@dataclass(frozen=True)
class Window:
    """One side choice: the active rows of one or more obstacles (``parts``: (obstacle, rows), each
    ``rows`` one run of consecutive rows, as ``windows`` makes them)."""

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


def _lane_band(cfg: Config) -> tuple[float, float]:
    """The y-range a rectangle must reach into to be active: the lane's centre -+ half the AV's
    width with its uncertainty."""
    veh, y = cfg.vehicle, cfg.road.lane_center_y
    half = veh.width / 2 + veh.dy_uncertainty
    return y - half, y + half


def active_rows(cfg: Config, rect: np.ndarray) -> np.ndarray:
    """(N,) bool: the rows where the rectangle reaches into the AV's lane band (``_active_runs``)."""
    out = np.zeros(len(rect), dtype=bool)
    for start, stop in _runs(rect, _lane_band(cfg)):
        out[start:stop] = True
    return out


def windows(cfg: Config, obstacles: list[np.ndarray]) -> list[Window]:
    """One window per run of consecutive active rows (``active_rows``) of each obstacle."""
    band = _lane_band(cfg)
    out = []
    for i, rect in enumerate(obstacles):
        out += [Window(((i, np.arange(start, stop)),)) for start, stop in _runs(rect, band)]
    return out


def _runs(rect: np.ndarray, band: tuple[float, float]) -> list[list[int]]:
    """[start, stop) of each run of active rows of ``rect`` (``_active_runs``)."""
    out = np.empty((len(rect), 2), dtype=np.int64)
    return out[: _active_runs(np.asarray(rect, dtype=float), *band, out)].tolist()


@kernel
def _active_runs(rect: np.ndarray, y_lo: float, y_hi: float, out: np.ndarray) -> int:
    """How many runs of rows with rect[:, 3] >= y_lo and rect[:, 2] <= y_hi; ``out[i]`` gets the i-th
    run's [start, stop)."""
    runs, start = 0, -1
    for k in range(len(rect)):
        if rect[k, 3] >= y_lo and rect[k, 2] <= y_hi:
            if start < 0:
                start = k
        elif start >= 0:
            out[runs, 0], out[runs, 1] = start, k
            runs, start = runs + 1, -1
    if start >= 0:
        out[runs, 0], out[runs, 1] = start, len(rect)
        runs += 1
    return runs


def yield_only(cfg: Config, obstacles: list[np.ndarray], win: Window, protected: Sequence[bool], x0: float) -> bool:
    """With ``mpc.crosswalk_right_of_way``: must this window be yielded to? (A rectangle of a
    ``protected`` obstacle overlaps the crosswalk's x-range at an active row, and the AV, at
    ``x0`` now, is still wholly behind that rectangle's start: one whose front has reached it can
    no longer yield, and clears it.) False with the option off."""
    if not cfg.mpc.crosswalk_right_of_way:
        return False
    lo, hi = cfg.road.crosswalk_x
    reach = cfg.vehicle.length / 2 + cfg.vehicle.dx_uncertainty
    return any(
        protected[i]
        and x0 - reach >= obstacles[i][rows[0], 1]
        and bool(((obstacles[i][rows, 1] >= lo) & (obstacles[i][rows, 0] <= hi)).any())
        for i, rows in win.parts
    )


def with_clearance(cfg: Config, obstacles: list[np.ndarray], protected: Sequence[bool]) -> list[np.ndarray]:
    """With ``mpc.crosswalk_right_of_way``: the rows of the ``protected`` obstacles where the
    rectangle is on the crosswalk (its x-range touches the crosswalk's, its centre is on the road),
    grown across the road by ``mpc.crosswalk_clearance`` each way: the AV waits until a pedestrian
    on the crosswalk is that far clear of its band, and so passes behind them no closer. (Along the
    road the yield line stays: growing it would put an AV that already waits at it inside the
    grown rectangle.) A pedestrian still on the sidewalk is not grown (passing them stays allowed)."""
    everywhere = cfg.mpc.clearance_everywhere
    if not (cfg.mpc.crosswalk_right_of_way or everywhere) or cfg.mpc.crosswalk_clearance == 0:
        return obstacles
    road, c = cfg.road, cfg.mpc.crosswalk_clearance
    lo, hi = road.crosswalk_x
    grow = np.array([0.0, 0.0, -c, c])
    out = []
    for r, p in zip(obstacles, protected, strict=True):
        centre_y = (r[:, 2] + r[:, 3]) / 2
        on_road = (centre_y >= road.near_curb_y) & (centre_y <= road.far_curb_y)
        # everywhere: on or off the crosswalk, and a pedestrian on the road now keeps it at every row
        on = on_road | on_road[0] if everywhere else (r[:, 1] >= lo) & (r[:, 0] <= hi) & on_road
        out.append(r + np.where(on[:, None], grow, 0.0) if p and on.any() else r)
    return out


def pass_rows(cfg: Config, rows: np.ndarray) -> np.ndarray:
    """The rows a "pass" constrains: the window's rows and ``mpc.pass_margin_s`` before them."""
    m = round(cfg.mpc.pass_margin_s / cfg.dt)
    if m == 0 or len(rows) == 0:
        return rows
    return np.arange(max(int(rows[0]) - m, 0), int(rows[-1]) + 1)


def _join(a: Window, b: Window) -> Window:
    return Window(a.parts + b.parts)


def must_share_side(cfg: Config, obstacles: list[np.ndarray], a: Window, b: Window) -> bool:
    """True when no plan can pass one window and yield to the other: at some row both are active,
    and their x-ranges are within 2 (L/2 + dx_v) of each other, so "pass a, yield to b" asks
    x >= x_max,b + r and x <= x_min,a - r at once (and symmetrically)."""
    r2 = 2 * (cfg.vehicle.length / 2 + cfg.vehicle.dx_uncertainty)
    for i, rows_i in a.parts:
        for j, rows_j in b.parts:
            start, stop = max(int(rows_i[0]), int(rows_j[0])), min(int(rows_i[-1]), int(rows_j[-1])) + 1  # two runs' common rows
            if start >= stop:
                continue
            ri, rj = obstacles[i][start:stop], obstacles[j][start:stop]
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
    cfg: Config,
    obstacles: list[np.ndarray],
    wins: list[Window],
    sides: tuple[str, ...],
    big: float,
    on_course: Sequence[bool] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds on x_{k+1}, k = 0..N-1, for one side per window (``mpc.pass_margin_s``
    on the passes of ``on_course`` obstacles; None: every obstacle). With no window, the read-only
    ``unbounded`` arrays."""
    if not wins:
        return unbounded(cfg.horizon_steps, big)  # read-only
    reach = cfg.vehicle.length / 2 + cfg.vehicle.dx_uncertainty
    lo, hi = (u.copy() for u in unbounded(cfg.horizon_steps, big))
    for w, side in zip(wins, sides, strict=True):
        for i, rows in w.parts:
            rect = obstacles[i]
            if side == "yield":  # behind the rectangle's far end
                _tighten(lo, rows, rect, 1, reach, False)
            else:  # ahead of its near end
                if on_course is None or on_course[i]:
                    rows = pass_rows(cfg, rows)
                _tighten(hi, rows, rect, 0, -reach, True)
    return lo, hi


@kernel
def _tighten(bound: np.ndarray, rows: np.ndarray, rect: np.ndarray, col: int, offset: float, upper: bool) -> None:
    """bound[k] = min (``upper``) or max of bound[k] and rect[k, col] + offset, for k in ``rows``."""
    for k in rows:
        edge = rect[k, col] + offset
        bound[k] = min(bound[k], edge) if upper else max(bound[k], edge)


@functools.lru_cache(maxsize=8)
def unbounded(n: int, big: float) -> tuple[np.ndarray, np.ndarray]:
    """(-big, +big) bounds of every row, read-only (``side_bounds`` starts from copies; no leader's
    bounds are the first)."""
    out = np.full(n, -big), np.full(n, big)
    for u in out:
        u.setflags(write=False)
    return out


def reachable(cfg: Config, x0: float, v0: float, hard: bool) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on x_{k+1} that any plan within the acceleration and speed limits respects (jerk
    ignored, so the true reachable set is smaller): (furthest travelled = lowest x, least = highest x)."""
    veh = cfg.vehicle
    a_min, a_max, _, _ = veh.limits(hard)
    n, dt = cfg.horizon_steps, cfg.dt
    far, near = np.empty(n), np.empty(n)
    for a, out in ((a_max, far), (a_min, near)):
        _reach(float(x0), float(v0), dt * a, veh.v_min, veh.v_max, dt, out)
    return far, near


@kernel
def _reach(x0: float, v0: float, dv: float, v_min: float, v_max: float, dt: float, out: np.ndarray) -> None:
    """out[k] = x0 - dt cumsum(clip(v0 + dv k, v_min, v_max)): constant acceleration (dv = dt a) until
    a speed bound, then that bound (numpy's operations in numpy's order)."""
    total = 0.0
    for k in range(len(out)):
        total += min(max(v0 + dv * k, v_min), v_max)
        out[k] = x0 - dt * total
