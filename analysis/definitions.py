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

from dataclasses import dataclass

import numpy as np
import pandas as pd

from bmpc.config import Config
from bmpc.controllers import REGISTRY
from bmpc.frame import Frame
from bmpc.record import AVS, Columns, Recording
from bmpc.vehicle import stepwise_distance

CLOSE_PASS_DISTANCE = 1.0  # [m]
CLOSE_PASS_SPEED = 3.0  # [m/s]
SLOW_ACCEL = -0.5  # [m/s^2] "slows": acceleration below this
SLOW_WINDOW = (-5.0, 1.0)  # [s] relative to the walk start


def _first(times: np.ndarray, default: float = np.nan) -> float:
    return float(times[0]) if len(times) else default


EPISODE_FIELDS = ("n_avs", "time_capped", "fallbacks", "emergencies", "control_steps", "av_overlaps", "max_windows", "max_combinations")
"""Row fields that belong to the episode (the same on every pedestrian's row): count them once per episode."""


def interactions(cfg: Config, rec: Recording | Columns) -> list[dict]:
    """One interaction row per pedestrian of the recording (its frames or its columns), in order of their id."""
    episode = _Episode.of(rec)
    return [interaction(cfg, rec, j, episode) for j in episode.peds]


AV_COLUMNS = ("av", "t", "x", "v", "a", "jerk", "arrival_t", "solve_time_s")  # what the definitions read of the AV steps
READS = {"true": ("x", "y"), AVS: (*AV_COLUMNS, "windows", "combinations")}
"""All that ``interactions`` reads of a recording's steps (``bmpc.record.read_columns(path, READS)``)."""


@dataclass(frozen=True)
class _Episode:
    """A recording's columns as numpy arrays and its episode-wide row fields, taken once for all
    of its pedestrians (``interaction`` reads nothing else of the recording)."""

    fields: dict
    peds: list[int]
    info: dict[int, dict]  # ped -> its row of the pedestrians' table
    ped: dict[str, np.ndarray]  # ped, t, x, y of the pedestrians' steps
    avs: dict[str, np.ndarray]  # AV_COLUMNS of the AV steps (empty: none)
    events: dict[str, np.ndarray]  # kind, t, av, ped (empty: none)

    @classmethod
    def of(cls, rec: Recording | Columns) -> _Episode:
        if isinstance(rec, Columns):
            ev = rec.events()
            return cls._make(rec.meta, rec.peds, rec.pedestrian, rec.avs, {c: ev[c] for c in ("kind", "t", "av", "ped")} if ev else {})

        def columns(frame: pd.DataFrame, names) -> dict[str, np.ndarray]:
            return {c: frame[c].to_numpy() for c in names if c in frame}

        avs, ev = rec.avs, rec.events
        return cls._make(
            rec.meta,
            columns(rec.peds, rec.peds.columns),
            columns(rec.pedestrian, ("ped", "t", "x", "y")),
            columns(avs, (*AV_COLUMNS, "windows", "combinations")) if not avs.empty else {},
            columns(ev, ("kind", "t", "av", "ped")) if len(ev) else {},
        )

    @classmethod
    def _make(cls, meta: dict, peds: dict, ped: dict, avs: dict, events: dict) -> _Episode:
        def count(kind: str) -> int:
            return int((events["kind"] == kind).sum()) if events else 0

        fields = {
            "n_avs": int(meta["n_avs"]),
            "avs_passing": 0,
            "close_passes": 0,
            "time_capped": bool(meta["time_capped"]),
            "collisions": 0,
            "fallbacks": count("fallback"),
            "emergencies": count("emergency"),  # safety.emergency_brake
            "control_steps": len(avs["t"]) if avs else 0,  # one plan per AV and step
            "av_overlaps": count("av_overlap"),
            "max_windows": int(avs["windows"].max()) if "windows" in avs and len(avs["t"]) else 0,
            "max_combinations": int(avs["combinations"].max()) if "combinations" in avs and len(avs["t"]) else 0,
        }
        info = {int(j): {c: v[i] for c, v in peds.items()} for i, j in enumerate(peds["ped"])}
        return cls(fields, [int(j) for j in peds["ped"]], info, ped, {c: avs[c] for c in AV_COLUMNS} if avs else {}, events)


def _mean(x: np.ndarray) -> float:
    """The mean of the values that are not NaN, as pandas' ``Series.mean`` takes it (NaN as 0 in
    the sum, divided by their count); NaN for none."""
    x = np.asarray(x, float)
    nan = np.isnan(x)
    n = len(x) - int(nan.sum())
    return float((np.where(nan, 0.0, x) if n < len(x) else x).sum() / n) if n else np.nan


