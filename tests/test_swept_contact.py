"""Collisions between steps: contact and distance are judged over the step (both bodies moving
linearly), so no dt lets the AV jump through a pedestrian."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bmpc.config import Config
from bmpc.scenario.spec import load_library, runs
from bmpc.sim.scenarios import run_one
from bmpc.vehicle import footprint_distance, footprints_overlap, stepwise_distance, swept_distance, swept_overlap

CFG = Config()
Y = CFG.road.lane_center_y


@settings(max_examples=300, deadline=None)
@given(
    dt=st.floats(0.01, 1.0),
    v=st.floats(0.5, CFG.vehicle.v_max),
    phase=st.floats(0.0, 1.0),
    ped_vy=st.floats(-2.0, 2.0),
)
def test_an_av_crossing_a_pedestrians_path_always_touches_them(dt, v, phase, ped_vy):
    """The AV's front passes x = 0 during the step; the pedestrian is in the lane at that moment."""
    x0 = CFG.vehicle.length / 2 + phase * v * dt  # the front reaches the pedestrian's x within the step
    x1 = x0 - v * dt
    p0 = (0.0, Y - ped_vy * dt * phase)  # in the lane centre at the moment the front is at x = 0
    p1 = (0.0, p0[1] + ped_vy * dt)
    assert swept_overlap(CFG, x0, x1, p0, p1)
    assert swept_distance(CFG, x0, x1, p0, p1) == 0.0


@settings(max_examples=300, deadline=None)
@given(x0=st.floats(-30, 30), x1=st.floats(-30, 30), px0=st.floats(-3, 3), px1=st.floats(-3, 3), py0=st.floats(-6, 6), py1=st.floats(-6, 6))
def test_the_swept_distance_is_the_minimum_over_the_step(x0, x1, px0, px1, py0, py1):
    s = np.linspace(0.0, 1.0, 2001)
    dense = footprint_distance(CFG, x0 + s * (x1 - x0), px0 + s * (px1 - px0), py0 + s * (py1 - py0))
    swept = float(swept_distance(CFG, x0, x1, (px0, py0), (px1, py1)))
    assert swept <= dense.min() + 1e-9
    assert swept >= dense.min() - 0.02 * max(abs(x1 - x0), abs(py1 - py0), 1e-3)  # the dense grid's own error
    touched = bool(footprints_overlap(CFG, x0 + s * (x1 - x0), px0 + s * (px1 - px0), py0 + s * (py1 - py0)).any())
    assert bool(swept_overlap(CFG, x0, x1, (px0, py0), (px1, py1))) >= touched


# one step of an AV and a pedestrian: the AV's start and move, the pedestrian's ends
STEP = {
    "x0": st.floats(-30, 30),
    "dx": st.floats(-3, 3),
    "px0": st.floats(-3, 3),
    "px1": st.floats(-3, 3),
    "py0": st.floats(-6, 6),
    "py1": st.floats(-6, 6),
}
NUDGES = [0.0, 1e-12, -1e-12, 1e-4, -1e-4]  # about the edge of a band


@settings(max_examples=500, deadline=None)
@given(**STEP, nudge=st.sampled_from(NUDGES))
def test_the_shortcut_for_pairs_clearly_apart_agrees_with_the_intervals(x0, dx, px0, px1, py0, py1, nudge):
    """``swept_overlap``'s shortcut (every pair clear on one axis at both ends) never answers
    otherwise than the exact intervals, also with the pair placed at the bands' edges."""
    from bmpc.vehicle import _relative, _swept_intervals

    hx = CFG.vehicle.length / 2 + CFG.pedestrian.body_size / 2
    edge = x0 if nudge == 0.0 else px0 + hx + nudge  # the AV's rear at the edge of touching
    for a0 in (x0, edge):
        a1 = a0 + dx
        dx0, dy0 = _relative(CFG, a0, px0, py0)
        dx1, dy1 = _relative(CFG, a1, px1, py1)
        assert bool(swept_overlap(CFG, a0, a1, (px0, py0), (px1, py1))) == bool(_swept_intervals(CFG, dx0, dx1, dy0, dy1))
    many = swept_overlap(
        CFG,
        np.array([x0, 60.0]),
        np.array([x0 + dx, 59.0]),
        (np.array([px0, 0.0]), np.array([py0, 0.0])),
        (np.array([px1, 0.0]), np.array([py1, 0.0])),
    )
    assert bool(many[0]) == bool(swept_overlap(CFG, x0, x0 + dx, (px0, py0), (px1, py1))) and not many[1]


