"""The emergency layer beneath both controllers (``safety.emergency_brake``; off in the paper's
formulation, on in the ``careful`` profile).

A behaviour-aware controller is only as safe as its behaviour model. This layer uses none of it:
every step, each pedestrian's *measured* estimate (the Kalman filter's position and velocity, not
the automaton's modes) is extrapolated at constant velocity over the horizon, as a box of
mean +- ``safety.k_sigma`` sd + half the body, the sd growing with the filter's velocity variance
plus ``safety.speed_sd``^2 (what the filter cannot have seen yet); an estimate whose velocity is
still the filter's prior (sd above ``safety.max_speed_sd``: a track just begun) is not used yet.
Where that box meets the AV's
footprint (with its position uncertainty) along the controller's plan *sooner than the AV can stop
at the comfortable limits*, the plan is replaced by jerk-limited hard braking: the acceleration
falls at the hard jerk bound ``j_min_hard`` to the hard bound ``a_min_hard`` and stays there. The
replacement has status ``"emergency"``; the simulator records an ``emergency`` event with its
reason. Where the box meets the plan only later than a comfortable stop takes, the controller still
has time to brake comfortably itself, and the layer leaves its plan alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bmpc.config import Config
from bmpc.control.types import EgoState, Plan, rollout


@dataclass(frozen=True)
class Estimate:
    """One pedestrian as measured, in the world: filtered position [m], velocity [m/s] and the
    variances of both (the filter's diagonal)."""

    ped: int
    x: float
    y: float
    vx: float
    vy: float
    var_x: float
    var_y: float
    var_vx: float
    var_vy: float


def braking(cfg: Config, a0: float, hard: bool) -> np.ndarray:
    """Accelerations (N,) of jerk-limited braking from ``a0``: down at the jerk bound to the
    deceleration bound (comfortable or hard) and held there."""
    veh, n, dt = cfg.vehicle, cfg.horizon_steps, cfg.dt
    a_min, _, j_min, _ = veh.limits(hard)
    return np.maximum(a_min, min(a0, 0.0) + j_min * dt * np.arange(1, n + 1))


def stopping_time(cfg: Config, ego: EgoState, hard: bool = False) -> float:
    """Time [s] to a standstill braking from ``ego`` (``braking``), past the horizon if need be."""
    accels = braking(cfg, ego.a, hard)
    _, v, _ = rollout(cfg, ego, accels)
    stopped = np.nonzero(v[1:] <= 1e-9)[0]
    if len(stopped):
        return float((stopped[0] + 1) * cfg.dt)
    return float(cfg.horizon_s + v[-1] / -accels[-1])


def meeting_time(cfg: Config, plan_x: np.ndarray, est: Estimate) -> float | None:
    """First time t + (k+1) dt at which the estimate's constant-velocity box overlaps the AV's
    footprint at ``plan_x[k + 1]``; None if it does not within the horizon."""
    veh, s = cfg.vehicle, cfg.safety
    ts = np.arange(1, cfg.horizon_steps + 1) * cfg.dt
    speed_var = s.speed_sd**2
    hx = s.k_sigma * np.sqrt(est.var_x + ts**2 * (est.var_vx + speed_var)) + cfg.pedestrian.body_size / 2
    hy = s.k_sigma * np.sqrt(est.var_y + ts**2 * (est.var_vy + speed_var)) + cfg.pedestrian.body_size / 2
    cx, cy = est.x + est.vx * ts, est.y + est.vy * ts
    ax = np.asarray(plan_x, dtype=float)[1 : cfg.horizon_steps + 1]
    hit = (np.abs(cx - ax) <= hx + veh.length / 2 + veh.dx_uncertainty) & (
        np.abs(cy - cfg.road.lane_center_y) <= hy + veh.width / 2 + veh.dy_uncertainty
    )
    return float(ts[int(np.argmax(hit))]) if hit.any() else None


def hard_braking_plan(cfg: Config, ego: EgoState, reason: str, sides: tuple[str, ...] = ()) -> Plan:
    """Jerk-limited hard braking from ``ego`` as a plan (status ``"emergency"``; ``sides`` kept
    from the plan it replaces)."""
    x, v, a = rollout(cfg, ego, braking(cfg, ego.a, hard=True))
    return Plan(float(a[0]), x, v, a, float("inf"), sides, "emergency", "emergency", reason)


def check(cfg: Config, ego: EgoState, plan: Plan, estimates: list[Estimate], braking_now: bool = False) -> tuple[Plan, Estimate | None]:
    """``plan``, or hard braking where a pedestrian's estimate meets the plan's footprint sooner
    than a comfortable stop (with the estimate that triggered it). ``braking_now``: the layer
    braked this AV at the last step; it holds on until the controller's plan meets no estimate
    within the horizon at all (so it does not hand back to a plan that would drive into them)."""
    if not cfg.safety.emergency_brake or not estimates:
        return plan, None
    settled = cfg.safety.max_speed_sd**2
    t_stop: float | None = cfg.horizon_s if braking_now else None  # computed once, and only if something meets the plan
    for est in estimates:
        if max(est.var_vx, est.var_vy) > settled:  # a new track: its velocity is still the filter's prior
            continue
        t_meet = meeting_time(cfg, plan.x, est)
        if t_meet is None:
            continue
        if t_stop is None:
            t_stop = stopping_time(cfg, ego)
        if t_meet <= t_stop if braking_now else t_meet < t_stop:
            reason = f"pedestrian {est.ped}: the estimate meets the footprint in {t_meet:.1f} s, a comfortable stop takes {t_stop:.1f} s"
            return hard_braking_plan(cfg, ego, reason, plan.sides), est
    return plan, None
