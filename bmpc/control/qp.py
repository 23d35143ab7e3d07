"""The B-MPC quadratic program on the hot path: its inputs, results and the two solvers.

The problem itself (eq. 2-3, its variables, constraints and cost) is written once in cvxpy in
``bmpc.control.model``, which compiles it into a ``QPData``: plain arrays, the QP
1/2 z'Pz + q(theta)'z + d(theta), A z + s = b(theta), s in the cones (the zero cone, equalities,
first; then the nonnegative cone), with q, b and d affine in the parameter values theta. Nothing
here imports cvxpy: a simulation's workers get the compiled data and never compile (nor import
cvxpy). Two backends solve it: ``DaqpQP`` (``mpc.solver = "daqp"``, default) eliminates the
equalities once and hands the dense QP in the control inputs to DAQP, a dual active-set solver;
``ClarabelQP`` (``mpc.solver = "clarabel"``, the interior-point reference) feeds Clarabel
directly, updating only q and b in place. ``bmpc.control.model.CvxpyQP`` solves the same problem
through ``Problem.solve``; tests check that all three agree.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import NamedTuple

import clarabel
import numpy as np
import scipy.sparse as sp

from bmpc.config import Config
from bmpc.jit import all_finite, kernel

try:  # the routine scipy's CSR-times-vector product calls, without its dispatch (about 8 us a call)
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
except ImportError:  # pragma: no cover - a scipy that moved it: the public product, the same sums
    _csr_matvec = None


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


VARIANTS = tuple((p, f) for p in (False, True) for f in (False, True))
"""The four compiled variants of the QP: (position bounds set, car-following bounds set)."""


def qp_variant(qp: QPInput, big: float) -> tuple[bool, bool]:
    """(position bounds set, car-following bounds set): which compiled variant can hold ``qp``."""
    return _variant(qp.lo, qp.hi, qp.lead, big)


@kernel
def _variant(lo: np.ndarray, hi: np.ndarray, lead: np.ndarray, big: float) -> tuple[bool, bool]:
    """``qp_variant``: some lo above -big or hi below big; some lead above -big (finite bounds: validated)."""
    positions = False
    for k in range(len(lo)):
        if lo[k] > -big or hi[k] < big:
            positions = True
            break
    following = False
    for k in range(len(lead)):
        if lead[k] > -big:
            following = True
            break
    return positions, following


class QPResult(NamedTuple):
    """One QP's answer (a named tuple: made at every solve, it costs a fraction of a frozen dataclass)."""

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
DAQP_INF = 1e30  # DAQP's infinity: its default fval_bound (no bound)
# Clarabel statuses that mean "no plan exists within these bounds"; every other non-solved status is a fault.
INFEASIBLE = ("PrimalInfeasible", "AlmostPrimalInfeasible", "DualInfeasible", "AlmostDualInfeasible")


def csr_times(m: sp.csr_array, x: np.ndarray) -> np.ndarray:
    """``m @ x`` for a CSR array and a float vector: the very sums of scipy's product (each row's
    nonzeros added in order into a zero), by the routine it calls."""
    if _csr_matvec is None:
        return m @ x
    out = np.zeros(m.shape[0])
    _csr_matvec(m.shape[0], m.shape[1], m.indptr, m.indices, m.data, x, out)
    return out


def objective_constant(weights: tuple[float, float, float], n: int, v_ref: float, qp: QPInput) -> float:
    """The part of J that does not depend on the decision variables: w_t (r/s_x)^2 + w_j
    (a_prev/s_du)^2 + w_s N (v_ref/s_v)^2 (``weights``: the three normalized weights)."""
    wt, wj, ws = weights
    return wt * qp.target**2 + wj * qp.a_prev**2 + ws * n * v_ref**2


