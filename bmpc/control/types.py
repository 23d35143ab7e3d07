"""The controller face shared by B-MPC and the baseline: ``plan(ego, obstacles, leader, pedestrians)``."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from bmpc.config import Config
from bmpc.jit import all_finite, kernel

STATUSES = ("optimal", "optimal-hard", "fallback", "rule")


@dataclass(frozen=True)
class EgoState:
    """The AV now: centre x [m] (world frame, driving toward -x), speed v >= 0 [m/s], and the
    acceleration a [m/s^2] applied at the previous step (positive = speeding up)."""

    x: float
    v: float
    a: float = 0.0


@dataclass(frozen=True)
class Plan:
    """A controller's answer. ``x``, ``v`` have N+1 rows from the current state; ``a`` has N rows.

    Row k of ``a`` acts from t + k dt; jerk_k = (a_k - a_{k-1}) / dt with a_{-1} = ego.a.
    ``accel`` == ``a[0]`` is applied now, with v + dt accel >= 0. ``cost`` is J of eq. (3)
    (inf on fallback, nan for the baseline); ``sides`` has one of "yield"/"pass"/"none" per
    obstacle; ``iterations`` sums the solver iterations of every QP solved for this plan.
    """

    accel: float
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    cost: float
    sides: tuple[str, ...]
    status: str
    state: str
    reason: str = ""
    solve_time_s: float = 0.0
    iterations: int = 0
    qps: int = field(default=0, compare=False)  # QPs solved (for the benchmark)
    windows: int = field(default=0, compare=False)  # active windows before merging (B-MPC)
    combinations: int = field(default=0, compare=False)  # side combinations after merging (B-MPC)


class Controller(Protocol):
    config: Config

    def plan(
        self,
        ego: EgoState,
        obstacles: Sequence[np.ndarray] = (),
        leader: np.ndarray | None = None,
        pedestrians: Sequence[Sequence[float]] = (),
        on_course: Sequence[bool] | None = None,
    ) -> Plan: ...


def validate(
    cfg: Config, ego: EgoState, obstacles: Sequence[np.ndarray], leader: np.ndarray | None, pedestrians: Sequence[Sequence[float]]
) -> tuple[EgoState, list[np.ndarray], np.ndarray | None, list[np.ndarray]]:
    """Check a caller's input; raise ValueError with a clear message. Returns normalized copies."""
    n = cfg.horizon_steps
    x, v, a = ego.x, ego.v, ego.a
    if not (type(x) is type(v) is type(a) is float and math.isfinite(x) and math.isfinite(a) and v >= 0.0 and v < math.inf):
        for name in ("x", "v", "a"):
            value = getattr(ego, name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value):
                raise ValueError(f"ego.{name} must be a finite number, got {value!r}")
        if ego.v < -1e-6:
            raise ValueError(f"ego.v must be >= 0 (speed along the direction of travel), got {ego.v}")
        ego = EgoState(float(ego.x), max(float(ego.v), 0.0), float(ego.a))  # floats (v >= 0), as the first test passes them on
    obs = check_obstacles(n, obstacles)
    lead = None
    if leader is not None:
        lead = np.asarray(leader, dtype=float)
        if lead.shape != (n,):
            raise ValueError(f"leader must have shape ({n},) (predicted centre x per step), got {lead.shape}")
        if not all_finite(lead):
            raise ValueError("leader has NaN or infinite values")
    return ego, obs, lead, list(check_pedestrians(pedestrians))


class Checked(tuple):
    """Inputs already checked, as ``check_obstacles`` / ``check_pedestrians`` return them: a caller
    that plans several AVs around the same step (``bmpc.sim.world``) checks them once, and the
    checks pass them through. ``n``: the horizon the obstacles were checked for (0 for pedestrians)."""

    n: int = 0

    @classmethod
    def of(cls, items: list[np.ndarray], n: int = 0) -> Checked:
        out = cls(items)
        out.n = n
        return out


def check_pedestrians(pedestrians: Sequence[Sequence[float]]) -> Checked:
    """The pedestrian estimates as float arrays of 4 or 5 finite numbers, checked once."""
    if isinstance(pedestrians, Checked) and pedestrians.n == 0:
        return pedestrians
    peds = []
    for i, p in enumerate(pedestrians):
        arr = np.asarray(p, dtype=float)
        if arr.shape not in ((4,), (5,)) or not all(map(math.isfinite, arr.tolist())):  # on 5 floats, cheaper than np.isfinite
            raise ValueError(f"pedestrian {i} must be 4 or 5 finite numbers (x, y, vx, vy[, crossing sign]), got {p!r}")
        peds.append(arr)
    return Checked.of(peds)


