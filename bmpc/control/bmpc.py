"""The Behavior-aware MPC (Section III-C to III-E).

``BMPC.plan`` solves eq. (2)-(3) over the 5 s horizon with the predicted pedestrian rectangles as
collision constraints (eq. 4-5, ``collision``). The disjunction "yield or pass" is handled in one of
two ways:

- ``mode="side-fixed"`` (default): every window of active rows gets one side; each combination of
  sides is a convex QP (DAQP through ``DaqpQP`` by default, ``mpc.solver = "clarabel"``: Clarabel
  through ``ClarabelQP``); the cheapest feasible one wins. Combinations
  that provably cannot be feasible (a bound outside the set reachable within the acceleration and
  speed limits, or crossing lower and upper bounds) are not solved.
- ``mode="mixed-integer"``: one binary per obstacle and active row with big-M, solved by SCIP
  through cvxpy (``mixed_integer``): the exact reference, for offline use.

Escalation: the comfortable limits first (status "optimal"); if no combination is feasible, the
hard bounds ("optimal-hard"); with ``predictor.standing_may_go`` (careful profile), then the
obstacles of the pedestrians' present courses only (``Mode.on_course``: without the crossings
that may or may not happen; too late to keep a way to stop for those, the AV passes); if that
fails too, the strongest braking the hard bounds allow, accel = max(a_min_hard,
ego.a + j_min_hard dt, -v/dt) ("fallback", with the reason). A solver
fault (the solver raises, returns NaN, reports a numerical error or runs out of iterations) gives
that fallback at once, its reason naming the fault: a plan is always returned.
The controller keeps no state between calls: one instance serves any number of AVs.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from bmpc.config import Config, config_hash
from bmpc.control.collision import Window, merge, reachable, side_bounds, unbounded, windows, with_clearance, yield_only
from bmpc.control.qp import VARIANTS, ClarabelQP, DaqpQP, QPData, QPInput, QPResult, qp_variant
from bmpc.control.types import EgoState, Plan, check_obstacles, no_reverse, rollout, validate
from bmpc.jit import kernel

if TYPE_CHECKING:
    from bmpc.control.model import Model

MODES = ("side-fixed", "mixed-integer")


@dataclasses.dataclass(frozen=True)
class Prepared:
    """One step's obstacles as ``BMPC.plan`` uses them (``BMPC.prepare``)."""

    source: tuple[np.ndarray, ...]  # as given (the present-courses re-plan picks from these)
    obs: list[np.ndarray]  # checked, with the crosswalk clearance
    row: tuple[bool, ...]  # on_course per obstacle
    wins: list[Window]  # the windows sides are assigned to (merged in side-fixed mode)
    n_windows: int  # before merging


def check_compiled(cfg: Config, compiled: Mapping[tuple[bool, bool], QPData]) -> None:
    """``compiled`` holds the four variants, each compiled from ``cfg``."""
    want = config_hash(cfg)
    if set(compiled) != set(VARIANTS):
        raise ValueError(f"compiled QP data must hold the four variants, got {sorted(compiled)}")
    for variant, data in compiled.items():
        if data.variant != variant or data.config != want:
            raise ValueError(f"compiled QP data {variant} is of config {data.config} variant {data.variant}, not of this config ({want})")


