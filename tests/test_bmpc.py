import itertools

import numpy as np
import pytest

from bmpc.config import Config
from bmpc.control import BMPC, EgoState
from bmpc.control.collision import active_rows, windows
from bmpc.control.handbuilt import HandBuiltQP, solve_piqp
from bmpc.control.model import CvxpyQP, Model
from tests.control_scenarios import crossing_rect, random_scenario


@pytest.fixture(scope="module")
def ctrl():
    return BMPC()


def check_plan(cfg: Config, ego: EgoState, plan, obstacles) -> None:
    """Dynamics, limits and clearance, checked on the returned arrays (not the solver status)."""
    n, dt, veh = cfg.horizon_steps, cfg.dt, cfg.vehicle
    tol = 1e-6
    assert plan.x.shape == (n + 1,) and plan.v.shape == (n + 1,) and plan.a.shape == (n,)
    assert plan.x[0] == ego.x and plan.v[0] == ego.v
    assert plan.accel == plan.a[0]
    assert ego.v + dt * plan.accel >= 0.0
    if plan.status not in ("optimal", "optimal-hard"):
        return
    hard = plan.status == "optimal-hard"
    a_lo, a_hi = (veh.a_min_hard, veh.a_max_hard) if hard else (veh.a_min_comf, veh.a_max_comf)
    j_lo, j_hi = (veh.j_min_hard, veh.j_max_hard) if hard else (veh.j_min_comf, veh.j_max_comf)
    np.testing.assert_allclose(plan.x[1:], plan.x[:-1] - dt * plan.v[:-1], atol=tol)
    np.testing.assert_allclose(plan.v[1:], plan.v[:-1] + dt * plan.a, atol=tol)
    assert (plan.v >= veh.v_min - tol).all() and (plan.v <= veh.v_max + tol).all()
    assert (plan.a >= a_lo - tol).all() and (plan.a <= a_hi + tol).all()
    jerk = np.diff(np.r_[ego.a, plan.a]) / dt
    assert (jerk >= j_lo - 1e-4).all() and (jerk <= j_hi + 1e-4).all()
    reach = veh.length / 2 + veh.dx_uncertainty
    for rect, side in zip(obstacles, plan.sides, strict=True):
        act = np.nonzero(active_rows(cfg, rect))[0]
        front, rear = plan.x[act + 1] - reach, plan.x[act + 1] + reach
        behind = front >= rect[act, 1] - tol
        beyond = rear <= rect[act, 0] + tol
        assert (behind | beyond).all(), f"plan overlaps obstacle ({side})"


def test_problem_is_dpp(ctrl):
    assert ctrl.model.problem.is_dpp()


def test_free_road_keeps_the_speed_limit(cfg):
    """Closed loop from x_spawn to the destination: within v_ref +- 0.5 from 3 s on."""
    ctrl = BMPC(cfg)
    for v0 in (14.0, 16.0):
        ego, t, speeds = EgoState(cfg.traffic.x_spawn, v0, 0.0), 0.0, []
        while ego.x - cfg.vehicle.length / 2 > cfg.road.destination_x:
            plan = ctrl.plan(ego)
            assert plan.status == "optimal" and plan.state == "free"
            if t >= 3.0:
                speeds.append(ego.v)
            ego = EgoState(ego.x - cfg.dt * ego.v, ego.v + cfg.dt * plan.accel, plan.accel)
            t += cfg.dt
        assert abs(np.array(speeds) - cfg.vehicle.v_ref).max() <= 0.5


