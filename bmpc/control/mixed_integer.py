"""The exact disjunction: one binary per obstacle and active row, big-M, solved by SCIP.

b = 1 means "yield" at that row (x_{k+1} - L/2 - dx_v >= x_max,k), b = 0 "pass"
(x_{k+1} + L/2 + dx_v <= x_min,k). The rest of the problem is the very same cvxpy ``Model`` as in
side-fixed mode (its position-bound parameters set inactive). SCIP runs with ``limits/gap`` and a
node limit from config (no wall-clock limit, so results do not depend on the machine) and with its
console output hidden.

The options beyond the paper hold here too: with ``mpc.crosswalk_right_of_way`` the binaries of a
window on the crosswalk (``collision.yield_only``) are fixed to 1; with ``mpc.pass_margin_s`` the
rows before a window (``collision.pass_rows``) take the pass bound when its first row passes.
"""

from __future__ import annotations

import contextlib
import os
import warnings

import cvxpy as cp
import numpy as np

from bmpc.control.collision import active_rows, pass_rows, windows, yield_only
from bmpc.control.qp import QPResult

BIG_M = 1000.0  # [m] far more than any distance within one horizon


@contextlib.contextmanager
def _quiet():
    """Silence C-level stdout and stderr (SCIP prints notes even when asked not to)."""
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        for fd, target in zip(saved, (1, 2), strict=True):
            os.dup2(fd, target)
            os.close(fd)


def solve_mixed_integer(ctrl, ego, obs: list[np.ndarray], lead_lo: np.ndarray, hard: bool, on_course=None):
    """Solve the MIQP; returns (QPResult or None, sides per active window, iterations, 1)."""
    cfg, m = ctrl.config, ctrl.model
    big, n = cfg.mpc.inactive_bound, cfg.horizon_steps
    reach = cfg.vehicle.length / 2 + cfg.vehicle.dx_uncertainty
    extra, binaries = [], []
    wins = windows(cfg, obs)
    flags = on_course if on_course is not None else (True,) * len(obs)
    for i, rect in enumerate(obs):
        rows = np.nonzero(active_rows(cfg, rect))[0]
        if len(rows) == 0:
            binaries.append(None)
            continue
        b = cp.Variable(len(rows), boolean=True)
        xs = m.x[rows + 1]
        extra += [xs >= rect[rows, 1] + reach - BIG_M * (1 - b), xs <= rect[rows, 0] - reach + BIG_M * b]
        for w in wins:
            ((j, w_rows),) = w.parts  # unmerged: one obstacle each
            if j != i:
                continue
            idx = np.searchsorted(rows, w_rows)
            if yield_only(cfg, obs, w, flags, ego.x):
                extra.append(b[idx] == 1)
            before = np.setdiff1d(pass_rows(cfg, w_rows), w_rows) if on_course is None or on_course[i] else w_rows[:0]
            if len(before):
                extra.append(m.x[before + 1] <= rect[before, 0] - reach + BIG_M * b[idx[0]])
        binaries.append(b)
    qp = ctrl.qp_input(ego, np.full(n, -big), np.full(n, big), lead_lo, hard)
    m.set(qp)
    problem = cp.Problem(m.problem.objective, m.constraints + extra)
    params = {
        "limits/gap": cfg.mpc.mi_gap,
        "limits/nodes": cfg.mpc.mi_node_limit,
        "numerics/feastol": 1e-9,  # the default 1e-6 m lets SCIP shave the optimum by cutting corners
        "display/verblevel": 0,
    }
    try:
        with _quiet(), warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "solution may be inaccurate" at gap > 0
            problem.solve(solver=cp.SCIP, scip_params=params)
    except Exception as exc:  # SolverError, or anything SCIP raises: a fault, reported by the caller
        return f"SCIP raised {type(exc).__name__}: {exc}", (), 0, 1
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or m.x.value is None:
        return None, (), 0, 1
    res = QPResult(True, m.x.value.copy(), m.v.value.copy(), m.a.value.copy(), float(problem.value) + m.constant(qp), 0, problem.status)
    sides = []
    for b in binaries:
        if b is not None:
            sides.append("yield" if (b.value > 0.5).any() else "pass")
    return res, _window_sides(cfg, obs, sides), 0, 1


def _window_sides(cfg, obs, per_obstacle: list[str]) -> tuple[str, ...]:
    """Spread the per-obstacle sides over that obstacle's windows (the order ``windows`` uses)."""
    it = iter(per_obstacle)
    side_of: dict[int, str] = {}
    out = []
    for w in windows(cfg, obs):
        (i,) = w.obstacles  # unmerged: one obstacle each
        if i not in side_of:
            side_of[i] = next(it)
        out.append(side_of[i])
    return tuple(out)
