"""Every parameter of bmpc in one place: Table II of the paper plus the choices the paper leaves open.

Frame (the paper's): x along the road, y across it, metres and seconds. AVs drive toward -x on the
lane centred at y = -1.75 (lane width 3.5 m, road y in [-3.5, 3.5]). The crosswalk is centred at
x = 0. The pedestrian walks toward +x on the sidewalk at y = -4.0 (0.5 m from the near curb at
y = -3.5), crosses toward +y over both lanes, and walks away toward +x on the far sidewalk.

A configuration is a frozen tree of dataclasses. ``load_config`` reads an optional TOML file and
``key=value`` overrides (dotted keys, e.g. ``mpc.w_speed=0.02``); unknown keys and out-of-range
values raise :class:`ConfigError`. ``config_hash`` is a stable digest that recordings carry.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar


class ConfigError(ValueError):
    """A configuration file or override is invalid (unknown key, wrong type, out of range)."""


def _f(default: float, lo: float | None = None, hi: float | None = None, doc: str = "") -> Any:
    return field(default=default, metadata={"lo": lo, "hi": hi, "doc": doc})


def _choice(default: str, choices: tuple[str, ...], doc: str = "") -> Any:
    """A named choice: one string of a fixed set."""
    assert default in choices
    return field(default=default, metadata={"choices": choices, "doc": doc})


def _switch(default: bool, doc: str = "") -> Any:
    """A switch: true or false."""
    return field(default=default, metadata={"switch": True, "doc": doc})


@dataclass(frozen=True)
class Road:
    lane_center_y: float = _f(-1.75, -10, 10, "centre line of the AV lane [m]")
    lane_width: float = _f(3.5, 2.0, 6.0, "width of one lane [m]")
    n_lanes: int = _f(2, 1, 4, "lanes between the curbs; the AV lane is the first (lowest y) [-]")
    sidewalk_y: float = _f(-4.0, -20, 0, "y of the path the pedestrian approaches on [m]")
    far_sidewalk_y: float = _f(4.0, 0, 20, "y of the far sidewalk path the pedestrian walks away on [m]")
    crosswalk_width: float = _f(3.0, 1.0, 10.0, "width of the crosswalk along x [m]")
    decision_zone_start: float = _f(-3.0, -20, 0, "Table II d_y: start of the decision zone, along x [m]")
    decision_zone_end: float = _f(1.0, 0, 20, "Table II d_y: end of the decision zone, along x [m]")
    destination_x: float = _f(-120.0, -1000, 0, "Table II P_ref x: AVs leave here [m]")

    @property
    def near_curb_y(self) -> float:
        """y of the road edge on the pedestrian's side (the AV lane's outer edge) [m]."""
        return self.lane_center_y - self.lane_width / 2

    @property
    def far_curb_y(self) -> float:
        return self.near_curb_y + self.n_lanes * self.lane_width

    @property
    def crosswalk_x(self) -> tuple[float, float]:
        """(x_min, x_max) of the crosswalk, centred at x = 0 [m]."""
        return (-self.crosswalk_width / 2, self.crosswalk_width / 2)

    @property
    def lane_y(self) -> tuple[float, float]:
        """(y_min, y_max) of the AV lane [m]."""
        return (self.lane_center_y - self.lane_width / 2, self.lane_center_y + self.lane_width / 2)


@dataclass(frozen=True)
class Vehicle:
    length: float = _f(4.5, 1.0, 20.0, "footprint length L [m]")
    width: float = _f(1.8, 0.5, 4.0, "footprint width W [m]")
    dx_uncertainty: float = _f(0.2, 0.1, 5.0, "delta x_v: AV position uncertainty along x, Fig. 4 [m]")
    dy_uncertainty: float = _f(0.1, 0.1, 5.0, "delta y_v: AV position uncertainty along y, Fig. 4 [m]")
    v_ref: float = _f(16.0, 1.0, 50.0, "speed limit v_ref [m/s]")
    v_min: float = _f(0.0, 0.0, 0.0, "hard speed bound, lower [m/s]")
    v_max: float = _f(50.0, 1.0, 100.0, "hard speed bound, upper [m/s]")
    a_min_comf: float = _f(-5.0, -20, -0.1, "comfortable deceleration limit d_comf (the headway check brakes with it) [m/s^2]")
    a_max_comf: float = _f(2.0, 0, 20, "comfortable acceleration limit a_comf [m/s^2]")
    a_min_hard: float = _f(-10.0, -30, 0, "hard acceleration bound, lower [m/s^2]")
    a_max_hard: float = _f(10.0, 0, 30, "hard acceleration bound, upper [m/s^2]")
    j_min_comf: float = _f(-5.0, -50, 0, "comfortable jerk limit, lower [m/s^3]")
    j_max_comf: float = _f(2.0, 0, 50, "comfortable jerk limit, upper [m/s^3]")
    j_min_hard: float = _f(-10.0, -100, 0, "hard jerk bound, lower [m/s^3]")
    j_max_hard: float = _f(10.0, 0, 100, "hard jerk bound, upper [m/s^3]")
    standstill_gap: float = _f(2.0, 0.0, 50.0, "bumper-to-bumper gap kept to the AV ahead at standstill [m]")
    # The time headway to the AV ahead is traffic.min_time_gap (Table II t_min), one value for both controllers.

    def limits(self, hard: bool) -> tuple[float, float, float, float]:
        """(a_min, a_max, j_min, j_max): the hard bounds, or the comfortable limits."""
        if hard:
            return self.a_min_hard, self.a_max_hard, self.j_min_hard, self.j_max_hard
        return self.a_min_comf, self.a_max_comf, self.j_min_comf, self.j_max_comf


@dataclass(frozen=True)
class MPC:
    """Cost of eq. (3). Each term is a sum over the horizon of a squared, scaled quantity.

    J = w_target ((x_N - r_N)/s_x)^2 + w_jerk sum((a_k - a_{k-1})/s_du)^2 + w_acc sum(a_k/s_a)^2
        + w_speed sum((v_k - v_ref)/s_v)^2,
    where r_N, the reference R of Z, is the point that driving at v_ref toward P_ref reaches by the
    end of the horizon, r_N = x_0 - v_ref N dt (a fixed terminal point at P_ref would make the AV race
    past the limit: the target term would swamp the speed term). The scales make every term
    dimensionless; s_v = 0.5 m/s makes a 0.5 m/s deviation cost what 1 m/s^2 of acceleration does.
    """

    w_target: float = _f(0.004, 0, 1e6, "Table II w_target [-]")
    w_jerk: float = _f(8.0, 0, 1e6, "Table II w_jerk [-]")
    w_acc: float = _f(0.02, 0, 1e6, "Table II w_acceleration [-]")
    w_speed: float = _f(0.01, 0, 1e6, "Table II w_speed [-]")
    scale_x: float = _f(1.0, 1e-3, 1e3, "s_x: position scale of the target term [m]")
    scale_du: float = _f(1.0, 1e-3, 1e3, "s_du: scale of the per-step change of acceleration [m/s^2]")
    scale_a: float = _f(1.0, 1e-3, 1e3, "s_a: acceleration scale [m/s^2]")
    scale_v: float = _f(0.5, 1e-3, 1e3, "s_v: speed scale [m/s]")
    terminal_target: str = _choice(
        "moving",
        ("moving", "fixed"),
        "r_N: 'moving' = x_0 - v_ref N dt (where driving at the limit takes the AV), 'fixed' = the paper's P_ref x",
    )
    solver: str = _choice(
        "daqp",
        ("daqp", "clarabel"),
        "side-fixed QP backend: 'daqp' (dual active set, states eliminated) or 'clarabel' (interior point, the reference)",
    )
    crosswalk_right_of_way: bool = _switch(
        False,
        "beyond the paper: a window whose rectangles touch the crosswalk in the AV's band may only be yielded to, never passed",
    )
    crosswalk_clearance: float = _f(
        1.0, 0, 5, "with crosswalk_right_of_way: protected rectangles on the crosswalk grow by this much across the road [m]"
    )
    pass_margin_s: float = _f(0.0, 0, 10, "beyond the paper: a pass clears a window's rectangles this long before it starts [s]")
    clearance_everywhere: bool = _switch(
        False,
        "beyond the paper: crosswalk_clearance also off the crosswalk, and for a pedestrian now on the road at every row "
        "(kept until they are that far clear of the AV's path, not only while their centre is on the road)",
    )
    max_side_combinations: int = _f(16, 1, 1024, "side-fixed: windows are merged until at most this many combinations [-]")
    mi_gap: float = _f(1e-4, 0, 1, "mixed-integer: SCIP limits/gap [-]")
    mi_node_limit: int = _f(1000, 1, 10**9, "mixed-integer: SCIP limits/nodes (bounds its time, not the clock) [-]")
    inactive_bound: float = _f(1e4, 1e3, 1e7, "stand-in for an absent position bound in the QP [m]")


@dataclass(frozen=True)
class Baseline:
    """The rule-based FSM of Fig. 6."""

    stop_margin: float = _f(2.0, 0, 50, "the AV stops this far before the pedestrian's near edge [m]")
    speed_gain: float = _f(1.0, 0.01, 10, "Accelerate/Maintain: target accel = gain (v_ref - v) [1/s]")
    gap_gain: float = _f(0.3, 0, 10, "car following: accel per metre of spacing error [1/s^2]")
    rel_speed_gain: float = _f(0.8, 0, 10, "car following: accel per m/s of closing speed [1/s]")
    cross_vy: float = _f(0.3, 0.01, 5, "InCW: lateral speed of a pedestrian walking to cross [m/s]")


@dataclass(frozen=True)
class Pedestrian:
    """Ground-truth behaviour (see bmpc.pedestrian.behaviour) and body."""

    speed_min: float = _f(1.0, 0.1, 3.0, "Table II pedestrian speed, lower [m/s]")
    speed_max: float = _f(1.5, 0.1, 3.0, "Table II pedestrian speed, upper [m/s]")
    body_size: float = _f(0.5, 0.1, 2.0, "side of the pedestrian's square footprint [m]")
    intent_fraction: float = _f(0.8, 0, 1, "share of pedestrians who intend to cross [-]")
    wait_x_min: float = _f(-0.75, -10, 10, "where an undecided pedestrian stops to wait, lower x [m]")
    wait_x_max: float = _f(0.25, -10, 10, "where an undecided pedestrian stops to wait, upper x [m]")
    motion_noise: float = _f(0.03, 0, 1, "std of the white velocity noise added each step [m/s]")
    walk_drift_sd: float = _f(
        0.0, 0, 2, "walking, a slowly varying velocity drift (Ornstein-Uhlenbeck, both axes) of this std; 0 = the paper's white noise [m/s]"
    )
    walk_drift_tau: float = _f(2.0, 0.1, 60, "time constant of that drift [s]")
    start_distance: float = _f(6.0, 0, 100, "the pedestrian appears this far before the decision zone [m]")
    walk_away_distance: float = _f(3.0, 0, 100, "after leaving the zone/crossing, done after this much walking [m]")
    # Critical gap (random utility): t_c ~ Normal(mu(features) + person offset, sigma) drawn at each
    # decision; the form is the HCM critical headway, its coefficients the VR study's pooled fit.
    walk_speed_nominal: float = _f(1.3333, 0.1, 3, "S_p in HCM t_c = L/S_p + t_s: 1/S_p is the curb coefficient [m/s]")
    startup_time: float = _f(0.1, -10, 10, "t_s, HCM start-up time [s]")
    clear_margin: float = _f(0.5, 0, 5, "added to curb distance + lane width to give L [m]")
    rolling_gain: float = _f(0.52, -5, 5, "critical gap shortening per m/s of current speed [s/(m/s)]")
    impatience: float = _f(0.0, 0, 10, "critical gap shortening after a long wait (0: none, as in the VR study) [s]")
    impatience_tau: float = _f(8.0, 0.1, 100, "time scale of impatience [s]")
    wait_gain: float = _f(0.0, -1, 1, "critical gap added per second of waiting, linear (fit-behaviour's wait term) [s/s]")
    crosswalk_penalty: float = _f(0.43, -5, 5, "critical gap added per m along the road from the crosswalk centre [s/m]")
    critical_gap_sd: float = _f(1.38, 0.01, 10, "sigma of t_c within one person (a fresh draw at every decision) [s]")
    person_sd: float = _f(0.62, 0, 5, "SD of the per-person offset of the critical gap (people differ) [s]")
    max_gap: float = _f(20.0, 1, 1000, "gaps are capped here (no AV or a stopped AV) [s]")
    yield_offers_gap: bool = _switch(
        False, "beyond the paper's Assumption 3: an AV that stops in front of a deciding pedestrian offers a gap (they decide then, too)"
    )


@dataclass(frozen=True)
class Predictor:
    measurement_sd: float = _f(0.05, 0.001, 5, "std of the position measurement [m]")
    process_accel_sd: float = _f(0.5, 0.001, 10, "Kalman filter white-acceleration std [m/s^2]")
    k_sigma: float = _f(3.0, 0.5, 10, "rectangle = mean +- k sigma + half the body size [-]")
    speed_sd_along: float = _f(0.15, 0, 5, "mode velocity uncertainty along the direction of walking [m/s]")
    speed_sd_cross: float = _f(0.03, 0, 5, "mode velocity uncertainty across the direction of walking [m/s]")
    speed_sd_wait: float = _f(0.06, 0, 5, "mode velocity uncertainty of a waiting pedestrian [m/s]")
    wait_speed: float = _f(0.15, 0.01, 1, "below this estimated speed the pedestrian waits [m/s]")
    stopping_fraction: float = _f(0.75, 0, 1, "a walker slower than this share of their walking speed is stopping [-]")
    cross_vy: float = _f(0.3, 0.05, 2, "lateral speed above which a pedestrian off their path crosses [m/s]")
    cross_offset: float = _f(0.1, 0.01, 2, "lateral offset from the sidewalk path that starts a crossing [m]")
    cross_guard: str = _choice(
        "offset",
        ("offset", "heading"),
        "what starts and holds Cross on the sidewalk: 'offset' (cross_offset off the path moving toward the road faster than cross_vy; "
        "held while still off the path: the paper's) or 'heading' (also moving toward the road at least cross_heading steeply; held "
        "only while still moving toward it: a weaving walker is not stepping out)",
    )
    cross_heading: float = _f(45.0, 0, 89, "cross_guard = 'heading': least angle of the velocity from the sidewalk's direction [deg]")
    commit_time: float = _f(0.3, 0.1, 10, "a still pedestrian this long into a gap has rejected it [s]")
    mode_rule: str = _choice(
        "risk-budget",
        ("risk-budget", "threshold"),
        "which modes become obstacles: 'risk-budget' (the most probable until at most risk_budget is left out) or 'threshold'",
    )
    risk_budget: float = _f(0.0, 0, 1, "epsilon: probability of the modes left out, at most; 0 = every mode (the paper) [-]")
    mode_threshold: float = _f(0.5, 0, 1, "tau, with mode_rule = 'threshold': modes at least this probable are obstacles [-]")
    rectangle_growth: str = _choice(
        "along",
        ("along", "isotropic", "drift"),
        "mode uncertainty growth: 'along' the walking direction (speed_sd_along, speed_sd_cross), 'isotropic' (speed_sd_along both "
        "ways) or 'drift' (speed_sd_along along, drift_sd across, the drift toward the road clipped at the curb outside crossing modes)",
    )
    drift_sd: float = _f(0.18, 0, 5, "with rectangle_growth = 'drift': velocity uncertainty across the walking direction [m/s]")
    default_speed: float = _f(1.25, 0.1, 3, "walking speed assumed before any is observed [m/s]")
    speed_bound: float = _f(1.5, 0.1, 10, "walking speeds seen are clipped to [pedestrian.speed_min, this] (Table II's 1.5) [m/s]")
    # Beyond the paper (off by default; the careful profile turns them on):
    road_watch: bool = _switch(
        False,
        "an estimate past the curb by 2 measurement SDs, or moving toward the road faster than watch_vy, is crossing at once "
        "(on or off the crosswalk, whatever the automaton's state; no absorbing Walk away while on the road)",
    )
    watch_vy: float = _f(0.5, 0.05, 5, "with road_watch: moving toward the road faster than this is crossing [m/s]")
    velocity_growth: bool = _switch(
        False, "along the direction of motion the rectangles also grow with the filter's velocity uncertainty (not across it, not standing)"
    )
    standing_may_go: bool = _switch(
        False, "a pedestrian waiting in the decision zone mid-gap gets a 'may-go' mode: stepping out now (passable, never right of way)"
    )
    go_probability: float = _f(0.05, 0.001, 1, "with standing_may_go: the probability given to that mode [-]")


@dataclass(frozen=True)
class Traffic:
    spawn_speed_min: float = _f(14.0, 0, 50, "Table II spawn speed, lower [m/s]")
    spawn_speed_max: float = _f(16.0, 0, 50, "Table II spawn speed, upper [m/s]")
    spawn_gap_min: float = _f(1.0, 0, 100, "Table II t_spawn, lower [s]")
    spawn_gap_max: float = _f(8.0, 0, 100, "Table II t_spawn, upper [s]")
    min_time_gap: float = _f(2.0, 0, 100, "Table II t_min, minimum time gap between AVs: both controllers' car-following headway [s]")
    t_min_role: str = _choice(
        "headway",
        ("headway", "spawn-clamp"),
        "'headway': spawn gaps unclamped, t_min only the headway; 'spawn-clamp': also every spawn gap >= t_min (the old reading)",
    )
    x_spawn: float = _f(150.0, 10, 1000, "AVs appear here: > 16 m/s x 8 s, so the next AV is seen when a gap starts [m]")
    preroll: bool = _switch(True, "populate the road before t = 0 (false: the first AV spawns at t = 0 on an empty road)")


@dataclass(frozen=True)
class Safety:
    """The emergency layer beneath both controllers (``bmpc.control.emergency``), beyond the paper."""

    emergency_brake: bool = _switch(
        False, "hard braking where a pedestrian's measured estimate, at constant velocity, meets the plan sooner than a comfortable stop"
    )
    k_sigma: float = _f(1.0, 0, 10, "the estimate's box: mean +- k sd + half the body [-]")
    speed_sd: float = _f(0.0, 0, 5, "velocity uncertainty added to the filter's (what it cannot have seen yet) [m/s]")
    max_speed_sd: float = _f(
        0.3, 0.01, 5, "an estimate whose velocity sd is above this (a new track: the filter's prior) is not used yet [m/s]"
    )


@dataclass(frozen=True)
class Sim:
    time_cap: float = _f(120.0, 10, 10000, "an episode ends here at the latest [s]")
    synth_sessions: int = _f(1000, 1, 10**7, "default number of synthesized training sessions [-]")
    pedestrians: int = _f(1, 1, 64, "pedestrians per episode: the first at t = 0 (the paper's one), the others arriving later [-]")
    arrival_window: float = _f(30.0, 0, 10000, "the other pedestrians arrive at times ~ U(0, arrival_window) [s]")


@dataclass(frozen=True)
class Synth:
    """The conditions of ``bmpc synth-ped``'s training sessions (not of ``simulate``)."""

    traffic: str = _choice(
        "study",
        ("study", "table2"),
        "training sessions: 'study' (the VR study's: dense gaps, approach from up to approach_max, varied standing spots) "
        "or 'table2' (the simulation's traffic and sidewalk)",
    )
    approach_min: float = _f(2.5, 0, 50, "study: pedestrians appear at least this far along the road before the crosswalk centre [m]")
    approach_max: float = _f(10.5, 0, 50, "study: ... and at most this far; they decide on every gap from there on [m]")
    lateral_approach_max: float = _f(3.5, 0, 20, "study: they come from up to this much farther from the curb than their standing spot [m]")
    stand_curb_median: float = _f(0.78, 0.05, 10, "study: median distance from the curb of the standing spot (log-normal) [m]")
    stand_curb_spread: float = _f(0.45, 0, 3, "study: log-normal sigma of that distance [-]")
    stand_curb_max: float = _f(3.0, 0.1, 10, "study: standing spots are clipped to this distance from the curb [m]")
    road_share: float = _f(0.02, 0, 1, "study: share of pedestrians who stand just on the road (up to 0.3 m past the curb) [-]")
    slow_down: float = _f(1.25, 0, 10, "study: within this distance of their standing spot they slow down in proportion to it [m]")
    wait_sway: float = _f(0.1, 0, 1, "study: std of the velocity noise of a standing pedestrian (body sway) [m/s]")
    anticipation: float = _f(
        0.9, 0, 5, "study: a standing pedestrian decides on the coming gap up to this long before it starts and, accepting, steps off [s]"
    )
    lead_gap_share: float = _f(0.4, 0, 0.84, "study: share of sessions whose first gap is a long one (4-6 s) [-]")
    lead_gap_from: float = _f(
        -11.5, -30, 30, "study: that gap starts at least this long after the pedestrian reaches their standing spot [s]"
    )
    lead_gap_to: float = _f(-4.5, -30, 30, "study: ... and at most this long after [s]")
    arrival_gap_share: float = _f(
        0.5, 0, 1, "study: share of sessions with a 3.4-4.0 s gap soon after the pedestrian reaches their standing spot [-]"
    )
    arrival_gap_from: float = _f(2.5, 0, 30, "study: that gap starts at least this long after they reach the spot [s]")
    arrival_gap_to: float = _f(5.5, 0, 30, "study: ... and at most this long after (the first gap starting in between) [s]")
    time_cap: float = _f(300.0, 10, 10000, "study: a session ends here at the latest (waits reach minutes) [s]")


