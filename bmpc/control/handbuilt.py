"""The B-MPC QP built by hand as sparse matrices, independently of cvxpy.

Two uses: the tests check the cvxpy model against it (solved by PIQP, another solver), and
``bmpc bench`` solves it with the Clarabel Python API, matrices built once and only q and b
updated in place: the floor for this formulation.

z = [x_0..x_N, v_0..v_N, a_0..a_{N-1}];  J = 1/2 z'Pz + q'z + c, with constraints l <= Az <= u.
"""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp

from bmpc.config import Config
from bmpc.control.qp import QPInput, qp_variant


class HandBuiltQP:
    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        n, dt, _veh, w = cfg.horizon_steps, cfg.dt, cfg.vehicle, cfg.mpc
        self.n = n
        nx, nv = n + 1, n + 1
        self.ix, self.iv, self.ia = 0, nx, nx + nv
        self.nz = nx + nv + n
        self.wt, self.wj = w.w_target / w.scale_x**2, w.w_jerk / w.scale_du**2
        self.wa, self.ws = w.w_acc / w.scale_a**2, w.w_speed / w.scale_v**2
        P = sp.lil_array((self.nz, self.nz))
        P[self.ix + n, self.ix + n] = 2 * self.wt
        for k in range(1, n + 1):
            P[self.iv + k, self.iv + k] = 2 * self.ws
        diff = np.eye(n) - np.eye(n, k=-1)
        qa = 2 * self.wa * np.eye(n) + 2 * self.wj * diff.T @ diff
        for i in range(n):
            for j in range(n):
                if qa[i, j] != 0.0:
                    P[self.ia + i, self.ia + j] = qa[i, j]
        self.P = sp.csc_array(P)
        rows: list[dict[int, float]] = []
        self.n_eq = 0

        def row(entries: dict[int, float]) -> None:
            rows.append(entries)

        ix, iv, ia = self.ix, self.iv, self.ia
        row({ix: 1.0})
        row({iv: 1.0})
        for k in range(n):
            row({ix + k + 1: 1.0, ix + k: -1.0, iv + k: dt})
            row({iv + k + 1: 1.0, iv + k: -1.0, ia + k: -dt})
        self.n_eq = len(rows)
        self.r_v = len(rows)
        for k in range(n + 1):
            row({iv + k: 1.0})
        self.r_a = len(rows)
        for k in range(n):
            row({ia + k: 1.0})
        self.r_du = len(rows)
        row({ia: 1.0})  # a_0 - a_prev
        for k in range(1, n):
            row({ia + k: 1.0, ia + k - 1: -1.0})
        self.r_x = len(rows)
        for k in range(n):
            row({ix + k + 1: 1.0})
        self.r_lead = len(rows)
        for k in range(n):
            row({ix + k + 1: 1.0, iv + k + 1: -cfg.traffic.min_time_gap})
        A = sp.lil_array((len(rows), self.nz))
        for r, entries in enumerate(rows):
            for c, value in entries.items():
                A[r, c] = value
        self.A = sp.csc_array(A)
        self.m = len(rows)

    def vectors(self, qp: QPInput) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """q, l, u and the constant c for one QP."""
        cfg, n, dt = self.cfg, self.n, self.cfg.dt
        veh, big = cfg.vehicle, cfg.mpc.inactive_bound
        q = np.zeros(self.nz)
        q[self.ix + n] = -2 * self.wt * qp.target
        q[self.iv + 1 : self.iv + n + 1] = -2 * self.ws * veh.v_ref
        q[self.ia] = -2 * self.wj * qp.a_prev
        c = self.wt * qp.target**2 + self.wj * qp.a_prev**2 + self.ws * n * veh.v_ref**2
        a_lo, a_hi, j_lo, j_hi = veh.limits(qp.hard)
        lo, hi = np.full(self.m, -big * 10), np.full(self.m, big * 10)
        lo[0] = hi[0] = qp.x0
        lo[1] = hi[1] = qp.v0
        lo[2 : self.n_eq] = hi[2 : self.n_eq] = 0.0
        lo[self.r_v : self.r_a], hi[self.r_v : self.r_a] = veh.v_min, veh.v_max
        lo[self.r_a : self.r_du], hi[self.r_a : self.r_du] = a_lo, a_hi
        lo[self.r_du : self.r_x], hi[self.r_du : self.r_x] = j_lo * dt, j_hi * dt
        lo[self.r_du] += qp.a_prev
        hi[self.r_du] += qp.a_prev
        lo[self.r_x : self.r_lead], hi[self.r_x : self.r_lead] = qp.lo, qp.hi
        lo[self.r_lead :] = qp.lead
        return q, lo, hi, c

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.n
        return z[self.ix : self.ix + n + 1], z[self.iv : self.iv + n + 1], z[self.ia : self.ia + n]


def solve_piqp(hb: HandBuiltQP, qp: QPInput) -> tuple[bool, float, np.ndarray]:
    """Solve with PIQP, an interior-point solver independent of Clarabel: (feasible, cost, z)."""
    import piqp

    q, lo, hi, c = hb.vectors(qp)
    m_eq = hb.n_eq
    solver = piqp.SparseSolver()
    solver.settings.verbose = False
    solver.settings.eps_abs = 1e-9
    solver.settings.eps_rel = 1e-10
    A = sp.csc_matrix(hb.A)
    solver.setup(sp.csc_matrix(hb.P), q, A[:m_eq], lo[:m_eq], A[m_eq:], lo[m_eq:], hi[m_eq:])
    status = solver.solve()
    if status != piqp.PIQP_SOLVED:
        return False, float("inf"), np.full(hb.nz, np.nan)
    z = np.asarray(solver.result.x)
    return True, float(0.5 * z @ (hb.P @ z) + q @ z + c), z


class ClarabelFloor:
    """The hand-built QP through the Clarabel Python API; only q and b change between solves.

    Like ``BMPC.solve_qp``, it keeps four solvers, without the rows of bounds that are not set."""

    def __init__(self, hb: HandBuiltQP) -> None:
        self.hb = hb
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        self._variants = {}
        for positions in (False, True):
            for leader in (False, True):
                rows = np.r_[np.arange(hb.n_eq, hb.r_x), np.arange(hb.r_x, hb.r_lead)[: hb.n if positions else 0]]
                if leader:
                    rows = np.r_[rows, np.arange(hb.r_lead, hb.m)]
                ineq = hb.A[rows]
                A = sp.vstack([hb.A[: hb.n_eq], ineq, -ineq]).tocsc()
                cones = [clarabel.ZeroConeT(hb.n_eq), clarabel.NonnegativeConeT(2 * len(rows))]
                solver = clarabel.DefaultSolver(sp.triu(hb.P).tocsc(), np.zeros(hb.nz), A, np.zeros(A.shape[0]), cones, settings)
                self._variants[(positions, leader)] = (rows, solver)

    def solve(self, qp: QPInput) -> tuple[bool, float, int]:
        rows, solver = self._variants[qp_variant(qp, self.hb.cfg.mpc.inactive_bound)]
        q, lo, hi, c = self.hb.vectors(qp)
        m_eq = self.hb.n_eq
        solver.update(q=q, b=np.concatenate([lo[:m_eq], hi[rows], -lo[rows]]))
        sol = solver.solve()
        ok = sol.status in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)
        return ok, float(sol.obj_val) + c if ok else float("inf"), int(sol.iterations)