@dataclass(frozen=True, eq=False)
class QPData:
    """One compiled variant of the QP, as plain arrays (``bmpc.control.model.compile_qp``)."""

    config: str  # config_hash of the configuration it was compiled from
    variant: tuple[bool, bool]  # (position bounds, car-following rows)
    P: sp.csc_array  # the upper triangle of P
    A: sp.csc_array
    q0: np.ndarray  # q(theta) = q0 + Q theta
    d0: float  # d(theta) = d0 + D theta
    b0: np.ndarray  # b(theta) = b0 + B theta
    Q: np.ndarray
    D: np.ndarray
    B: np.ndarray
    ix: tuple[int, int, int]  # where x, v and a start in z
    n_eq: int  # rows of the zero cone (first)
    n_ineq: int  # rows of the nonnegative cone
    at: dict[str, slice]  # where each QPInput field goes in theta
    theta_base: dict[bool, np.ndarray]  # theta with every field 0: the limits, by ``hard``
    weights: tuple[float, float, float]  # w_target, w_jerk, w_speed, normalized (``objective_constant``)

    def theta(self, qp: QPInput) -> np.ndarray:
        """The parameter vector, in the compiled order (the same values as ``Model.values``)."""
        out = self.theta_base[qp.hard].copy()
        _fill_theta(out, self._starts, qp.x0, qp.v0, qp.a_prev, qp.target, qp.lo, qp.hi, qp.lead)
        return out

    @functools.cached_property
    def _starts(self) -> np.ndarray:
        """Where each field of ``THETA_FIELDS`` starts in theta (-1: not a parameter of this variant)."""
        unknown = set(self.at) - set(THETA_FIELDS)
        if unknown:  # a parameter _fill_theta would leave out
            raise ValueError(f"QPData.at has fields _fill_theta does not fill: {sorted(unknown)}")
        return np.array([self.at[f].start if f in self.at else -1 for f in THETA_FIELDS], dtype=np.int64)


THETA_FIELDS = ("x0", "v0", "a_prev", "target", "lo", "hi", "lead")  # QPInput's parameters, in ``_fill_theta``'s order


@kernel
def _fill_theta(out, starts, x0, v0, a_prev, target, lo, hi, lead) -> None:
    """``QPData.theta``: each field's value at its start (the scalars one entry, the bounds N)."""
    if starts[0] >= 0:
        out[starts[0]] = x0
    if starts[1] >= 0:
        out[starts[1]] = v0
    if starts[2] >= 0:
        out[starts[2]] = a_prev
    if starts[3] >= 0:
        out[starts[3]] = target
    _put(out, starts[4], lo)
    _put(out, starts[5], hi)
    _put(out, starts[6], lead)


@kernel
def _put(out, start, values) -> None:
    """out[start:start + len(values)] = values (start -1: nothing)."""
    if start >= 0:
        for k in range(len(values)):
            out[start + k] = values[k]


class CompiledQP:
    """A solver of one compiled variant (``QPData``), built once per controller."""

    def __init__(self, cfg: Config, data: QPData) -> None:
        self.cfg, self.data = cfg, data

    def theta(self, qp: QPInput) -> np.ndarray:
        return self.data.theta(qp)

    def constant_terms(self, qp: QPInput, theta: np.ndarray) -> tuple[float, float, float]:
        """The parts of J beside the solver's objective: d0, D theta and ``objective_constant``
        (``result`` adds them to it, in this order)."""
        data = self.data
        return data.d0, float(data.D @ theta), objective_constant(data.weights, self.cfg.horizon_steps, self.cfg.vehicle.v_ref, qp)

    def result(self, qp: QPInput, theta: np.ndarray, z: np.ndarray, obj: float, iters: int, status: str) -> QPResult:
        """A QPResult from the solver's z and objective (without d(theta) and the constant of J)."""
        cfg, n = self.cfg, self.cfg.horizon_steps
        ix, iv, ia = self.data.ix
        d0, d_theta, constant = self.constant_terms(qp, theta)
        cost = float(obj) + d0 + d_theta + constant
        if not (all_finite(z) and math.isfinite(cost)):
            return infeasible(cfg, status, iters, f"{type(self).__name__} returned NaN or inf ({status})")
        return QPResult(True, z[ix : ix + n + 1], z[iv : iv + n + 1], z[ia : ia + n], cost, iters, status)  # views of the solver's own z


