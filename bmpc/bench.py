"""``bmpc bench``: time per control step of every block, on steps replayed from a simulation.

The scenario set is the control steps of ``bmpc simulate --seed 0 --n 20`` (B-MPC, side-fixed),
run in this process. Each step is classed by what the B-MPC plan needed: ``free`` (no obstacle
row active), ``active`` (at least one active, solved within the comfortable limits) or ``hard``
(escalated to the hard bounds, or fallback). Then, on the same steps:

- ``predictor``: the hybrid predictor's ``update`` (all calls; ``gap_start`` the calls where a gap
  starts and the gap model is evaluated);
- ``bmpc_side_fixed``: ``BMPC.plan`` end to end, from EgoState to Plan, every combination, with
  the backend of ``mpc.solver`` (DAQP by default; ``--set mpc.solver=clarabel`` for the reference);
- ``clarabel_floor``: the same QPs (the same number per step, same bounds) built by hand as
  matrices once and solved through the Clarabel Python API, updating q and b in place;
- ``bmpc_mixed_integer``: ``BMPC(mode="mixed-integer")`` on a seeded sample per class;
- ``baseline``: ``BaselineFSM.plan`` with the pedestrian estimates.

The side-fixed plan and the baseline replay a class's steps ``passes`` times (default 3), one pass
over all of them after the other, and a step's time is its fastest pass: what the step costs,
without the moments the machine is slower (``timeit`` takes the best of its repeats for the same
reason). That takes out short slow spells only: a slow spell longer than the passes (this
two-core VM has had them last minutes) slows every pass. The first pass alone, one time per step
as a simulation sees it, is kept beside it (``first_pass_*``). The floor is solved in one pass,
and ``ratio_to_floor`` sets it against side-fixed's first pass.

The mode rule in force (``predictor.mode_rule``; ``--set`` to compare) decides how many modes, and
so windows, each step has; the scenario records it with the most windows and side combinations seen.

JSON (``--out``, default ``runs/bench.json``): ``{"scenario": {...}, "blocks": {block: {class:
{"n", "median_ms", "p95_ms", "p99_ms", "qps_per_step"}}} (side-fixed also "first_pass_median_ms",
"first_pass_p99_ms" and "iterations_per_step": the solvers' iterations, summed over a step's QPs, the
unconstrained optimum counting one), "passes", "ratio_to_floor": {class: median
side-fixed (first pass) / median floor}, "targets": {name: {"value", "limit", "met"}}}``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from bmpc.config import Config
from bmpc.control import BMPC, BaselineFSM, EgoState, Plan
from bmpc.control.handbuilt import ClarabelFloor, HandBuiltQP
from bmpc.pedestrian.gap_probability import Acceptance
from bmpc.sim.episode import run_episode

CLASSES = ("free", "active", "hard")


@dataclass
class Step:
    ego: EgoState
    obstacles: list[np.ndarray]
    leader: np.ndarray | None
    pedestrians: list
    cls: str
    on_course: list[bool] | None = None  # Mode.on_course per obstacle, as the world passed them


@dataclass
class Capture:
    steps: list[Step] = field(default_factory=list)
    predict_s: list[float] = field(default_factory=list)
    gap_start: list[bool] = field(default_factory=list)
    windows: list[tuple[int, int]] = field(default_factory=list)  # (active windows, side combinations) per step

    def predicted(self, seconds: float, gap_started: bool) -> None:
        self.predict_s.append(seconds)
        self.gap_start.append(gap_started)

    def planned(self, ego, obstacles, leader, pedestrians, plan: Plan, on_course=None) -> None:
        cls = "hard" if plan.status in ("optimal-hard", "fallback") else ("free" if plan.state == "free" else "active")
        course = None if on_course is None else list(on_course)
        self.steps.append(Step(ego, list(obstacles), None if leader is None else np.array(leader), list(pedestrians), cls, course))
        self.windows.append((plan.windows, plan.combinations))


def _stats(seconds: list[float], qps: list[int] | None = None) -> dict:
    if not seconds:
        return {"n": 0}
    ms = np.asarray(seconds) * 1e3
    out = {"n": len(ms), "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)), "p99_ms": float(np.percentile(ms, 99))}
    if qps is not None:
        out["qps_per_step"] = float(np.mean(qps))
    return out


def _floor_qps(ctrl: BMPC, step: Step):
    """The QPs side-fixed solves for this step (the same candidates, the same escalation)."""
    wins = ctrl.windows(step.obstacles)
    lead = ctrl.lead_bounds(step.leader)
    for hard in (False, True):
        yield [qp for _, qp in ctrl.side_candidates(step.ego, step.obstacles, wins, lead, hard)]
        if step.cls != "hard":
            return


def _fastest(times: list[list[float]]) -> list[float]:
    """Each step's fastest time over the passes (``times[p][i]``: pass p, step i)."""
    return list(np.min(np.asarray(times), axis=0)) if times and times[0] else []


