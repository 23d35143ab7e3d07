"""Property tests over random states and obstacles (hypothesis)."""

import os

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from bmpc.config import Config, load_config
from bmpc.control import BMPC, BaselineFSM, EgoState
from bmpc.control.collision import side_bounds, windows, with_clearance, yield_only
from bmpc.control.handbuilt import HandBuiltQP
from bmpc.control.types import STATUSES
from tests.control_scenarios import crossing_rect
from tests.test_bmpc import check_plan

CFG = Config()
CTRL = BMPC(CFG)
HB = HandBuiltQP(CFG)

egos = st.builds(
    EgoState,
    st.floats(-20, 150),
    st.floats(0, 25),
    st.floats(-10, 10),
)
rects = st.builds(
    lambda x, y, vy, half: crossing_rect(CFG, x, y, vy, half),
    st.floats(-5, 40),
    st.floats(-8, 0),
    st.floats(0, 2),
    st.floats(0.2, 1.5),
)
# `make test` runs a small profile; `make test-long` (BMPC_HYPOTHESIS=long) at least 10,000 examples per property.
LONG = os.environ.get("BMPC_HYPOTHESIS") == "long"
SETTINGS = settings(max_examples=10_000 if LONG else 60, deadline=None, suppress_health_check=list(HealthCheck))


def lp_feasible(ego: EgoState, obs: list[np.ndarray], margin: float) -> bool:
    """Is some side combination feasible within the hard bounds, with ``margin`` on every inequality?"""
    import itertools

    wins = windows(CFG, obs)
    m_eq = HB.n_eq
    A = sp.csr_matrix(HB.A)
    for sides in itertools.product(("yield", "pass"), repeat=len(wins)):
        lo, hi = side_bounds(CFG, obs, wins, sides, CFG.mpc.inactive_bound)
        _, low, up, _ = HB.vectors(CTRL.qp_input(ego, lo, hi, CTRL.lead_bounds(None), True))
        G = A[m_eq:]
        res = linprog(
            np.zeros(HB.nz),
            A_ub=sp.vstack([G, -G]),
            b_ub=np.r_[up[m_eq:] - margin, -(low[m_eq:] + margin)],
            A_eq=A[:m_eq],
            b_eq=low[:m_eq],
            bounds=(None, None),
            method="highs",
        )
        if res.status == 0:
            return True
    return False


@SETTINGS
@given(ego=egos, obs=st.lists(rects, max_size=2))
def test_valid_input_never_raises_and_status_is_documented(ego, obs):
    plan = CTRL.plan(ego, obs)
    assert plan.status in STATUSES[:3]
    assert len(plan.sides) == len(obs)
    check_plan(CFG, ego, plan, obs)


@SETTINGS
@given(ego=egos, obs=st.lists(rects, min_size=1, max_size=1))
def test_falls_back_exactly_when_nothing_is_feasible(ego, obs):
    plan = CTRL.plan(ego, obs)
    if lp_feasible(ego, obs, 1e-3):
        assert plan.status != "fallback"
    if not lp_feasible(ego, obs, 0.0):
        assert plan.status == "fallback"


@settings(max_examples=10_000 if LONG else 40, deadline=None)
@given(ego=egos, ped=st.tuples(st.floats(-5, 40), st.floats(-6, 3), st.floats(-1, 1), st.floats(-1, 2)))
def test_baseline_valid_input(ego, ped):
    plan = BaselineFSM(CFG).plan(ego, pedestrians=[ped])
    assert plan.status == "rule" and np.isnan(plan.cost)
    assert plan.accel == plan.a[0] and ego.v + CFG.dt * plan.accel >= 0


N = CFG.horizon_steps
GOOD = crossing_rect(CFG, 0.0, -4.0, 1.2)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"obstacles": [np.zeros((N - 1, 4))]}, "shape"),
        ({"obstacles": [np.where(np.arange(N * 4).reshape(N, 4) == 7, np.nan, GOOD)]}, "NaN"),
        ({"obstacles": [GOOD[:, [1, 0, 2, 3]]]}, "inverted"),
        ({"leader": np.zeros(N + 1)}, "leader"),
        ({"leader": np.full(N, np.inf)}, "leader"),
        ({"pedestrians": [(0.0, 1.0, 2.0)]}, "pedestrian"),
    ],
)
@pytest.mark.parametrize("controller", [CTRL, BaselineFSM(CFG)], ids=["bmpc", "baseline"])
def test_invalid_input_raises_value_error(controller, kwargs, message):
    with pytest.raises(ValueError, match=message):
        controller.plan(EgoState(30.0, 10.0, 0.0), **kwargs)


@pytest.mark.parametrize("controller", [CTRL, BaselineFSM(CFG)], ids=["bmpc", "baseline"])
def test_negative_speed(controller):
    with pytest.raises(ValueError, match=r"ego\.v"):
        controller.plan(EgoState(30.0, -0.01, 0.0))
    assert controller.plan(EgoState(30.0, -1e-7, 0.0)).v[0] == 0.0


# -- the safety options beyond the paper -------------------------------------------------------

