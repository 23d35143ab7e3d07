import dataclasses

import numpy as np

from bmpc.config import Config
from bmpc.pedestrian.behaviour import Traits, TruePedestrian, critical_gap_mean, draw_traits, p_accept_true, population_sd
from bmpc.pedestrian.features import FEATURES
from bmpc.pedestrian.states import State
from bmpc.pedestrian.synth import synthesize
from bmpc.seeding import streams


def test_default_critical_gap_is_the_study_fit(cfg):
    # the VR study's pooled probit: mu = 3.30 + 0.75 max(curb, 0) + 0.43 |x| - 0.52 speed, no impatience
    f = np.array([4.0, 0.0, 0.0, 0.0, 0.0])
    base = float(critical_gap_mean(cfg, f))
    for i, slope in ((1, 0.0), (2, 0.75), (3, 0.43), (4, -0.52)):
        g = f.copy()
        g[i] += 2.0
        assert abs((float(critical_gap_mean(cfg, g)) - base) / 2.0 - slope) < 0.005, FEATURES[i]
    on_road = f.copy()
    on_road[2] = -0.3  # on the road the curb term stops at 0
    assert float(critical_gap_mean(cfg, on_road)) == base
    # within-person and between-person spreads make up the pooled sigma of about 1.51 s
    assert abs(population_sd(cfg) - 1.51) < 0.05


def test_people_differ_by_an_offset(cfg):
    rng = np.random.default_rng(5)
    offsets = np.array([draw_traits(cfg, rng).gap_offset for _ in range(4000)])
    assert abs(offsets.std() - cfg.pedestrian.person_sd) < 0.03 and abs(offsets.mean()) < 0.03
    f = np.array([4.0, 0.0, 0.5, 0.5, 0.0])
    cautious, bold = float(p_accept_true(cfg, f, offset=1.0)), float(p_accept_true(cfg, f, offset=-1.0))
    population = float(p_accept_true(cfg, f))
    assert cautious < population < bold
    # the population probability is the person's averaged over offsets
    grid = np.linspace(-5, 5, 2001) * cfg.pedestrian.person_sd
    w = np.exp(-0.5 * (grid / cfg.pedestrian.person_sd) ** 2)
    mean = sum(float(p_accept_true(cfg, f, offset=u)) * wi for u, wi in zip(grid, w, strict=True)) / w.sum()
    assert abs(mean - population) < 1e-4


def test_every_feature_but_the_wait_moves_the_probability(cfg):
    base = np.array([4.0, 2.0, 0.5, 0.5, 0.6])
    p0 = float(p_accept_true(cfg, base))
    for i, name in enumerate(FEATURES):
        f = base.copy()
        f[i] += 1.0
        moved = abs(float(p_accept_true(cfg, f)) - p0)
        assert (moved < 1e-12) if name == "wait_time_s" else (moved > 0.02), name


def test_p_true_is_the_acceptance_frequency(cfg, dataset):
    dec = dataset[1].to_pandas()
    bins = np.digitize(dec["p_true"], [0.2, 0.4, 0.6, 0.8])
    for b in range(5):
        sel = dec[bins == b]
        n = len(sel)
        assert n > 100
        se = np.sqrt(sel["p_true"].mean() * (1 - sel["p_true"].mean()) / n)
        assert abs(sel["accepted"].mean() - sel["p_true"].mean()) < 4 * se + 0.01


def test_training_sessions_span_the_study_conditions(cfg, dataset):
    traj, dec = (t.to_pandas() for t in dataset)
    assert len(dec) >= 3000
    rows = traj.merge(dec[["session", "t"]], on=["session", "t"])
    assert len(rows) == len(dec)
    # decisions from up to approach_max before the crosswalk on, while walking and while standing
    assert rows["x"].between(-cfg.synth.approach_max, cfg.road.decision_zone_end).all()
    assert (rows["x"] < cfg.road.decision_zone_start).mean() > 0.1
    assert 0.2 < (dec["speed_mps"] > 0.3).mean() < 0.45
    # standing 0.3-2.2 m from the curb, a few on the road; every pedestrian means to cross
    curb = dec["curb_distance_m"]
    assert curb.quantile(0.05) < 0.45 and curb.quantile(0.95) > 1.5 and (curb < 0).any()
    assert traj.groupby("session")["intent"].first().all()
    # dense traffic: offered gaps with a median near 3 s, and waits that reach minutes
    assert 2.3 < dec["gap_s"].median() < 3.1 and dec["wait_time_s"].max() > 60


def test_table2_sessions_keep_the_simulation_sidewalk(cfg):
    traj, dec = (t.to_pandas() for t in synthesize(cfg, 300, 7, conditions="table2"))
    rows = traj.merge(dec[["session", "t"]], on=["session", "t"])
    assert rows["x"].between(cfg.road.decision_zone_start, cfg.road.decision_zone_end).all()
    intent = traj.groupby("session")["intent"].first()
    assert abs(intent.mean() - 0.8) < 0.07
    no_intent = traj[~traj["intent"]]
    assert not (no_intent["state"] == State.CROSS).any()
    assert abs(dec["curb_distance_m"].mean() - (cfg.road.near_curb_y - cfg.road.sidewalk_y)) < 0.05