def run_bench(cfg: Config, model: Acceptance, n: int = 20, seed: int = 0, mi_samples: int = 30, passes: int = 3, progress=None) -> dict:
    if passes < 1:
        raise ValueError(f"passes must be at least 1, got {passes}")
    ctrl = BMPC(cfg)
    capture = Capture()
    for i in range(n):
        run_episode(cfg, model, "bmpc", seed, i, ctrl, probe=capture)
        if progress:
            progress("simulating", i + 1, n)
    by_class = {c: [s for s in capture.steps if s.cls == c] for c in CLASSES}
    blocks: dict[str, dict] = {"predictor": {}, "bmpc_side_fixed": {}, "clarabel_floor": {}, "bmpc_mixed_integer": {}, "baseline": {}}
    gs = np.asarray(capture.gap_start)
    ps = np.asarray(capture.predict_s)
    blocks["predictor"] = {"all": _stats(list(ps)), "gap_start": _stats(list(ps[gs]))}
    floor = ClarabelFloor(HandBuiltQP(cfg))
    mi = BMPC(cfg, mode="mixed-integer")
    rng = np.random.default_rng(seed)
    for c, steps in by_class.items():
        sf_t: list[list[float]] = []
        bl_t: list[list[float]] = []
        for _ in range(passes):
            sf_p, sf_q, sf_i, bl_p = [], [], [], []
            for step in steps:
                plan = ctrl.plan(step.ego, step.obstacles, step.leader, on_course=step.on_course)
                sf_p.append(plan.solve_time_s)
                sf_q.append(plan.qps)
                sf_i.append(plan.iterations)
                bl_p.append(BaselineFSM(cfg).plan(step.ego, (), step.leader, step.pedestrians).solve_time_s)
            sf_t.append(sf_p)
            bl_t.append(bl_p)
        fl_t, fl_q = [], []
        for step in steps:  # one pass: the floor is only compared at the median, with side-fixed's first pass
            t0, count = time.perf_counter(), 0
            for batch in _floor_qps(ctrl, step):
                for qp in batch:
                    floor.solve(qp)
                    count += 1
            fl_t.append(time.perf_counter() - t0)
            fl_q.append(count)
        blocks["bmpc_side_fixed"][c] = _stats(_fastest(sf_t), sf_q)
        if steps:
            first = _stats(sf_t[0])
            blocks["bmpc_side_fixed"][c].update(
                first_pass_median_ms=first["median_ms"], first_pass_p99_ms=first["p99_ms"], iterations_per_step=float(np.mean(sf_i))
            )
        blocks["clarabel_floor"][c] = _stats(fl_t, fl_q)
        blocks["baseline"][c] = _stats(_fastest(bl_t))
        sample = [steps[j] for j in rng.choice(len(steps), size=min(mi_samples, len(steps)), replace=False)] if steps else []
        mi_t = [mi.plan(s.ego, s.obstacles, s.leader, on_course=s.on_course).solve_time_s for s in sample]
        blocks["bmpc_mixed_integer"][c] = _stats(mi_t)
        if progress:
            progress(f"replaying {c}", CLASSES.index(c) + 1, len(CLASSES))
    ratio = {}
    for c in CLASSES:
        sf, fl = blocks["bmpc_side_fixed"][c], blocks["clarabel_floor"][c]
        if sf.get("n") and fl.get("median_ms"):
            ratio[c] = sf["first_pass_median_ms"] / fl["median_ms"]  # one pass each
    sf = blocks["bmpc_side_fixed"]
    # issue 21's per-step targets (free, active); the rare hard class keeps the earlier 3 ms p99
    targets = {
        "predictor median <= 0.5 ms": (blocks["predictor"]["all"].get("median_ms"), 0.5),
        "side-fixed free median <= 0.10 ms": (sf["free"].get("median_ms"), 0.10),
        "side-fixed active median <= 0.20 ms": (sf["active"].get("median_ms"), 0.20),
    }
    for c in CLASSES:
        p99 = 3.0 if c == "hard" else 0.5
        targets[f"side-fixed {c} p99 <= {p99:g} ms"] = (sf[c].get("p99_ms"), p99)
        targets[f"side-fixed {c} <= 1.5x the Clarabel floor"] = (ratio.get(c), 1.5)
    return {
        "scenario": {
            "source": f"bmpc simulate --seed {seed} --n {n} (B-MPC steps)",
            "solver": cfg.mpc.solver,
            "steps": len(capture.steps),
            "per_class": {c: len(v) for c, v in by_class.items()},
            "mode_rule": cfg.predictor.mode_rule,
            "risk_budget": cfg.predictor.risk_budget,
            "mode_threshold": cfg.predictor.mode_threshold,
            "max_windows": max((w for w, _ in capture.windows), default=0),
            "max_combinations": max((c for _, c in capture.windows), default=0),
        },
        "blocks": blocks,
        "ratio_to_floor": ratio,
        "targets": {k: {"value": v, "limit": lim, "met": None if v is None else bool(v <= lim)} for k, (v, lim) in targets.items()},
        "passes": passes,
        "paper_ms_per_solve": {"mean": 24.7, "sd": 3.1},
    }


