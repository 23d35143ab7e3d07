"""One simulated episode of Section IV-A: a stream of AVs and one pedestrian.

The episode starts when the pedestrian appears on the near sidewalk ``pedestrian.start_distance``
before the decision zone (the road is already populated, see ``bmpc.traffic``). Each step of dt:

1. the AVs observe the pedestrian's position with Gaussian noise (``predictor.measurement_sd``)
   and the predictor (hybrid automaton + learned gap model) updates: nothing of the truth (intent,
   decisions, traits) reaches the AVs;
2. every AV plans, front-most first, each seeing the plan just made by the AV ahead as its
   ``leader``: B-MPC gets the retained modes (``Prediction.retained``: by default every mode) as
   obstacles, the baseline the pedestrian's estimated position and Kalman velocity;
3. the AVs move by the Euler step, the pedestrian by the ground-truth behaviour;
4. collisions (overlap of the true footprints) are recorded as events; nothing else happens
   to either party (the AV drives on, the pedestrian walks on), so every episode is complete;
   so are overlaps of two AVs' footprints (``av_overlap``), which the spawn hold should prevent;
5. AVs whose front reaches the destination leave; new AVs spawn while the pedestrian is active.

The episode ends when the pedestrian has crossed or walked past the decision zone (``done``) and
every AV has left, or at ``sim.time_cap`` (then ``time_capped`` is set).
"""

from __future__ import annotations

import itertools
import time
from typing import Protocol

import numpy as np

from bmpc.config import Config, config_hash
from bmpc.control import BMPC, BaselineFSM, EgoState, Plan
from bmpc.pedestrian.behaviour import TruePedestrian, draw_traits
from bmpc.pedestrian.gap_model import GapModel
from bmpc.pedestrian.predictor import Prediction, Predictor
from bmpc.record import AVTrack, EpisodeLog
from bmpc.seeding import streams
from bmpc.traffic import TrafficStream

CONTROLLERS = ("bmpc", "baseline")
PREDICTION_STRIDE = 5  # rows of the horizon kept in the recording: every 0.5 s


class _Obstacles:
    """What a controller of each kind gets from one prediction."""

    def __init__(self, cfg: Config, pred: Prediction) -> None:
        kept = pred.retained(cfg.predictor)
        self.rects = [m.rects for m in kept]
        self.is_cross = [m.name != "keep" for m in kept]
        self.pedestrians = [(pred.position[0], pred.position[1], pred.velocity[0], pred.velocity[1])]


def _footprints_overlap(cfg: Config, av_x: float, ped_x: float, ped_y: float) -> bool:
    veh, half_b = cfg.vehicle, cfg.pedestrian.body_size / 2
    y0 = cfg.road.lane_center_y
    return abs(av_x - ped_x) <= veh.length / 2 + half_b and abs(ped_y - y0) <= veh.width / 2 + half_b


class Probe(Protocol):
    """Sees every predictor call and every control step (``bmpc bench`` replays them)."""

    def predicted(self, seconds: float, gap_started: bool) -> None: ...

    def planned(self, ego: EgoState, obstacles: list[np.ndarray], leader: np.ndarray | None, pedestrians: list, plan: Plan) -> None: ...