def test_fast_path_equals_problem_solve(cfg, ctrl):
    """Every compiled variant of the fast path agrees with Problem.solve on the full problem."""
    from bmpc.control.collision import side_bounds

    ref = CvxpyQP(Model(cfg))
    rng = np.random.default_rng(11)
    ts = np.arange(1, cfg.horizon_steps + 1) * cfg.dt
    for i in range(24):
        ego, rect = random_scenario(cfg, rng)
        wins = windows(cfg, [rect]) if i % 3 else []
        leader = ego.x - 25.0 - 10.0 * ts if i % 2 else None
        for side in ("yield", "pass"):
            lo, hi = side_bounds(cfg, [rect], wins, (side,) * len(wins), cfg.mpc.inactive_bound)
            qp = ctrl.qp_input(ego, lo, hi, ctrl.lead_bounds(leader), bool(i % 4 == 0))
            a, b = ctrl.solve_qp(qp), ref.solve(qp)
            assert a.feasible == b.feasible
            if a.feasible:
                assert abs(a.cost - b.cost) <= 1e-6 * max(1.0, abs(b.cost))
                np.testing.assert_allclose(a.a, b.a, atol=1e-3)  # flat directions near a bound


def test_side_fixed_equals_handbuilt_piqp(cfg, ctrl):
    """>= 200 seeded single-obstacle scenarios: the optimum matches a hand-built QP solved by PIQP."""
    from bmpc.control.collision import side_bounds

    hb = HandBuiltQP(cfg)
    rng = np.random.default_rng(2024)
    compared = 0
    for _ in range(200):
        ego, rect = random_scenario(cfg, rng)
        plan = ctrl.plan(ego, [rect])
        check_plan(cfg, ego, plan, [rect])
        if plan.status == "fallback":
            continue
        wins = windows(cfg, [rect])
        best = np.inf
        for sides in [("yield",) * len(wins), ("pass",) * len(wins)] if wins else [()]:
            lo, hi = side_bounds(cfg, [rect], wins, sides, cfg.mpc.inactive_bound)
            ok, cost, _ = solve_piqp(hb, ctrl.qp_input(ego, lo, hi, ctrl.lead_bounds(None), plan.status == "optimal-hard"))
            if ok:
                best = min(best, cost)
        assert np.isfinite(best)
        assert abs(plan.cost - best) / abs(best) <= 1e-4
        compared += 1
    assert compared >= 150


@pytest.mark.parametrize("solver", ["daqp", "clarabel"])
def test_both_backends_match_the_handbuilt_piqp_optimum(solver):
    """The same 200 seeded scenarios, each backend against PIQP on the hand-built QP (every QP, both sides)."""
    from bmpc.config import load_config
    from bmpc.control.collision import side_bounds

    cfg = load_config(None, {"mpc.solver": solver})
    ctrl, hb = BMPC(cfg), HandBuiltQP(cfg)
    rng = np.random.default_rng(2025)
    compared = infeasible = 0
    for i in range(200):
        ego, rect = random_scenario(cfg, rng)
        wins = windows(cfg, [rect])
        for sides in [("yield",) * len(wins), ("pass",) * len(wins)] if wins else [()]:
            lo, hi = side_bounds(cfg, [rect], wins, sides, cfg.mpc.inactive_bound)
            qp = ctrl.qp_input(ego, lo, hi, ctrl.lead_bounds(None), i % 5 == 0)
            ours = ctrl.solve_qp(qp)
            ok, cost, _ = solve_piqp(hb, qp)
            assert ours.feasible == ok and not ours.fault
            if ok:
                assert abs(ours.cost - cost) <= 1e-5 * max(1.0, abs(cost)), (solver, ours.cost, cost)
                compared += 1
            else:
                infeasible += 1
    assert compared >= 150 and infeasible >= 20


def test_daqp_and_clarabel_agree_on_plans(cfg):
    """Whole plans (side choice included) from the two backends on 200 seeded one- and two-obstacle scenarios."""
    from bmpc.config import load_config

    daqp, clar = BMPC(cfg), BMPC(load_config(None, {"mpc.solver": "clarabel"}))
    rng = np.random.default_rng(99)
    for _ in range(200):
        ego, rect = random_scenario(cfg, rng)
        obs = [rect, crossing_rect(cfg, float(rng.uniform(-3, 3)), -4.5, 1.0)] if rng.random() < 0.5 else [rect]
        a, b = daqp.plan(ego, obs), clar.plan(ego, obs)
        assert a.status == b.status and a.sides == b.sides
        if a.status != "fallback":
            assert abs(a.cost - b.cost) <= 1e-5 * max(1.0, abs(b.cost))
            np.testing.assert_allclose(a.a, b.a, atol=2e-3)


