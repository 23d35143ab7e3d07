"""The AV stream of Table II: spawn gaps of 1-8 s, t_min as the headway between AVs, a spawn held only
while the new AV could not keep that headway by braking comfortably."""

import itertools

import numpy as np
import pytest

from bmpc.config import load_config
from bmpc.seeding import streams
from bmpc.traffic import STUDY_ARRIVAL_GAP, StudyTraffic, TrafficStream, can_follow, required_spacing


def _min_slack(cfg, spacing: float, v_f: float, v_l: float, dt: float = 1e-3) -> float:
    """Follow the proof: the follower brakes at -a_min_comf until it has the leader's speed; the
    lowest headway slack seen (spacing - L - s_0 - h v_f)."""
    b, lowest = -cfg.vehicle.a_min_comf, np.inf
    while True:
        lowest = min(lowest, spacing - required_spacing(cfg, v_f))
        if v_f <= v_l:
            return lowest
        spacing -= dt * (v_f - v_l)
        v_f = max(v_f - b * dt, v_l)


@pytest.mark.parametrize("gain", [0.0, 1.0, 12.0])
def test_can_follow_is_exact(cfg, gain):
    """At the spacing the closed form asks for, braking keeps the headway (to the integration error);
    a little less and it cannot: the rule is neither loose nor too strict."""
    h, b = cfg.traffic.min_time_gap, -cfg.vehicle.a_min_comf
    v_l = 5.0
    v_f = v_l + gain * h * b / 10  # closing speeds below and above h b
    excess = max(v_f - v_l - h * b, 0.0)
    spacing = required_spacing(cfg, v_f) + excess**2 / (2 * b)
    assert can_follow(cfg, spacing, v_f, v_l)
    assert _min_slack(cfg, spacing, v_f, v_l) >= -0.05
    assert not can_follow(cfg, spacing - 0.1, v_f, v_l)
    if excess > 0:
        assert _min_slack(cfg, spacing - 1.0, v_f, v_l) < 0


def _spawns(cfg, seed: int, steps: int = 1200):
    """Roll the stream at constant speeds: (spawn times, AVs on the road at t = 0, drawn gaps)."""
    rng = streams(seed, 0)
    stream = TrafficStream(cfg, rng.traffic)
    avs = [[s.x, s.v] for s in stream.initial()]
    initial = [tuple(a) for a in avs]
    times = []
    for k in range(steps):
        t = round((k + 1) * cfg.dt, 10)
        for a in avs:
            a[0] -= cfg.dt * a[1]
        new = stream.poll(t, tuple(avs[-1]) if avs else None)
        if new is not None:
            avs.append([new.x, new.v])
            times.append(t)
    return np.array(times), initial


def test_initial_road_keeps_the_headway(cfg):
    pairs = 0
    for seed in range(50):
        _, initial = _spawns(cfg, seed, steps=0)
        pairs += len(initial) - 1
        for (x_l, _), (x_f, v_f) in itertools.pairwise(initial):
            assert x_f - x_l >= required_spacing(cfg, v_f) - 1e-6
    assert pairs >= 30


def test_spawn_gaps_are_not_clamped_but_held(cfg):
    """Headway role: intervals below t_min occur only as the hold allows (a short drawn gap behind a
    slower or equal AV is held to about (L + s_0 + h v) / v); spawn-clamp: none below t_min."""
    clamp = load_config(None, {"traffic.t_min_role": "spawn-clamp"})
    headway_intervals, clamp_intervals = [], []
    for seed in range(40):
        headway_intervals += list(np.diff(_spawns(cfg, seed)[0]))
        clamp_intervals += list(np.diff(_spawns(clamp, seed)[0]))
    headway_intervals, clamp_intervals = np.array(headway_intervals), np.array(clamp_intervals)
    assert clamp_intervals.min() >= clamp.traffic.min_time_gap - 1e-9
    # the hold: at least the time the headway of the slowest follower needs behind the fastest leader
    veh, tr = cfg.vehicle, cfg.traffic
    floor = (veh.length + veh.standstill_gap + tr.min_time_gap * tr.spawn_speed_min) / tr.spawn_speed_max
    assert floor - cfg.dt <= headway_intervals.min() < tr.min_time_gap + 0.5
    # and the drawn gaps above that are used as drawn: the spread reaches t_spawn's upper end
    assert headway_intervals.max() > 7.0