@dataclass(frozen=True)
class View:
    """How ``bmpc view`` frames the top-down scene (presentation only: not part of ``config_hash``)."""

    x_min: float = _f(-60.0, -1000, 1000, "left edge of the scene's visual bounds [m]")
    x_max: float = _f(60.0, -1000, 1000, "right edge of the scene's visual bounds [m]")
    y_min: float = _f(-8.0, -100, 100, "lower edge of the scene's visual bounds [m]")
    y_max: float = _f(8.0, -100, 100, "upper edge of the scene's visual bounds [m]")


@dataclass(frozen=True)
class Config:
    dt: float = _f(0.1, 0.01, 1.0, "control and simulation step [s]")
    horizon_steps: int = _f(50, 5, 200, "N, steps of the prediction and planning horizon [-]")
    road: Road = field(default_factory=Road)
    vehicle: Vehicle = field(default_factory=Vehicle)
    mpc: MPC = field(default_factory=MPC)
    baseline: Baseline = field(default_factory=Baseline)
    pedestrian: Pedestrian = field(default_factory=Pedestrian)
    predictor: Predictor = field(default_factory=Predictor)
    traffic: Traffic = field(default_factory=Traffic)
    safety: Safety = field(default_factory=Safety)
    sim: Sim = field(default_factory=Sim)
    synth: Synth = field(default_factory=Synth)
    view: View = field(default_factory=View)

    @property
    def horizon_s(self) -> float:
        return self.dt * self.horizon_steps


