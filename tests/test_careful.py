"""The careful profile: the packaged profile itself, the predictor that sees what is on the road, the
waiting pedestrian who may go, the clearance everywhere, and the emergency layer beneath both
controllers (property tests with hypothesis), on the scenario library."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bmpc.analysis.scenarios import write_tables
from bmpc.config import Config, ConfigError, config_hash, load_config, profiles
from bmpc.control import BMPC, EgoState
from bmpc.control.emergency import Estimate, braking, check, hard_braking_plan, stopping_time
from bmpc.control.types import Plan, rollout
from bmpc.pedestrian.predictor import Predictor
from bmpc.pedestrian.states import State
from bmpc.scenario.spec import LIBRARY, load_library, runs
from bmpc.sim.scenarios import run_library
from tests.conftest import assert_user_error, run_cli
from tests.test_control_properties import SETTINGS

CAREFUL = load_config(profile="careful")
MAY_GO = load_config(None, {"predictor.standing_may_go": True}, profile="careful")
NO_AVS = (np.array([], dtype=np.int64), np.array([]), np.array([]))


# -- the profile ------------------------------------------------------------------------------
def test_the_profile_turns_every_piece_on_and_is_hashed(tmp_path):
    assert "careful" in profiles()
    c = CAREFUL
    assert c.predictor.road_watch and c.predictor.velocity_growth and c.mpc.crosswalk_right_of_way and c.mpc.clearance_everywhere
    assert c.predictor.cross_guard == "heading" and c.predictor.rectangle_growth == "drift"
    assert not c.predictor.standing_may_go and c.pedestrian.yield_offers_gap  # may-go: its own key, too costly
    assert c.safety.emergency_brake
    assert config_hash(c) != config_hash(Config())
    # defaults < profile < --config < --set
    f = tmp_path / "c.toml"
    f.write_text("[predictor]\nspeed_bound = 4.0\n[safety]\nk_sigma = 1.5\n")
    mixed = load_config(f, {"safety.k_sigma": 2.5}, profile="careful")
    assert mixed.predictor.speed_bound == 4.0 and mixed.safety.k_sigma == 2.5 and mixed.predictor.road_watch
    with pytest.raises(ConfigError, match="--profile 'nope': unknown profile"):
        load_config(profile="nope")


def test_every_command_takes_the_profile(tmp_path):
    proc = run_cli("simulate", "--help")
    assert "--profile" in proc.stdout and "careful" in proc.stdout
    assert_user_error(run_cli("synth-ped", "--sessions", "1", "--profile", "nope", "--out", str(tmp_path / "s")), "--profile", "nope")
    assert not (tmp_path / "s").exists()
    assert run_cli("synth-ped", "--sessions", "2", "--profile", "careful", "--out", str(tmp_path / "s")).returncode == 0


# -- the predictor sees what is on the road ------------------------------------------------------
def _walk(cfg, model, zs):
    p = Predictor(cfg, model)
    return p, [p.update(k * cfg.dt, z, *NO_AVS) for k, z in enumerate(zs)]


def test_stepping_onto_the_road_past_the_crosswalk_is_a_crossing(cfg, model):
    """Walking past the zone (Walk away) and then onto the road 5 m past the crosswalk."""
    x = np.r_[np.linspace(-9, 5, 100), np.full(30, 5.0)]
    y = np.r_[np.full(100, -4.0), -4.0 + 1.3 * 0.1 * np.arange(1, 31)]
    zs = np.stack([x, y], axis=1)
    _, paper = _walk(cfg, model, zs)
    _, careful = _walk(CAREFUL, model, zs)
    assert paper[99].state == State.WALK_AWAY and careful[99].state == State.WALK_AWAY
    assert paper[-1].state == State.WALK_AWAY  # absorbing in the paper's automaton
    assert careful[-1].state == State.CROSS
    first = next(k for k, p in enumerate(careful) if p.state == State.CROSS)
    assert zs[first, 1] < cfg.road.near_curb_y + 0.2  # seen at the curb, not in the lane


def _weave(cfg):
    """Walking the sidewalk at 1.25 m/s through the decision zone, drifting 0.45 m/s toward the road
    for 0.8 s (0.36 m, still on the sidewalk), then walking straight on at the new y."""
    t = np.arange(70) * cfg.dt
    x = -6.0 + 1.25 * t
    vy = np.where((t >= 4.0) & (t < 4.8), 0.45, 0.0)
    y = cfg.road.sidewalk_y + np.cumsum(vy) * cfg.dt
    assert y.max() < cfg.road.near_curb_y
    return np.stack([x, y], axis=1)


def test_a_weaving_walker_is_not_stepping_out(cfg, model):
    zs = _weave(cfg)
    _, paper = _walk(cfg, model, zs)
    _, careful = _walk(CAREFUL, model, zs)
    in_zone = [k for k, z in enumerate(zs) if cfg.road.decision_zone_start <= z[0] <= cfg.road.decision_zone_end]
    # the paper's guard takes the drift for stepping out, and holds it while the walker is off the path
    assert paper[in_zone[-1]].state == State.CROSS
    assert careful[-1].state != State.CROSS and all(p.state != State.CROSS for p in careful)


def test_both_guards_see_a_pedestrian_step_out(cfg, model):
    """Standing at the crosswalk for 3 s, then stepping toward the road at 1.2 m/s."""
    y = np.r_[np.full(30, cfg.road.sidewalk_y), cfg.road.sidewalk_y + 1.2 * cfg.dt * np.arange(1, 21)]
    zs = np.stack([np.zeros(len(y)), y], axis=1)
    first = {}
    for name, c in (("paper", cfg), ("careful", CAREFUL)):
        _, out = _walk(c, model, zs)
        first[name] = next(k for k, p in enumerate(out) if p.state == State.CROSS)
        assert all(p.state == State.CROSS for p in out[first[name] :])
    assert zs[first["careful"], 1] < cfg.road.near_curb_y  # seen on the sidewalk, before the road
    assert first["careful"] - first["paper"] <= 1  # the heading costs at most one step here


def test_a_runner_is_predicted_at_their_speed(cfg, model):
    zs = np.stack([np.linspace(-25, -13, 41), np.full(41, -4.0)], axis=1)  # 3 m/s along the sidewalk
    _, paper = _walk(cfg, model, zs)
    _, careful = _walk(load_config(None, {"predictor.speed_bound": 3.0}), model, zs)
    reach = lambda pred: float(pred.most_probable().mean[9, 0] - pred.position[0])  # noqa: E731  1 s ahead
    assert reach(paper[-1]) == pytest.approx(1.5, abs=0.01)  # clipped at Table II's 1.5 m/s
    assert reach(careful[-1]) == pytest.approx(3.0, abs=0.1)


def test_a_waiting_pedestrian_may_go_at_any_moment(cfg, model):
    zs = np.stack([np.r_[np.linspace(-9, -0.3, 70), np.full(40, -0.3)], np.full(110, -4.0)], axis=1)
    _, paper = _walk(cfg, model, zs)
    _, careful = _walk(MAY_GO, model, zs)
    assert paper[-1].state == State.WAIT and [m.name for m in paper[-1].modes] == ["keep"]
    go = [m for m in careful[-1].modes if m.name == "may-go"]
    assert len(go) == 1 and not go[0].on_course  # passable: never the right of way
    assert go[0].mean[-1, 1] > cfg.road.lane_center_y + 1.0  # through the AV lane within the horizon


# -- the clearance on the road, on or off the crosswalk -------------------------------------------
CTRL = BMPC(CAREFUL)
REACH = CAREFUL.vehicle.length / 2 + CAREFUL.vehicle.dx_uncertainty
HALF_BAND = CAREFUL.vehicle.width / 2 + CAREFUL.vehicle.dy_uncertainty


def _standing(x: float, y_lo: float, n: int) -> np.ndarray:
    """A pedestrian standing on the road at x (anywhere along it), their rectangle [y_lo, y_lo + 0.6]."""
    return np.tile([x - 0.3, x + 0.3, y_lo, y_lo + 0.6], (n, 1))


@SETTINGS
@given(
    x_ped=st.floats(-30, 30),
    side=st.sampled_from(["far", "near"]),
    share=st.floats(0.05, 0.95),
    ahead=st.floats(5, 80),
    v=st.floats(0, 16),
)
def test_no_plan_passes_within_the_clearance_of_a_pedestrian_on_the_road(x_ped, side, share, ahead, v):
    """A pedestrian on the road within the clearance (1 m) of the AV's band, beside it on either
    side, on or off the crosswalk: the AV stays behind them (or, where it cannot stop, brakes as
    hard as it may)."""
    n, road, c = CAREFUL.horizon_steps, CAREFUL.road, CAREFUL.mpc.crosswalk_clearance
    if side == "far":  # in the other lane, up to c from the band
        gap = share * c
        rect = _standing(x_ped, road.lane_center_y + HALF_BAND + gap, n)
    else:  # between the near curb and the band: their centre on the road
        room = road.lane_center_y - HALF_BAND - 0.3 - road.near_curb_y
        gap = share * room
        rect = _standing(x_ped, road.lane_center_y - HALF_BAND - gap - 0.6, n)
    ego = EgoState(x_ped + 0.3 + REACH + ahead, v, 0.0)
    plan = CTRL.plan(ego, [rect])
    if plan.status == "fallback":
        assert plan.accel <= 1e-9
        return
    assert (plan.x[1:] - REACH >= rect[:, 1] - 1e-5).all()
    # the paper's formulation passes the same pedestrian (the clearance is what holds the AV back),
    # where its horizon reaches them at the speed it has
    if v > 8 and gap > 0.2 and ahead + 1.0 < v * CAREFUL.horizon_s:
        paper = BMPC(Config()).plan(ego, [rect])
        assert (paper.x[1:] - REACH < rect[:, 1]).any()


# -- the emergency layer ----------------------------------------------------------------------------
def _reference_meets(cfg: Config, plan_x: np.ndarray, e: Estimate) -> float | None:
    """Independent of ``meeting_time``: step by step, box against footprint."""
    veh, s = cfg.vehicle, cfg.safety
    for k in range(cfg.horizon_steps):
        t = (k + 1) * cfg.dt
        hx = s.k_sigma * (e.var_x + t * t * (e.var_vx + s.speed_sd**2)) ** 0.5 + cfg.pedestrian.body_size / 2
        hy = s.k_sigma * (e.var_y + t * t * (e.var_vy + s.speed_sd**2)) ** 0.5 + cfg.pedestrian.body_size / 2
        px, py = e.x + e.vx * t, e.y + e.vy * t
        ax = plan_x[k + 1]
        x_overlap = px + hx >= ax - veh.length / 2 - veh.dx_uncertainty and px - hx <= ax + veh.length / 2 + veh.dx_uncertainty
        y_overlap = abs(py - cfg.road.lane_center_y) <= hy + veh.width / 2 + veh.dy_uncertainty
        if x_overlap and y_overlap:
            return t
    return None


def _reference_stop(cfg: Config, v: float, a: float) -> float:
    """Comfortable braking step by step until standstill."""
    veh, t = cfg.vehicle, 0.0
    acc = min(a, 0.0)
    while v > 1e-9 and t < 60:
        acc = max(veh.a_min_comf, acc + veh.j_min_comf * cfg.dt)
        acc = max(acc, -v / cfg.dt)
        v = max(v + cfg.dt * acc, 0.0)
        t += cfg.dt
    return t


estimates = st.builds(
    Estimate,
    st.just(0),
    st.floats(-30, 60),
    st.floats(-6, 6),
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(0, 0.05),
    st.floats(0, 0.05),
    st.floats(0, 0.3),
    st.floats(0, 0.3),
)


@SETTINGS
@given(x0=st.floats(-10, 80), v=st.floats(0.5, 17), a=st.floats(-3, 2), est=estimates)
def test_the_emergency_layer_brakes_exactly_when_an_estimate_meets_the_plan_sooner_than_a_stop(x0, v, a, est):
    cfg = CAREFUL
    ego = EgoState(x0, v, a)
    x, vv, acc = rollout(cfg, ego, np.zeros(cfg.horizon_steps))  # a plan that keeps its speed
    plan = Plan(float(acc[0]), x, vv, acc, 0.0, (), "optimal", "optimal")
    out, trigger = check(cfg, ego, plan, [est])
    t_meet, t_stop = _reference_meets(cfg, x, est), _reference_stop(cfg, v, a)
    if max(est.var_vx, est.var_vy) > cfg.safety.max_speed_sd**2:  # a new track (the filter's prior): not used yet
        assert trigger is None and out is plan
    elif t_meet is None or t_meet > t_stop + cfg.dt:
        assert trigger is None and out is plan  # never brakes when nothing meets it within the stopping time
    elif t_meet < t_stop - cfg.dt:
        assert trigger is est and out.status == "emergency" and "pedestrian 0" in out.reason
    if trigger is not None:  # jerk-limited hard braking
        steps = np.diff(np.r_[min(a, 0.0), out.a[out.v[:-1] > 1e-9]])
        assert (steps >= cfg.vehicle.j_min_hard * cfg.dt - 1e-9).all()
        assert out.a.min() >= cfg.vehicle.a_min_hard - 1e-9


def test_braking_helpers():
    cfg = CAREFUL
    acc = braking(cfg, 0.5, hard=True)
    assert acc[0] == pytest.approx(cfg.vehicle.j_min_hard * cfg.dt) and acc.min() == cfg.vehicle.a_min_hard
    assert stopping_time(cfg, EgoState(0.0, 14.0, 0.0)) == pytest.approx(_reference_stop(cfg, 14.0, 0.0), abs=cfg.dt)
    plan = hard_braking_plan(cfg, EgoState(0.0, 14.0, 0.0), "why", ("yield",))
    assert plan.status == "emergency" and plan.sides == ("yield",) and plan.v[-1] < 14.0
    off = dataclasses.replace(cfg, safety=dataclasses.replace(cfg.safety, emergency_brake=False))
    e = Estimate(0, 5.0, -1.75, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # standing in the lane just ahead
    x, v, a = rollout(cfg, EgoState(20.0, 14.0, 0.0), np.zeros(cfg.horizon_steps))
    keep = Plan(0.0, x, v, a, 0.0, (), "optimal", "optimal")
    assert check(cfg, EgoState(20.0, 14.0, 0.0), keep, [e])[1] is e
    assert check(off, EgoState(20.0, 14.0, 0.0), keep, [e])[1] is None


# -- on the scenario library ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def careful_runs(tmp_path_factory, model):
    root = tmp_path_factory.mktemp("careful")
    lib = load_library(CAREFUL)
    chosen = runs(lib, ["ncap-far-50", "outside-past", "false-start"])
    run_library(CAREFUL, model, chosen, ("bmpc", "baseline"), root / "careful", LIBRARY.read_text())
    run_library(Config(), model, chosen, ("bmpc", "baseline"), root / "paper", LIBRARY.read_text())
    return write_tables(root / "careful"), write_tables(root / "paper")


def test_the_profile_passes_where_the_paper_fails(careful_runs):
    careful, paper = careful_runs
    b = careful[careful["controller"] == "bmpc"]
    assert b["pass"].all() and b["pass_moving"].all() and b["pass_ncap"].all() and (b["close_passes"] == 0).all()
    p = paper[paper["controller"] == "bmpc"]
    assert not p["pass"].all()  # the paper's formulation fails at least one of these
    assert (paper["emergencies"] == 0).all()  # the layer is off by default
    assert careful.loc[careful["controller"] == "baseline", "emergencies"].sum() >= 1  # beneath the baseline too
    for col in ("pass_moving", "pass_ncap", "moving_t", "stops_short_from_moving", "emergencies"):
        assert col in careful.columns


def test_an_av_that_stops_for_a_waiting_pedestrian_offers_a_gap(cfg):
    """pedestrian.yield_offers_gap: the world's side of the may-go rule (else nobody moves)."""
    from bmpc.pedestrian.behaviour import Traits, TruePedestrian
    from bmpc.seeding import streams

    def decisions(c):
        rng = streams(3, 0)
        ped = TruePedestrian(c, Traits(speed=1.2, intent=True, wait_x=-0.5), rng.motion, rng.decision)
        ped.x, ped.state, ped.wait_start = -0.5, State.WAIT, 0.0
        ids, xs, vs = np.array([7]), np.array([6.0]), np.array([0.0])  # stopped 3.75 m short of them
        return [d for k in range(30) if (d := ped.step(k * c.dt, ids, xs, vs)) is not None]

    assert decisions(cfg) == []  # the paper's Assumption 3: no AV passes, no gap starts
    offered = decisions(load_config(None, {"pedestrian.yield_offers_gap": True}))
    assert len(offered) == 1 and offered[0].features[0] == cfg.pedestrian.max_gap  # once per stop, the gap capped