class ClarabelQP(CompiledQP):
    """The compiled QP fed to Clarabel directly; only q and b change between solves (``mpc.solver
    = "clarabel"``, the interior-point reference)."""

    def __init__(self, cfg: Config, data: QPData) -> None:
        super().__init__(cfg, data)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False  # keeps data updates allowed
        # far tighter than the defaults (1e-8): the reference for the DAQP path, whose active-set solution is exact
        # (at 1e-10 a closed-loop episode drifted by 3e-5 m/s^2; at 1e-12 Clarabel sometimes stops for lack of progress)
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = settings.tol_ktratio = 1e-11
        self._solver = clarabel.DefaultSolver(data.P, data.q0.copy(), data.A, data.b0.copy(), self._cones(), settings)

    def _cones(self) -> list:
        """The zero cone (the equalities, first), then the nonnegative cone; empty ones left out."""
        cones = []
        if self.data.n_eq > 0:
            cones.append(clarabel.ZeroConeT(self.data.n_eq))
        if self.data.n_ineq > 0:
            cones.append(clarabel.NonnegativeConeT(self.data.n_ineq))
        return cones

    def solve(self, qp: QPInput, beat: float = math.inf) -> QPResult:
        """``beat`` is not used: an interior-point method has no bound to stop at (``DaqpQP.solve``)."""
        theta, data = self.theta(qp), self.data
        q = data.q0 + data.Q @ theta
        b = data.b0 + data.B @ theta
        try:
            self._solver.update(q=q, b=b)
            sol = self._solver.solve()
        except Exception as exc:  # a solver that raises is a fault of this step, not of the run
            return infeasible(self.cfg, "error", 0, f"Clarabel raised {type(exc).__name__}: {exc}")
        status = str(sol.status).split(".")[-1]
        iters = int(sol.iterations)
        if sol.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
            return infeasible(self.cfg, status, iters, "" if status in INFEASIBLE else f"Clarabel status {status}")
        return self.result(qp, theta, np.asarray(sol.x, dtype=float), float(sol.obj_val), iters, status)