def interaction(cfg: Config, rec: Recording | Columns, ped: int = 0, episode: _Episode | None = None) -> dict:
    """The interaction row of pedestrian ``ped`` of one recording (see the module docstring);
    ``episode``: the recording's ``_Episode`` when several of its pedestrians are asked for.

    Positions are tested in the pedestrian's own frame (``bmpc.frame``: the decision zone, the
    sidewalk, the AV lane they leave), distances to the AVs in the world."""
    ep = episode if episode is not None else _Episode.of(rec)
    meta, info = rec.meta, ep.info[ped]
    frame = Frame.of(cfg, str(info["side"]), int(info["direction"]))
    mine_track = ep.ped["ped"] == ped
    road, half_l, half_b = cfg.road, cfg.vehicle.length / 2, cfg.pedestrian.body_size / 2
    t, px, py = (ep.ped[c][mine_track] for c in ("t", "x", "y"))
    lx, ly = frame.x(px), frame.y(py)  # as the paper's pedestrian
    walk_start = float(info["walk_start"])
    crossed = bool(np.isfinite(walk_start))
    exit_t = float(info["exit_t"])
    exit_t = exit_t if np.isfinite(exit_t) else float(t[-1])
    in_zone = (lx >= road.decision_zone_start) & (lx <= road.decision_zone_end) & (ly < road.near_curb_y)
    ev = ep.events
    mine_ev = ev["ped"] == ped if ev else None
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
    } | ep.fields
    if ev:
        row["collisions"] = int((mine_ev & (ev["kind"] == "collision")).sum())
    avs = ep.avs
    if not avs or not len(t):
        return row
    # the AV steps at the pedestrian's instants (each instant once), as numpy columns
    at_t, av_t = np.round(t, 6), np.round(avs["t"], 6)
    by_t = np.argsort(at_t, kind="stable")
    pos = by_t[np.minimum(np.searchsorted(at_t[by_t], av_t), len(at_t) - 1)]
    seen = at_t[pos] == av_t
    k = pos[seen]
    s_av, s_t, s_x, s_v = (avs[c][seen] for c in ("av", "t", "x", "v"))
    passed = s_x + half_l < px[k]
    if not len(k):
        return row
    on_road = close_pass_candidates(cfg, s_v, py[k])
    pool = in_zone[k] if in_zone[k].any() else np.ones(len(k), bool)
    at_walk = np.isclose(s_t, walk_start) & ~passed if crossed else np.zeros(len(k), bool)

    def swept(rows: np.ndarray) -> np.ndarray:  # the costly part: only the rows that use it, in one call
        return stepwise_distance(cfg, s_av, s_t, s_x, px[k], py[k], rows=rows)

    # the AV: at a walk the nearest one not yet past (no distances needed), else the nearest one
    # (without a crossing, the nearest in the zone): then the distances for the close passes too
    dist = None if at_walk.any() else swept(on_road | (np.ones(len(k), bool) if crossed else pool))
    row["avs_passing"] = count_passing(s_av, s_t, passed, exit_t)
    entered = t[in_zone]
    zone_entry = _first(entered, float(t[0]))
    if crossed:
        av = int(s_av[at_walk][np.argmin(s_x[at_walk])]) if dist is None else int(s_av[np.argmin(dist)])
        origin = walk_start
        left = t[(t > walk_start) & (ly - half_b > frame.lane_y(cfg)[1])]
        end_ped = _first(left, float(t[-1]))
    else:
        av = int(s_av[pool][np.argmin(dist[pool])])
        origin = zone_entry
        end_ped = _first(t[(t > zone_entry) & (lx > road.decision_zone_end)], float(t[-1]))
    t_start = origin
    if REGISTRY[meta["controller"]].predicts and ev:
        pred = ev["t"][mine_ev & (ev["kind"] == "walk_predicted") & (ev["av"] == av)]
        if len(pred):
            t_start = min(t_start, float(pred.min()))
    own = s_av == av
    mine = seen.copy()
    mine[seen] = own  # the interacting AV's rows of avs
    m_t, m_passed = s_t[own], passed[own]
    # crossing, the window ends when the pedestrian has left the lane or the AV has passed them
    t_end = min(end_ped, _first(m_t[m_passed & (m_t >= t_start)], np.inf)) if crossed else end_ped
    t_end = max(t_end, t_start)
    window = (m_t >= t_start - 1e-9) & (m_t <= t_end + 1e-9)
    if not window.any():  # the AV was not on the road in that window: take its nearest step
        window = np.arange(len(m_t)) == int(np.argmin(np.abs(m_t - t_start)))
    if dist is None:  # the close passes' distances and d_ped's (the window's)
        in_window = np.zeros(len(k), bool)
        in_window[np.flatnonzero(own)[window]] = True
        dist = swept(on_road | in_window)
    row["close_passes"] = count_close_passes(cfg, s_av[on_road], dist[on_road], s_v[on_road], py[k][on_road])
    m_dist = dist[own]
    col = {c: avs[c][mine] for c in ("v", "a", "jerk", "arrival_t", "solve_time_s")}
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
            "v_m": _mean(col["v"][window]),
            "a_m": _mean(col["a"][window]),
            "j_m": _mean(np.abs(col["jerk"][window])),
            "slow_lead": slow_lead(m_t, col["a"], walk_start) if crossed else np.nan,
            "solve_ms_mean": _mean(col["solve_time_s"]) * 1e3,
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


def close_pass_candidates(cfg: Config, v: np.ndarray, ped_y: np.ndarray) -> np.ndarray:
    """Mask of the AV steps that are a close pass if near enough: the pedestrian on the road, the
    AV faster than CLOSE_PASS_SPEED."""
    road = cfg.road
    on_road = (np.asarray(ped_y) >= road.near_curb_y) & (np.asarray(ped_y) <= road.far_curb_y)
    return on_road & (np.asarray(v) > CLOSE_PASS_SPEED)


def close_pass_steps(cfg: Config, dist: np.ndarray, v: np.ndarray, ped_y: np.ndarray) -> np.ndarray:
    """Mask of the AV steps that are a close pass (see the module docstring): the pedestrian on the
    road, the AV within CLOSE_PASS_DISTANCE of them at more than CLOSE_PASS_SPEED."""
    return close_pass_candidates(cfg, v, ped_y) & (np.asarray(dist) <= CLOSE_PASS_DISTANCE)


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