def test_pruning_never_drops_the_winner(cfg, ctrl):
    """Full enumeration (no pruning) gives the same optimum as the pruned search."""
    from bmpc.control.collision import side_bounds

    rng = np.random.default_rng(5)
    for _ in range(60):
        ego, rect = random_scenario(cfg, rng)
        rect2 = crossing_rect(cfg, float(rng.uniform(-10, -5)), float(rng.uniform(-6, -3)), 1.2)
        obs = [rect, rect2]
        plan = ctrl.plan(ego, obs)
        wins = windows(cfg, obs)
        import itertools

        for hard in (False, True):
            costs = []
            for sides in itertools.product(("yield", "pass"), repeat=len(wins)):
                lo, hi = side_bounds(cfg, obs, wins, sides, cfg.mpc.inactive_bound)
                res = ctrl.solve_qp(ctrl.qp_input(ego, lo, hi, ctrl.lead_bounds(None), hard))
                if res.feasible:
                    costs.append(res.cost)
            if costs:
                assert plan.status == ("optimal-hard" if hard else "optimal")
                assert plan.cost == pytest.approx(min(costs), rel=1e-9)
                break
        else:
            assert plan.status == "fallback"


def test_obstacles_prepared_once_plan_every_av_as_before(cfg, ctrl):
    """``prepare`` once and ``plan(..., prepared=)`` for several AVs gives, for each, the plan of
    ``plan`` on the obstacles themselves, bit for bit (the world prepares once per step)."""
    rng = np.random.default_rng(11)
    for _ in range(30):
        rects = [random_scenario(cfg, rng)[1], crossing_rect(cfg, float(rng.uniform(-10, -5)), float(rng.uniform(-6, -3)), 1.2)]
        course = [True, bool(rng.random() < 0.5)]
        prepared = ctrl.prepare(rects, course)
        for _ in range(3):
            ego = random_scenario(cfg, rng)[0]
            want, got = ctrl.plan(ego, rects, None, (), course), ctrl.plan(ego, (), None, (), None, prepared=prepared)
            assert (got.status, got.sides, got.state, got.cost) == (want.status, want.sides, want.state, want.cost)
            for a, b in ((got.x, want.x), (got.v, want.v), (got.a, want.a)):
                assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="on_course"):
        ctrl.prepare(rects, [True])


def test_a_controller_on_shipped_qp_data_plans_as_one_that_compiles(cfg, ctrl):
    """What a simulation's client ships to its workers (``compile_variants``, copied as a transport
    would) gives the very plans of a controller that compiles for itself, without building the cvxpy
    model; the hot path imports no cvxpy; data of another configuration or an incomplete set is
    refused by name."""
    import copy
    import subprocess
    import sys

    from bmpc.config import load_config
    from bmpc.control.model import compile_variants

    shipped = BMPC(cfg, compiled=copy.deepcopy(compile_variants(cfg)))
    rng = np.random.default_rng(5)
    ts = np.arange(1, cfg.horizon_steps + 1) * cfg.dt
    for i in range(30):
        ego, rect = random_scenario(cfg, rng)
        leader = ego.x - 20.0 - 10.0 * ts if i % 2 else None
        want, got = ctrl.plan(ego, [rect], leader), shipped.plan(ego, [rect], leader)
        assert (got.status, got.sides, got.cost, got.qps) == (want.status, want.sides, want.cost, want.qps)
        assert np.array_equal(got.a, want.a) and np.array_equal(got.x, want.x)
    assert "model" not in vars(shipped)  # the cvxpy problem is built only when asked for (mixed-integer mode)
    code = "import sys, bmpc.sim.runner, bmpc.sim.episode, bmpc.record, bmpc.control; print('cvxpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"
    other = compile_variants(load_config(None, {"mpc.w_speed": 0.5}))
    with pytest.raises(ValueError, match="not of this config"):
        BMPC(cfg, compiled=other)
    with pytest.raises(ValueError, match="four variants"):
        BMPC(cfg, compiled={(False, False): other[(False, False)]})


