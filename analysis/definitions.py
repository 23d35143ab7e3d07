"""Every definition of the report in one place: the interaction of one recording, and the claim rules.

Applied identically to both controllers (also written into report.md):

- *interacting AV*: for a pedestrian who crossed, the AV whose gap they accepted, i.e. the
  nearest AV that had not yet passed them (its rear beyond their x) when they started walking; for
  a pedestrian who did not cross (no intent, or an episode that hit the time cap), the AV that came
  nearest to them while they were in the decision zone.
- *the AV predicts the walk*: the first step at which a predicted crossing entered that AV's
  constraints (a crossing mode with an active window in its horizon; the recording's
  ``walk_predicted`` event). Only B-MPC AVs predict.
- *interaction window* [t_start, t_end], as the paper defines it (its start differs by controller):
  for a crossing, t_start is the walk start (B-MPC: the time the interacting AV predicted the walk,
  if earlier), and t_end the first time the pedestrian has left the AV's lane or the AV has passed
  them, whichever is earlier; without a crossing, from the entry into the decision zone (B-MPC: or
  the interacting AV's predicted walk, if earlier) to the exit from it. t_int = t_end - t_start.
- *origin*, shared by both controllers: the true walk start for a crossing, the entry into the
  decision zone otherwise. t_des: from the origin to the interacting AV's arrival at the
  destination. t_des_window: from t_start (the paper gives no origin; this one differs by
  controller).
- d_ped: over crossings only (NA without a crossing, as in Table IV): the minimum
  footprint-to-footprint distance between the interacting AV and the pedestrian over the window
  (0 on contact).
- v_m, a_m, j_m: means over the window of the interacting AV's speed, acceleration and absolute
  jerk (jerk_k = (a_k - a_{k-1}) / dt, the paper's "average absolute jerk").
- *AVs* (Table III): the AVs that pass the pedestrian's position (their rear beyond the
  pedestrian's x) while the pedestrian is in the scene; ``n_avs`` counts every AV simulated.
- *close pass*: an AV whose front passes within ``CLOSE_PASS_DISTANCE`` = 1 m of a pedestrian who
  is on the road (their centre between the curbs) at more than ``CLOSE_PASS_SPEED`` = 3 m/s: some
  step with footprint-to-body distance <= 1 m (contact included) at that speed. ``close_passes``
  counts the AVs that do so to the pedestrian, over the whole episode.
- *slow lead*: per crossing, the interacting AV's first acceleration below -0.5 m/s^2 within
  [walk start - 5 s, walk start + 1 s], minus the walk start; NaN (does not slow before) without one.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from bmpc.config import Config
from bmpc.controllers import REGISTRY
from bmpc.frame import Frame
from bmpc.record import Recording
from bmpc.vehicle import stepwise_distance

CLOSE_PASS_DISTANCE = 1.0  # [m]
CLOSE_PASS_SPEED = 3.0  # [m/s]
SLOW_ACCEL = -0.5  # [m/s^2] "slows": acceleration below this
SLOW_WINDOW = (-5.0, 1.0)  # [s] relative to the walk start


def _first(times: np.ndarray, default: float = np.nan) -> float:
    return float(times[0]) if len(times) else default


EPISODE_FIELDS = ("n_avs", "time_capped", "fallbacks", "emergencies", "control_steps", "av_overlaps", "max_windows", "max_combinations")
"""Row fields that belong to the episode (the same on every pedestrian's row): count them once per episode."""


def interactions(cfg: Config, rec: Recording) -> list[dict]:
    """One interaction row per pedestrian of the recording, in order of their id."""
    return [interaction(cfg, rec, int(j)) for j in rec.peds["ped"]]


def interaction(cfg: Config, rec: Recording, ped: int = 0) -> dict:
    """The interaction row of pedestrian ``ped`` of one recording (see the module docstring).

    Positions are tested in the pedestrian's own frame (``bmpc.frame``: the decision zone, the
    sidewalk, the AV lane they leave), distances to the AVs in the world."""
    meta, avs, ev = rec.meta, rec.avs, rec.events
    info = rec.peds.set_index("ped").loc[ped]
    frame = Frame.of(cfg, str(info["side"]), int(info["direction"]))
    track = rec.pedestrian[rec.pedestrian["ped"] == ped]
    road, half_l, half_b = cfg.road, cfg.vehicle.length / 2, cfg.pedestrian.body_size / 2
    t, px, py = track["t"].to_numpy(), track["x"].to_numpy(), track["y"].to_numpy()
    lx, ly = frame.x(px), frame.y(py)  # as the paper's pedestrian
    walk_start = float(info["walk_start"])
    crossed = bool(np.isfinite(walk_start))
    exit_t = float(info["exit_t"])
    exit_t = exit_t if np.isfinite(exit_t) else float(t[-1])
    in_zone = (lx >= road.decision_zone_start) & (lx <= road.decision_zone_end) & (ly < road.near_curb_y)
    n_events = len(ev)
    mine_ev = ev[ev["ped"] == ped] if n_events else ev
    row = {
        "controller": meta["controller"],
        "index": int(meta["index"]),
        "ped": ped,
        "side": str(info["side"]),
        "direction": int(info["direction"]),
        "intent": bool(info["intent"]),
        "crossed": crossed,
        "accepted_gap": float(info["accepted_gap"]),
        "walk_start": walk_start,
        "n_avs": int(meta["n_avs"]),
        "avs_passing": 0,
        "close_passes": 0,
        "time_capped": bool(meta["time_capped"]),
        "collisions": int((mine_ev["kind"] == "collision").sum()) if n_events else 0,
        "fallbacks": int((ev["kind"] == "fallback").sum()) if n_events else 0,
        "emergencies": int((ev["kind"] == "emergency").sum()) if n_events else 0,  # safety.emergency_brake
        "control_steps": len(avs),  # one plan per AV and step
        "av_overlaps": int((ev["kind"] == "av_overlap").sum()) if n_events else 0,
        "max_windows": int(avs["windows"].max()) if "windows" in avs and len(avs) else 0,
        "max_combinations": int(avs["combinations"].max()) if "combinations" in avs and len(avs) else 0,
    }
    if avs.empty or not len(t):
        return row
    ped_at = pd.Series(np.arange(len(t)), index=np.round(t, 6))
    k = ped_at.reindex(np.round(avs["t"].to_numpy(), 6)).to_numpy()
    seen = np.isfinite(k)  # the AV steps at the pedestrian's instants, as numpy columns
    k = k[seen].astype(int)
    s_av, s_t, s_x = (avs[c].to_numpy()[seen] for c in ("av", "t", "x"))
    dist = stepwise_distance(cfg, s_av, s_t, s_x, px[k], py[k])  # swept
    passed = s_x + half_l < px[k]
    if not len(k):
        return row
    row["avs_passing"] = count_passing(s_av, s_t, passed, exit_t)
    row["close_passes"] = count_close_passes(cfg, s_av, dist, avs["v"].to_numpy()[seen], py[k])
    entered = t[in_zone]
    zone_entry = _first(entered, float(t[0]))
    if crossed:
        at_walk = np.isclose(s_t, walk_start) & ~passed
        av = int(s_av[at_walk][np.argmin(s_x[at_walk])]) if at_walk.any() else int(s_av[np.argmin(dist)])
        origin = walk_start
        left = t[(t > walk_start) & (ly - half_b > frame.lane_y(cfg)[1])]
        end_ped = _first(left, float(t[-1]))
    else:
        pool = in_zone[k] if in_zone[k].any() else np.ones(len(k), bool)
        av = int(s_av[pool][np.argmin(dist[pool])])
        origin = zone_entry
        end_ped = _first(t[(t > zone_entry) & (lx > road.decision_zone_end)], float(t[-1]))
    t_start = origin
    if REGISTRY[meta["controller"]].predicts and n_events:
        pred = mine_ev.loc[(mine_ev["kind"] == "walk_predicted") & (mine_ev["av"] == av), "t"]
        if len(pred):
            t_start = min(t_start, float(pred.min()))
    own = s_av == av
    mine = seen.copy()
    mine[seen] = own  # the interacting AV's rows of avs
    m_t, m_passed, m_dist = s_t[own], passed[own], dist[own]
    # crossing, the window ends when the pedestrian has left the lane or the AV has passed them
    t_end = min(end_ped, _first(m_t[m_passed & (m_t >= t_start)], np.inf)) if crossed else end_ped
    t_end = max(t_end, t_start)
    window = (m_t >= t_start - 1e-9) & (m_t <= t_end + 1e-9)
    if not window.any():  # the AV was not on the road in that window: take its nearest step
        window = np.arange(len(m_t)) == int(np.argmin(np.abs(m_t - t_start)))
    col = {c: avs[c].to_numpy()[mine] for c in ("v", "a", "jerk", "arrival_t", "solve_time_s")}
    arrival = float(col["arrival_t"][0])
    row.update(
        {
            "av": av,
            "origin": origin,
            "t_start": t_start,
            "t_end": t_end,
            "t_int": t_end - t_start,
            "t_des": arrival - origin if np.isfinite(arrival) else np.nan,
            "t_des_window": arrival - t_start if np.isfinite(arrival) else np.nan,
            "d_ped": float(m_dist[window].min()) if crossed else np.nan,
            "v_m": float(pd.Series(col["v"][window]).mean()),
            "a_m": float(pd.Series(col["a"][window]).mean()),
            "j_m": float(pd.Series(np.abs(col["jerk"][window])).mean()),
            "slow_lead": slow_lead(m_t, col["a"], walk_start) if crossed else np.nan,
            "solve_ms_mean": float(pd.Series(col["solve_time_s"]).mean() * 1e3),
        }
    )
    return row


def count_passing(av: np.ndarray, t: np.ndarray, passed: np.ndarray, exit_t: float) -> int:
    """AVs that pass the pedestrian (not passed at an earlier step, passed at a later one, by exit_t).

    One entry per AV step: the AV's id, the time and whether it has passed (rear beyond the
    pedestrian)."""
    keep = np.asarray(t) <= exit_t + 1e-9
    av, t, passed = np.asarray(av)[keep], np.asarray(t)[keep], np.asarray(passed, dtype=bool)[keep]
    if not len(av):
        return 0
    order = np.lexsort((t, av))  # by AV, then time
    av, passed = av[order], passed[order]
    starts = np.flatnonzero(np.r_[True, av[1:] != av[:-1]])
    return int((~passed[starts] & np.logical_or.reduceat(passed, starts)).sum())


def close_pass_steps(cfg: Config, dist: np.ndarray, v: np.ndarray, ped_y: np.ndarray) -> np.ndarray:
    """Mask of the AV steps that are a close pass (see the module docstring): the pedestrian on the
    road, the AV within CLOSE_PASS_DISTANCE of them at more than CLOSE_PASS_SPEED."""
    road = cfg.road
    on_road = (np.asarray(ped_y) >= road.near_curb_y) & (np.asarray(ped_y) <= road.far_curb_y)
    return on_road & (np.asarray(dist) <= CLOSE_PASS_DISTANCE) & (np.asarray(v) > CLOSE_PASS_SPEED)


def count_close_passes(cfg: Config, av: np.ndarray, dist: np.ndarray, v: np.ndarray, ped_y: np.ndarray) -> int:
    """AVs with at least one close-pass step; one entry per AV step (id, distance, speed, the
    pedestrian's y)."""
    hit = close_pass_steps(cfg, dist, v, ped_y)
    return int(np.unique(np.asarray(av)[hit]).size)


def slow_lead(t: np.ndarray, a: np.ndarray, walk_start: float) -> float:
    """First time the AV's acceleration ``a`` (at times ``t``) drops below SLOW_ACCEL within
    SLOW_WINDOW of the walk start, minus the walk start [s]; NaN when it does not."""
    t, a = np.asarray(t, float), np.asarray(a, float)
    lo, hi = walk_start + SLOW_WINDOW[0], walk_start + SLOW_WINDOW[1]
    hit = t[(t >= lo - 1e-9) & (t <= hi + 1e-9) & (a < SLOW_ACCEL)]
    return float(hit.min()) - walk_start if len(hit) else np.nan


# -- the claim rules -----------------------------------------------------------------------------

RULES = """Each claim is judged by a rule fixed before looking at the numbers:
- a comparison is *reproduced* when the paired difference B-MPC - baseline (paired by episode) has
  the paper's sign and its 95 % bootstrap interval excludes 0, *inconclusive* when the interval
  includes 0, *contradicted* otherwise;
- "B-MPC has no collisions" is reproduced at 0 collisions of N episodes, contradicted otherwise;
- "baseline collides at short gaps" is reproduced when there is at least one baseline collision and
  every one happened at an accepted gap below the median accepted gap; contradicted otherwise;
- "B-MPC slows before the pedestrian walks": per crossing, the slow lead (the interacting AV's first
  acceleration below -0.5 m/s^2 within [walk start - 5 s, walk start + 1 s], minus the walk start;
  a crossing without one does not slow before). Reproduced when the share of crossings with a
  negative lead exceeds one half with its 95 % bootstrap interval and the median lead (over the
  crossings with one) is negative; contradicted when the interval lies below one half or the median
  is not negative; inconclusive otherwise."""


def comparison_verdict(sign: int, lo: float, hi: float) -> str:
    """The paper says B-MPC - baseline has ``sign``; [lo, hi] is the 95 % interval of the difference."""
    if not np.isfinite(lo) or not np.isfinite(hi) or lo <= 0 <= hi:
        return "inconclusive"
    return "reproduced" if (lo > 0) == (sign > 0) else "contradicted"


def no_collision_verdict(collisions: int) -> str:
    return "reproduced" if collisions == 0 else "contradicted"


def short_gap_collision_verdict(collision_gaps: np.ndarray, median_gap: float) -> str:
    """``collision_gaps``: the accepted gap of every episode in which the baseline collided."""
    gaps = np.asarray(collision_gaps, dtype=float)
    return "reproduced" if len(gaps) and bool((gaps < median_gap).all()) else "contradicted"


def slows_before_verdict(share_lo: float, share_hi: float, median_lead: float) -> str:
    if not np.isfinite(share_lo) or not np.isfinite(share_hi):
        return "inconclusive"
    if share_hi < 0.5 or (np.isfinite(median_lead) and median_lead >= 0) or not np.isfinite(median_lead):
        return "contradicted"
    return "reproduced" if share_lo > 0.5 else "inconclusive"