@pytest.mark.slow
def test_no_spawn_causes_a_fallback_or_an_overlap(cfg, model, tmp_path):
    """200 episodes (100 per controller): no B-MPC fallback and no overlap of two AVs' footprints."""
    from bmpc.analysis.frames import load_run
    from bmpc.pedestrian.gap_model import save_model
    from bmpc.sim.runner import simulate

    save_model(model, tmp_path / "m.skops")
    stats = simulate(cfg, tmp_path / "m.skops", tmp_path / "run", 100, seed=11, workers=2)
    assert stats.done == 200
    frame = load_run(tmp_path / "run").interactions
    assert len(frame) == 200
    assert frame["fallbacks"].sum() == 0
    assert frame["av_overlaps"].sum() == 0
    assert frame["avs_passing"].sum() >= 200  # traffic did flow past the pedestrians


def _study_gaps(cfg, seed: int, arrival: float, until: float) -> np.ndarray:
    """(start, length) at x = 0 of the gaps of one study session's traffic up to ``until`` s."""
    tr = StudyTraffic(cfg, np.random.default_rng(seed), arrival=arrival)
    spawns = [(0.0, s) for s in tr.initial()]
    t = 0.0
    while t < until:
        t += cfg.dt
        s = tr.poll(t, None)
        if s is not None:
            spawns.append((t, s))
    half = cfg.vehicle.length / 2
    rear = np.array([t0 + (s.x + half) / s.v for t0, s in spawns])  # the rear passes x = 0
    front = np.array([t0 + (s.x - half) / s.v for t0, s in spawns])  # the front reaches x = 0
    return np.column_stack([rear[:-1], front[1:] - rear[:-1]])


def test_study_traffic_offers_the_long_lead_gap_before_the_pedestrian_arrives():
    cfg = load_config()
    sy = cfg.synth
    arrival = 15.0
    firsts = np.array([_study_gaps(cfg, seed, arrival, arrival + 10)[0] for seed in range(200)])  # each session's first gap
    firsts[:, 0] -= arrival
    lead = (firsts[:, 0] >= sy.lead_gap_from - 0.05) & (firsts[:, 0] <= sy.lead_gap_to + 0.05) & (firsts[:, 1] >= 3.95)
    assert abs(lead.mean() - sy.lead_gap_share) < 0.1  # that share opens with a long gap while they approach
    assert firsts[lead, 1].max() <= 6.05


def test_study_traffic_offers_a_moderate_gap_soon_after_the_arrival_in_a_share_of_sessions():
    arrival = 15.0
    for share in (0.0, 0.5):
        cfg = load_config(None, {"synth.arrival_gap_share": share, "synth.lead_gap_share": 0.0})
        sy = cfg.synth
        hits = []
        for seed in range(200):
            gaps = _study_gaps(cfg, seed, arrival, arrival + sy.arrival_gap_to + 10)
            window = gaps[(gaps[:, 0] >= arrival + sy.arrival_gap_from - 1e-6) & (gaps[:, 0] <= arrival + sy.arrival_gap_to + 1e-6)]
            if len(window):  # a long gap may span the whole window: then it has no arrival gap
                hits.append(STUDY_ARRIVAL_GAP[0] - 1e-6 <= window[0, 1] <= STUDY_ARRIVAL_GAP[1] + 1e-6)
        assert len(hits) > 150
        # the regular draws rarely give 3.4-4.0 s (the study's 3-4 s bin less the arrival gaps it stands for)
        assert abs(np.mean(hits) - share) < 0.1, (share, np.mean(hits))