def test_yields_to_a_crossing_pedestrian_and_passes_a_far_one(cfg, ctrl):
    rect = crossing_rect(cfg, 0.0, -4.0, 1.25)
    far = ctrl.plan(EgoState(45.0, 15.0, 0.0), [rect])
    assert far.status == "optimal" and far.sides == ("yield",) and far.state == "yield"
    check_plan(cfg, EgoState(45.0, 15.0, 0.0), far, [rect])
    last = np.nonzero(active_rows(cfg, rect))[0][-1]
    assert far.x[last + 1] - cfg.vehicle.length / 2 > rect[last, 1]  # short of them until they leave the lane
    assert far.x[-1] < rect[-1, 0]  # and through the crosswalk by the end of the horizon
    # a pedestrian that only enters the lane after 4 s: the AV at 20 m passes first
    late = crossing_rect(cfg, 0.0, -8.0, 1.2)
    near = ctrl.plan(EgoState(20.0, 15.0, 0.0), [late])
    assert near.status == "optimal" and near.sides == ("pass",)
    none = ctrl.plan(EgoState(20.0, 15.0, 0.0), [crossing_rect(cfg, 0.0, 2.0, 1.0)])
    assert none.sides == ("none",) and none.state == "free"


def test_escalates_to_hard_bounds_then_falls_back(cfg, ctrl):
    rect = np.tile([-1.0, 1.0, -3.0, -0.5], (cfg.horizon_steps, 1))  # standing in the lane
    hard = ctrl.plan(EgoState(24.0, 15.0, 0.0), [rect])
    assert hard.status == "optimal-hard"
    check_plan(cfg, EgoState(24.0, 15.0, 0.0), hard, [rect])
    assert hard.a.min() < cfg.vehicle.a_min_comf
    fb = ctrl.plan(EgoState(10.0, 15.0, 0.5), [rect])
    assert fb.status == "fallback" and fb.reason and fb.cost == np.inf and fb.sides == ("none",)
    veh = cfg.vehicle
    assert fb.accel == max(veh.a_min_hard, 0.5 - veh.j_max_hard * cfg.dt, -15.0 / cfg.dt)


def test_follows_the_leader(cfg, ctrl):
    ts = np.arange(1, cfg.horizon_steps + 1) * cfg.dt
    leader = 0.0 - 5.0 * ts  # slow car 45 m ahead
    plan = ctrl.plan(EgoState(45.0, 15.0, 0.0), leader=leader)
    assert plan.status == "optimal"
    veh = cfg.vehicle
    gap = plan.x[1:] - cfg.traffic.min_time_gap * plan.v[1:] - leader
    assert (gap >= veh.length + veh.standstill_gap - 1e-6).all()
    assert plan.accel < 0


def test_many_windows_are_merged_not_refused(cfg, ctrl):
    """Five crossings far apart: 32 combinations, merged down to at most 16; the plan still clears all."""
    obs = [crossing_rect(cfg, -10.0 * i, -4.0, 1.25) for i in range(5)]
    ego = EgoState(50.0, 15.0, 0.0)
    plan = ctrl.plan(ego, obs)
    assert plan.windows == 5 and 1 < plan.combinations <= cfg.mpc.max_side_combinations
    assert plan.status in ("optimal", "optimal-hard")
    check_plan(cfg, ego, plan, obs)


def test_windows_of_one_crosswalk_share_a_side_exactly(cfg):
    """Modes of one crosswalk overlapping in time are joined (no feasible plan lost); far ones are not."""
    from bmpc.control.collision import merge

    same = [crossing_rect(cfg, 0.0, -4.0, 1.25), crossing_rect(cfg, 0.3, -4.5, 1.0)]
    apart = [crossing_rect(cfg, 0.0, -4.0, 1.25), crossing_rect(cfg, -30.0, -4.0, 1.25)]
    assert len(merge(cfg, same, windows(cfg, same), 1024)) == 1
    assert len(merge(cfg, apart, windows(cfg, apart), 1024)) == 2
    assert len(merge(cfg, apart, windows(cfg, apart), 2)) == 1  # over the limit: joined, conservatively


