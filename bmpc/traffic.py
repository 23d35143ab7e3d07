"""The stream of AVs of Section IV-A: spawn times and speeds (Table II).

Spawns are drawn as (time gap ~ U(t_spawn), speed ~ U(spawn speed)) pairs in a fixed order from the
stream's own generator, so two controllers driven by the same seed meet the same traffic.

Table II calls t_min = 2 s the "minimum time gap between vehicles to avoid collision": a headway
between AVs. Both controllers keep it as their car-following headway (spacing to the AV ahead at
least L + standstill gap + t_min v). A drawn spawn gap is not clamped (``traffic.t_min_role =
"headway"``, default); a spawn is only *held* while the new AV, appearing at x_spawn with its drawn
speed, could not keep that headway to the rearmost AV with comfortable braking (``can_follow``).
``t_min_role = "spawn-clamp"`` also clamps every drawn gap to at least t_min (the other reading of
Table II). Before t = 0 the stream is rolled forward at constant speeds so that the road
between the spawn point and the crosswalk is already populated (``traffic.preroll``); there the hold
also keeps the headway at t = 0 (nobody brakes in the preroll).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bmpc.config import Config


@dataclass(frozen=True)
class Spawn:
    x: float  # [m]
    v: float  # [m/s]


def required_spacing(cfg: Config, v_follower: float) -> float:
    """Centre-to-centre spacing the car-following headway asks of a follower at this speed [m]."""
    return cfg.vehicle.length + cfg.vehicle.standstill_gap + cfg.traffic.min_time_gap * v_follower


def can_follow(cfg: Config, spacing: float, v_follower: float, v_leader: float) -> bool:
    """Can a follower ``spacing`` behind a leader keep the headway by braking comfortably?

    With the follower braking at b = -a_min_comf until it has the leader's speed, the slack
    g = spacing - (L + s_0 + h v_f) changes at rate h b - (v_f - v_l): it falls only while the
    closing speed exceeds h b, by (v_f - v_l - h b)^2 / (2 b) at most. So the headway can be kept
    iff g >= max(v_f - v_l - h b, 0)^2 / (2 b)."""
    b = -cfg.vehicle.a_min_comf
    slack = spacing - required_spacing(cfg, v_follower)
    excess = max(v_follower - v_leader - cfg.traffic.min_time_gap * b, 0.0)
    return slack >= excess**2 / (2 * b) - 1e-9


class TrafficStream:
    def __init__(self, cfg: Config, rng: np.random.Generator) -> None:
        self._cfg = cfg
        self._rng = rng
        tr = cfg.traffic
        preroll = (tr.x_spawn - cfg.road.decision_zone_start + 10.0) / max(tr.spawn_speed_min, 1.0)
        self._initial: list[Spawn] = []
        t = -preroll if tr.preroll else 0.0
        gap, speed = self._draw()
        t_next = t + gap if tr.preroll else 0.0  # no preroll: the first AV spawns at t = 0
        last: tuple[float, float] | None = None  # (spawn time, speed) of the previous AV
        while True:
            if last is not None:  # hold until the headway holds at the spawn and, at constant speeds, at t = 0
                t_last, v_last = last
                need = required_spacing(cfg, speed)
                t_next = max(t_next, t_last + need / max(v_last, 1e-6), (need + v_last * t_last) / max(speed, 1e-6))
            if t_next > 0 or not tr.preroll:
                break
            self._initial.append(Spawn(tr.x_spawn - speed * (0.0 - t_next), speed))
            last = (t_next, speed)
            gap, speed = self._draw()
            t_next = t_next + gap
        self._next_time = t_next
        self._next_speed = speed  # spawned earliest = travelled furthest: the list is front-most first

    def _draw(self) -> tuple[float, float]:
        tr = self._cfg.traffic
        gap = self._rng.uniform(tr.spawn_gap_min, tr.spawn_gap_max)
        if tr.t_min_role == "spawn-clamp":
            gap = max(gap, tr.min_time_gap)
        return gap, self._rng.uniform(tr.spawn_speed_min, tr.spawn_speed_max)

    def initial(self) -> list[Spawn]:
        """AVs on the road at t = 0, front-most (lowest x) first."""
        return list(self._initial)

    def poll(self, t: float, last: tuple[float, float] | None) -> Spawn | None:
        """The AV that spawns at time ``t``, if any; ``last`` is the rearmost AV's (x, v)."""
        cfg = self._cfg
        if t + 1e-9 < self._next_time:
            return None
        if last is not None and not can_follow(cfg, cfg.traffic.x_spawn - last[0], self._next_speed, last[1]):
            return None  # held: the new AV could not keep the headway
        spawn = Spawn(cfg.traffic.x_spawn, self._next_speed)
        gap, self._next_speed = self._draw()
        self._next_time = t + gap
        return spawn


class FixedTraffic:
    """A scenario's AVs: on the road at t = 0 (front-most first), no further spawns."""

    def __init__(self, spawns: list[Spawn]) -> None:
        self._spawns = list(spawns)

    def initial(self) -> list[Spawn]:
        return list(self._spawns)

    def poll(self, t: float, last: tuple[float, float] | None) -> Spawn | None:
        return None


