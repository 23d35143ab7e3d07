"""The B-MPC quadratic program of eq. (2)-(3), written once in cvxpy, and compiled.

Decision variables over the horizon N (rows k = 0..N): positions x, speeds v (N+1 each) and
accelerations a (N); the input changes are a_k - a_{k-1} with a_{-1} the acceleration applied at the
previous step. World-frame dynamics (the AV drives toward -x, v >= 0 is its speed):

    x_{k+1} = x_k - dt v_k,   v_{k+1} = v_k + dt a_k.

Cost (eq. 3, normalized as documented in ``bmpc.config.MPC``):

    J = w_target ((x_N - r_N)/s_x)^2 + w_jerk sum_k ((a_k - a_{k-1})/s_du)^2
        + w_acc sum_k (a_k/s_a)^2 + w_speed sum_{k>=1} ((v_k - v_ref)/s_v)^2.

Constraints: the dynamics and the initial state (A_eq Z = B_eq); speed bounds; acceleration and
jerk limits (parameters, so one problem serves the comfortable and the hard limits); a lower and an
upper bound on every x_{k+1} (the collision constraints of eq. 4 once each window's side is fixed,
+-``inactive_bound`` where none applies); and the car-following constraint
x_{k+1} - h v_{k+1} >= leader_k + L + gap_0.

Every parameter enters affinely, so the problem is DPP. ``compile_qp`` takes cvxpy's compiled
problem data once and records the affine maps from the parameter values to the QP vectors (q, b)
and the constant: a ``bmpc.control.qp.QPData`` of plain arrays, which the hot path's solvers
(``bmpc.control.qp``) use without importing cvxpy (a simulation compiles once and ships the data
to its workers). ``CvxpyQP`` solves the same problem through ``Problem.solve``; tests check that
every path agrees.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from bmpc.config import Config, config_hash
from bmpc.control.qp import VARIANTS, QPData, QPInput, QPResult, infeasible, objective_constant


class Model:
    """The cvxpy problem: variables, parameters, constraints and cost. Built once per controller."""

    def __init__(self, cfg: Config, positions: bool = True, leader: bool = True) -> None:
        """``positions=False`` / ``leader=False`` leave out the position bounds / the car-following
        rows: the same problem for steps where they cannot bind, a quarter smaller and faster."""
        self.cfg = cfg
        self.positions, self.leader = positions, leader
        n, dt, veh, w = cfg.horizon_steps, cfg.dt, cfg.vehicle, cfg.mpc
        self.x = cp.Variable(n + 1, name="x")
        self.v = cp.Variable(n + 1, name="v")
        self.a = cp.Variable(n, name="a")
        self.p_x0 = cp.Parameter(name="x0")
        self.p_v0 = cp.Parameter(name="v0")
        self.p_a_prev = cp.Parameter(name="a_prev")
        self.p_target = cp.Parameter(name="target")
        self.p_lo = cp.Parameter(n, name="lo")
        self.p_hi = cp.Parameter(n, name="hi")
        self.p_lead = cp.Parameter(n, name="lead")
        self.p_a_min = cp.Parameter(name="a_min")
        self.p_a_max = cp.Parameter(name="a_max")
        self.p_du_min = cp.Parameter(name="du_min")  # jerk lower limit times dt
        self.p_du_max = cp.Parameter(name="du_max")
        x, v, a = self.x, self.v, self.a
        du = cp.hstack([a[:1] - self.p_a_prev, a[1:] - a[:-1]])
        self.constraints = [
            x[0] == self.p_x0,
            v[0] == self.p_v0,
            x[1:] == x[:-1] - dt * v[:-1],
            v[1:] == v[:-1] + dt * a,
            v >= veh.v_min,
            v <= veh.v_max,
            a >= self.p_a_min,
            a <= self.p_a_max,
            du >= self.p_du_min,
            du <= self.p_du_max,
        ]
        if positions:
            self.constraints += [x[1:] >= self.p_lo, x[1:] <= self.p_hi]
        if leader:
            self.constraints.append(x[1:] - cfg.traffic.min_time_gap * v[1:] >= self.p_lead)
        # Eq. (3), each square expanded so that cvxpy sees quadratic forms of whole variables (no
        # auxiliary variables: half the QP's size). The terms constant in the decision variables
        # (w_t (r/s_x)^2, w_j (a_prev/s_du)^2, w_s N (v_ref/s_v)^2) are added by ``constant``.
        wt, wj = w.w_target / w.scale_x**2, w.w_jerk / w.scale_du**2
        wa, ws = w.w_acc / w.scale_a**2, w.w_speed / w.scale_v**2
        diff = np.eye(n) - np.eye(n, k=-1)  # (D a)_k = a_k - a_{k-1}, with a_{-1} handled below
        qx = np.zeros((n + 1, n + 1))
        qx[n, n] = wt
        qv = ws * np.diag(np.r_[0.0, np.ones(n)])
        qa = wa * np.eye(n) + wj * diff.T @ diff
        self.objective = (
            cp.quad_form(x, qx)
            - 2 * wt * self.p_target * x[n]  # J_target = wt (x_N - r_N)^2
            + cp.quad_form(a, qa)
            - 2 * wj * self.p_a_prev * a[0]  # J_jerk = wj sum (a_k - a_{k-1})^2, J_acc = wa sum a_k^2
            + cp.quad_form(v, qv)
            - 2 * ws * veh.v_ref * cp.sum(v[1:])  # J_speed = ws sum (v_k - v_ref)^2
        )
        self._weights = (wt, wj, ws)
        self.problem = cp.Problem(cp.Minimize(self.objective), self.constraints)

    def values(self, qp: QPInput) -> dict[cp.Parameter, float | np.ndarray]:
        """The value of every parameter for ``qp``."""
        veh, dt = self.cfg.vehicle, self.cfg.dt
        a_min, a_max, j_min, j_max = veh.limits(qp.hard)
        return {
            self.p_x0: qp.x0,
            self.p_v0: qp.v0,
            self.p_a_prev: qp.a_prev,
            self.p_target: qp.target,
            self.p_lo: qp.lo,
            self.p_hi: qp.hi,
            self.p_lead: qp.lead,
            self.p_a_min: a_min,
            self.p_a_max: a_max,
            self.p_du_min: j_min * dt,
            self.p_du_max: j_max * dt,
        }

    def set(self, qp: QPInput) -> None:
        for param, value in self.values(qp).items():
            param.value = value

    def constant(self, qp: QPInput) -> float:
        """The part of J that does not depend on the decision variables."""
        return objective_constant(self._weights, self.cfg.horizon_steps, self.cfg.vehicle.v_ref, qp)


class CvxpyQP:
    """The reference path: ``Problem.solve`` with Clarabel."""

    def __init__(self, model: Model) -> None:
        self.model = model

    def solve(self, qp: QPInput) -> QPResult:
        m = self.model
        m.set(qp)
        try:
            m.problem.solve(solver=cp.CLARABEL)
        except cp.SolverError as exc:
            return infeasible(m.cfg, "error", 0, f"solver error: {exc}")
        stats = m.problem.solver_stats
        iters = int(stats.num_iters or 0) if stats is not None else 0
        if m.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return infeasible(m.cfg, m.problem.status, iters)
        cost = float(m.problem.value) + m.constant(qp)
        return QPResult(True, m.x.value.copy(), m.v.value.copy(), m.a.value.copy(), cost, iters, m.problem.status)


def compile_qp(model: Model) -> QPData:
    """cvxpy's compiled problem data of ``model`` for Clarabel's conic form, with the affine maps
    from the parameter values theta to the QP vectors: 1/2 z'Pz + q(theta)'z + d(theta), A z + s =
    b(theta), s in the cones (the zero cone, equalities, first; then the nonnegative cone)."""
    n = model.cfg.horizon_steps
    model.set(QPInput(0.0, 0.0, 0.0, 0.0, np.zeros(n), np.zeros(n), np.zeros(n), hard=False))
    data, _, _ = model.problem.get_problem_data(cp.CLARABEL)
    dims = data["dims"]
    if dims.soc or dims.psd or dims.exp or dims.p3d or dims.pnd:
        raise RuntimeError("the B-MPC QP must have only equality and inequality rows")
    param_prob = data["param_prob"]
    params = model.problem.parameters()
    slices, start = [], 0
    for p in params:
        size = int(np.prod(p.shape)) if p.shape else 1
        slices.append(slice(start, start + size))
        start += size

    def apply(theta: np.ndarray):
        values = {p.id: theta[s].reshape(p.shape) if p.shape else theta[s][0] for p, s in zip(params, slices, strict=True)}
        P, q, d, A, b = param_prob.apply_parameters(values, keep_zeros=True, quad_obj=True)
        return sp.csc_array(P), np.asarray(q, dtype=float), float(d), sp.csc_array(A), np.asarray(b, dtype=float)

    base = apply(np.zeros(start))
    q0, d0, b0 = base[1], base[2], base[4]
    cols_q, cols_d, cols_b = [], [], []
    for j in range(start):
        theta = np.zeros(start)
        theta[j] = 1.0
        P, q, d, A, b = apply(theta)
        if (base[0] != P).nnz or (base[3] != A).nnz:
            raise RuntimeError("parameters must enter q and b only")
        cols_q.append(q - q0)
        cols_d.append(d - d0)
        cols_b.append(b - b0)
    offsets = param_prob.var_id_to_col
    # where each QPInput field goes in theta, and theta's constant part (the limits) for the
    # comfortable and the hard limits: QPData.theta then fills in the fields, nothing else
    at = {p.id: sl for p, sl in zip(params, slices, strict=True)}
    fields = {"x0": model.p_x0, "v0": model.p_v0, "a_prev": model.p_a_prev, "target": model.p_target}
    fields |= {"lo": model.p_lo, "hi": model.p_hi, "lead": model.p_lead}
    theta_base = {}
    for hard in (False, True):
        values = model.values(QPInput(0.0, 0.0, 0.0, 0.0, np.zeros(n), np.zeros(n), np.zeros(n), hard))
        row = np.zeros(start)
        for p, sl in zip(params, slices, strict=True):
            row[sl] = values[p]
        theta_base[hard] = row
    return QPData(
        config=config_hash(model.cfg),
        variant=(model.positions, model.leader),
        P=sp.triu(base[0]).tocsc(),
        A=(-base[3]).tocsc(),  # cvxpy: A z + b in K; Clarabel: A z + s = b, s in K
        q0=q0,
        d0=d0,
        b0=b0,
        Q=np.stack(cols_q, 1),
        D=np.array(cols_d),
        B=np.stack(cols_b, 1),
        ix=(int(offsets[model.x.id]), int(offsets[model.v.id]), int(offsets[model.a.id])),
        n_eq=int(dims.zero),
        n_ineq=int(dims.nonneg),
        at={name: at[p.id] for name, p in fields.items() if p.id in at},
        theta_base=theta_base,
        weights=model._weights,
    )


def compile_variants(cfg: Config) -> dict[tuple[bool, bool], QPData]:
    """The QP compiled four times: with and without the position bounds and the car-following
    rows (``bmpc.control.qp.qp_variant`` picks the smallest one that holds every bound that is set)."""
    return {(p, f): compile_qp(Model(cfg, p, f)) for p, f in VARIANTS}