class DaqpQP(CompiledQP):
    """The compiled QP with the equalities eliminated, solved by DAQP, a dual active-set solver
    (``mpc.solver = "daqp"``, default).

    The equalities (initial state and dynamics) E z = e(theta) are eliminated once: z = z_p(theta)
    + N y with N an orthonormal basis of ker E and z_p = E^+ e(theta) (both from the SVD of E), so
    the QP in y (one coordinate per control input) has the dense, positive definite Hessian N'PN
    and the inequality rows G N y <= h(theta) - G z_p(theta). All matrices are constant. Each solve
    first takes the unconstrained optimum y = -H^{-1} f(theta) (``free``: H from its Cholesky factor;
    y, its rows' residuals and its z are affine in theta, so one sparse product gives them, compiled
    with the residuals first, ``_unconstrained``): when it
    meets every row it is the QP's optimum, the point DAQP's first iteration (an empty working set)
    would stop at, and DAQP is not called (most QPs of a simulation: nothing binds). Otherwise DAQP's
    workspace (allocated once) is updated and solved from an empty working set.
    Same problem, same optimum as Clarabel's, to solver tolerance; a point DAQP returns is checked
    against the constraints before it is used."""

    def __init__(self, cfg: Config, data: QPData) -> None:
        import daqp

        super().__init__(cfg, data)
        m_eq = data.n_eq
        A = data.A.toarray()
        E, G = A[:m_eq], A[m_eq:]
        u, sv, vt = np.linalg.svd(E)
        rank = int((sv > 1e-10 * sv[0]).sum())
        self._N = N = vt[rank:].T  # (nz, dof)
        Ep = vt[:rank].T @ np.diag(1.0 / sv[:rank]) @ u[:, :rank].T  # (nz, m_eq): E^+
        P = data.P.toarray()
        P = P + np.triu(P, 1).T  # cvxpy hands the upper triangle
        self._H = N.T @ P @ N
        self._GN = G @ N
        # z_p = Ep e, with e = b[:m_eq] = b0 + B theta (first rows); f = N'(P z_p + q); h = b[m_eq:] - G z_p
        zp0, zpB = Ep @ data.b0[:m_eq], Ep @ data.B[:m_eq]
        self._zp0 = zp0
        self._f0 = N.T @ (P @ zp0 + data.q0)
        self._h0 = data.b0[m_eq:] - G @ zp0
        # mostly zeros (a bound parameter moves one row): sparse products per solve
        sparse = lambda m: sp.csr_array(np.where(np.abs(m) > 1e-14 * max(1.0, np.abs(m).max()), m, 0.0))  # noqa: E731
        self._fT, self._hT, self._zpB, self._Psp, self._Qsp = map(
            sparse, (N.T @ (P @ zpB + data.Q), data.B[m_eq:] - G @ zpB, zpB, P, data.Q)
        )
        # the four maps of theta stacked: one sparse product per solve (row by row the same sums)
        self._M = sp.csr_array(sp.vstack([self._fT, self._hT, self._zpB, self._Qsp]))
        cuts = np.cumsum([0, self._fT.shape[0], self._hT.shape[0], self._zpB.shape[0], self._Qsp.shape[0]])
        self._parts = tuple(slice(int(a), int(b)) for a, b in itertools.pairwise(cuts))
        # f, h, z_p and q in one compiled product plus their constants (``_affine``)
        self._M_args = (self._M.indptr, self._M.indices, self._M.data, np.concatenate([self._f0, self._h0, zp0, data.q0]))
        # A row and its exact negation (an upper and a lower bound of one expression) go to DAQP as
        # one two-sided row, -h_j <= g_i y <= h_i: 452 rows become 251, solved in about two thirds of
        # the time. A lower bound's slack is the negated row's to the bit, so DAQP takes the same
        # steps to the same y; only where two rows are exactly as violated can it pick the other one
        # first (their order changed), which in 250 B-MPC episodes changed the iteration count of 10
        # steps and no plan
        self._upper, self._lower_of = _two_sided_rows(self._GN)
        self._A = self._GN[self._upper]
        self._sense = np.zeros(len(self._upper), dtype=np.intc)
        # The unconstrained optimum y = -H^{-1} f(theta) is affine in theta, and so are its rows' residuals
        # G N y - h(theta) and its z = z_p(theta) + N y: all three (with q(theta), for the cost) in one
        # sparse product. When it meets every row it is the QP's optimum (DAQP's own first iteration ends
        # there), and DAQP is not called (``free``: None calls it always).
        c_inv = np.linalg.inv(np.linalg.cholesky(self._H))
        h_inv = c_inv.T @ c_inv
        y_t, y_0 = -h_inv @ self._fT.toarray(), -h_inv @ self._f0  # y = y_0 + y_t theta
        free_t = np.vstack([self._GN @ y_t - self._hT.toarray(), self._zpB.toarray() + N @ y_t, data.Q])
        free_t, free_0 = sparse(free_t), np.concatenate([self._GN @ y_0 - self._h0, self._zp0 + N @ y_0, data.q0])
        n_rows, nz = self._GN.shape[0], len(zp0)
        self._free_parts = (slice(n_rows, n_rows + nz), slice(n_rows + nz, n_rows + 2 * nz))  # z, q
        # ``_unconstrained``'s arguments after theta (the map, its constant, the residual rows, P)
        p_csr = (self._Psp.indptr, self._Psp.indices, self._Psp.data)
        self.free: tuple | None = (free_t.indptr, free_t.indices, free_t.data, free_0, n_rows, *p_csr)
        self._solver = daqp.Model()
        settings = self._solver.settings
        settings["presolve"] = 0  # presolve drops rows that are redundant for the first data: later bounds would be lost
        self._solver.settings = settings
        self._bound: float | None = DAQP_INF  # the fval_bound in DAQP's settings (None: unknown)
        self._chol_inv = c_inv  # L^{-1}, H = L L' (``_fval_bound``)
        self._ready = False

    def _fval_bound(self, qp: QPInput, theta: np.ndarray, f: np.ndarray, zp: np.ndarray, q: np.ndarray, beat: float) -> float:
        """DAQP's ``fval_bound`` for a QP whose cost must be below ``beat``. DAQP's objective is
        1/2 |u|^2 with u = L'y + L^{-1} f, that is 1/2 y'Hy + f'y + 1/2 |L^{-1} f|^2; the cost J is
        that objective in y plus 1/2 z_p'P z_p + q'z_p (z = z_p + N y) and the constants of
        ``result``. The margin, 1e-9 of the terms' sizes, is far above their rounding (about 1e-16
        of them), so a QP that could beat ``beat`` is never cut short."""
        v = self._chol_inv @ f
        half_vv = 0.5 * float(v @ v)
        at_zp = 0.5 * float(zp @ csr_times(self._Psp, zp)) + float(q @ zp)
        const = sum(self.constant_terms(qp, theta))
        terms = abs(beat) + abs(const) + abs(at_zp) + half_vv + 1.0
        return beat - const - at_zp + half_vv + 1e-9 * terms

    def solve(self, qp: QPInput, beat: float = math.inf) -> QPResult:
        """``beat``: the cost of the best plan found so far (inf: none). Where DAQP runs, it stops
        as soon as its objective, which never decreases from one iteration to the next and bounds
        the optimum from below, is above ``beat`` plus a relative 1e-9 (``_fval_bound``): this QP
        cannot have the lower cost then, and it is returned infeasible (status "NotBetter": no plan
        cheaper than ``beat`` here, whether the QP is infeasible or dearer).
        A QP whose optimum is below ``beat``, or within that margin of it, is solved to its end,
        so the cheapest feasible QP of a step comes out as without the bound."""
        theta = self.theta(qp)
        if self.free is not None:
            mapped, pz = np.empty(len(self.free[3])), np.empty(len(self._zp0))
            if _unconstrained(theta, *self.free, mapped, pz):  # every row met (NaN is not): one iteration of the active-set method
                z, q = (mapped[sl] for sl in self._free_parts)
                return self.result(qp, theta, z, 0.5 * z @ pz + q @ z, 1, "Solved")
        mapped = np.empty(len(self._M_args[3]))
        _affine(theta, *self._M_args, mapped)
        f, h, zp, q = (mapped[sl] for sl in self._parts)  # this solve's own buffer
        try:
            upper, lower = np.empty(len(self._upper)), np.empty(len(self._upper))
            if not self._ready:  # the workspace set up on a QP that y = 0 meets (DAQP's setup refuses an infeasible one)
                upper[:], lower[:] = 1.0, -1e30  # one-sided: the update gives each row its bounds
                flag, _ = self._solver.setup(self._H, np.zeros_like(f), self._A, upper, lower)
                if flag < 0:
                    raise RuntimeError(f"setup exit flag {flag}")
                self._ready = True
            _bounds(h, self._upper, self._lower_of, upper, lower)
            bound = self._fval_bound(qp, theta, f, zp, q, beat) if beat < math.inf else DAQP_INF
            if bound != self._bound:  # a settings write only when it changes (inf for most QPs)
                settings = self._solver.settings
                settings["fval_bound"] = bound
                self._solver.settings = settings
                self._bound = bound
            # a cold start each time: DAQP 0.11 warm-started from the previous working set can call a
            # primal-infeasible QP solved (seen in the tests), so the working set is cleared
            self._solver.update(f=f, bupper=upper, blower=lower, sense=self._sense)
            y, _, exitflag, info = self._solver.solve()
        except Exception as exc:  # a solver that raises is a fault of this step, not of the run
            self._ready, self._bound = False, None  # the next solve sets its bound again
            return infeasible(self.cfg, "error", 0, f"DAQP raised {type(exc).__name__}: {exc}")
        iters = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        if exitflag == -1:
            return infeasible(self.cfg, "PrimalInfeasible" if self._bound == DAQP_INF else "NotBetter", iters)
        if exitflag < 1:
            self._ready = False  # start the next solve from a fresh workspace
            why = DAQP_FLAGS.get(int(exitflag), "unknown")
            return infeasible(self.cfg, f"exitflag {exitflag}", iters, f"DAQP exit flag {exitflag} ({why})")
        y = np.asarray(y, dtype=float)
        residual = self._GN @ y
        residual -= h
        worst = residual.max()
        # never trust an infeasible "optimum" (h's scale, at least 1, only matters past 1e-5; NaN is caught below)
        if worst > 1e-5 and worst > 1e-5 * max(1.0, float(np.abs(h).max())):
            self._ready = False
            return infeasible(self.cfg, "violated", iters, "DAQP returned a point that violates the constraints")
        z = zp
        z += self._N @ y
        obj = 0.5 * z @ csr_times(self._Psp, z) + q @ z
        return self.result(qp, theta, z, obj, iters, "Solved")


