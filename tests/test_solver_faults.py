"""Whatever the QP solver does, plan() returns a valid plan: faults are injected one by one, for both backends."""

import math
from types import SimpleNamespace
from typing import ClassVar

import clarabel
import cvxpy as cp
import numpy as np
import pytest

from bmpc import record
from bmpc.config import load_config
from bmpc.control import BMPC, EgoState
from bmpc.control.qp import DAQP_INF
from bmpc.sim.episode import run_episode
from tests.control_scenarios import crossing_rect
from tests.test_bmpc import check_plan


class FaultyClarabel:
    """Stands in for clarabel.DefaultSolver: fails the way ``kind`` says."""

    STATUS: ClassVar[dict[str, str]] = {"numerical": "NumericalError", "iterations": "MaxIterations", "progress": "InsufficientProgress"}

    def __init__(self, kind: str, n: int) -> None:
        self.kind, self.n = kind, n

    def update(self, q, b) -> None:
        pass

    def solve(self):
        if self.kind == "raises":
            raise RuntimeError("injected")
        x = np.full(self.n, np.nan) if self.kind == "nan" else np.zeros(self.n)
        status = getattr(clarabel.SolverStatus, self.STATUS.get(self.kind, "Solved"))
        return SimpleNamespace(status=status, iterations=7, x=x, obj_val=0.0)


class FaultyDaqp:
    """Stands in for daqp.Model: fails the way ``kind`` says."""

    FLAGS: ClassVar[dict[str, int]] = {"iterations": -4, "cycling": -2, "unbounded": -3}

    def __init__(self, kind: str, n: int) -> None:
        self.kind, self.n = kind, n

    def setup(self, *args, **kwargs):
        return 1, 0.0

    def update(self, **kwargs) -> None:
        pass

    def solve(self):
        if self.kind == "raises":
            raise RuntimeError("injected")
        y = np.full(self.n, np.nan) if self.kind == "nan" else np.zeros(self.n)
        return y, 0.0, self.FLAGS.get(self.kind, 1), {"iterations": 3}


KINDS = {
    "clarabel": {
        "raises": "RuntimeError",
        "numerical": "NumericalError",
        "iterations": "MaxIterations",
        "progress": "InsufficientProgress",
        "nan": "NaN",
    },
    "daqp": {"raises": "RuntimeError", "iterations": "iteration limit", "cycling": "cycling", "unbounded": "unbounded", "nan": "NaN"},
}
CASES = [(solver, kind) for solver, kinds in KINDS.items() for kind in sorted(kinds)]


def _inject(monkeypatch, ctrl: BMPC, kind: str) -> None:
    cfg = ctrl.config
    for fast in ctrl._fast.values():
        if cfg.mpc.solver == "clarabel":
            monkeypatch.setattr(fast, "_solver", FaultyClarabel(kind, 3 * cfg.horizon_steps + 2))
        else:
            monkeypatch.setattr(fast, "_solver", FaultyDaqp(kind, cfg.horizon_steps))
            monkeypatch.setattr(fast, "_ready", False)
            monkeypatch.setattr(fast, "free", None)  # every QP to DAQP, even one whose unconstrained optimum is feasible


@pytest.mark.parametrize(("solver", "kind"), CASES)
@pytest.mark.parametrize("with_obstacle", [False, True], ids=["free", "active"])
def test_fault_gives_a_valid_fallback_naming_it(monkeypatch, solver, kind, with_obstacle):
    cfg = load_config(None, {"mpc.solver": solver})
    ctrl = BMPC(cfg)
    _inject(monkeypatch, ctrl, kind)
    obs = [crossing_rect(cfg, 0.0, -4.0, 1.25)] if with_obstacle else []
    ego = EgoState(40.0, 14.0, 0.5)
    plan = ctrl.plan(ego, obs)
    assert plan.status == "fallback" and plan.state == "fallback"
    assert plan.reason.startswith("solver fault:") and KINDS[solver][kind] in plan.reason, plan.reason
    assert np.isfinite(plan.x).all() and np.isfinite(plan.v).all() and (plan.v >= 0).all()
    assert plan.accel < ego.a  # it brakes
    check_plan(cfg, ego, plan, obs)


def test_mixed_integer_fault(cfg, monkeypatch):
    ctrl = BMPC(cfg, mode="mixed-integer")

    def boom(self, *args, **kwargs):
        raise cp.SolverError("injected")

    monkeypatch.setattr(cp.Problem, "solve", boom)
    plan = ctrl.plan(EgoState(40.0, 14.0, 0.0), [crossing_rect(cfg, 0.0, -4.0, 1.25)])
    assert plan.status == "fallback" and "SCIP raised SolverError" in plan.reason


def test_episode_goes_on_and_the_recording_shows_the_fault(cfg, model, tmp_path):
    ctrl = BMPC(cfg)
    real, calls = ctrl.solve_qp, {"n": 0}

    def sometimes_faulty(qp, beat=math.inf):
        calls["n"] += 1
        if calls["n"] % 97 == 0:  # every 97th QP hits DAQP's iteration limit
            fast = ctrl._fast[(False, False)]
            saved = fast._solver, fast.free, fast._bound  # the bound set in the real workspace's settings
            fast._solver, fast._ready, fast.free, fast._bound = FaultyDaqp("iterations", cfg.horizon_steps), True, None, DAQP_INF
            try:
                return fast.solve(qp)
            finally:
                fast._solver, fast.free, fast._bound = saved
        return real(qp, beat)

    ctrl.solve_qp = sometimes_faulty
    log = run_episode(cfg, model, "bmpc", 0, 3, ctrl)
    faults = [e for e in log.events if e.kind == "fallback"]
    assert faults and all("iteration limit" in e.text for e in faults)
    assert not log.meta["time_capped"] and log.meta["n_avs"] >= 2
    path = tmp_path / "faulty.rrd"
    path.write_bytes(record.encode(cfg, log))
    events = record.read(path).events
    assert (events["kind"] == "fallback").sum() == len(faults)