def to_dict(cfg: Config) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


T = TypeVar("T")


def per_config(fn: Callable[[Config], T]) -> Callable[[Config], T]:
    """``fn(cfg)`` computed once per configuration object (by identity, not equality: two equal
    configurations may still print differently, 1 against 1.0); a few dozen kept per process."""
    cache: dict[int, tuple[Config, T]] = {}

    @functools.wraps(fn)
    def once(cfg: Config) -> T:
        hit = cache.get(id(cfg))
        if hit is not None and hit[0] is cfg:
            return hit[1]
        value = fn(cfg)
        if len(cache) >= 64:
            cache.clear()
        cache[id(cfg)] = (cfg, value)  # keeps cfg alive while cached: its id is not reused
        return value

    return once


@per_config
def config_hash(cfg: Config) -> str:
    """A stable 16-hex-digit digest of the effective configuration."""
    data = {k: v for k, v in to_dict(cfg).items() if k != "view"}  # presentation only
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def differences(reference: dict[str, Any], other: dict[str, Any], prefix: str = "") -> list[str]:
    """``key=value`` for every key of ``other`` (a ``to_dict`` tree) that differs from ``reference``;
    a key ``reference`` lacks (a configuration made by an older bmpc) reads ``key=value (new)``.
    The presentation-only ``view`` section is left out."""
    out = []
    for k, v in other.items():
        if not prefix and k == "view":
            continue
        if isinstance(v, dict):
            out += differences(reference.get(k, {}) if isinstance(reference.get(k), dict) else {}, v, f"{prefix}{k}.")
        elif k not in reference:
            out.append(f"{prefix}{k}={v} (new)")
        elif reference[k] != v:
            out.append(f"{prefix}{k}={v}")
    return out


