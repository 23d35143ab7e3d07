"""The B-MPC quadratic program of eq. (2)-(3), written once in cvxpy.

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

Every parameter enters affinely, so the problem is DPP and is compiled once. ``CompiledQP`` takes
the compiled problem data from cvxpy once and records the affine maps from the parameter values to
the QP vectors (q, b) and the constant. Two backends solve it on the hot path: ``DaqpQP``
(``mpc.solver = "daqp"``, default) eliminates the equalities once and hands the dense QP in the
control inputs to DAQP, a dual active-set solver; ``ClarabelQP`` (``mpc.solver = "clarabel"``, the
interior-point reference) feeds Clarabel directly, updating only q and b in place. ``CvxpyQP``
solves the same problem through ``Problem.solve``; tests check that all three agree.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import dims_to_solver_cones

from bmpc.config import Config


@dataclass(frozen=True)
class QPInput:
    """The values of every parameter of the QP."""

    x0: float
    v0: float
    a_prev: float
    target: float  # r_N [m]
    lo: np.ndarray  # (N,) lower bounds of x_{k+1} [m]
    hi: np.ndarray  # (N,) upper bounds of x_{k+1} [m]
    lead: np.ndarray  # (N,) lower bounds of x_{k+1} - h v_{k+1} [m]
    hard: bool  # hard bounds instead of the comfortable limits


def qp_variant(qp: QPInput, big: float) -> tuple[bool, bool]:
    """(position bounds set, car-following bounds set): which compiled variant can hold ``qp``."""
    return bool((qp.lo > -big).any() or (qp.hi < big).any()), bool((qp.lead > -big).any())


@dataclass(frozen=True)
class QPResult:
    feasible: bool
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    cost: float
    iterations: int
    status: str
    fault: str = ""  # non-empty when the solver failed (raised, NaN, numerical error, iteration limit), not infeasible


# DAQP's exit flags other than 1 (solved) and -1 (infeasible): faults.
DAQP_FLAGS = {-2: "cycling", -3: "unbounded", -4: "iteration limit", -5: "nonconvex", -6: "overdetermined initial working set"}
# Clarabel statuses that mean "no plan exists within these bounds"; every other non-solved status is a fault.
INFEASIBLE = ("PrimalInfeasible", "AlmostPrimalInfeasible", "DualInfeasible", "AlmostDualInfeasible")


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
        wt, wj, ws = self._weights
        n, v_ref = self.cfg.horizon_steps, self.cfg.vehicle.v_ref
        return wt * qp.target**2 + wj * qp.a_prev**2 + ws * n * v_ref**2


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
            return _infeasible(m.cfg, "error", 0, f"solver error: {exc}")
        stats = m.problem.solver_stats
        iters = int(stats.num_iters or 0) if stats is not None else 0
        if m.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return _infeasible(m.cfg, m.problem.status, iters)
        cost = float(m.problem.value) + m.constant(qp)
        return QPResult(True, m.x.value.copy(), m.v.value.copy(), m.a.value.copy(), cost, iters, m.problem.status)


class CompiledQP:
    """cvxpy's compiled problem data of a ``Model``, with the affine maps from the parameter values
    theta to the QP vectors: 1/2 z'Pz + q(theta)'z + d(theta), A z + s = b(theta), s in the cones
    (the zero cone, equalities, first; then the nonnegative cone). Built once per model."""

    def __init__(self, model: Model) -> None:
        self.model = model
        n = model.cfg.horizon_steps
        zero = QPInput(0.0, 0.0, 0.0, 0.0, np.zeros(n), np.zeros(n), np.zeros(n), hard=False)
        model.set(zero)
        data, _, _ = model.problem.get_problem_data(cp.CLARABEL)
        self._param_prob = data["param_prob"]
        self._cones = dims_to_solver_cones(data["dims"])
        params = model.problem.parameters()
        sizes = [int(np.prod(p.shape)) if p.shape else 1 for p in params]
        self._slices, start = [], 0
        for size in sizes:
            self._slices.append(slice(start, start + size))
            start += size
        self._params = params
        base = self._apply(np.zeros(start))
        self._P = sp.triu(base[0]).tocsc()
        self._A = (-base[3]).tocsc()  # cvxpy: A z + b in K; Clarabel: A z + s = b, s in K
        self._q0, self._d0, self._b0 = base[1], base[2], base[4]
        cols_q, cols_d, cols_b = [], [], []
        for j in range(start):
            theta = np.zeros(start)
            theta[j] = 1.0
            P, q, d, A, b = self._apply(theta)
            if (base[0] != P).nnz or (base[3] != A).nnz:
                raise RuntimeError("parameters must enter q and b only")
            cols_q.append(q - self._q0)
            cols_d.append(d - self._d0)
            cols_b.append(b - self._b0)
        self._Q, self._D, self._B = np.stack(cols_q, 1), np.array(cols_d), np.stack(cols_b, 1)
        offsets = self._param_prob.var_id_to_col
        self._ix = offsets[model.x.id], offsets[model.v.id], offsets[model.a.id]
        self._n_eq = int(data["dims"].zero)
        self._n_theta = start
        self._theta_layout()

    def _apply(self, theta: np.ndarray):
        values = {p.id: theta[s].reshape(p.shape) if p.shape else theta[s][0] for p, s in zip(self._params, self._slices, strict=True)}
        P, q, d, A, b = self._param_prob.apply_parameters(values, keep_zeros=True, quad_obj=True)
        return sp.csc_array(P), np.asarray(q, dtype=float), float(d), sp.csc_array(A), np.asarray(b, dtype=float)

    def _theta_layout(self) -> None:
        """Where each ``QPInput`` field goes in theta, and theta's constant part (the limits) for the
        comfortable and the hard limits: ``theta`` then fills in the fields, nothing else."""
        m, n = self.model, self.model.cfg.horizon_steps
        at = {p.id: sl for p, sl in zip(self._params, self._slices, strict=True)}
        fields = {"x0": m.p_x0, "v0": m.p_v0, "a_prev": m.p_a_prev, "target": m.p_target, "lo": m.p_lo, "hi": m.p_hi, "lead": m.p_lead}
        self._at = {name: at[p.id] for name, p in fields.items() if p.id in at}
        self._base = {}
        for hard in (False, True):
            zero = QPInput(0.0, 0.0, 0.0, 0.0, np.zeros(n), np.zeros(n), np.zeros(n), hard)
            values = m.values(zero)
            base = np.zeros(self._n_theta)
            for p, sl in zip(self._params, self._slices, strict=True):
                base[sl] = values[p]
            self._base[hard] = base

    def theta(self, qp: QPInput) -> np.ndarray:
        """The parameter vector, in the compiled order (the same values as ``Model.values``)."""
        out = self._base[qp.hard].copy()
        for name, sl in self._at.items():
            out[sl] = getattr(qp, name)
        return out

    def result(self, qp: QPInput, theta: np.ndarray, z: np.ndarray, obj: float, iters: int, status: str) -> QPResult:
        """A QPResult from the solver's z and objective (without d(theta) and the constant of J)."""
        m, n = self.model, self.model.cfg.horizon_steps
        ix, iv, ia = self._ix
        cost = float(obj) + self._d0 + float(self._D @ theta) + m.constant(qp)
        if not (np.isfinite(z).all() and np.isfinite(cost)):
            return _infeasible(m.cfg, status, iters, f"{type(self).__name__} returned NaN or inf ({status})")
        return QPResult(True, z[ix : ix + n + 1].copy(), z[iv : iv + n + 1].copy(), z[ia : ia + n].copy(), cost, iters, status)


