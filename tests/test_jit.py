"""The compiled kernels of the hot path (``bmpc.jit``) do numpy's arithmetic in numpy's order: each is
checked bit for bit against the numpy (or scipy) expressions it replaced, and against its own source
run by the interpreter (``py_func``), on seeded random inputs."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from bmpc.config import Config
from bmpc.control import collision, qp
from bmpc.control.bmpc import _out_of_reach
from bmpc.jit import all_finite
from bmpc.pedestrian import predictor
from bmpc.pedestrian.states import State

CFG = Config()
N = CFG.horizon_steps


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def test_reachable_is_the_clipped_cumulative_sum():
    rng = np.random.default_rng(0)
    veh, dt = CFG.vehicle, CFG.dt
    steps = np.arange(N)
    for _ in range(200):
        x0, v0, hard = rng.uniform(-50, 80), rng.uniform(0, veh.v_max), bool(rng.integers(2))
        a_min, a_max, _, _ = veh.limits(hard)
        want = [x0 - dt * np.cumsum(np.clip(v0 + dt * a * steps, veh.v_min, veh.v_max)) for a in (a_max, a_min)]
        for got, ref in zip(collision.reachable(CFG, x0, v0, hard), want, strict=True):
            assert _same(got, ref)


def test_active_runs_are_the_edges_of_the_active_rows():
    rng = np.random.default_rng(1)
    y, half = CFG.road.lane_center_y, CFG.vehicle.width / 2 + CFG.vehicle.dy_uncertainty
    for _ in range(200):
        centre = y + rng.uniform(-4, 4) + np.cumsum(rng.normal(0, 0.4, N))
        rect = np.stack([np.zeros(N), np.ones(N), centre - 0.5, centre + 0.5], axis=1)
        act = (rect[:, 3] >= y - half) & (rect[:, 2] <= y + half)
        edges = np.diff(np.r_[0, act.astype(int), 0])
        want = list(zip(np.nonzero(edges == 1)[0].tolist(), np.nonzero(edges == -1)[0].tolist(), strict=True))
        assert [(w.first, w.last + 1) for w in collision.windows(CFG, [rect])] == want
        assert _same(collision.active_rows(CFG, rect), act)


def test_rectangles_and_curb_bound_are_numpys():
    rng = np.random.default_rng(2)
    k, half = CFG.predictor.k_sigma, CFG.pedestrian.body_size / 2
    near, far = CFG.road.near_curb_y, CFG.road.far_curb_y
    for _ in range(100):
        mean, var = rng.normal(0, 3, (N, 2)), rng.uniform(0, 2, (N, 2))
        states = rng.choice([int(s) for s in State], N)
        pad = k * np.sqrt(var) + half
        want = np.empty((N, 4))
        want[:, 0::2], want[:, 1::2] = mean - pad, mean + pad
        rects = predictor.rectangles(CFG, mean, var)
        assert _same(rects, want)
        walking = states != int(State.CROSS)
        on_near, on_far = walking & (mean[:, 1] <= near), walking & (mean[:, 1] >= far)
        want[:, 3] = np.where(on_near, np.minimum(rects[:, 3], np.maximum(near + half, mean[:, 1] + half)), rects[:, 3])
        want[:, 2] = np.where(on_far, np.maximum(rects[:, 2], np.minimum(far - half, mean[:, 1] - half)), rects[:, 2])
        assert _same(predictor.curb_bounded(CFG, rects, mean, states), want)


@pytest.mark.parametrize("velocity_growth", [False, True])
def test_a_modes_rows_are_their_source_run_as_python(velocity_growth):
    rng = np.random.default_rng(3)
    t = np.arange(1, N + 1) * CFG.dt
    road = np.array([predictor.WAIT_X_PREDICTED, CFG.road.far_curb_y, CFG.road.far_sidewalk_y])
    for _ in range(60):
        state = int(rng.choice([int(s) for s in State]))
        args = (state, rng.uniform(-6, 2), rng.uniform(-1, 5), rng.uniform(0.5, 2), rng.uniform(0.5, 2.5), t, road)
        keep = [(np.empty((N, 2)), np.empty(N, dtype=np.int64)) for _ in range(2)]
        predictor._keep_path(*args, *keep[0])
        predictor._keep_path.py_func(*args, *keep[1])
        for got, want in zip(*keep, strict=True):
            assert _same(got, want)
        mean, states = keep[0]
        g = predictor._growth(CFG.predictor, t**2, states)
        P = np.diag(rng.uniform(0.01, 0.3, 4))
        box = (mean, states, g, t**2, P, velocity_growth, CFG.predictor.k_sigma, 0.0, 3.5, 0.25, bool(rng.integers(2)))
        boxes = [(np.empty((N, 2)), np.empty((N, 4))) for _ in range(2)]
        predictor._mode_box(*box, *boxes[0])
        predictor._mode_box.py_func(*box, *boxes[1])
        for got, want in zip(*boxes, strict=True):
            assert _same(got, want)


def test_the_qp_products_are_scipys_sums():
    rng = np.random.default_rng(4)
    for _ in range(50):
        m = sp.random_array((60, 12), density=0.3, format="csr", rng=rng)
        theta, const = rng.normal(0, 5, 12), rng.normal(0, 1, 60)
        want = qp.csr_times(m, theta) + const
        got = np.empty(60)
        qp._affine(theta, m.indptr, m.indices, m.data, const, got)
        assert _same(got, want)
        p = sp.random_array((20, 20), density=0.3, format="csr", rng=rng)
        free = sp.csr_array(sp.vstack([m[:20], sp.random_array((40, 12), density=0.3, format="csr", rng=rng)]))
        const[:20] = -np.abs(const[:20]) - np.abs(qp.csr_times(free, theta)[:20])  # every row met
        mapped, pz = np.empty(60), np.empty(20)
        assert qp._unconstrained(theta, free.indptr, free.indices, free.data, const, 20, p.indptr, p.indices, p.data, mapped, pz)
        assert _same(mapped, qp.csr_times(free, theta) + const)
        assert _same(pz, qp.csr_times(p, mapped[20:40]))
        const[int(rng.integers(20))] = 1e6  # a row not met: stops there
        assert not qp._unconstrained(theta, free.indptr, free.indices, free.data, const, 20, p.indptr, p.indices, p.data, mapped, pz)


def test_theta_is_each_field_at_its_slice():
    """``QPData.theta`` (``_fill_theta``) puts each QPInput field where the compiled order has it."""
    from bmpc.control.model import compile_variants

    rng = np.random.default_rng(5)
    unbounded = collision.unbounded(N, CFG.mpc.inactive_bound)
    for data in compile_variants(CFG).values():
        for _ in range(20):
            lo, hi, lead = (rng.normal(0, 30, N) for _ in range(3))
            if rng.integers(2):
                lo, hi = unbounded  # the read-only unbounded rows, as side_bounds hands them
            inp = qp.QPInput(*rng.normal(0, 10, 4), lo, hi, lead, bool(rng.integers(2)))
            want = data.theta_base[inp.hard].copy()
            for name, sl in data.at.items():
                want[sl] = getattr(inp, name)
            assert _same(data.theta(inp), want)
    extra = dataclasses.replace(data, at={**data.at, "speed_limit": slice(0, 1)})  # a field the kernel does not know
    with pytest.raises(ValueError, match="speed_limit"):
        extra.theta(inp)


def test_the_checks_and_tests_are_numpys():
    rng = np.random.default_rng(5)
    big = CFG.mpc.inactive_bound
    for _ in range(200):
        lo, hi, lead = (np.where(rng.random(N) < 0.9, s * big, rng.normal(0, 30, N)) for s in (-1, 1, -1))
        assert qp._variant(lo, hi, lead, big) == (bool(lo.max() > -big or hi.min() < big), bool(lead.max() > -big))
        far, near = rng.normal(-20, 10, N), rng.normal(20, 10, N)
        assert _out_of_reach(lo, hi, far, near) == bool((lo > hi).any() or (hi < far).any() or (lo > near).any())
        z = rng.normal(0, 1, 30)
        if rng.random() < 0.3:
            z[int(rng.integers(30))] = rng.choice([np.nan, np.inf, -np.inf])
        assert all_finite(z) == bool(np.isfinite(z).all())
        bound, rows = rng.normal(0, 5, N), np.arange(int(rng.integers(N)), N)
        rect = rng.normal(0, 5, (N, 4))
        want = bound.copy()
        want[rows] = np.minimum(want[rows], rect[rows, 0] - 1.5)
        collision._tighten(bound, rows, rect, 0, -1.5, True)
        assert _same(bound, want)


def test_no_python_runs_inside_a_kernel_of_an_episode(cfg, model):
    """A compiled kernel that boxes an array it made calls back into Python (numba's
    ``_numba_unpickle``), and an exception a signal handler raises there (SIGTERM, Ctrl-C) comes out
    as a SystemError. The kernels fill arrays their callers made instead: no call of an episode runs
    Python inside compiled code."""
    import cProfile
    import pstats

    from bmpc.control import BMPC
    from bmpc.sim.episode import run_episode

    ctrl = BMPC(cfg)
    for controller in ("bmpc", "baseline"):
        run_episode(cfg, model, controller, 0, 1, ctrl)  # compiled (or loaded) first
        profile = cProfile.Profile()
        profile.enable()
        run_episode(cfg, model, controller, 0, 1, ctrl)
        profile.disable()
        stats = pstats.Stats(profile).stats
        assert sum(1 for func in stats if "numba" in func[0]) == 0, [func for func in stats if "numba" in func[0]]
