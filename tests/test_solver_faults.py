"""Whatever the QP solver does, plan() returns a valid plan: faults are injected one by one."""

from types import SimpleNamespace

import clarabel
import cvxpy as cp
import numpy as np
import pytest

from bmpc import record
from bmpc.control import BMPC, EgoState
from bmpc.sim.episode import run_episode
from tests.control_scenarios import crossing_rect
from tests.test_bmpc import check_plan


class FaultySolver:
    """Stands in for clarabel.DefaultSolver: fails the way ``kind`` says."""

    def __init__(self, kind: str, n: int) -> None:
        self.kind, self.n = kind, n

    def update(self, q, b) -> None:
        pass

    def solve(self):
        if self.kind == "raises":
            raise RuntimeError("injected")
        status = {"numerical": "NumericalError", "iterations": "MaxIterations", "progress": "InsufficientProgress"}.get(self.kind, "Solved")
        x = np.full(self.n, np.nan) if self.kind == "nan" else np.zeros(self.n)
        return SimpleNamespace(status=getattr(clarabel.SolverStatus, status), iterations=7, x=x, obj_val=0.0)


KINDS = {
    "raises": "RuntimeError",
    "numerical": "NumericalError",
    "iterations": "MaxIterations",
    "progress": "InsufficientProgress",
    "nan": "NaN",
}


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("with_obstacle", [False, True], ids=["free", "active"])
def test_fault_gives_a_valid_fallback_naming_it(cfg, monkeypatch, kind, with_obstacle):
    ctrl = BMPC(cfg)
    for fast in ctrl._fast.values():
        monkeypatch.setattr(fast, "_solver", FaultySolver(kind, 3 * cfg.horizon_steps + 2))
    obs = [crossing_rect(cfg, 0.0, -4.0, 1.25)] if with_obstacle else []
    ego = EgoState(40.0, 14.0, 0.5)
    plan = ctrl.plan(ego, obs)
    assert plan.status == "fallback" and plan.state == "fallback"
    assert plan.reason.startswith("solver fault:") and KINDS[kind] in plan.reason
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

    def sometimes_faulty(qp):
        calls["n"] += 1
        if calls["n"] % 97 == 0:
            fast = ctrl._fast[(False, False)]
            saved, fast._solver = fast._solver, FaultySolver("numerical", 3 * cfg.horizon_steps + 2)
            try:
                return fast.solve(qp)
            finally:
                fast._solver = saved
        return real(qp)

    ctrl.solve_qp = sometimes_faulty
    log = run_episode(cfg, model, "bmpc", 0, 3, ctrl)
    faults = [e for e in log.events if e["kind"] == "fallback"]
    assert faults and all("NumericalError" in e["text"] for e in faults)
    assert not log.meta["time_capped"] and log.meta["n_avs"] >= 2
    path = tmp_path / "faulty.rrd"
    path.write_bytes(record.encode(cfg, log))
    events = record.read(path).events
    assert (events["kind"] == "fallback").sum() == len(faults)
