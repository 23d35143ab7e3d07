"""An AV as the simulator, the synthesized sessions and the analysis all see it.

The AV drives along the lane toward -x (Section IV-A): state (x, v) with the acceleration a of the
last step, Euler-stepped as x <- x - dt v, v <- max(v + dt a, 0) (the controllers' model, eq. 2).
Its footprint is the L x W rectangle centred on (x, lane centre); it leaves the road when its
front (x - L/2) reaches the destination ``road.destination_x``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bmpc.config import Config


@dataclass
class AV:
    id: int
    x: float  # centre [m]
    v: float  # speed [m/s], >= 0
    a: float = 0.0  # acceleration applied over the last step [m/s^2]

    def step(self, dt: float, accel: float) -> None:
        """Apply ``accel`` for one step of ``dt``."""
        self.a = accel
        self.x -= dt * self.v
        self.v = max(self.v + dt * accel, 0.0)


def step_positions(dt: float, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Centres after one step at constant speed (AVs that never brake, as in the synthesized sessions)."""
    return np.asarray(x) - dt * np.asarray(v)


def arrived(cfg: Config, x) -> np.ndarray | bool:
    """Has the AV's front reached the destination (it leaves the road)?"""
    if isinstance(x, float):  # one AV (the world's step): the same comparison without numpy
        return x - cfg.vehicle.length / 2 <= cfg.road.destination_x
    return np.asarray(x) - cfg.vehicle.length / 2 <= cfg.road.destination_x


def footprint_distance(cfg: Config, av_x, ped_x, ped_y) -> np.ndarray:
    """Distance between the AV's footprint and the pedestrian's body (0 on contact) [m]."""
    veh, half_b = cfg.vehicle, cfg.pedestrian.body_size / 2
    dx = np.maximum(np.abs(np.asarray(av_x) - ped_x) - (veh.length / 2 + half_b), 0.0)
    dy = np.maximum(np.abs(np.asarray(ped_y) - cfg.road.lane_center_y) - (veh.width / 2 + half_b), 0.0)
    return np.hypot(dx, dy)


GOLDEN_STEPS = 40  # golden-section iterations of ``swept_distance``: the step's fraction to 0.618**40 ~ 4e-9


def _relative(cfg: Config, av_x, ped_x, ped_y) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(av_x, float) - ped_x, np.asarray(ped_y, float) - cfg.road.lane_center_y


SWEPT_MARGIN = 1e-3  # [m] pairs this much clear of touching at both ends of a step skip the exact test (both say apart)


def clear_bands(cfg: Config) -> tuple[float, float]:
    """(along x, along y): how far apart [m] an AV's centre and a pedestrian must stay, on one side, at
    both ends of a step for ``swept_overlap`` (and ``lane_clear``) to call them apart without the
    exact test: the footprints' half sizes plus ``SWEPT_MARGIN``."""
    veh, half_b = cfg.vehicle, cfg.pedestrian.body_size / 2
    return veh.length / 2 + half_b + SWEPT_MARGIN, veh.width / 2 + half_b + SWEPT_MARGIN


def lane_clear(cfg: Config, y0: float, y1: float) -> bool:
    """Does a pedestrian moving from y = ``y0`` to ``y1`` over a step stay ``SWEPT_MARGIN`` clear of
    every AV's footprint band, on one side, at both ends (so all through the step: no AV can touch
    them)? ``swept_overlap``'s test along y for one pedestrian, in floats (the world's step asks it of
    each pedestrian before asking ``swept_overlap`` of every pair)."""
    dy0, dy1 = y0 - cfg.road.lane_center_y, y1 - cfg.road.lane_center_y
    return min(abs(dy0), abs(dy1)) > clear_bands(cfg)[1] and (dy0 > 0) == (dy1 > 0)


def swept_overlap(cfg: Config, av_x0, av_x1, ped0: tuple, ped1: tuple) -> np.ndarray:
    """Do the footprints touch at any moment of a step in which the AV moves from ``av_x0`` to
    ``av_x1`` and the pedestrian from ``ped0`` to ``ped1`` (both linearly)? Exact: the moments
    inside the x band and inside the y band are two intervals of the step; they must meet. When
    every pair stays ``SWEPT_MARGIN`` clear on one axis at both ends (most steps), they cannot."""
    dx0, dy0 = _relative(cfg, av_x0, *ped0)
    dx1, dy1 = _relative(cfg, av_x1, *ped1)
    hx, hy = clear_bands(cfg)
    apart_y = (np.minimum(np.abs(dy0), np.abs(dy1)) > hy) & (np.sign(dy0) == np.sign(dy1))
    apart_x = (np.minimum(np.abs(dx0), np.abs(dx1)) > hx) & (np.sign(dx0) == np.sign(dx1))
    if (apart_x | apart_y).all():
        return np.zeros(np.shape(dx0), bool)
    return _swept_intervals(cfg, dx0, dx1, dy0, dy1)