def _coerce(path: str, f: dataclasses.Field, value: Any) -> Any:
    if "choices" in f.metadata:
        choices = f.metadata["choices"]
        if not isinstance(value, str) or value not in choices:
            raise ConfigError(f"config key '{path}': expected one of {', '.join(repr(c) for c in choices)}, got {value!r}")
        return value
    if f.metadata.get("switch"):
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{path}': expected true or false, got {value!r}")
        return value
    kind = f.type if isinstance(f.type, type) else {"float": float, "int": int}.get(str(f.type))
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"config key '{path}': expected a number, got {value!r}")
    if kind is int:
        if float(value) != int(value):
            raise ConfigError(f"config key '{path}': expected a whole number, got {value!r}")
        value = int(value)
    else:
        value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"config key '{path}': must be finite, got {value!r}")
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"config key '{path}': {value} is out of range [{lo}, {hi}]")
    return value


def _build(cls: type, data: dict[str, Any], prefix: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        path = f"{prefix}{key}"
        if key not in fields:
            raise ConfigError(f"unknown config key '{path}'")
        f = fields[key]
        section = f.default_factory
        if section is not dataclasses.MISSING and dataclasses.is_dataclass(section):
            if not isinstance(value, dict):
                raise ConfigError(f"config key '{path}': expected a table")
            kwargs[key] = _build(section, value, f"{path}.")
        else:
            kwargs[key] = _coerce(path, f, value)
    return cls(**kwargs)


def _validate(cfg: Config) -> Config:
    pairs = [
        ("vehicle.a_min_hard <= vehicle.a_min_comf", cfg.vehicle.a_min_hard <= cfg.vehicle.a_min_comf),
        ("vehicle.a_max_comf <= vehicle.a_max_hard", cfg.vehicle.a_max_comf <= cfg.vehicle.a_max_hard),
        ("vehicle.j_min_hard <= vehicle.j_min_comf", cfg.vehicle.j_min_hard <= cfg.vehicle.j_min_comf),
        ("vehicle.j_max_comf <= vehicle.j_max_hard", cfg.vehicle.j_max_comf <= cfg.vehicle.j_max_hard),
        ("pedestrian.speed_min <= pedestrian.speed_max", cfg.pedestrian.speed_min <= cfg.pedestrian.speed_max),
        ("pedestrian.wait_x_min <= pedestrian.wait_x_max", cfg.pedestrian.wait_x_min <= cfg.pedestrian.wait_x_max),
        ("traffic.spawn_speed_min <= traffic.spawn_speed_max", cfg.traffic.spawn_speed_min <= cfg.traffic.spawn_speed_max),
        ("traffic.spawn_gap_min <= traffic.spawn_gap_max", cfg.traffic.spawn_gap_min <= cfg.traffic.spawn_gap_max),
        ("road.decision_zone_start < road.decision_zone_end", cfg.road.decision_zone_start < cfg.road.decision_zone_end),
        ("road.sidewalk_y < road.near_curb_y", cfg.road.sidewalk_y < cfg.road.near_curb_y),
        ("road.far_curb_y < road.far_sidewalk_y", cfg.road.far_curb_y < cfg.road.far_sidewalk_y),
        ("synth.approach_min <= synth.approach_max", cfg.synth.approach_min <= cfg.synth.approach_max),
        ("synth.lead_gap_from <= synth.lead_gap_to", cfg.synth.lead_gap_from <= cfg.synth.lead_gap_to),
        ("synth.arrival_gap_from <= synth.arrival_gap_to", cfg.synth.arrival_gap_from <= cfg.synth.arrival_gap_to),
        ("view.x_min < view.x_max", cfg.view.x_min < cfg.view.x_max),
        ("view.y_min < view.y_max", cfg.view.y_min < cfg.view.y_max),
    ]
    for text, ok in pairs:
        if not ok:
            raise ConfigError(f"config must satisfy {text}")
    return cfg


def _nest(dotted: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in dotted.items():
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"config key '{key}': '{p}' is not a table")
        node[leaf] = value
    return out


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one ``key=value`` override; the value is read as TOML (numbers, booleans, strings)."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' is not of the form key=value")
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        raw = raw.strip()
        if raw and all(ch.isalnum() or ch in "-_" for ch in raw):  # a bare name: a named choice
            return key.strip(), raw
        raise ConfigError(f"override '{text}': '{raw}' is not a number, a boolean or a name") from None
    return key.strip(), value