# The VR study's offered gaps at decision time (vr-gap-study.md): (lower, upper [s], gaps offered).
STUDY_GAPS: tuple[tuple[float, float, int], ...] = ((1, 2, 403), (2, 3, 1436), (3, 4, 279), (4, 5, 375), (5, 6, 80), (6, 9, 72))
STUDY_CROSSINGS = 540  # the study's crossings: one lead or arrival gap at most per crossing
STUDY_LEAD_GAP = (4.0, 6.0)  # [s] the range of a session's first gap, when it is a long one
STUDY_ARRIVAL_GAP = (3.4, 4.0)  # [s] the range of the gap soon after the pedestrian's arrival, in sessions that have one


class StudyTraffic:
    """The VR study's traffic for training sessions (``synth.traffic = "study"``): AVs at one
    constant speed (drawn per session from Table II's spawn speeds) whose gaps at x = 0 are drawn
    from the study's offered gaps (``STUDY_GAPS``: piecewise uniform, so 54 % of them 2-3 s). The
    first AV's rear passes x = 0 within the first 0.5-3 s, or, in a session that opens with a long
    gap (``synth.lead_gap_share``), ``synth.lead_gap_from``-``lead_gap_to`` s after the
    pedestrian's ``arrival`` at their standing spot; AVs ahead of it are on the road at t = 0. In
    a share of the sessions (``synth.arrival_gap_share``) the first gap that starts
    ``synth.arrival_gap_from``-``arrival_gap_to`` s after the arrival is a 3.4-4.0 s one
    (``STUDY_ARRIVAL_GAP``): the study accepts 39 % of the gaps in the first 5 s of waiting, against
    17-20 % at other waits. The gaps drawn otherwise are the study's less those these designed
    gaps stand for, so that the offered gaps keep the study's distribution."""

    def __init__(self, cfg: Config, rng: np.random.Generator, arrival: float = 0.0) -> None:
        self._cfg, self._rng = cfg, rng
        tr = cfg.traffic
        self._v = float(rng.uniform(max(tr.spawn_speed_min, 1.0), max(tr.spawn_speed_max, 1.0)))
        sy = cfg.synth
        # The study's gaps less the 4-6 s ones that lead sessions (synth.lead_gap_share of the 540 crossings)
        # and the arrival gaps (arrival_gap_share of them, from the bins they overlap).
        counts = np.array([n for _, _, n in STUDY_GAPS], dtype=float)
        long = counts[3] + counts[4]
        counts[3:5] *= max(long - sy.lead_gap_share * STUDY_CROSSINGS, 0.0) / long
        if sy.arrival_gap_share > 0:
            a_lo, a_hi = STUDY_ARRIVAL_GAP
            for k, (lo, hi, _) in enumerate(STUDY_GAPS):
                overlap = max(min(hi, a_hi) - max(lo, a_lo), 0.0) / (a_hi - a_lo)
                counts[k] = max(counts[k] - overlap * sy.arrival_gap_share * STUDY_CROSSINGS, 0.0)
        self._share = counts / counts.sum()
        lead = (tr.x_spawn + cfg.vehicle.length / 2) / self._v  # spawn to rear passing x = 0 [s]
        self._travel = lead
        self._next_pass = float(rng.uniform(0.5, 3.0))
        self._lead = bool(rng.random() < sy.lead_gap_share)  # the first gap is a long one
        if self._lead:
            self._next_pass = max(arrival + float(rng.uniform(sy.lead_gap_from, sy.lead_gap_to)), 0.5)
        # when the gap soon after the arrival may start (None: no arrival gap in this session)
        self._arrival: tuple[float, float] | None = None
        if sy.arrival_gap_share > 0 and rng.random() < sy.arrival_gap_share:
            self._arrival = (arrival + sy.arrival_gap_from, arrival + sy.arrival_gap_to)
        self._passes = 0
        self._initial: list[Spawn] = []
        while self._next_pass - lead <= 0.0:  # spawned before t = 0
            self._initial.append(Spawn(self._x_at(0.0), self._v))
            self._advance()

    def _x_at(self, t: float) -> float:
        """Centre x at time t of the next AV (its rear passes x = 0 at ``_next_pass``)."""
        return -self._cfg.vehicle.length / 2 + self._v * (self._next_pass - t)

    def _advance(self) -> None:
        self._passes += 1
        if self._lead and self._passes == 1:
            lo, hi = STUDY_LEAD_GAP
        elif self._arrival is not None and self._arrival[0] <= self._next_pass <= self._arrival[1]:
            (lo, hi), self._arrival = STUDY_ARRIVAL_GAP, None
        else:
            lo, hi, _ = STUDY_GAPS[int(self._rng.choice(len(STUDY_GAPS), p=self._share))]
        self._next_pass += float(self._rng.uniform(lo, hi)) + self._cfg.vehicle.length / self._v

    def initial(self) -> list[Spawn]:
        return list(self._initial)

    def poll(self, t: float, last: tuple[float, float] | None) -> Spawn | None:
        if t + 1e-9 < self._next_pass - self._travel:
            return None
        spawn = Spawn(self._x_at(t), self._v)
        self._advance()
        return spawn