def run_crowd_bench(cfg: Config, model: Acceptance, pedestrians: tuple[int, ...], n: int = 10, seed: int = 0, progress=None) -> dict:
    """``bmpc bench --pedestrians K,...``: B-MPC's cost per control step with K pedestrians per episode.

    For each K, the B-MPC steps of ``bmpc simulate --seed SEED --n N --set sim.pedestrians=K`` are
    captured and replayed through ``BMPC.plan`` (side-fixed, ``mpc.solver``); a step that raises is
    counted, never hidden. JSON: ``{"scenario": {...}, "per_pedestrians": {K: {"steps", "qps_per_step",
    "median_ms", "p95_ms", "p99_ms", "raised", "max_obstacles", "max_windows", "max_combinations"}},
    "targets": {...}}``; the targets are for K = 4: median <= 3 ms, p99 <= 10 ms."""
    import dataclasses

    per: dict[str, dict] = {}
    for i_k, k in enumerate(pedestrians):
        cfg_k = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, pedestrians=k))
        ctrl, capture = BMPC(cfg_k), Capture()
        for i in range(n):
            run_episode(cfg_k, model, "bmpc", seed, i, ctrl, probe=capture)
            if progress:
                progress(f"K = {k}: simulating", i + 1, n)
        times, qps, raised = [], [], 0
        for step in capture.steps:
            try:
                plan = ctrl.plan(step.ego, step.obstacles, step.leader, step.pedestrians, step.on_course)
            except Exception:  # counted: the target is that no step raises
                raised += 1
                continue
            times.append(plan.solve_time_s)
            qps.append(plan.qps)
        stats = _stats(times, qps)
        stats.update(
            {
                "steps": len(capture.steps),
                "raised": raised,
                "max_obstacles": max((len(s.obstacles) for s in capture.steps), default=0),
                "max_windows": max((w for w, _ in capture.windows), default=0),
                "max_combinations": max((c for _, c in capture.windows), default=0),
            }
        )
        per[str(k)] = stats
        if progress:
            progress("replaying", i_k + 1, len(pedestrians))
    targets = {}
    if "4" in per:
        four = per["4"]
        targets = {
            "4 pedestrians: median <= 3 ms per step": (four.get("median_ms"), 3.0),
            "4 pedestrians: p99 <= 10 ms per step": (four.get("p99_ms"), 10.0),
            "4 pedestrians: no step raises": (float(four["raised"]), 0.0),
        }
    return {
        "scenario": {
            "source": f"bmpc simulate --seed {seed} --n {n} --set sim.pedestrians=K (B-MPC steps)",
            "solver": cfg.mpc.solver,
            "mode_rule": cfg.predictor.mode_rule,
            "risk_budget": cfg.predictor.risk_budget,
            "max_side_combinations": cfg.mpc.max_side_combinations,
        },
        "per_pedestrians": per,
        "targets": {k: {"value": v, "limit": lim, "met": None if v is None else bool(v <= lim)} for k, (v, lim) in targets.items()},
    }