class ClarabelQP(CompiledQP):
    """The compiled QP fed to Clarabel directly; only q and b change between solves (``mpc.solver
    = "clarabel"``, the interior-point reference)."""

    def __init__(self, model: Model) -> None:
        super().__init__(model)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False  # keeps data updates allowed
        # far tighter than the defaults (1e-8): the reference for the DAQP path, whose active-set solution is exact
        # (at 1e-10 a closed-loop episode drifted by 3e-5 m/s^2; at 1e-12 Clarabel sometimes stops for lack of progress)
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = settings.tol_ktratio = 1e-11
        self._solver = clarabel.DefaultSolver(self._P, self._q0.copy(), self._A, self._b0.copy(), self._cones, settings)

    def solve(self, qp: QPInput) -> QPResult:
        m = self.model
        theta = self.theta(qp)
        q = self._q0 + self._Q @ theta
        b = self._b0 + self._B @ theta
        try:
            self._solver.update(q=q, b=b)
            sol = self._solver.solve()
        except Exception as exc:  # a solver that raises is a fault of this step, not of the run
            return _infeasible(m.cfg, "error", 0, f"Clarabel raised {type(exc).__name__}: {exc}")
        status = str(sol.status).split(".")[-1]
        iters = int(sol.iterations)
        if sol.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
            return _infeasible(m.cfg, status, iters, "" if status in INFEASIBLE else f"Clarabel status {status}")
        return self.result(qp, theta, np.asarray(sol.x, dtype=float), float(sol.obj_val), iters, status)


