"""Ground-truth pedestrian behaviour: what synthesized and simulated pedestrians actually do.

Motion. Each pedestrian has a walking speed s ~ U(1, 1.5) m/s (Table II), an intent to cross
(probability 0.8) and a spot x_w ~ U(-0.75, 0.25) m where, undecided, they stop to wait. Every
state moves at constant velocity plus white Gaussian velocity noise (Section III-B):
Approach (q1) walks at s toward the standing spot (along the sidewalk, +x, for the simulated
pedestrians); Wait (q2) stands; Cross (q3) walks +y at s from where the gap was accepted to the far
sidewalk; Walk away (q4) walks +x at s. A pedestrian without intent walks straight past the
crosswalk. Training sessions in the VR study's conditions (``synth``) vary where people appear and
stand, slow down before they stop, sway while they stand and decide ahead of a gap (stepping off
before it starts when they accept it).

Gap acceptance (Assumptions 1-3). A pedestrian with intent decides only when a gap starts while
they are inside the decision zone (x in [-3, 1] m, not yet crossing; from farther away in the study
sessions), and holds the decision for that gap: accept -> Cross at once; reject -> keep approaching
to x_w (or stop, if past it) and wait for the next gap. Reaching x_w undecided -> Wait.

The decision is a random-utility model with people who differ: each person has an offset
u ~ Normal(0, person_sd^2) of their critical gap; at every decision a critical gap is drawn afresh,
t_c ~ Normal(mu(f) + u, sigma^2), and the gap g is accepted iff g > t_c. mu keeps the form of the
HCM critical headway t_c = L / S_p + t_s with L the distance to clear the AV lane (curb distance,
0 on the road, + lane width + 0.5 m), shortened for a pedestrian already walking (rolling start)
and lengthened per metre from the crosswalk centre:

    mu = L / S_p + t_s - rolling_gain speed + crosswalk_penalty |x| + wait_gain wait
         - impatience (1 - exp(-wait / impatience_tau)).

Calibration (``shared/reference/vr-gap-study.md``): the coefficients of the study's pooled probit
at decision time, 1/S_p = 0.75 s/m, 0.43 s/m from the crosswalk, 0.52 s per m/s; no term in the
wait (the study's acceptance does not rise with waiting: long waits belong to cautious people, which
the per-person offset reproduces); person_sd = 0.62 s, the study's between-subject SD; sigma =
1.38 s, the within-person part of the study's pooled 1.51 s (sqrt(1.51^2 - 0.62^2)); t_s chosen
(``bmpc study-check``) so that the synthesized sessions' acceptance per gap bin follows the study's.
So p_true = Phi((g - mu(f) - u) / sigma) is exact for one person, and
Phi((g - mu(f)) / sqrt(sigma^2 + person_sd^2)) (``p_accept_true`` without an offset) is the
behaviour given the five Table I features alone.

Frames. All of the above is in the pedestrian's own frame (``bmpc.frame``): a pedestrian who
walks toward -x, or starts on the far sidewalk, is this one mirrored. Gaps are measured in the
world (the AVs always drive toward -x). A far-side pedestrian has the other lanes to cross before
the AV lane, so their L covers ``Frame.lanes_to_clear`` lanes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from bmpc.config import Config
from bmpc.frame import NEAR, Frame
from bmpc.pedestrian.features import SpeedWindow, feature_vector
from bmpc.pedestrian.gaps import GapTracker, gap_duration, not_passed
from bmpc.pedestrian.states import State


def critical_gap_mean(cfg: Config, features: np.ndarray, lanes: int = 1) -> np.ndarray:
    """mu(f) [s] for features of shape (..., 5) in ``FEATURES`` order, for a pedestrian who has
    ``lanes`` lanes to cross until the AV lane is cleared (a person's own offset not included)."""
    p = cfg.pedestrian
    f = np.asarray(features, dtype=float)
    wait, curb, xdist, speed = f[..., 1], f[..., 2], f[..., 3], f[..., 4]
    clear = np.maximum(curb, 0.0) + lanes * cfg.road.lane_width + p.clear_margin
    return (
        clear / p.walk_speed_nominal
        + p.startup_time
        - p.rolling_gain * speed
        - p.impatience * (1.0 - np.exp(-wait / p.impatience_tau))
        + p.wait_gain * wait
        + p.crosswalk_penalty * xdist
    )


def population_sd(cfg: Config) -> float:
    """SD of the critical gap over people and draws: within-person and between-person combined [s]."""
    return float(np.hypot(cfg.pedestrian.critical_gap_sd, cfg.pedestrian.person_sd))


def p_accept_true(cfg: Config, features: np.ndarray, lanes: int = 1, offset: float | None = None) -> np.ndarray:
    """P(gap accepted) given its Table I features: for one person with critical-gap ``offset``
    (exact), or, with ``offset`` None, for someone drawn from the population (the offset
    marginalised: sigma = ``population_sd``)."""
    f = np.asarray(features, dtype=float)
    mu = critical_gap_mean(cfg, f, lanes)
    if offset is None:
        return ndtr((f[..., 0] - mu) / population_sd(cfg))
    return ndtr((f[..., 0] - mu - offset) / cfg.pedestrian.critical_gap_sd)


@dataclass(frozen=True)
class Traits:
    speed: float  # [m/s]
    intent: bool
    wait_x: float  # [m]
    gap_offset: float = 0.0  # [s] this person's critical-gap offset (people differ)
    start: tuple[float, float] | None = None  # own-frame (x, y) where they appear; None: the sidewalk's start
    stand_y: float | None = None  # own-frame y of their standing spot; None: where they appear


def draw_traits(cfg: Config, rng: np.random.Generator) -> Traits:
    """A simulated pedestrian: Table II's speed, intent, waiting spot and a critical-gap offset."""
    p = cfg.pedestrian
    return Traits(
        speed=float(rng.uniform(p.speed_min, p.speed_max)),
        intent=bool(rng.random() < p.intent_fraction),
        wait_x=float(rng.uniform(p.wait_x_min, p.wait_x_max)),
        gap_offset=float(p.person_sd * rng.standard_normal()),
    )


def draw_study_traits(cfg: Config, rng: np.random.Generator) -> Traits:
    """A pedestrian of a training session in the VR study's conditions (``synth.traffic = "study"``):
    every one intends to cross; they appear ``approach_min``-``approach_max`` m before the
    crosswalk centre and up to ``lateral_approach_max`` m farther from the curb than their standing
    spot, which is log-normal in its distance from the curb (or, for ``road_share`` of them, just
    on the road), and walk straight to it."""
    p, sy, curb = cfg.pedestrian, cfg.synth, cfg.road.near_curb_y
    speed = float(rng.uniform(p.speed_min, p.speed_max))
    wait_x = float(rng.uniform(p.wait_x_min, p.wait_x_max))
    offset = float(p.person_sd * rng.standard_normal())
    if rng.random() < sy.road_share:
        stand = -float(rng.uniform(0.0, 0.3))
    else:
        stand = float(min(sy.stand_curb_median * np.exp(sy.stand_curb_spread * rng.standard_normal()), sy.stand_curb_max))
    x0 = -float(rng.uniform(sy.approach_min, sy.approach_max))
    c0 = max(stand, 0.05) + float(rng.uniform(0.0, sy.lateral_approach_max))
    return Traits(speed, True, max(wait_x, x0 + 0.1), offset, (x0, curb - c0), curb - stand)


def arrival_time(cfg: Config, traits: Traits) -> float:
    """About when a study-session pedestrian (``draw_study_traits``) reaches their standing spot
    [s]: the straight walk at their speed, slowing down (exponentially, to a tenth of it) over the
    last ``synth.slow_down`` m."""
    assert traits.start is not None and traits.stand_y is not None
    d = float(np.hypot(traits.wait_x - traits.start[0], traits.stand_y - traits.start[1]))
    slow = min(cfg.synth.slow_down, d)
    return ((d - slow) + slow * np.log(10.0)) / traits.speed


@dataclass(frozen=True)
class Decision:
    t: float
    features: np.ndarray
    p_true: float  # exact, given this person (their offset included)
    p_features: float  # given the five features alone (someone drawn from the population)
    accepted: bool


YIELD_SPEED = 0.05  # [m/s] an AV this slow in front of a deciding pedestrian has stopped for them
YIELD_DISTANCE = 15.0  # [m] ... when its front is this close to them
YIELD_CLEAR = 0.5  # [m] ... and stands at least this far short of their path (not on it)
STEP_OFF_RAMP = 1.0  # [s] an anticipating pedestrian reaches walking speed this long after stepping off
YIELD_REPEAT = 2.0  # [s] a stopped AV offers the gap again this often while it waits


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
        decide_from: float | None = None,
        wait_sway: float | None = None,
        slow_down: float = 0.0,
        anticipation: float = 0.0,
    ):
        """``decide_from``: the decision zone's start along x (default ``road.decision_zone_start``);
        ``wait_sway``: the velocity noise while standing, swaying about the spot where they stopped
        (default: ``pedestrian.motion_noise``, no pull back); ``slow_down``: within this distance
        of their standing spot they slow down in proportion to it (default 0: full speed to it);
        ``anticipation``: a standing pedestrian decides on the coming gap up to this long before it
        starts (a lead drawn uniformly per gap) and, accepting, steps toward the road at once,
        reaching walking speed in ``STEP_OFF_RAMP`` s; the decision is recorded when the gap starts,
        with the features of that instant (default 0: decisions at gap starts, Assumption 3)."""
        self.cfg = cfg
        self.traits = traits
        self.frame = frame
        self._lanes = frame.lanes_to_clear(cfg)
        self._motion_rng = motion_rng
        self._decision_rng = decision_rng
        self._zone_start = cfg.road.decision_zone_start if decide_from is None else decide_from
        self._wait_sway = wait_sway  # None: standing still with the motion noise, no pull back to the spot
        self._spot: tuple[float, float] | None = None  # where they stopped
        self._slow_down = slow_down
        self._anticipation = anticipation
        self._lead: tuple[int, float] | None = None  # the AV whose passing is anticipated, and the lead drawn for it
        self._pending: Decision | None = None  # decided ahead of the coming gap's start
        self._stepping = 0.0  # how long they have been stepping off ahead of an accepted gap [s]
        self._drift = np.zeros(2)  # walking: the slowly varying velocity drift (along, across the heading) [m/s]
        start = traits.start or (cfg.road.decision_zone_start - cfg.pedestrian.start_distance, cfg.road.sidewalk_y)
        self.x, self.y = start
        stand_y = self.y if traits.stand_y is None else traits.stand_y
        dx, dy = (traits.wait_x - self.x, stand_y - self.y) if traits.intent else (1.0, 0.0)
        norm = float(np.hypot(dx, dy))
        self._heading = (dx / norm, dy / norm) if norm > 0 and dx > 0 else (1.0, 0.0)  # Approach: toward the standing spot
        self.vx, self.vy = traits.speed * self._heading[0], traits.speed * self._heading[1]
        self.state = State.APPROACH
        self.wait_start: float | None = None
        self.accepted_gap: float | None = None
        self.walk_start: float | None = None  # when the accepted crossing started
        self.done = False
        self._walked_away = 0.0
        self._gaps = GapTracker(cfg)
        self._yielding: tuple[int, float] | None = None  # the stopped AV whose stop was last offered as a gap, and when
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
        return self._zone_start <= self.x <= r.decision_zone_end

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
        if deciding and cfg.pedestrian.yield_offers_gap and not gap_started:
            gap_started = self._yielded_to(t, av_ids, av_x, av_v)
        if deciding and self._anticipation > 0 and not gap_started and self.state == State.WAIT:
            self._anticipate(t, av_ids, av_x, av_v)
        if gap_started and deciding:
            f = self.features(t, av_x, av_v)
            if self._pending is not None:  # decided ahead: the outcome stands, the features are this instant's
                decision, self._pending, self._lead = dataclasses.replace(self._pending, t=t, features=f), None, None
            else:
                decision = self._decide(t, f)
            accepted = decision.accepted
            if accepted:
                self.state, self.accepted_gap, self.walk_start = State.CROSS, float(f[0]), t
            elif self.x >= tr.wait_x:
                self._start_wait(t)
        if self.state == State.APPROACH and tr.intent and self.x >= tr.wait_x:
            self._start_wait(t)
        self._move()
        return decision

    def _decide(self, t: float, f: np.ndarray) -> Decision:
        """Draw a critical gap and judge the gap of features ``f``."""
        cfg, tr = self.cfg, self.traits
        mu = float(critical_gap_mean(cfg, f, self._lanes)) + tr.gap_offset
        t_c = mu + cfg.pedestrian.critical_gap_sd * self._decision_rng.standard_normal()
        p_true = float(p_accept_true(cfg, f, self._lanes, tr.gap_offset))
        return Decision(t, f, p_true, float(p_accept_true(cfg, f, self._lanes)), bool(f[0] > t_c))

    def _anticipate(self, t: float, av_ids: np.ndarray, av_x: np.ndarray, av_v: np.ndarray) -> None:
        """``anticipation``: once the AV about to pass is within this gap's lead of passing, judge
        the gap behind it (at the speeds of now) and, accepting, start stepping off."""
        cfg = self.cfg
        ped_x = self.frame.x(self.x)
        mask = not_passed(cfg, av_x, ped_x)
        if self._pending is not None or not mask.any():
            return
        i = int(np.argmin(np.where(mask, av_x, np.inf)))
        if self._lead is None or self._lead[0] != int(av_ids[i]):
            self._lead = (int(av_ids[i]), float(self._anticipation * self._decision_rng.random()))
        v = float(av_v[i])
        to_pass = (av_x[i] + cfg.vehicle.length / 2 - ped_x) / v if v > 1e-3 else np.inf
        if to_pass > self._lead[1]:
            return
        behind = mask.copy()
        behind[i] = False
        gap = gap_duration(cfg, av_x[behind], av_v[behind], ped_x) - to_pass if behind.any() else cfg.pedestrian.max_gap
        wait = 0.0 if self.wait_start is None else t - self.wait_start
        f = feature_vector(cfg, max(gap, 0.0), wait + to_pass, self.x, self.y, self._speed.speed())
        self._pending = self._decide(t, f)

    def _yielded_to(self, t: float, av_ids: np.ndarray, av_x: np.ndarray, av_v: np.ndarray) -> bool:
        """``pedestrian.yield_offers_gap``: the nearest AV that has not passed has come to rest short
        of their path (by ``YIELD_CLEAR`` to ``YIELD_DISTANCE``); it offers a gap when it stops and
        again every ``YIELD_REPEAT`` s while it waits (the gap then is the cap). An AV that stopped
        on their path offers nothing."""
        ped_x = self.frame.x(self.x)
        mask = not_passed(self.cfg, av_x, ped_x)
        if not mask.any():
            self._yielding = None
            return False
        i = int(np.argmin(np.where(mask, av_x, np.inf)))
        front = av_x[i] - self.cfg.vehicle.length / 2 - ped_x  # how far short of their path it stands
        stopped = av_v[i] <= YIELD_SPEED and self.cfg.pedestrian.body_size / 2 + YIELD_CLEAR <= front < YIELD_DISTANCE
        if not stopped:
            self._yielding = None
            return False
        av = int(av_ids[i])
        offered = self._yielding is None or self._yielding[0] != av or t - self._yielding[1] >= YIELD_REPEAT - 1e-9
        if offered:
            self._yielding = (av, t)
        return offered

    def _drifted(self, vx: float, vy: float) -> tuple[float, float]:
        """``pedestrian.walk_drift_sd``: the walking velocity plus an Ornstein-Uhlenbeck drift along
        and across the direction of walking (real walkers weave and change pace); on the sidewalk
        the drift never carries them past the curb (it turns back there)."""
        p, cfg = self.cfg.pedestrian, self.cfg
        decay = np.exp(-cfg.dt / p.walk_drift_tau)
        self._drift = decay * self._drift + p.walk_drift_sd * np.sqrt(1 - decay**2) * self._motion_rng.standard_normal(2)
        speed = float(np.hypot(vx, vy))
        ux, uy = (vx / speed, vy / speed) if speed > 1e-9 else (1.0, 0.0)
        near, far = cfg.road.near_curb_y - p.body_size / 2, cfg.road.far_curb_y + p.body_size / 2
        dvy = self._drift[0] * uy + self._drift[1] * ux
        y_next = self.y + cfg.dt * (vy + dvy)
        near_side = self.y < (near + far) / 2
        if (near_side and y_next > near and dvy > 0) or (not near_side and y_next < far and dvy < 0):  # toward the road: turn back
            self._drift[1] = -self._drift[1]
        along, across = self._drift
        return vx + along * ux - across * uy, vy + along * uy + across * ux

    def _start_wait(self, t: float) -> None:
        if self.state != State.WAIT:
            self.state, self.wait_start = State.WAIT, t

    def _move(self) -> None:
        cfg, s = self.cfg, self.traits.speed
        road = cfg.road
        noise_sd = cfg.pedestrian.motion_noise
        if self.state == State.APPROACH:
            if self._slow_down > 0 and self.traits.intent:
                s *= min(1.0, max((self.traits.wait_x - self.x) / (self._heading[0] * self._slow_down), 0.1))
            vx, vy = s * self._heading[0], s * self._heading[1]
            if not self.traits.intent and self.x > road.decision_zone_end:
                self.state = State.WALK_AWAY
        elif self.state == State.WAIT and self._pending is not None and self._pending.accepted:
            self._stepping += cfg.dt  # stepping off ahead of the gap they have accepted
            vx, vy = 0.0, s * min(self._stepping / STEP_OFF_RAMP, 1.0)
        elif self.state == State.WAIT:
            vx, vy = 0.0, 0.0
            if self._wait_sway is not None:  # sway about the spot where they stopped
                self._spot = self._spot or (self.x, self.y)
                vx, vy, noise_sd = self._spot[0] - self.x, self._spot[1] - self.y, self._wait_sway
        elif self.state == State.CROSS:
            vx, vy = 0.0, s
            if self.y >= road.far_sidewalk_y:
                self.state, vx, vy = State.WALK_AWAY, s, 0.0
        else:
            vx, vy = s, 0.0
        if self.state in (State.APPROACH, State.WALK_AWAY) and cfg.pedestrian.walk_drift_sd > 0:
            vx, vy = self._drifted(vx, vy)
        noise = self._motion_rng.normal(0.0, noise_sd, size=2)
        self.vx, self.vy = vx + noise[0], vy + noise[1]
        self.x += cfg.dt * self.vx
        self.y += cfg.dt * self.vy
        if self.state == State.WALK_AWAY:
            self._walked_away += cfg.dt * s
            self.done = self._walked_away >= cfg.pedestrian.walk_away_distance
        self._speed.push(self.x, self.y)
