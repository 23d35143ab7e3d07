import dataclasses

import numpy as np
import pytest

from bmpc.pedestrian.evaluate import evaluate_sessions, summarize
from bmpc.pedestrian.predictor import Predictor
from bmpc.pedestrian.states import State
from bmpc.pedestrian.synth import synthesize


@pytest.fixture(scope="module")
def summary(cfg, model):
    traj, _ = synthesize(cfg, 200, 1007, conditions="table2")  # held out: training uses seed 7
    per, _ = evaluate_sessions(cfg, model, traj.to_pandas(), np.random.default_rng(1007))
    return summarize(per).set_index("horizon_s")


def test_coverage_at_one_second(summary):
    assert summary.loc[1.0, "coverage_hybrid"] >= 0.95
    assert summary.loc[1.0, "pedestrians"] == 200


@pytest.mark.parametrize("h", [3.0, 5.0])
def test_not_worse_than_constant_velocity(summary, h):
    assert summary.loc[h, "diff_hi_m"] <= 0.1
    # better on pedestrians who wait and then cross
    assert summary.loc[h, "diff_wtc_hi_m"] < 0
    assert summary.loc[h, "n_wait_then_cross"] >= 30


def _waiting_predictor(cfg, model):
    pred = Predictor(cfg, model)
    z = np.array([0.0, cfg.road.sidewalk_y])
    ids = np.array([0, 1])
    out = None
    for k in range(40):  # stands still at the crosswalk with two AVs approaching
        t = k * cfg.dt
        out = pred.update(t, z, ids, np.array([30.0, 80.0]) - 15.0 * t, np.array([15.0, 15.0]))
    return pred, out


def test_modes_shapes_and_probabilities(cfg, model):
    _, p = _waiting_predictor(cfg, model)
    assert p.state == State.WAIT
    n = cfg.horizon_steps
    assert abs(sum(m.probability for m in p.modes) - 1.0) < 1e-9
    assert p.modes[0].name == "keep"
    assert any(m.name.startswith("cross-gap") for m in p.modes)  # the first AV passes within 5 s
    for m in p.modes:
        assert m.rects.shape == (n, 4) and m.mean.shape == (n, 2) and m.cov.shape == (n, 2, 2)
        # the rectangles are the mean +- k sigma + half the body of the covariance's diagonal
        np.testing.assert_array_equal(m.cov[:, [0, 1], [0, 1]], m.var)
        np.testing.assert_array_equal(m.cov[:, 0, 1], np.full(n, m.cov_xy))
        pad = cfg.predictor.k_sigma * np.sqrt(m.var) + cfg.pedestrian.body_size / 2
        np.testing.assert_array_equal(
            m.rects,
            np.column_stack([m.mean[:, 0] - pad[:, 0], m.mean[:, 0] + pad[:, 0], m.mean[:, 1] - pad[:, 1], m.mean[:, 1] + pad[:, 1]]),
        )
        assert (m.rects[:, 0] <= m.rects[:, 1]).all() and (m.rects[:, 2] <= m.rects[:, 3]).all()
    assert 0.0 <= p.p_cross <= 1.0
    assert abs(p.p_cross - (1 - p.modes[0].probability)) < 1e-9
    assert len(p.retained(cfg.predictor)) >= 1
    # the keep mode stands still: row k is t + (k+1) dt, centred on the pedestrian
    np.testing.assert_allclose(p.modes[0].mean[:, 0], 0.0, atol=0.05)


def test_cross_branch_starts_when_the_av_passes(cfg, model):
    _, p = _waiting_predictor(cfg, model)
    cross = next(m for m in p.modes if m.name.startswith("cross-gap"))
    first = int(np.argmax(cross.states == State.CROSS))
    # AV 0 is at 30 - 15*3.9 = -28.5 m: it has passed. AV 1 at 21.5 m passes x = 0 when its rear
    # (x + L/2) is below 0: after (21.5 + 2.25) / 15 = 1.58 s, at row 15 (t + 1.6 s). The gap starts
    # there, and the first step of the crossing is the next row.
    assert first == 16
    assert cross.mean[first - 1, 1] == pytest.approx(cfg.road.sidewalk_y, abs=0.05)
    assert cross.mean[first, 1] - cross.mean[first - 1, 1] == pytest.approx(0.1 * cfg.pedestrian.speed_min, rel=0.6)


def test_gap_probability_is_held_then_dropped_after_commit_time(cfg, model):
    pred = Predictor(cfg, model)
    z = np.array([0.0, cfg.road.sidewalk_y])
    ids = np.array([0, 1])
    xs = np.array([10.0, 120.0])
    probs = []
    for k in range(40):
        t = k * cfg.dt
        p = pred.update(t, z, ids, xs - 15.0 * t, np.array([15.0, 15.0]))
        probs.append((p.gap_started, p.gap_p, any(m.name == "cross-now" for m in p.modes)))
    start = next(i for i, (s, _, _) in enumerate(probs) if s)
    held = {round(gp, 12) for _, gp, _ in probs[start:]}
    assert len(held) == 1  # evaluated once, kept for the gap
    n_commit = round(cfg.predictor.commit_time / cfg.dt)
    assert probs[start][2] and probs[start + n_commit][2]
    assert not probs[start + n_commit + 1][2]