def test_accepting_pedestrian_crosses_at_once(cfg):
    rng = streams(3, 0)
    ped = TruePedestrian(cfg, Traits(speed=1.2, intent=True, wait_x=0.0), rng.motion, rng.decision)
    ped.x = -1.0
    # one AV just passed (rear below x), the next 200 m away: a 13 s gap is accepted almost surely
    ids = np.array([0, 1])
    assert ped.step(0.0, ids, np.array([0.0, 200.0]), np.array([15.0, 15.0])) is None  # no gap start yet
    d = ped.step(0.1, ids, np.array([-4.0, 198.5]), np.array([15.0, 15.0]))
    assert d is not None and d.accepted and ped.state == State.CROSS
    assert ped.accepted_gap > 12 and d.p_true > 0.99


def test_no_intent_never_decides(cfg):
    rng = streams(3, 1)
    ped = TruePedestrian(cfg, Traits(speed=1.2, intent=False, wait_x=0.0), rng.motion, rng.decision)
    ped.x = -1.0
    ids = np.array([0, 1])
    ped.step(0.0, ids, np.array([0.0, 200.0]), np.array([15.0, 15.0]))
    assert ped.step(0.1, ids, np.array([-4.0, 198.5]), np.array([15.0, 15.0])) is None
    assert ped.state == State.APPROACH


def _wait_for_gap(cfg, seed: int, gap_behind_m: float, anticipation: float):
    """A standing pedestrian at x = 0 (spot at the curb's side), one AV passing 3 s from now and
    one ``gap_behind_m`` behind it; steps until the gap starts. Returns (decision, lateral moves
    before the gap started)."""
    rng = streams(seed, 0)
    traits = Traits(speed=1.2, intent=True, wait_x=-0.5, start=(0.0, cfg.road.near_curb_y - 1.0), stand_y=cfg.road.near_curb_y - 1.0)
    ped = TruePedestrian(cfg, traits, rng.motion, rng.decision, wait_sway=0.0, anticipation=anticipation)
    ids, v = np.array([0, 1]), 15.0
    x = np.array([3.0 * v - cfg.vehicle.length / 2, 3.0 * v - cfg.vehicle.length / 2 + gap_behind_m])
    y0, t = ped.y, 0.0
    for _ in range(60):
        before = ped.y
        d = ped.step(t, ids, x, np.array([v, v]))
        if d is not None:
            return d, before - y0
        x, t = x - v * cfg.dt, t + cfg.dt
    raise AssertionError("no gap started")


def test_anticipating_pedestrians_step_off_before_an_accepted_gap(cfg):
    # a 12 s gap behind the passing AV is accepted; with anticipation the pedestrian has already
    # stepped toward the road when it starts, and the recorded features (of that instant) show it
    d0, moved0 = _wait_for_gap(cfg, 3, 180.0, anticipation=0.0)
    d1, moved1 = _wait_for_gap(cfg, 3, 180.0, anticipation=1.0)
    assert d0.accepted and d1.accepted
    assert abs(moved0) < 0.05 and d0.features[4] < 0.1  # Assumption 3: nobody moves before the gap starts
    assert moved1 > 0.1 and d1.features[4] > 0.1 and d1.features[2] < d0.features[2] - 0.1
    assert abs(d1.features[0] - d0.features[0]) < 0.2  # the gap judged ahead is the gap that starts


def test_anticipating_pedestrians_stand_still_before_a_rejected_gap(cfg):
    d, moved = _wait_for_gap(cfg, 3, 10.0, anticipation=1.0)  # under 1 s: rejected
    assert not d.accepted and abs(moved) < 0.05 and d.features[4] < 0.1


def test_walk_drift_never_carries_a_walker_off_either_sidewalk():
    # pedestrian.walk_drift_sd: a strong drift, walkers on the near sidewalk (approaching, no intent)
    # and on the far one (walking away): their bodies stay off the road
    base = Config()
    cfg = dataclasses.replace(base, pedestrian=dataclasses.replace(base.pedestrian, walk_drift_sd=0.6, walk_drift_tau=4.0))
    half, near, far = cfg.pedestrian.body_size / 2, cfg.road.near_curb_y, cfg.road.far_curb_y
    for seed in range(20):
        rng = streams(seed, 0)
        ped = TruePedestrian(cfg, Traits(speed=1.3, intent=False, wait_x=0.0), rng.motion, rng.decision)
        away = TruePedestrian(cfg, Traits(speed=1.3, intent=True, wait_x=0.0), rng.motion, rng.decision)
        away.state, away.y = State.WALK_AWAY, cfg.road.far_sidewalk_y
        ys, ys_far = [], []
        for k in range(300):
            ped.step(k * cfg.dt, np.array([], dtype=np.int64), np.array([]), np.array([]))
            away.step(k * cfg.dt, np.array([], dtype=np.int64), np.array([]), np.array([]))
            ys.append(ped.y)
            ys_far.append(away.y)
        assert max(ys) <= near - half + 0.05 and min(ys_far) >= far + half - 0.05, seed
        assert np.std(np.diff(ys)) > 0.02  # they do drift