def _swept_intervals(cfg: Config, dx0, dx1, dy0, dy1) -> np.ndarray:
    """``swept_overlap`` from the relative positions at both ends, by the two bands' intervals."""
    veh, half_b = cfg.vehicle, cfg.pedestrian.body_size / 2
    lo, hi = np.zeros(np.shape(dx0)), np.ones(np.shape(dx0))
    for d0, d1, half in ((dx0, dx1, veh.length / 2 + half_b), (dy0, dy1, veh.width / 2 + half_b)):
        rate = d1 - d0
        still = np.abs(rate) < 1e-12
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a, b = (-half - d0) / rate, (half - d0) / rate
        enter = np.where(still, np.where(np.abs(d0) <= half, 0.0, np.inf), np.minimum(a, b))
        leave = np.where(still, np.where(np.abs(d0) <= half, 1.0, -np.inf), np.maximum(a, b))
        lo, hi = np.maximum(lo, enter), np.minimum(hi, leave)
    return lo <= hi


def swept_distance(cfg: Config, av_x0, av_x1, ped0: tuple, ped1: tuple) -> np.ndarray:
    """The smallest footprint distance over such a step [m] (0 if they touch at any moment). The
    distance is convex in the step's fraction (the relative motion is linear), so a golden-section
    search finds its minimum."""
    x0, px0, py0 = np.asarray(av_x0), np.asarray(ped0[0]), np.asarray(ped0[1])
    dx, dpx, dpy = np.asarray(av_x1) - av_x0, np.asarray(ped1[0]) - px0, np.asarray(ped1[1]) - py0  # once, not per evaluation
    shape = np.broadcast_shapes(*(np.shape(v) for v in (x0, dx, px0, dpx, py0, dpy)))
    flat = [np.broadcast_to(v, shape).ravel() for v in (x0, dx, px0, dpx, py0, dpy)]
    n = flat[0].size
    twice = [np.concatenate([v, v]) for v in flat]

    def at(s, u):  # two fractions per row in one evaluation: the same numbers, half the numpy calls
        x0, dx, px0, dpx, py0, dpy = twice
        f = np.concatenate([s, u])
        both = footprint_distance(cfg, x0 + f * dx, px0 + f * dpx, py0 + f * dpy)
        return both[:n], both[n:]

    g = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = np.zeros(n), np.ones(n)
    for _ in range(GOLDEN_STEPS):
        c, d = b - g * (b - a), a + g * (b - a)
        at_c, at_d = at(c, d)
        left = at_c <= at_d
        a, b = np.where(left, a, c), np.where(left, d, b)
    start, end = at(np.zeros(n), np.ones(n))
    middle = at((a + b) / 2, (a + b) / 2)[0]
    best = np.minimum(np.minimum(start, end), middle).reshape(shape)
    return np.where(swept_overlap(cfg, av_x0, av_x1, ped0, ped1), 0.0, best)


def stepwise_distance(cfg: Config, av, t, av_x, ped_x, ped_y, rows=None) -> np.ndarray:
    """Per recorded step (rows of any order; ``av`` ids, times ``t``), the smallest footprint
    distance over the step that ended there: swept from the same AV's row one ``dt`` earlier, the
    instant's distance where there is none (an AV's first step). With ``rows`` (a mask of the
    rows), only those rows' distances (each the same as over all rows), NaN for the others."""
    av, t = np.asarray(av), np.asarray(t, float)
    ax, px, py = (np.asarray(a, float) for a in (av_x, ped_x, ped_y))
    order = np.lexsort((t, av))
    a_s, t_s, x_s, px_s, py_s = av[order], t[order], ax[order], px[order], py[order]
    prev = np.r_[0, np.arange(len(order) - 1)] if len(order) else np.zeros(0, int)
    linked = (a_s[prev] == a_s) & np.isclose(t_s - t_s[prev], cfg.dt) & (np.arange(len(order)) > 0)
    p = np.where(linked, prev, np.arange(len(order)))
    want = np.ones(len(order), bool) if rows is None else np.asarray(rows, bool)[order]
    p, out = p[want], np.full(len(order), np.nan)
    out[order[want]] = swept_distance(cfg, x_s[p], x_s[want], (px_s[p], py_s[p]), (px_s[want], py_s[want]))
    return out


def footprints_overlap(cfg: Config, av_x, ped_x, ped_y) -> np.ndarray | bool:
    """Do the AV's footprint and the pedestrian's body touch (a collision)?"""
    veh, half_b = cfg.vehicle, cfg.pedestrian.body_size / 2
    return (np.abs(np.asarray(av_x) - ped_x) <= veh.length / 2 + half_b) & (
        np.abs(np.asarray(ped_y) - cfg.road.lane_center_y) <= veh.width / 2 + half_b
    )


def overlaps_leader(cfg: Config, x: float, x_leader: float) -> bool:
    """Do an AV and the AV ahead of it overlap (centre spacing below one length)?"""
    return x - x_leader < cfg.vehicle.length