PROFILES_DIR = Path(__file__).parent / "profiles"
TRAINING_SEED = 7  # the seed of the synthesized training sessions (synth-ped's default; train-ped's when it makes them)
HELD_OUT_SEED = 1007  # eval-ped's held-out sessions: never the training seed's


def profiles() -> list[str]:
    """The names of the packaged profiles (``bmpc/profiles/NAME.toml``)."""
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def load_profile(name: str) -> dict[str, Any]:
    """The settings of a packaged profile, e.g. ``careful`` (every key beyond the paper turned on)."""
    if name not in profiles():
        raise ConfigError(f"--profile {name!r}: unknown profile (known: {', '.join(profiles())})")
    return tomllib.loads((PROFILES_DIR / f"{name}.toml").read_text())


def load_config(path: Path | str | None = None, overrides: dict[str, Any] | None = None, profile: str | None = None) -> Config:
    """Defaults, then the packaged ``profile`` (if given), then the TOML file at ``path`` (if
    given), then dotted ``overrides``."""
    data: dict[str, Any] = load_profile(profile) if profile else {}
    if path is not None:
        path = Path(path)
        if path.is_dir():
            raise ConfigError(f"config file '{path}' is a folder, not a TOML file")
        try:
            data = _merge(data, tomllib.loads(path.read_text()))
        except FileNotFoundError:
            raise ConfigError(f"config file '{path}' does not exist") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file '{path}' is not valid TOML: {exc}") from None
    if overrides:
        data = _merge(data, _nest(overrides))
    return _validate(_build(Config, data, ""))


def from_dict(data: dict[str, Any]) -> Config:
    """Rebuild a configuration from ``to_dict`` output (e.g. a run manifest)."""
    return _validate(_build(Config, data, ""))