def test_stepwise_distance_links_each_avs_steps_only():
    dt = CFG.dt
    av = np.array([0, 0, 1, 1])
    t = np.array([0.0, dt, 0.0, dt])
    x = np.array([20.0, -20.0, 20.0, 19.0])  # AV 0 jumps through the pedestrian between its steps
    d = stepwise_distance(CFG, av, t, x, np.zeros(4), np.full(4, Y))
    assert d[1] == 0.0 and d[0] > 0 and d[3] > 10
    assert np.isclose(d[2], footprint_distance(CFG, 20.0, 0.0, Y))  # a first step: the instant's distance
    some = np.array([False, True, False, True])  # only some rows: the same numbers there, NaN elsewhere
    part = stepwise_distance(CFG, av, t, x, np.zeros(4), np.full(4, Y), rows=some)
    assert np.isnan(part[~some]).all() and (part[some] == d[some]).all()


def test_swept_distance_of_many_steps_is_each_steps_own():
    rng = np.random.default_rng(3)
    x0, x1 = rng.uniform(-10, 10, 50), rng.uniform(-10, 10, 50)
    p0, p1 = (rng.uniform(-3, 3, 50), rng.uniform(-2, 6, 50)), (rng.uniform(-3, 3, 50), rng.uniform(-2, 6, 50))
    many = swept_distance(CFG, x0, x1, p0, p1)
    one_by_one = [float(swept_distance(CFG, x0[i], x1[i], (p0[0][i], p0[1][i]), (p1[0][i], p1[1][i]))) for i in range(50)]
    assert many.shape == (50,) and (many == np.array(one_by_one)).all() and (many == 0).any() and (many > 0).any()


def test_a_coarse_step_does_not_hide_a_collision(model):
    """The issue's reproduction: the B-MPC hits the far-side runner of ncap-far-50@60 at the default
    dt; at dt = 1 s (20 m per step) it used to jump through them and pass."""
    (run,) = runs(load_library(CFG), ["ncap-far-50@60"])
    for dt in (0.1, 1.0):
        base = Config(dt=dt, horizon_steps=max(5, round(5.0 / dt)))
        _, log = run_one(base, model, run, "bmpc")
        assert log.count("collision") >= 1, f"dt = {dt}"


@settings(max_examples=500, deadline=None)
@given(**STEP, nudge=st.sampled_from([None, *NUDGES]))
def test_a_pedestrian_clear_of_the_lane_is_touched_by_no_av(x0, dx, px0, px1, py0, py1, nudge):
    """``lane_clear`` (the world's test before ``swept_overlap``): clear at both ends on one side means
    no AV anywhere touches them during the step; and it says so only that far from the band."""
    from bmpc.vehicle import clear_bands, lane_clear

    band = clear_bands(CFG)[1]
    if nudge is not None:  # the pedestrian's start at the edge of the clear band
        py0 = Y + np.copysign(band, py0 - Y) + nudge
    if lane_clear(CFG, py0, py1):
        assert not swept_overlap(CFG, x0, x0 + dx, (px0, py0), (px1, py1))
        assert min(abs(py0 - Y), abs(py1 - Y)) > band
    else:
        assert min(abs(py0 - Y), abs(py1 - Y)) <= band or (py0 > Y) != (py1 > Y)