CFG_ROW = load_config(None, {"mpc.crosswalk_right_of_way": True})
CTRL_ROW = BMPC(CFG_ROW)
CFG_MARGIN = load_config(None, {"mpc.pass_margin_s": 1.0})
CTRL_MARGIN = BMPC(CFG_MARGIN)
REACH = CFG.vehicle.length / 2 + CFG.vehicle.dx_uncertainty
on_crosswalk = st.builds(
    lambda x, y, vy, half: crossing_rect(CFG, x, y, vy, half),
    st.floats(-2.5, 2.5),
    st.floats(-6, -1),
    st.floats(0, 2),
    st.floats(0.2, 1.0),
)


@SETTINGS
@given(ego=egos, obs=st.lists(st.one_of(on_crosswalk, rects), min_size=1, max_size=2))
def test_right_of_way_never_passes_in_front_of_a_pedestrian_on_the_crosswalk(ego, obs):
    """With mpc.crosswalk_right_of_way, every active row of a rectangle on the crosswalk (grown by
    the clearance) has the AV behind it: no plan passes in front; with nothing feasible it brakes."""
    plan = CTRL_ROW.plan(ego, obs)
    if plan.status == "fallback":
        assert plan.accel <= max(ego.a, 0.0) + 1e-9 and "pass" not in plan.sides
        return
    check_plan(CFG_ROW, ego, plan, with_clearance(CFG_ROW, obs, [True] * len(obs)))
    grown = with_clearance(CFG_ROW, obs, [True] * len(obs))
    for w in windows(CFG_ROW, grown):
        if yield_only(CFG_ROW, grown, w, [True] * len(obs), ego.x):
            for i, rows in w.parts:
                assert (plan.x[rows + 1] - REACH >= grown[i][rows, 1] - 1e-5).all()
                assert plan.sides[i] == "yield"


@SETTINGS
@given(ego=egos, obs=st.lists(rects, min_size=1, max_size=2))
def test_a_pass_clears_the_rectangle_by_the_margin(ego, obs):
    """With mpc.pass_margin_s, a window that is passed is clear from that long before it starts."""
    plan = CTRL_MARGIN.plan(ego, obs)
    if plan.status == "fallback":
        return
    m = round(CFG_MARGIN.mpc.pass_margin_s / CFG_MARGIN.dt)
    for w in windows(CFG_MARGIN, obs):
        ((i, rows),) = w.parts
        if plan.x[rows[0] + 1] + REACH <= obs[i][rows[0], 0] + 1e-5:  # this window is passed
            early = np.arange(max(rows[0] - m, 0), rows[0])
            assert (plan.x[early + 1] + REACH <= obs[i][early, 0] + 1e-5).all()


def test_on_course_flags_limit_the_options_to_the_present_course():
    """A crossing mode at a gap the AV itself opens (not on course) may still be passed, and without a margin."""
    ego = EgoState(25.0, 15.0, 0.0)
    rect = crossing_rect(CFG, 0.0, -6.5, 1.2, 0.3)
    assert CTRL.plan(ego, [rect]).sides == ("pass",)
    assert CTRL_ROW.plan(ego, [rect]).sides == ("yield",)
    assert CTRL_ROW.plan(ego, [rect], on_course=[False]).sides == ("pass",)
    wide = BMPC(load_config(None, {"mpc.pass_margin_s": 1.5}))
    assert wide.plan(ego, [rect]).sides == ("yield",)
    assert wide.plan(ego, [rect], on_course=[False]).sides == ("pass",)
    with pytest.raises(ValueError, match="one flag per obstacle"):
        CTRL_ROW.plan(ego, [rect], on_course=[True, False])
    mi = BMPC(CFG_ROW, mode="mixed-integer")
    for flags in ([True], [False]):
        a, b = CTRL_ROW.plan(ego, [rect], on_course=flags), mi.plan(ego, [rect], on_course=flags)
        assert a.sides == b.sides and abs(a.cost - b.cost) <= 1e-3 * max(1.0, abs(a.cost))


def _rollout_by_steps(cfg: Config, ego: EgoState, accels: np.ndarray):
    """The rollout's definition, one Euler step at a time, in plain Python (``no_reverse`` too: the
    compiled kernel's own source, run by the interpreter)."""
    from bmpc.control.types import _no_reverse

    no_reverse = _no_reverse.py_func

    n, dt = cfg.horizon_steps, cfg.dt
    x, v, a = np.empty(n + 1), np.empty(n + 1), np.array(accels, dtype=float)
    x[0], v[0] = ego.x, ego.v
    for k in range(n):
        a[k] = no_reverse(v[k], a[k], dt)
        x[k + 1] = x[k] - dt * v[k]
        v[k + 1] = max(v[k] + dt * a[k], 0.0)
    return x, v, a


@SETTINGS
@given(ego=egos, accel=st.floats(-10, 4), noise=st.lists(st.floats(-3, 3), min_size=CFG.horizon_steps, max_size=CFG.horizon_steps))
def test_compiled_rollout_is_the_step_by_step_one_bit_for_bit(ego, accel, noise):
    from bmpc.control.types import rollout

    ego = EgoState(ego.x, ego.v, ego.a)
    for accels in (np.full(CFG.horizon_steps, accel), accel + np.asarray(noise)):  # the baseline's constant one, and any
        for got, want in zip(rollout(CFG, ego, accels), _rollout_by_steps(CFG, ego, accels), strict=True):
            assert np.array_equal(got, want)