def test_windows_sharing_a_side_are_found_on_their_common_rows(cfg):
    """``must_share_side`` on the windows of random rectangles (runs of rows, as ``windows`` makes
    them) answers as the same test on the rows both windows hold, found by numpy's intersection."""
    from bmpc.control.collision import must_share_side

    rng = np.random.default_rng(2)
    r2 = 2 * (cfg.vehicle.length / 2 + cfg.vehicle.dx_uncertainty)
    shared = 0
    for _ in range(150):
        obs = [crossing_rect(cfg, float(rng.uniform(-8, 4)), float(rng.uniform(-6, -3)), float(rng.uniform(0.8, 1.6))) for _ in range(3)]
        wins = windows(cfg, obs)
        for a, b in itertools.combinations(wins, 2):
            want = False
            for i, rows_i in a.parts:
                for j, rows_j in b.parts:
                    common = np.intersect1d(rows_i, rows_j)
                    ri, rj = obs[i][common], obs[j][common]
                    want |= bool(((rj[:, 1] + r2 > ri[:, 0]) & (ri[:, 1] + r2 > rj[:, 0])).any())
            assert must_share_side(cfg, obs, a, b) == want
            shared += want
    assert shared >= 10


@pytest.mark.slow
def test_mixed_integer_agrees_with_side_fixed(cfg, ctrl):
    """>= 30 scenarios with one unbroken window, >= 10 with both sides feasible, costs > 1 % apart."""
    from bmpc.control.collision import side_bounds

    mi = BMPC(cfg, mode="mixed-integer")
    rng = np.random.default_rng(77)
    checked = both = 0
    while checked < 30 or both < 10:
        ego, rect = random_scenario(cfg, rng)
        wins = windows(cfg, [rect])
        if len(wins) != 1:
            continue
        sf = ctrl.plan(ego, [rect])
        if sf.status != "optimal":
            continue
        costs = []
        for side in ("yield", "pass"):
            lo, hi = side_bounds(cfg, [rect], wins, (side,), cfg.mpc.inactive_bound)
            res = ctrl.solve_qp(ctrl.qp_input(ego, lo, hi, ctrl.lead_bounds(None), False))
            if res.feasible:
                costs.append(res.cost)
        two = len(costs) == 2 and abs(costs[0] - costs[1]) > 0.01 * min(costs)
        if checked >= 30 and not two:
            continue
        m = mi.plan(ego, [rect])
        assert m.status == "optimal"
        rel = (m.cost - sf.cost) / abs(sf.cost)
        assert -1e-6 <= rel <= 1.01e-4, rel
        assert m.sides == sf.sides
        checked += 1
        both += two


def test_the_fallback_brakes_at_the_lower_hard_jerk_bound():
    # issue 22: braking is bounded by j_min_hard (it braked at j_max_hard before; the same only while |j_min| = j_max)
    import time

    from bmpc.config import load_config

    cfg = load_config(None, {"vehicle.j_min_hard": -5.0})
    plan = BMPC(cfg)._fallback(EgoState(40.0, 12.0, 0.0), 0, "test", time.perf_counter(), 0, 0)
    jerk = np.diff(np.r_[0.0, plan.a]) / cfg.dt
    assert plan.status == "fallback"
    assert np.allclose(jerk[:4], -5.0)  # -5 m/s^3 until the hard deceleration bound is reached
    assert plan.a.min() >= cfg.vehicle.a_min_hard - 1e-12