def _two_sided_rows(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """DAQP's rows of the inequalities G y <= h: each row of G once, in order (``upper``), with the
    row that is exactly its negation (``lower_of``, -1: none), which becomes its lower bound."""
    rows: dict[bytes, list[int]] = {}
    for i, row in enumerate(G):
        rows.setdefault(row.tobytes(), []).append(i)
    upper, lower_of, taken = [], [], set()
    for i, row in enumerate(G):
        if i in taken:
            continue
        j = next((j for j in rows.get((-row).tobytes(), ()) if j > i and j not in taken), -1)
        taken.add(j)
        upper.append(i)
        lower_of.append(j)
    return np.array(upper, dtype=np.int64), np.array(lower_of, dtype=np.int64)


@kernel
def _bounds(h: np.ndarray, upper: np.ndarray, lower_of: np.ndarray, out_upper: np.ndarray, out_lower: np.ndarray) -> None:
    """The two-sided rows' bounds from h: h of the row, and -h of its negation (-1e30: none)."""
    for k in range(len(upper)):
        out_upper[k] = h[upper[k]]
        j = lower_of[k]
        out_lower[k] = -h[j] if j >= 0 else -1e30


@kernel
def _csr_rows(out: np.ndarray, first: int, last: int, indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, x: np.ndarray) -> None:
    """out[i] = row i of a CSR matrix times x, i = first..last-1: scipy's sums (``csr_times``: each
    row's nonzeros added in order into a zero)."""
    for i in range(first, last):
        s = 0.0
        for jj in range(indptr[i], indptr[i + 1]):
            s += data[jj] * x[indices[jj]]
        out[i] = s


@kernel
def _affine(theta, indptr, indices, data, const, out) -> None:
    """out = a CSR matrix times theta plus ``const`` (scipy's row sums, then the constant:
    ``csr_times`` and an addition)."""
    _csr_rows(out, 0, len(const), indptr, indices, data, theta)
    for i in range(len(const)):
        out[i] += const[i]


@kernel
def _unconstrained(theta, indptr, indices, data, const, n_rows, p_indptr, p_indices, p_data, mapped, pz) -> bool:
    """The free path of ``DaqpQP.solve``: ``mapped`` = the free map times theta plus its constant, its
    first ``n_rows`` rows (the residuals) first; if every one is <= 0, the rest (z, then q), and ``pz``
    = P z. Returns whether every row was met; when one is not, the rest is left unset."""
    m = len(const)
    _csr_rows(mapped, 0, n_rows, indptr, indices, data, theta)
    for i in range(n_rows):
        mapped[i] += const[i]
        if not mapped[i] <= 0.0:
            return False
    _csr_rows(mapped, n_rows, m, indptr, indices, data, theta)
    for i in range(n_rows, m):
        mapped[i] += const[i]
    _csr_rows(pz, 0, len(pz), p_indptr, p_indices, p_data, mapped[n_rows : n_rows + len(pz)])
    return True


def infeasible(cfg: Config, status: str, iterations: int, fault: str = "") -> QPResult:
    n = cfg.horizon_steps
    nan = np.full(n + 1, np.nan)
    return QPResult(False, nan, nan.copy(), np.full(n, np.nan), float("inf"), iterations, status, fault)
