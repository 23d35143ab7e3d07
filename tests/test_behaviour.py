import numpy as np

from bmpc.pedestrian.behaviour import Traits, TruePedestrian, critical_gap_mean, p_accept_true
from bmpc.pedestrian.features import FEATURES
from bmpc.pedestrian.states import State
from bmpc.seeding import streams


def test_reference_critical_gap_is_feliciani(cfg):
    # walking at 1.25 m/s, 0.5 m from the curb, at the crosswalk centre, no wait: N(4.0, 2.5)
    f = np.array([4.0, 0.0, 0.5, 0.0, 1.25])
    assert abs(float(critical_gap_mean(cfg, f)) - 4.0) < 1e-9
    assert abs(cfg.pedestrian.critical_gap_sd**2 - 2.5) < 0.01
    assert abs(float(p_accept_true(cfg, f)) - 0.5) < 1e-9


def test_every_feature_moves_the_probability(cfg):
    base = np.array([4.0, 2.0, 0.5, 0.5, 0.6])
    p0 = float(p_accept_true(cfg, base))
    for i, name in enumerate(FEATURES):
        f = base.copy()
        f[i] += 1.0
        assert abs(float(p_accept_true(cfg, f)) - p0) > 0.02, name


def test_p_true_is_the_acceptance_frequency(cfg, dataset):
    dec = dataset[1].to_pandas()
    bins = np.digitize(dec["p_true"], [0.2, 0.4, 0.6, 0.8])
    for b in range(5):
        sel = dec[bins == b]
        n = len(sel)
        assert n > 100
        se = np.sqrt(sel["p_true"].mean() * (1 - sel["p_true"].mean()) / n)
        assert abs(sel["accepted"].mean() - sel["p_true"].mean()) < 4 * se + 0.01


def test_decisions_only_in_decision_zone_and_intent_share(cfg, dataset):
    traj, dec = (t.to_pandas() for t in dataset)
    assert len(dec) >= 3000
    rows = traj.merge(dec[["session", "t"]], on=["session", "t"])
    assert len(rows) == len(dec)
    assert rows["x"].between(cfg.road.decision_zone_start, cfg.road.decision_zone_end).all()
    intent = traj.groupby("session")["intent"].first()
    assert abs(intent.mean() - 0.8) < 0.03
    # pedestrians without intent never cross
    no_intent = traj[~traj["intent"]]
    assert not (no_intent["state"] == State.CROSS).any()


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