def test_the_direct_sparse_product_is_scipys_to_the_bit(ctrl):
    """``csr_times`` (scipy's CSR routine without its dispatch) gives ``m @ x`` exactly on the
    matrices the DAQP path multiplies, for vectors of every scale."""
    from bmpc.control.qp import csr_times

    rng = np.random.default_rng(3)
    for fast in ctrl._fast.values():
        for m in (fast._M, fast._Psp):
            for scale in (1e-6, 1.0, 1e4):
                x = scale * rng.standard_normal(m.shape[1])
                assert np.array_equal(csr_times(m, x), m @ x)


def _random_qps(ctrl: BMPC, rng: np.random.Generator, n: int):
    """``n`` QPs of random scenarios: with and without a window, a leader, the hard bounds."""
    from bmpc.control.collision import side_bounds

    cfg = ctrl.config
    ts = np.arange(1, cfg.horizon_steps + 1) * cfg.dt
    for i in range(n):
        ego, rect = random_scenario(cfg, rng)
        wins = windows(cfg, [rect]) if i % 3 else []
        leader = ego.x - 20.0 - float(rng.uniform(5.0, 14.0)) * ts if i % 2 else None
        lo, hi = side_bounds(cfg, [rect], wins, ("yield",) * len(wins), cfg.mpc.inactive_bound)
        yield ctrl.qp_input(ego, lo, hi, ctrl.lead_bounds(leader), bool(i % 4 == 0))


