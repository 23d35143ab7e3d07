"""Every origin is the paper's pedestrian mirrored (``bmpc.frame``): the ground truth, the predictor
and the baseline's crossing test give the mirror image of the near-side answer, one test per origin."""

import numpy as np
import pytest

from bmpc.control import BaselineFSM, EgoState
from bmpc.frame import Frame
from bmpc.pedestrian.behaviour import Traits, TruePedestrian
from bmpc.pedestrian.predictor import Predictor
from bmpc.pedestrian.states import State

ORIGINS = [("near", -1), ("far", 1), ("far", -1)]
NO_AVS = (np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0))


def _walk(cfg, frame, steps=200):
    """A ground-truth pedestrian with intent on an empty road (they cross at the first gap, none
    comes: they wait); returns world positions and states."""
    truth = TruePedestrian(cfg, Traits(1.2, True, -0.3), np.random.default_rng(3), np.random.default_rng(4), frame)
    out = []
    for k in range(steps):
        out.append((*truth.position, int(truth.state)))
        truth.step(k * cfg.dt, *NO_AVS)
    return np.array(out)


@pytest.mark.parametrize("side,direction", ORIGINS)
def test_ground_truth_is_mirrored(cfg, side, direction):
    fr = Frame.of(cfg, side, direction)
    near, other = _walk(cfg, Frame.of(cfg)), _walk(cfg, fr)
    assert np.allclose(other[:, 0], fr.x(near[:, 0])) and np.allclose(other[:, 1], fr.y(near[:, 1]))
    assert (other[:, 2] == near[:, 2]).all()
    start = other[0, :2]
    assert (start[0] < 0) == (direction == 1) and (start[1] > 0) == (side == "far")  # enters at that end, on that side


def test_far_side_pedestrians_have_both_lanes_to_clear(cfg):
    from bmpc.pedestrian.behaviour import critical_gap_mean

    f = np.array([5.0, 0.0, 0.5, 0.0, 1.25])
    assert float(critical_gap_mean(cfg, f, lanes=2) - critical_gap_mean(cfg, f)) == pytest.approx(
        cfg.road.lane_width / cfg.pedestrian.walk_speed_nominal
    )
    assert Frame.of(cfg, "far").lanes_to_clear(cfg) == 2 and Frame.of(cfg).lanes_to_clear(cfg) == 1


def _predict(cfg, model, zs, av_x=None):
    p = Predictor(cfg, model)
    out = []
    for k, z in enumerate(zs):
        ids, xs, vs = NO_AVS if av_x is None else (np.array([0]), np.array([av_x - 15.0 * k * cfg.dt]), np.array([15.0]))
        out.append(p.update(k * cfg.dt, z, ids, xs, vs))
    return p, out


@pytest.mark.parametrize("side,direction", ORIGINS)
def test_predictor_infers_the_frame_and_mirrors_its_prediction(cfg, model, side, direction):
    fr = Frame.of(cfg, side, direction)
    rng = np.random.default_rng(5)
    x = np.r_[np.linspace(-9, -0.3, 70), np.full(20, -0.3), np.full(40, -0.3)]
    y = np.r_[np.full(90, -4.0), -4.0 + 1.2 * 0.1 * np.arange(1, 41)]  # walk, wait, cross
    zs = np.stack([x, y], axis=1) + rng.normal(0, 0.03, size=(len(x), 2))
    av = 80.0 if side == "far" and direction == 1 else None  # an AV breaks only the x-mirror
    p0, near = _predict(cfg, model, zs, av)
    p1, other = _predict(cfg, model, fr.point(zs), av)
    assert p0.frame == Frame.of(cfg) and p1.frame == fr
    assert [q.state for q in other] == [q.state for q in near]
    assert State.CROSS in [q.state for q in other]
    for a, b in zip(near, other, strict=True):
        assert np.allclose(b.position, fr.point(a.position)) and np.allclose(b.velocity, fr.velocity(a.velocity))
        assert [m.name for m in b.modes] == [m.name for m in a.modes]
        assert np.allclose([m.probability for m in b.modes], [m.probability for m in a.modes])
        for ma, mb in zip(a.modes, b.modes, strict=True):
            assert np.allclose(mb.rects, fr.rects(ma.rects)) and np.allclose(mb.mean, fr.point(ma.mean))
    if av is not None:
        assert any(len(q.modes) > 1 for q in other)  # the AV's gap entered the prediction


@pytest.mark.parametrize("side,direction", [("near", 1), *ORIGINS])
def test_baseline_crossing_test_is_mirrored(cfg, side, direction):
    """In the pedestrian's own coordinates: standing on the sidewalk no, stepping out yes, in the AV
    lane yes (for a far-side pedestrian the AV lane is the second one), past the AV lane no."""
    fr = Frame.of(cfg, side, direction)
    fsm = BaselineFSM(cfg)
    ego = EgoState(40.0, 14.0)
    lo, hi = fr.lane_y(cfg)  # the AV lane, in the pedestrian's coordinates
    for y, vy, expected in ((-4.0, 0.0, False), (-4.0, 0.9, True), ((lo + hi) / 2, 1.2, True), (hi + 0.3, 1.2, False)):
        ped = (0.0, fr.y(y), 0.0, fr.vy(vy), fr.crossing_sign)
        assert fsm.in_crosswalk(ego, np.array(ped)) == expected, (y, vy)