@pytest.mark.parametrize("shipped", [False, True])
def test_the_shared_gain_table_filters_as_filterpy_does(cfg, shipped, monkeypatch):
    """The covariances and gains are computed once per configuration; every track's state and
    covariance equal those of its own filterpy KalmanFilter, step for step, bit for bit, past the
    table's fixed point too. ``shipped``: the table as a simulation's worker has it, made from the
    arrays another process sent (``gain_table``, ``install_gains``)."""
    from filterpy.kalman import KalmanFilter

    from bmpc.pedestrian import predictor
    from bmpc.pedestrian.predictor import Tracker

    if shipped:
        data = predictor.gain_table(cfg)
        monkeypatch.setattr(predictor, "_TABLES", {})  # this test's own tables: the others keep theirs
        predictor.install_gains(data)
        (table,) = predictor._TABLES.values()
        assert table.fixed and len(table.K) < 260 and not hasattr(table, "_kf")  # no filterpy behind it
    p, dt = cfg.predictor, cfg.dt
    rng = np.random.default_rng(3)
    for length in (1, 7, 260):  # the second and third tracks reuse and then extend the table
        zs = np.cumsum(rng.normal(0.0, 0.12, (length, 2)), axis=0) + np.array([-6.0, cfg.road.sidewalk_y])
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
        kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], dtype=float)
        kf.R = np.eye(2) * p.measurement_sd**2
        g = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])
        kf.Q = g @ g.T * p.process_accel_sd**2
        kf.P = np.diag([p.measurement_sd**2, p.measurement_sd**2, 0.25, 0.25])
        tracker = Tracker(cfg)
        for j, z in enumerate(zs):
            if j == 0:
                kf.x = np.array([z[0], z[1], p.default_speed, 0.0])
            else:
                kf.predict()
                kf.update(z)
            pos, vel = tracker.update(z)
            np.testing.assert_array_equal(np.r_[pos, vel], kf.x)
            np.testing.assert_array_equal(tracker.P, kf.P)
        assert not tracker.P.flags.writeable  # shared by every track


def test_a_gain_table_short_of_its_fixed_point_stays_home_and_grows_with_filterpy(cfg, monkeypatch):
    """Only a table at its fixed point travels; one whose search stopped short grows as tracks do
    (filterpy's predict and update), to the same values as a longer search gives. Arrays of the
    wrong shapes are refused."""
    from bmpc.pedestrian import predictor

    full = predictor.gain_table(cfg)
    assert full is not None and full["P"].shape[0] > 20
    monkeypatch.setattr(predictor, "FIXED_POINT_SEARCH", 10)
    monkeypatch.setattr(predictor, "_TABLES", {})
    assert predictor.gain_table(cfg) is None
    (short,) = predictor._TABLES.values()
    assert not short.fixed and len(short.K) == 11
    n = full["P"].shape[0]
    np.testing.assert_array_equal(short.gain(n - 1), full["K"][-1])
    np.testing.assert_array_equal(short.covariance(n + 50), full["P"][-1])
    assert short.fixed
    with pytest.raises(ValueError, match="wrong shapes"):
        predictor.install_gains(full | {"K": full["K"][:-1]})
    with pytest.raises(ValueError, match="short of its fixed point"):
        predictor._Gains(*short.key).to_arrays()  # searched for 10 observations again


@pytest.mark.parametrize("growth", ["along", "isotropic", "drift"])
@pytest.mark.parametrize("velocity_growth", [False, True])
def test_mode_covariance_grows_per_state_with_each_tracks_own_filter_covariance(cfg, model, growth, velocity_growth):
    """cov_k = P_pos + t_k^2 diag(sx^2, sy^2) by the state at row k; the growth table shared by
    every predictor of a configuration (``_mode_cov``'s cache) must not carry one track's P over."""
    p = dataclasses.replace(cfg.predictor, rectangle_growth=growth, velocity_growth=velocity_growth)
    c = dataclasses.replace(cfg, predictor=p)
    n = c.horizon_steps
    states = np.array([int(State.APPROACH)] * 10 + [int(State.WAIT)] * 15 + [int(State.CROSS)] * 15 + [int(State.WALK_AWAY)] * (n - 40))
    t2 = (np.arange(1, n + 1) * c.dt) ** 2
    young, old = Predictor(c, model), Predictor(c, model)
    for pred, steps in ((young, 2), (old, 30)):
        for k in range(steps):
            pred.update(k * c.dt, np.array([-10.0 + 1.2 * k * c.dt, c.road.sidewalk_y]), np.array([0]), np.array([60.0]), np.array([15.0]))
    covs = [young._mode_cov(states), old._mode_cov(states)]  # the second from the table the first filled
    assert not np.array_equal(young._tracker.P, old._tracker.P)
    along, wait = p.speed_sd_along, p.speed_sd_wait
    across = {"along": p.speed_sd_cross, "isotropic": along, "drift": p.drift_sd}[growth]
    cross_x = along if growth == "isotropic" else p.speed_sd_cross
    for pred, cov in zip((young, old), covs, strict=True):
        P = pred._tracker.P
        sx = np.select([states == int(State.WAIT), states == int(State.CROSS)], [wait, cross_x], along)
        sy = np.select([states == int(State.WAIT), states == int(State.CROSS)], [wait, along], across)
        if velocity_growth:
            sx = np.sqrt(sx**2 + np.where((states == int(State.APPROACH)) | (states == int(State.WALK_AWAY)), P[2, 2], 0.0))
            sy = np.sqrt(sy**2 + np.where(states == int(State.CROSS), P[3, 3], 0.0))
        np.testing.assert_allclose(cov[:, 0, 0], P[0, 0] + t2 * sx**2, rtol=1e-14, atol=0)
        np.testing.assert_allclose(cov[:, 1, 1], P[1, 1] + t2 * sy**2, rtol=1e-14, atol=0)
        np.testing.assert_array_equal(cov[:, 0, 1], np.full(n, P[0, 1]))