def test_the_unconstrained_optimum_skips_daqp_only_when_it_meets_every_row(cfg):
    """``DaqpQP.free``: a QP whose unconstrained optimum meets every row gets it without DAQP, equal to
    DAQP's own answer (``free = None``) to 1e-9; one with a row that binds goes to DAQP."""

    ctrl = BMPC(cfg)
    plain = BMPC(cfg, compiled={v: f.data for v, f in ctrl._fast.items()})
    for fast in plain._fast.values():
        fast.free = None
    calls = {"n": 0}

    class Counted:  # DAQP's workspace, its solves counted
        def __init__(self, solver) -> None:
            self.solver = solver

        def __getattr__(self, name):
            return getattr(self.solver, name)

        def solve(self):
            calls["n"] += 1
            return self.solver.solve()

    for fast in ctrl._fast.values():
        fast._solver = Counted(fast._solver)
    skipped = via_daqp = 0
    for qp in _random_qps(ctrl, np.random.default_rng(7), 60):
        before = calls["n"]
        a, b = ctrl.solve_qp(qp), plain.solve_qp(qp)
        assert a.feasible == b.feasible and a.fault == b.fault == ""
        if not b.feasible:
            assert calls["n"] == before + 1
            continue
        np.testing.assert_allclose(a.a, b.a, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
        assert abs(a.cost - b.cost) <= 1e-9 * max(1.0, abs(b.cost))
        if b.iterations == 1:  # DAQP's first iteration, the unconstrained optimum, was its answer
            assert calls["n"] == before and a.iterations == 1
            skipped += 1
        else:
            assert calls["n"] == before + 1 and a.iterations == b.iterations
            via_daqp += 1
    assert skipped >= 10 and via_daqp >= 10


def test_two_sided_rows_give_daqp_s_one_sided_answer_to_the_bit(cfg):
    """``DaqpQP`` hands DAQP each row and its exact negation as one two-sided row: on these QPs where
    rows bind, the same y, iterations and exit flag as DAQP on the one-sided rows G N y <= h (a tie
    between two equally violated rows, rare, may be broken the other way: other iterations)."""
    import daqp

    from bmpc.control.qp import _affine, _bounds, qp_variant

    ctrl = BMPC(cfg)
    one_sided = {}
    compared = 0
    for qp in _random_qps(ctrl, np.random.default_rng(11), 80):
        fast = ctrl._fast[qp_variant(qp, cfg.mpc.inactive_bound)]
        assert 2 * len(fast._upper) - (fast._lower_of < 0).sum() == fast._GN.shape[0]  # every row once
        mapped = np.empty(len(fast._M_args[3]))
        _affine(fast.theta(qp), *fast._M_args, mapped)
        f, h = mapped[fast._parts[0]], mapped[fast._parts[1]]
        if (fast._GN @ np.linalg.solve(fast._H, -f) - h).max() <= 0:
            continue  # nothing binds: no DAQP call
        ref = one_sided.get(id(fast))
        if ref is None:
            ref = one_sided[id(fast)] = daqp.Model()
            settings = ref.settings
            settings["presolve"] = 0
            ref.settings = settings
            ref.setup(fast._H, np.zeros_like(f), fast._GN, np.ones_like(h), np.full(len(h), -1e30))
        ref.update(f=f, bupper=h, sense=np.zeros(len(h), dtype=np.intc))
        y_ref, _, flag_ref, info_ref = ref.solve()
        if not fast._ready:  # the workspace set up by a solve on the DAQP path
            free, fast.free = fast.free, None
            fast.solve(qp)
            fast.free = free
        upper, lower = np.empty(len(fast._upper)), np.empty(len(fast._upper))
        _bounds(h, fast._upper, fast._lower_of, upper, lower)
        fast._solver.update(f=f, bupper=upper, blower=lower, sense=fast._sense)
        y, _, flag, info = fast._solver.solve()
        assert flag == flag_ref and info["iterations"] == info_ref["iterations"]
        assert np.array_equal(np.asarray(y), np.asarray(y_ref))
        compared += 1
    assert compared >= 10


def test_a_qp_that_cannot_beat_the_best_stops_early_one_that_can_is_solved_to_its_end(cfg):
    """``DaqpQP.solve(qp, beat)``: with ``beat`` above the QP's optimum the answer is the one without
    a bound, to the bit; with ``beat`` below it, DAQP stops ("NotBetter", infeasible), in fewer
    iterations for some QPs and never in more."""
    ctrl = BMPC(cfg)
    solved = cut_short = 0
    for qp in _random_qps(ctrl, np.random.default_rng(3), 80):
        ref = ctrl.solve_qp(qp)
        if not ref.feasible or ref.iterations <= 1:  # infeasible, or the unconstrained optimum (DAQP not called)
            continue
        above = ctrl.solve_qp(qp, ref.cost + 1e-6 * max(1.0, abs(ref.cost)))
        assert above.feasible and above.iterations == ref.iterations and above.cost == ref.cost
        for got, want in ((above.x, ref.x), (above.v, ref.v), (above.a, ref.a)):
            assert np.array_equal(got, want)
        below = ctrl.solve_qp(qp, ref.cost - 1e-3 * max(1.0, abs(ref.cost)))
        assert not below.feasible and below.status == "NotBetter" and below.fault == ""
        assert below.iterations <= ref.iterations
        cut_short += below.iterations < ref.iterations
        solved += 1
    assert solved >= 10 and cut_short >= 3


def test_plans_with_the_cost_bound_equal_plans_without_it(cfg):
    """``BMPC`` passes each QP the best cost found so far: the plans, with two obstacles and up to
    four side combinations, are those of a search that solves every QP to its end, bit for bit."""
    import math

    ctrl = BMPC(cfg)
    plain = BMPC(cfg, compiled={v: f.data for v, f in ctrl._fast.items()})
    plain.solve_qp = lambda qp, beat=math.inf: BMPC.solve_qp(plain, qp)  # every QP solved to its end
    rng = np.random.default_rng(5)
    two_solved = fewer = 0
    for _ in range(300):
        ego, rect = random_scenario(cfg, rng)
        obs = [rect, crossing_rect(cfg, float(rng.uniform(-10, -5)), float(rng.uniform(-6, -3)), 1.2)]
        got, want = ctrl.plan(ego, obs), plain.plan(ego, obs)
        assert (got.status, got.sides, got.state, got.cost, got.qps) == (want.status, want.sides, want.state, want.cost, want.qps)
        for a, b in ((got.x, want.x), (got.v, want.v), (got.a, want.a)):
            assert np.array_equal(a, b)
        assert got.iterations <= want.iterations
        two_solved += want.qps >= 2
        fewer += got.iterations < want.iterations
    assert two_solved >= 10 and fewer >= 1
