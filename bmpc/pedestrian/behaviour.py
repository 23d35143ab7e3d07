"""Ground-truth pedestrian behaviour: what synthesized and simulated pedestrians actually do.

Motion. Each pedestrian has a walking speed s ~ U(1, 1.5) m/s (Table II), an intent to cross
(probability 0.8) and a spot x_w ~ U(-0.75, 0.25) m where, undecided, they stop to wait. Every
state moves at constant velocity plus white Gaussian velocity noise (Section III-B):
Approach (q1) walks +x at s along the near sidewalk; Wait (q2) stands; Cross (q3) walks +y at s
from where the gap was accepted to the far sidewalk; Walk away (q4) walks +x at s. A pedestrian
without intent walks straight past the crosswalk.

Gap acceptance (Assumptions 1-3). A pedestrian with intent decides only when a gap starts while
they are inside the decision zone (x in [-3, 1] m, not yet crossing), and holds the decision for
that gap: accept -> Cross at once; reject -> keep approaching to x_w (or stop, if past it) and
wait for the next gap. Reaching x_w undecided -> Wait.

The decision is a random-utility model: a critical gap is drawn afresh at every decision,
t_c ~ Normal(mu(f), sigma^2), and the gap g is accepted iff g > t_c, so the exact acceptance
probability given the five Table I features f is p_true = Phi((g - mu(f)) / sigma). mu follows the
HCM critical headway t_c = L / S_p + t_s with L the distance to clear the AV lane (curb distance +
lane width + 0.5 m) and S_p = 1.25 m/s, shortened for a pedestrian already walking (rolling start,
0.5 s per m/s of the Table I speed) and by impatience (up to 1.2 s, time scale 8 s of waiting),
and lengthened by 0.25 s per metre from the crosswalk centre:

    mu = L / S_p + t_s - 0.5 speed - 1.2 (1 - exp(-wait / 8)) + 0.25 |x|.

Frames. All of the above is in the pedestrian's own frame (``bmpc.frame``): a pedestrian who
walks toward -x, or starts on the far sidewalk, is this one mirrored. Gaps are measured in the
world (the AVs always drive toward -x). A far-side pedestrian has the other lanes to cross before
the AV lane, so their L covers ``Frame.lanes_to_clear`` lanes.

Calibration: with t_s = 1.025 s, a pedestrian walking at 1.25 m/s, 0.5 m from the curb at the
crosswalk centre who has not waited has t_c ~ N(4.0 s, 2.5 s^2): the mean and variance of the
pedestrian gaps reported by Feliciani et al. (2017). No hidden per-person trait enters the
decision, so p_true is the best that any model of these five features can do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from bmpc.config import Config
from bmpc.frame import NEAR, Frame
from bmpc.pedestrian.features import SpeedWindow, feature_vector
from bmpc.pedestrian.gaps import GapTracker, gap_duration
from bmpc.pedestrian.states import State


def critical_gap_mean(cfg: Config, features: np.ndarray, lanes: int = 1) -> np.ndarray:
    """mu(f) [s] for features of shape (..., 5) in ``FEATURES`` order, for a pedestrian who has
    ``lanes`` lanes to cross until the AV lane is cleared."""
    p = cfg.pedestrian
    f = np.asarray(features, dtype=float)
    wait, curb, xdist, speed = f[..., 1], f[..., 2], f[..., 3], f[..., 4]
    clear = np.maximum(curb, 0.0) + lanes * cfg.road.lane_width + p.clear_margin
    return (
        clear / p.walk_speed_nominal
        + p.startup_time
        - p.rolling_gain * speed
        - p.impatience * (1.0 - np.exp(-wait / p.impatience_tau))
        + p.crosswalk_penalty * xdist
    )


def p_accept_true(cfg: Config, features: np.ndarray, lanes: int = 1) -> np.ndarray:
    """The exact probability that a gap is accepted given its Table I features."""
    f = np.asarray(features, dtype=float)
    return ndtr((f[..., 0] - critical_gap_mean(cfg, f, lanes)) / cfg.pedestrian.critical_gap_sd)


@dataclass(frozen=True)
class Traits:
    speed: float  # [m/s]
    intent: bool
    wait_x: float  # [m]


def draw_traits(cfg: Config, rng: np.random.Generator) -> Traits:
    p = cfg.pedestrian
    return Traits(
        speed=float(rng.uniform(p.speed_min, p.speed_max)),
        intent=bool(rng.random() < p.intent_fraction),
        wait_x=float(rng.uniform(p.wait_x_min, p.wait_x_max)),
    )


@dataclass(frozen=True)
class Decision:
    t: float
    features: np.ndarray
    p_true: float
    accepted: bool


class TruePedestrian:
    """One pedestrian following the ground-truth behaviour; ``step`` advances by one dt.

    ``x, y, vx, vy`` are in the pedestrian's own frame (``frame``); ``position`` and ``velocity``
    are in the world."""

    def __init__(
        self,
        cfg: Config,
        traits: Traits,
        motion_rng: np.random.Generator,
        decision_rng: np.random.Generator,
        frame: Frame = NEAR,
    ):
        self.cfg = cfg
        self.traits = traits
        self.frame = frame
        self._lanes = frame.lanes_to_clear(cfg)
        self._motion_rng = motion_rng
        self._decision_rng = decision_rng
        self.x = cfg.road.decision_zone_start - cfg.pedestrian.start_distance
        self.y = cfg.road.sidewalk_y
        self.vx, self.vy = traits.speed, 0.0
        self.state = State.APPROACH
        self.wait_start: float | None = None
        self.accepted_gap: float | None = None
        self.walk_start: float | None = None  # when the accepted crossing started
        self.done = False
        self._walked_away = 0.0
        self._gaps = GapTracker(cfg)
        self._speed = SpeedWindow(cfg)
        self._speed.push(self.x, self.y)

    @property
    def position(self) -> tuple[float, float]:
        """World position [m]."""
        return self.frame.x(self.x), self.frame.y(self.y)

    @property
    def velocity(self) -> tuple[float, float]:
        """World velocity [m/s]."""
        return self.frame.vx(self.vx), self.frame.vy(self.vy)

    def in_decision_zone(self) -> bool:
        r = self.cfg.road
        return r.decision_zone_start <= self.x <= r.decision_zone_end

    def features(self, t: float, av_x: np.ndarray, av_v: np.ndarray) -> np.ndarray:
        wait = 0.0 if self.wait_start is None else t - self.wait_start
        gap = gap_duration(self.cfg, av_x, av_v, self.frame.x(self.x))
        return feature_vector(self.cfg, gap, wait, self.x, self.y, self._speed.speed())

    def step(self, t: float, av_ids: np.ndarray, av_x: np.ndarray, av_v: np.ndarray) -> Decision | None:
        """Decide (if a gap starts now), then move from t to t + dt. Returns the decision, if any."""
        cfg, tr = self.cfg, self.traits
        decision = None
        gap_started = self._gaps.update(av_ids, av_x, self.frame.x(self.x))
        deciding = tr.intent and self.state in (State.APPROACH, State.WAIT) and self.in_decision_zone()
        if gap_started and deciding:
            f = self.features(t, av_x, av_v)
            mu = float(critical_gap_mean(cfg, f, self._lanes))
            t_c = mu + cfg.pedestrian.critical_gap_sd * self._decision_rng.standard_normal()
            accepted = bool(f[0] > t_c)
            decision = Decision(t, f, float(p_accept_true(cfg, f, self._lanes)), accepted)
            if accepted:
                self.state, self.accepted_gap, self.walk_start = State.CROSS, float(f[0]), t
            elif self.x >= tr.wait_x:
                self._start_wait(t)
        if self.state == State.APPROACH and tr.intent and self.x >= tr.wait_x:
            self._start_wait(t)
        self._move()
        return decision

    def _start_wait(self, t: float) -> None:
        if self.state != State.WAIT:
            self.state, self.wait_start = State.WAIT, t

    def _move(self) -> None:
        cfg, s = self.cfg, self.traits.speed
        road = cfg.road
        if self.state == State.APPROACH:
            vx, vy = s, 0.0
            if not self.traits.intent and self.x > road.decision_zone_end:
                self.state = State.WALK_AWAY
        elif self.state == State.WAIT:
            vx, vy = 0.0, 0.0
        elif self.state == State.CROSS:
            vx, vy = 0.0, s
            if self.y >= road.far_sidewalk_y:
                self.state, vx, vy = State.WALK_AWAY, s, 0.0
        else:
            vx, vy = s, 0.0
        noise = self._motion_rng.normal(0.0, cfg.pedestrian.motion_noise, size=2)
        self.vx, self.vy = vx + noise[0], vy + noise[1]
        self.x += cfg.dt * self.vx
        self.y += cfg.dt * self.vy
        if self.state == State.WALK_AWAY:
            self._walked_away += cfg.dt * s
            self.done = self._walked_away >= cfg.pedestrian.walk_away_distance
        self._speed.push(self.x, self.y)
