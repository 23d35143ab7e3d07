"""A scenario's pedestrian: follows a script of legs exactly (``bmpc.scenario.spec``), with the
ground-truth pedestrian's interface (``position``, ``velocity``, ``state``, ``done``, ``walk_start``)
so the world, the recording and the analysis treat them like any other. The AVs still see them only
through the predictor (and, when hidden, only once an AV has a line of sight: ``line_of_sight``).

States, for the recording: standing = Wait; a leg that changes y (toward, across or back off the
road) = Cross, and its first step is the walk start; walking along x = Approach before any crossing
leg, Walk away after. The path is exact (no motion noise); the measurement noise remains.
"""

from __future__ import annotations

import math

import numpy as np

from bmpc.config import Config
from bmpc.frame import Frame
from bmpc.pedestrian.behaviour import Traits, TruePedestrian
from bmpc.pedestrian.states import State
from bmpc.scenario.spec import Leg, PedestrianSpec

EPS = 1e-9


class ScenarioPedestrian(TruePedestrian):
    def __init__(self, cfg: Config, spec: PedestrianSpec, av_start: tuple[float, float]) -> None:
        """``av_start``: the AV under test's initial (centre x, speed), for ``impact`` legs."""
        fr = Frame.of(cfg, spec.side, spec.direction)
        crosses = any(leg.kind == "walk" and abs(leg.value[1] - spec.start[1]) > EPS for leg in spec.script)
        super().__init__(cfg, Traits(spec.speed, crosses, spec.start[0]), np.random.default_rng(0), np.random.default_rng(0), fr)
        self.spec = spec
        self.x, self.y = spec.start
        self.vx = self.vy = 0.0
        self.state = State.WAIT if spec.script[0].kind != "walk" else State.APPROACH
        self._speed.push(self.x, self.y)
        self._av0 = av_start
        self._leg = 0
        self._leg_t: float | None = None  # when the current leg began
        self._crossed = False

    # -- the script ----------------------------------------------------------------------------
    def _current(self) -> Leg | None:
        return self.spec.script[self._leg] if self._leg < len(self.spec.script) else None

    def _impact_point(self, fraction: float) -> tuple[float, float] | None:
        """Walking on along the walk legs that follow: (time to reach ``fraction`` of the AV's
        width, their x there), or None if those legs never get there."""
        cfg = self.cfg
        lo, hi = self.frame.lane_y(cfg)
        hit_y = (lo + hi) / 2 - cfg.vehicle.width / 2 + fraction * cfg.vehicle.width
        x, y, elapsed = self.x, self.y, 0.0
        for leg in self.spec.script[self._leg + 1 :]:
            if leg.kind != "walk":
                return None
            (tx, ty), speed = leg.value, leg.speed or self.traits.speed
            length = math.hypot(tx - x, ty - y)
            if min(y, ty) <= hit_y <= max(y, ty) and abs(ty - y) > EPS:
                share = (hit_y - y) / (ty - y)
                return elapsed + share * length / speed, x + share * (tx - x)
            elapsed, x, y = elapsed + length / speed, tx, ty
        return None

    def _impact_due(self, t: float, fraction: float) -> bool:
        """Would walking on now bring them to ``fraction`` of the AV's width just as its front
        reaches them, had the AV under test kept its initial speed?"""
        point = self._impact_point(fraction)
        if point is None:
            return True
        t_ped, x_hit = point
        x0, v0 = self._av0
        front_x = x0 - v0 * t - self.cfg.vehicle.length / 2
        t_av = (front_x - self.frame.x(x_hit)) / max(v0, EPS)
        return t_av <= t_ped + self.cfg.dt / 2

    def _leg_done(self, leg: Leg, t: float, gap_started: bool) -> bool:
        if leg.kind == "walk":
            return math.hypot(leg.value[0] - self.x, leg.value[1] - self.y) < 1e-6
        if leg.kind == "wait":
            return t + EPS >= self._leg_t + leg.value
        if leg.kind == "until":
            return t + EPS >= leg.value
        if leg.kind == "gap":
            return gap_started and t > self._leg_t + EPS
        return self._impact_due(t, leg.value)

    def step(self, t: float, av_ids: np.ndarray, av_x: np.ndarray, av_v: np.ndarray) -> None:
        gap_started = self._gaps.update(av_ids, av_x, self.frame.x(self.x))
        leg = self._current()
        while leg is not None:
            if self._leg_t is None:
                self._leg_t = t
            if not self._leg_done(leg, t, gap_started):
                break
            self._leg, self._leg_t = self._leg + 1, None
            leg = self._current()
        self._move(t, leg, av_x, av_v)
        return None

    def _move(self, t: float, leg: Leg | None, av_x: np.ndarray, av_v: np.ndarray) -> None:
        dt = self.cfg.dt
        if leg is None:
            self.vx = self.vy = 0.0
            self.state, self.done = State.WALK_AWAY, True
        elif leg.kind != "walk":
            self.vx = self.vy = 0.0
            self.state = State.WAIT
        else:
            tx, ty = leg.value
            dx, dy = tx - self.x, ty - self.y
            dist = math.hypot(dx, dy)
            step = min((leg.speed or self.traits.speed) * dt, dist)
            self.vx, self.vy = dx / dist * step / dt, dy / dist * step / dt
            if abs(dy) > EPS:
                if self.walk_start is None:
                    self.walk_start = t
                    self.accepted_gap = float(self.features(t, av_x, av_v)[0])
                self.state, self._crossed = State.CROSS, True
            else:
                self.state = State.WALK_AWAY if self._crossed else State.APPROACH
            self.x, self.y = self.x + dx / dist * step, self.y + dy / dist * step
        self._speed.push(self.x, self.y)


def line_of_sight(cfg: Config, box: tuple[float, float, float, float]):
    """A ``Visibility`` rule: some AV sees the pedestrian when the segment from its front centre
    (x - L/2, lane centre) to the pedestrian's centre does not cross ``box`` (Liang-Barsky)."""
    x0, x1, y0, y1 = box

    def blocked(ax: float, ay: float, px: float, py: float) -> bool:
        dx, dy = px - ax, py - ay
        lo, hi = 0.0, 1.0
        for p, q in ((-dx, ax - x0), (dx, x1 - ax), (-dy, ay - y0), (dy, y1 - ay)):
            if abs(p) < EPS:
                if q < 0:
                    return False
                continue
            r = q / p
            if p < 0:
                lo = max(lo, r)
            else:
                hi = min(hi, r)
            if lo > hi:
                return False
        return True

    def visible(position: tuple[float, float], av_x: np.ndarray) -> bool:
        ay = cfg.road.lane_center_y
        return any(not blocked(float(x) - cfg.vehicle.length / 2, ay, *position) for x in av_x)

    return visible