def run_episode(
    cfg: Config, model: GapModel, controller: str, seed: int, index: int, bmpc: BMPC | None = None, probe: Probe | None = None
) -> EpisodeLog:
    """Simulate episode ``index`` of run ``seed`` with ``controller`` ("bmpc" or "baseline")."""
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    wall0 = time.perf_counter()
    rng = streams(seed, index)
    traffic = TrafficStream(cfg, rng.traffic)
    ped = TruePedestrian(cfg, draw_traits(cfg, rng.traits), rng.motion, rng.decision)
    predictor = Predictor(cfg, model)
    if controller == "bmpc" and bmpc is None:
        bmpc = BMPC(cfg)
    log = EpisodeLog(
        meta={
            "seed": seed,
            "index": index,
            "controller": controller,
            "config_hash": config_hash(cfg),
            "intent": ped.traits.intent,
            "ped_speed": ped.traits.speed,
        }
    )
    dt, n_cap = cfg.dt, round(cfg.sim.time_cap / cfg.dt)
    # AV state: id -> [x, v, a_prev]; the dict keeps spawn order (front-most first).
    avs: dict[int, list[float]] = {}
    fsms: dict[int, BaselineFSM] = {}
    next_id = 0
    walk_predicted_by: set[int] = set()
    in_contact: set[int] = set()

    def spawn(x: float, v: float, t: float) -> None:
        nonlocal next_id
        avs[next_id] = [x, v, 0.0]
        log.avs[next_id] = AVTrack(spawn_t=t)
        if controller == "baseline":
            fsms[next_id] = BaselineFSM(cfg)
        next_id += 1

    for s in traffic.initial():
        spawn(s.x, s.v, 0.0)
    time_capped = True
    exit_t: float | None = None  # when the pedestrian left the scene (done)
    for k in range(n_cap):
        t = round(k * dt, 10)
        ids = np.fromiter(avs.keys(), dtype=np.int64, count=len(avs))
        xs = np.array([s[0] for s in avs.values()])
        vs = np.array([s[1] for s in avs.values()])
        z = np.array([ped.x, ped.y]) + rng.measurement.normal(0.0, cfg.predictor.measurement_sd, size=2)
        t_pred = time.perf_counter()
        pred = predictor.update(t, z, ids, xs, vs)
        if probe is not None:
            probe.predicted(time.perf_counter() - t_pred, pred.gap_started)
        obstacles = _Obstacles(cfg, pred)
        _log_pedestrian(log, t, ped, pred, obstacles)
        if pred.gap_started:
            log.events.append({"t": t, "kind": "gap_start", "av": -1, "value": pred.gap_p, "text": f"gap starts, p = {pred.gap_p:.2f}"})
        # plan, front-most first
        leader_plan: Plan | None = None
        for av_id, state in avs.items():
            ego = EgoState(state[0], state[1], state[2])
            leader = leader_plan.x[1:] if leader_plan is not None else None
            if controller == "bmpc":
                plan = bmpc.plan(ego, obstacles.rects, leader)
                # The AV predicts the walk when a predicted crossing first enters its constraints
                # (a crossing mode has an active window within its horizon).
                constrained = any(side != "none" and cross for side, cross in zip(plan.sides, obstacles.is_cross, strict=True))
                if constrained and av_id not in walk_predicted_by:
                    walk_predicted_by.add(av_id)
                    log.events.append(
                        {"t": t, "kind": "walk_predicted", "av": av_id, "value": pred.p_cross, "text": "AV predicts the walk"}
                    )
            else:
                plan = fsms[av_id].plan(ego, (), leader, obstacles.pedestrians)
            if probe is not None:
                probe.planned(ego, obstacles.rects, leader, obstacles.pedestrians, plan)
            if plan.status == "fallback":
                log.events.append({"t": t, "kind": "fallback", "av": av_id, "value": ego.v, "text": plan.reason})
            _log_av(log.avs[av_id], t, ego, plan, dt)
            state[2] = plan.accel
            leader_plan = plan
            log.control_steps += 1
        # move
        decision = ped.step(t, ids, xs, vs)
        if decision is not None:
            text = f"gap {decision.features[0]:.2f} s {'accepted' if decision.accepted else 'rejected'} (p_true {decision.p_true:.2f})"
            log.events.append(
                {"t": t, "kind": "decision", "av": -1, "value": float(decision.features[0]), "text": text, "accepted": decision.accepted}
            )
        for state in avs.values():
            state[0] -= dt * state[1]
            state[1] = max(state[1] + dt * state[2], 0.0)
        t_next = round((k + 1) * dt, 10)
        for av_id, state in avs.items():
            hit = _footprints_overlap(cfg, state[0], ped.x, ped.y)
            if hit and av_id not in in_contact:
                text = f"collision at AV speed {state[1]:.2f} m/s, x {state[0]:.2f}, pedestrian ({ped.x:.2f}, {ped.y:.2f})"
                log.events.append({"t": t_next, "kind": "collision", "av": av_id, "value": state[1], "text": text})
            (in_contact.add if hit else in_contact.discard)(av_id)
        order = list(avs.items())  # front-most first
        for (lead_id, lead), (av_id, state) in itertools.pairwise(order):
            hit = state[0] - lead[0] < cfg.vehicle.length
            key = -1 - av_id  # contact between AVs, keyed apart from pedestrian contacts
            if hit and key not in in_contact:
                text = f"AV {av_id} overlaps AV {lead_id} ahead at spacing {state[0] - lead[0]:.2f} m"
                log.events.append({"t": t_next, "kind": "av_overlap", "av": av_id, "value": state[0] - lead[0], "text": text})
            (in_contact.add if hit else in_contact.discard)(key)
        for av_id in [i for i, s in avs.items() if s[0] - cfg.vehicle.length / 2 <= cfg.road.destination_x]:
            log.avs[av_id].arrival_t = t_next
            del avs[av_id]
        if not ped.done:
            rear = list(avs.values())[-1] if avs else None
            new = traffic.poll(t_next, (rear[0], rear[1]) if rear is not None else None)
            if new is not None:
                spawn(new.x, new.v, t_next)
        if ped.done and exit_t is None:
            exit_t = t_next
        if ped.done and not avs:
            time_capped = False
            break
    log.meta.update(
        {
            "accepted_gap": float("nan") if ped.accepted_gap is None else ped.accepted_gap,
            "walk_start": float("nan") if ped.walk_start is None else ped.walk_start,
            "n_avs": len(log.avs),
            "ped_exit_t": float("nan") if exit_t is None else exit_t,
            "time_capped": time_capped,
            "duration_s": log.t[-1] if log.t else 0.0,
        }
    )
    log.wall_time_s = time.perf_counter() - wall0
    return log


def _log_pedestrian(log: EpisodeLog, t: float, ped: TruePedestrian, pred: Prediction, obstacles: _Obstacles) -> None:
    log.t.append(t)
    for key, value in (("x", ped.x), ("y", ped.y), ("vx", ped.vx), ("vy", ped.vy), ("state", int(ped.state))):
        log.truth[key].append(value)
    est = log.estimate
    est["x"].append(pred.position[0])
    est["y"].append(pred.position[1])
    est["vx"].append(pred.velocity[0])
    est["vy"].append(pred.velocity[1])
    est["state"].append(int(pred.state))
    est["p_cross"].append(pred.p_cross)
    est["gap_p"].append(pred.gap_p)
    rows = [r[PREDICTION_STRIDE - 1 :: PREDICTION_STRIDE] for r in obstacles.rects]
    log.boxes.append(np.concatenate(rows) if rows else np.zeros((0, 4)))


def _log_av(track: AVTrack, t: float, ego: EgoState, plan: Plan, dt: float) -> None:
    track.t.append(t)
    track.x.append(ego.x)
    track.v.append(ego.v)
    track.a.append(plan.accel)
    track.jerk.append((plan.accel - ego.a) / dt)
    track.status.append(plan.status)
    track.state.append(plan.state)
    track.sides.append(",".join(plan.sides))
    track.cost.append(plan.cost)
    track.solve_time_s.append(plan.solve_time_s)
    track.iterations.append(plan.iterations)
    track.windows.append(plan.windows)
    track.combinations.append(plan.combinations)