class BMPC:
    def __init__(
        self, config: Config | None = None, mode: str = "side-fixed", compiled: Mapping[tuple[bool, bool], QPData] | None = None
    ) -> None:
        """``compiled``: ``bmpc.control.model.compile_variants`` of this configuration, compiled
        elsewhere (a simulation's client ships it to its workers: they neither compile nor import
        cvxpy); None compiles here."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.config = config if config is not None else Config()
        self.mode = mode
        if compiled is None:
            from bmpc.control.model import compile_variants

            compiled = compile_variants(self.config)
        check_compiled(self.config, compiled)
        # The QP compiled four times: with and without the position bounds and the car-following
        # rows; ``solve_qp`` picks the smallest one that holds every bound that is set.
        backend = DaqpQP if self.config.mpc.solver == "daqp" else ClarabelQP
        self._fast = {variant: backend(self.config, data) for variant, data in compiled.items()}

    @functools.cached_property
    def model(self) -> Model:
        """The cvxpy problem with every row (mixed-integer mode builds on it), built on first use."""
        from bmpc.control.model import Model

        return Model(self.config)

    # -- helpers --------------------------------------------------------------------------------
    def target(self, x0: float) -> float:
        """r_N. ``mpc.terminal_target = "moving"`` (default): where driving at v_ref toward P_ref
        takes the AV by the end of the horizon, not clipped at P_ref (AVs leave the road there, they
        do not stop there); ``"fixed"``: P_ref's x itself, as the paper writes J_target."""
        cfg = self.config
        if cfg.mpc.terminal_target == "fixed":
            return cfg.road.destination_x
        return x0 - cfg.vehicle.v_ref * cfg.horizon_s

    def lead_bounds(self, leader: np.ndarray | None) -> np.ndarray:
        cfg = self.config
        if leader is None:
            return unbounded(cfg.horizon_steps, cfg.mpc.inactive_bound)[0]  # read-only
        return leader + cfg.vehicle.length + cfg.vehicle.standstill_gap

    def qp_input(self, ego: EgoState, lo: np.ndarray, hi: np.ndarray, lead: np.ndarray, hard: bool) -> QPInput:
        return QPInput(ego.x, ego.v, ego.a, self.target(ego.x), lo, hi, lead, hard)

    def solve_qp(self, qp: QPInput, beat: float = math.inf) -> QPResult:
        """Solve one side-fixed QP on the fast path. ``beat``: the lowest cost found so far; a QP
        that provably cannot cost less may stop early and come back infeasible (``DaqpQP.solve``)."""
        return self._fast[qp_variant(qp, self.config.mpc.inactive_bound)].solve(qp, beat)

    def _fallback(self, ego: EgoState, n_obs: int, reason: str, t0: float, iterations: int, qps: int, counts=(0, 0)) -> Plan:
        cfg = self.config
        veh, dt = cfg.vehicle, cfg.dt
        accels, a = np.empty(cfg.horizon_steps), ego.a
        for k in range(cfg.horizon_steps):  # brake ever harder at the hard jerk bound (braking: the lower one)
            a = max(veh.a_min_hard, a + veh.j_min_hard * dt)
            accels[k] = a
        x, v, acc = rollout(cfg, ego, accels)  # clips a_0 at -v/dt
        return Plan(
            float(acc[0]),
            x,
            v,
            acc,
            float("inf"),
            ("none",) * n_obs,
            "fallback",
            "fallback",
            reason,
            time.perf_counter() - t0,
            iterations,
            qps,
            *counts,
        )

    # -- the controller face --------------------------------------------------------------------
    def prepare(self, obstacles: Sequence[np.ndarray] = (), on_course: Sequence[bool] | None = None) -> Prepared:
        """The obstacles checked, with their clearance and their windows: what ``plan`` needs of
        them that does not depend on the AV. A caller planning several AVs around the same
        obstacles (``bmpc.sim.world``) prepares them once per step and passes ``prepared``."""
        obs = check_obstacles(self.config.horizon_steps, obstacles)
        row = tuple(on_course) if on_course is not None else (True,) * len(obs)
        if len(row) != len(obs):
            raise ValueError(f"on_course must have one flag per obstacle ({len(obs)}), got {len(row)}")
        obs = with_clearance(self.config, obs, row)
        wins = windows(self.config, obs)
        n_windows = len(wins)
        if self.mode == "side-fixed":
            wins = merge(self.config, obs, wins, self.config.mpc.max_side_combinations)
        return Prepared(tuple(obstacles), obs, row, wins, n_windows)

    def plan(
        self,
        ego: EgoState,
        obstacles: Sequence[np.ndarray] = (),
        leader: np.ndarray | None = None,
        pedestrians: Sequence[Sequence[float]] = (),
        on_course: Sequence[bool] | None = None,
        prepared: Prepared | None = None,
    ) -> Plan:
        """``on_course``: per obstacle, is it the pedestrian's present course (``Mode.on_course``)?
        The options beyond the paper (``mpc.crosswalk_right_of_way``, ``mpc.pass_margin_s``) apply to
        those only (``bmpc.control.collision``). None: every obstacle. ``prepared``: ``prepare`` of
        these obstacles (then ``obstacles`` and ``on_course`` are not read)."""
        t0 = time.perf_counter()
        ego, _, lead, _ = validate(self.config, ego, (), leader, pedestrians)
        prep = prepared if prepared is not None else self.prepare(obstacles, on_course)
        obstacles, obs, row, wins = prep.source, prep.obs, prep.row, prep.wins
        counts = (prep.n_windows, 2 ** len(wins))
        lead_lo = self.lead_bounds(lead)
        iterations = qps = 0
        for hard in (False, True):
            if self.mode == "side-fixed":
                best, sides, it, nq = self._side_fixed(ego, obs, wins, lead_lo, hard, row)
            else:
                from bmpc.control.mixed_integer import solve_mixed_integer

                best, sides, it, nq = solve_mixed_integer(self, ego, obs, lead_lo, hard, row)
            iterations += it
            qps += nq
            if isinstance(best, str):  # a solver fault: brake, and say why
                return self._fallback(ego, len(obs), f"solver fault: {best}", t0, iterations, qps, counts)
            if best is not None:
                return self._plan_from(ego, best, obs, wins, sides, hard, t0, iterations, qps, counts)
        if self.config.predictor.standing_may_go and not all(row):
            # Too late to keep a way to stop for what may happen: plan for the present courses only.
            keep = [i for i, r in enumerate(row) if r]
            plan = self.plan(ego, [obstacles[i] for i in keep], leader, pedestrians, [True] * len(keep))
            if plan.status != "fallback":
                sides = ["none"] * len(obs)
                for i, side in zip(keep, plan.sides, strict=True):
                    sides[i] = side
                return dataclasses.replace(plan, sides=tuple(sides), reason="the present courses only: no way to stop for the others")
        return self._fallback(ego, len(obs), "infeasible within the hard bounds", t0, iterations, qps, counts)

    def windows(self, obs: list[np.ndarray]) -> list[Window]:
        """The windows side-fixed mode assigns sides to (merged, see ``collision.merge``)."""
        return merge(self.config, obs, windows(self.config, obs), self.config.mpc.max_side_combinations)

    def side_candidates(
        self, ego, obs, wins: list[Window], lead_lo, hard: bool, on_course: Sequence[bool] | None = None
    ) -> list[tuple[tuple[str, ...], QPInput]]:
        """Every side combination that is not provably infeasible, with its QP (no window: one QP).
        With ``mpc.crosswalk_right_of_way`` a window on the crosswalk offers "yield" only."""
        cfg, big = self.config, self.config.mpc.inactive_bound
        if not wins:  # one QP, no position bounds
            lo, hi = side_bounds(cfg, obs, wins, (), big)
            return [((), self.qp_input(ego, lo, hi, lead_lo, hard))]
        far, near = reachable(cfg, ego.x, ego.v, hard)
        far, near = far - 1e-9, near + 1e-9
        row = on_course if on_course is not None else (True,) * len(obs)
        choices = [("yield",) if yield_only(cfg, obs, w, row, ego.x) else ("yield", "pass") for w in wins]
        out = []
        for sides in itertools.product(*choices):
            lo, hi = side_bounds(cfg, obs, wins, sides, big, row)
            if _out_of_reach(lo, hi, far, near):
                continue  # provably infeasible: no plan within the limits reaches these bounds
            out.append((sides, self.qp_input(ego, lo, hi, lead_lo, hard)))
        return out

    def _side_fixed(self, ego, obs, wins: list[Window], lead_lo, hard: bool, on_course: Sequence[bool]):
        best: QPResult | None = None
        best_sides: tuple[str, ...] = ()
        iterations = qps = 0
        for sides, qp in self.side_candidates(ego, obs, wins, lead_lo, hard, on_course):
            res = self.solve_qp(qp, best.cost if best is not None else math.inf)
            iterations += res.iterations
            qps += 1
            if res.fault:
                return res.fault, (), iterations, qps
            if res.feasible and (best is None or res.cost < best.cost):
                best, best_sides = res, sides
        return best, best_sides, iterations, qps

    def _plan_from(
        self, ego, res: QPResult, obs, wins: list[Window], sides, hard: bool, t0: float, iterations: int, qps: int, counts=(0, 0)
    ) -> Plan:
        cfg = self.config
        per_obstacle = ["none"] * len(obs)
        for w, side in zip(wins, sides, strict=True):
            for i in w.obstacles:
                if per_obstacle[i] == "none" or side == "yield":
                    per_obstacle[i] = side
        a = res.a.copy()
        a[0] = no_reverse(ego.v, a[0], cfg.dt)
        x, v = res.x.copy(), res.v.copy()
        x[0], v[0] = ego.x, ego.v
        state = "free" if not wins else ("yield" if "yield" in sides else "pass")
        return Plan(
            accel=float(a[0]),
            x=x,
            v=v,
            a=a,
            cost=float(res.cost),
            sides=tuple(per_obstacle),
            status="optimal-hard" if hard else "optimal",
            state=state,
            solve_time_s=time.perf_counter() - t0,
            iterations=iterations,
            qps=qps,
            windows=counts[0],
            combinations=counts[1],
        )


@kernel
def _out_of_reach(lo: np.ndarray, hi: np.ndarray, far: np.ndarray, near: np.ndarray) -> bool:
    """Some row with crossing bounds (lo > hi), or bounds the reachable set [far, near] cannot meet."""
    for k in range(len(lo)):  # noqa: SIM110 - a loop numba compiles
        if lo[k] > hi[k] or hi[k] < far[k] or lo[k] > near[k]:
            return True
    return False