def checked_obstacles(n: int, obstacles: Sequence[np.ndarray]) -> Checked:
    """``check_obstacles`` once, marked checked (the checks of every plan of the step pass it through)."""
    if isinstance(obstacles, Checked) and obstacles.n == n:
        return obstacles
    return Checked.of(check_obstacles(n, obstacles), n)


def check_obstacles(n: int, obstacles: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The obstacles as (n, 4) float arrays, all checked at once; a failure is named by the loop."""
    if isinstance(obstacles, Checked) and obstacles.n == n:
        return list(obstacles)
    if not len(obstacles):
        return []
    try:
        stack = np.asarray(obstacles, dtype=float) if len(obstacles) else np.zeros((0, n, 4))
    except ValueError:  # ragged: the loop names the odd one
        stack = None
    if stack is not None and stack.shape[1:] == (n, 4) and _rectangles_valid(stack):
        return list(stack)
    obs = []
    for i, o in enumerate(obstacles):
        arr = np.asarray(o, dtype=float)
        if arr.shape != (n, 4):
            raise ValueError(f"obstacle {i} must have shape ({n}, 4) (x_min, x_max, y_min, y_max per step), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"obstacle {i} has NaN or infinite values")
        if (arr[:, 0] > arr[:, 1]).any() or (arr[:, 2] > arr[:, 3]).any():
            raise ValueError(f"obstacle {i} has an inverted rectangle (x_min > x_max or y_min > y_max)")
        obs.append(arr)
    return obs


@kernel
def _rectangles_valid(stack: np.ndarray) -> bool:
    """Every value of the (k, n, 4) rectangles finite, none inverted (x_min > x_max or y_min > y_max)."""
    for i in range(stack.shape[0]):
        for k in range(stack.shape[1]):
            x0, x1, y0, y1 = stack[i, k, 0], stack[i, k, 1], stack[i, k, 2], stack[i, k, 3]
            if not (np.isfinite(x0) and np.isfinite(x1) and np.isfinite(y0) and np.isfinite(y1)) or x0 > x1 or y0 > y1:
                return False
    return True


def no_reverse(v: float, accel: float, dt: float) -> float:
    """The acceleration nearest ``accel`` with v + dt * accel >= 0 in floating point."""
    return _no_reverse(float(v), float(accel), float(dt))


@kernel
def _no_reverse(v: float, accel: float, dt: float) -> float:
    accel = max(accel, -v / dt)
    while v + dt * accel < 0.0:
        accel = np.nextafter(accel, np.inf)
    return accel


def rollout(cfg: Config, ego: EgoState, accels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Euler-integrate accelerations (clipped so the speed never goes below 0): x, v (N+1) and a (N).

    x <- x - dt v, v <- v + dt a, one compiled loop over the horizon (``bmpc.jit``); from the first
    step where the speed would go below 0 on, each acceleration is clipped (``no_reverse``) and the
    speed held at 0 or above."""
    n = cfg.horizon_steps
    a = np.array(accels, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"accels must have {n} values (one per step of the horizon), got shape {a.shape}")
    xs, vs = np.empty(n + 1), np.empty(n + 1)
    _rollout(float(ego.x), float(ego.v), a, float(cfg.dt), xs, vs)
    return xs, vs, a


@kernel
def _rollout(x: float, v: float, a: np.ndarray, dt: float, xs: np.ndarray, vs: np.ndarray) -> None:
    """The loop of ``rollout``: fills x and v, clips ``a`` in place."""
    n = len(a)
    xs[0], vs[0] = x, v
    clipping = False
    for k in range(n):
        ak = a[k]
        if not clipping and (ak < -v / dt or v + dt * ak < 0.0):
            clipping = True
        if clipping:
            a[k] = ak = _no_reverse(v, ak, dt)
            x, v = x - dt * v, max(v + dt * ak, 0.0)
        else:
            x, v = x - dt * v, v + dt * ak
        xs[k + 1], vs[k + 1] = x, v