class DaqpQP(CompiledQP):
    """The compiled QP with the equalities eliminated, solved by DAQP, a dual active-set solver
    (``mpc.solver = "daqp"``, default).

    The equalities (initial state and dynamics) E z = e(theta) are eliminated once: z = z_p(theta)
    + N y with N an orthonormal basis of ker E and z_p = E^+ e(theta) (both from the SVD of E), so
    the QP in y (one coordinate per control input) has the dense, positive definite Hessian N'PN
    and the inequality rows G N y <= h(theta) - G z_p(theta). All matrices are constant; each solve
    computes two small matrix-vector products and updates DAQP's workspace (allocated once), starting
    from an empty working set. Same problem, same optimum as Clarabel's, to solver tolerance; a
    returned point is checked against the constraints before it is used."""

    def __init__(self, model: Model) -> None:
        import daqp

        super().__init__(model)
        m_eq = self._n_eq
        A = self._A.toarray()
        E, G = A[:m_eq], A[m_eq:]
        u, sv, vt = np.linalg.svd(E)
        rank = int((sv > 1e-10 * sv[0]).sum())
        self._N = N = vt[rank:].T  # (nz, dof)
        Ep = vt[:rank].T @ np.diag(1.0 / sv[:rank]) @ u[:, :rank].T  # (nz, m_eq): E^+
        P = self._P.toarray()
        P = P + np.triu(P, 1).T  # cvxpy hands the upper triangle
        self._H = N.T @ P @ N
        self._GN = G @ N
        # z_p = Ep e, with e = b[:m_eq] = b0 + B theta (first rows); f = N'(P z_p + q); h = b[m_eq:] - G z_p
        zp0, zpB = Ep @ self._b0[:m_eq], Ep @ self._B[:m_eq]
        self._zp0, self._zpB = zp0, zpB
        self._f0 = N.T @ (P @ zp0 + self._q0)
        self._fT = N.T @ (P @ zpB + self._Q)
        self._h0 = self._b0[m_eq:] - G @ zp0
        self._hT = self._B[m_eq:] - G @ zpB
        # mostly zeros (a bound parameter moves one row): sparse products per solve
        sparse = lambda m: sp.csr_array(np.where(np.abs(m) > 1e-14 * max(1.0, np.abs(m).max()), m, 0.0))  # noqa: E731
        self._fT, self._hT, self._zpB, self._Psp, self._Qsp = map(sparse, (self._fT, self._hT, zpB, P, self._Q))
        # the four maps of theta stacked: one sparse product per solve (row by row the same sums)
        self._M = sp.csr_array(sp.vstack([self._fT, self._hT, self._zpB, self._Qsp]))
        cuts = np.cumsum([0, self._fT.shape[0], self._hT.shape[0], self._zpB.shape[0], self._Qsp.shape[0]])
        self._parts = tuple(slice(int(a), int(b)) for a, b in itertools.pairwise(cuts))
        self._sense = np.zeros(self._GN.shape[0], dtype=np.intc)
        self._lower = np.full(self._GN.shape[0], -1e30)  # one-sided rows: G N y <= h
        self._solver = daqp.Model()
        settings = self._solver.settings
        settings["presolve"] = 0  # presolve drops rows that are redundant for the first data: later bounds would be lost
        self._solver.settings = settings
        self._ready = False

    def solve(self, qp: QPInput) -> QPResult:
        m = self.model
        theta = self.theta(qp)
        mapped = self._M @ theta
        f_t, h_t, zp_t, q_t = (mapped[sl] for sl in self._parts)
        f = self._f0 + f_t
        h = self._h0 + h_t
        try:
            if not self._ready:
                flag, _ = self._solver.setup(self._H, f, self._GN, h, self._lower)
                if flag < 0:
                    raise RuntimeError(f"setup exit flag {flag}")
                self._ready = True
            else:
                # a cold start each time: DAQP 0.11 warm-started from the previous working set can call a
                # primal-infeasible QP solved (seen in the tests), so the working set is cleared
                self._solver.update(f=f, bupper=h, sense=self._sense)
            y, _, exitflag, info = self._solver.solve()
        except Exception as exc:  # a solver that raises is a fault of this step, not of the run
            self._ready = False
            return _infeasible(m.cfg, "error", 0, f"DAQP raised {type(exc).__name__}: {exc}")
        iters = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        if exitflag == -1:
            return _infeasible(m.cfg, "PrimalInfeasible", iters)
        if exitflag < 1:
            self._ready = False  # start the next solve from a fresh workspace
            why = DAQP_FLAGS.get(int(exitflag), "unknown")
            return _infeasible(m.cfg, f"exitflag {exitflag}", iters, f"DAQP exit flag {exitflag} ({why})")
        y = np.asarray(y, dtype=float)
        if (self._GN @ y - h).max() > 1e-5 * max(1.0, float(np.abs(h).max())):  # never trust an infeasible "optimum"
            self._ready = False
            return _infeasible(m.cfg, "violated", iters, "DAQP returned a point that violates the constraints")
        z = self._zp0 + zp_t + self._N @ y
        obj = 0.5 * z @ (self._Psp @ z) + (self._q0 + q_t) @ z
        return self.result(qp, theta, z, obj, iters, "Solved")


def _infeasible(cfg: Config, status: str, iterations: int, fault: str = "") -> QPResult:
    n = cfg.horizon_steps
    nan = np.full(n + 1, np.nan)
    return QPResult(False, nan, nan.copy(), np.full(n, np.nan), float("inf"), iterations, status, fault)
