"""The world of one episode, stepped in the blocks of the paper's Fig. 1: observe -> predict ->
plan -> move -> events.

Who is in it: a stream of AVs (``bmpc.traffic``, ``bmpc.vehicle.AV``) and ``sim.pedestrians``
pedestrians. Pedestrian 0 is the paper's: on the near sidewalk at t = 0, walking toward +x, on the
episode's own random streams (``bmpc.seeding.streams``). Every other pedestrian j has its own
streams (``pedestrian_streams``), arrives at a time ~ U(0, ``sim.arrival_window``) (at the first step
at or after it) from one of four origins with equal probability (either end of the near sidewalk,
either end of the far sidewalk; ``bmpc.frame``), has their own traits and decides independently
with the ground-truth model.

Each step of dt:

1. *observe*: every pedestrian in the scene is observed at their true position plus Gaussian noise
   (``predictor.measurement_sd``), labelled with who they are (the AVs know which observation
   belongs to whom; nothing else of the truth reaches them). A walker with a ``visible`` rule (a
   scenario's occluder) is observed from the first step the rule lets an AV see them on (and from
   then on: the track is kept); until then no AV knows of them;
2. *predict*: one predictor (Kalman filter + hybrid automaton + learned gap model) per pedestrian;
3. *plan*: every AV, front-most first, is driven by one call, ``controller.plan(ego, rectangles,
   leader, pedestrians)``, whatever the controller: the retained modes of every pedestrian
   (``Prediction.retained``) as rectangles (B-MPC uses them), every pedestrian's estimate with
   their crossing sign (the baseline uses those), and the plan just made by the AV ahead as the
   ``leader``. The B-MPC instance (a compiled QP) is shared; each AV has its own baseline FSM;
4. *move*: the pedestrians by the ground-truth behaviour, the AVs by the Euler step;
5. *events*: collisions (true footprints touching at any moment of the step, both moving linearly
   over it: ``swept_overlap``, so no ``dt`` lets a body pass through another), overlaps of two AVs'
   footprints (``av_overlap``, which the spawn hold should prevent), arrivals at the destination,
   new AVs while any pedestrian is still to come or active. Nothing else happens after a collision
   (both go on), so every episode is complete.

The episode ends when every pedestrian has crossed or walked past the decision zone (``done``) and
every AV has left, or at ``sim.time_cap`` (then ``time_capped`` is set).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from bmpc.config import Config, config_hash
from bmpc.control import BMPC, EgoState, Plan, emergency
from bmpc.control.types import Controller, check_pedestrians, checked_obstacles
from bmpc.controllers import CONTROLLERS, REGISTRY, build
from bmpc.frame import Frame
from bmpc.pedestrian.behaviour import TruePedestrian, draw_traits
from bmpc.pedestrian.gap_probability import Acceptance
from bmpc.pedestrian.predictor import Prediction, Predictor
from bmpc.record import PREDICTION_STRIDE, AVTrack, EpisodeLog, Event, PedTrack
from bmpc.seeding import pedestrian_streams, streams
from bmpc.traffic import Spawn, TrafficStream
from bmpc.vehicle import AV, arrived, lane_clear, overlaps_leader, swept_overlap

ORIGINS = (("near", 1), ("near", -1), ("far", 1), ("far", -1))


class Traffic(Protocol):
    """Where AVs come from: ``bmpc.traffic.TrafficStream`` (the paper's), or a scenario's fixed AVs."""

    def initial(self) -> list[Spawn]: ...

    def poll(self, t: float, last: tuple[float, float] | None) -> Spawn | None: ...


Visibility = Callable[[tuple[float, float], np.ndarray], bool]
"""(pedestrian's world position, every AV's centre x) -> can some AV see them?"""


class Probe(Protocol):
    """Sees every predictor call and every control step (``bmpc bench`` replays them)."""

    def predicted(self, seconds: float, gap_started: bool) -> None: ...

    def planned(
        self, ego: EgoState, obstacles: list[np.ndarray], leader: np.ndarray | None, pedestrians: list, plan: Plan, on_course: list[bool]
    ) -> None: ...


@dataclass
class Walker:
    """One pedestrian of the episode: the truth, the AVs' predictor of them, and their log."""

    id: int
    arrival_t: float
    truth: TruePedestrian
    predictor: Predictor
    measurement: np.random.Generator
    track: PedTrack
    visible: Visibility | None = None  # None: seen from arrival
    present: bool = False
    observed_t: float | None = None  # first step the AVs observed them
    prediction: Prediction | None = None
    exit_t: float | None = None


def walker(
    cfg: Config,
    model: Acceptance,
    j: int,
    arrival: float,
    truth: TruePedestrian,
    measurement: np.random.Generator,
    frame_seen: bool = False,
    visible: Visibility | None = None,
) -> Walker:
    """Pedestrian ``j`` (the truth, arriving at ``arrival``) with the AVs' predictor of them.

    The predictor infers the pedestrian's frame from the first observation (they enter at one end
    of a sidewalk, walking toward the crosswalk); ``frame_seen`` hands it the frame instead, for a
    scripted pedestrian who appears mid-scene (where the first position cannot tell the way).
    ``visible``: who can see them (default: every AV, from their arrival)."""
    fr = truth.frame
    info = {"intent": truth.traits.intent, "speed": truth.traits.speed, "side": fr.side, "direction": fr.direction, "arrival_t": arrival}
    return Walker(j, arrival, truth, Predictor(cfg, model, fr if frame_seen else None), measurement, PedTrack(info), visible)


def place_pedestrians(cfg: Config, model: Acceptance, seed: int, index: int) -> list[Walker]:
    """Every pedestrian of episode ``index``, in order of their id (see the module docstring)."""
    out = []
    for j in range(cfg.sim.pedestrians):
        if j == 0:
            rng = streams(seed, index)
            arrival, (side, direction) = 0.0, ORIGINS[0]
        else:
            rng = pedestrian_streams(seed, index, j)
            arrival = float(rng.placement.uniform(0.0, cfg.sim.arrival_window))
            side, direction = ORIGINS[int(rng.placement.integers(len(ORIGINS)))]
        truth = TruePedestrian(cfg, draw_traits(cfg, rng.traits), rng.motion, rng.decision, Frame.of(cfg, side, direction))
        out.append(walker(cfg, model, j, arrival, truth, rng.measurement))
    return out


class Obstacles:
    """What the controllers get from every pedestrian's prediction at one step."""

    def __init__(self, cfg: Config, walkers: list[Walker]) -> None:
        rects: list[np.ndarray] = []
        self.owner: list[int] = []  # the pedestrian of each rectangle sequence
        self.is_cross: list[bool] = []
        self.on_course: list[bool] = []  # Mode.on_course: what mpc.crosswalk_right_of_way protects
        pedestrians: list[tuple[float, ...]] = []
        self.estimates: list[emergency.Estimate] = []  # what the emergency layer sees: the measured estimates
        self.retained: dict[int, tuple] = {}
        for w in walkers:
            pred = w.prediction
            kept = pred.retained(cfg.predictor)
            self.retained[w.id] = kept
            rects += [m.rects for m in kept]
            self.owner += [w.id] * len(kept)
            self.is_cross += [m.name != "keep" for m in kept]
            self.on_course += [m.on_course for m in kept]
            sign = w.predictor.frame.crossing_sign
            pedestrians.append((*pred.position.tolist(), *pred.velocity.tolist(), sign))
            if cfg.safety.emergency_brake:
                self.estimates.append(emergency.Estimate(w.id, *pred.position, *pred.velocity, *pred.variances))
        # checked once for every AV's plan of the step (the controllers' checks pass them through)
        self.rects = checked_obstacles(cfg.horizon_steps, rects)
        self.pedestrians = check_pedestrians(pedestrians)


class World:
    def __init__(
        self,
        cfg: Config,
        model: Acceptance,
        controller: str,
        seed: int,
        index: int,
        bmpc: BMPC | None = None,
        probe: Probe | None = None,
        walkers: list[Walker] | None = None,
        traffic: Traffic | None = None,
    ) -> None:
        """``controller``: a name of ``bmpc.controllers.REGISTRY``; ``bmpc``: a compiled B-MPC to
        reuse (a shared controller: one instance plans for every AV; ignored for the others);
        ``walkers``: the pedestrians (default: ``place_pedestrians``; scripted ones for scenarios);
        ``traffic``: the AVs (default: the episode's ``TrafficStream``)."""
        if controller not in REGISTRY:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
        self.cfg, self.kind, self.probe = cfg, controller, probe
        rng = streams(seed, index)
        self.traffic = traffic if traffic is not None else TrafficStream(cfg, rng.traffic)
        self.walkers = walkers if walkers is not None else place_pedestrians(cfg, model, seed, index)
        shared = REGISTRY[controller].shared  # one instance for every AV (B-MPC), or one per AV (the FSM)
        self._shared = (bmpc if bmpc is not None else build(controller, cfg)) if shared else None
        self.avs: dict[int, AV] = {}  # spawn order = front-most first
        self.controllers: dict[int, Controller] = {}
        meta = {"seed": seed, "index": index, "controller": controller, "config_hash": config_hash(cfg), "pedestrians": len(self.walkers)}
        self.log = EpisodeLog(meta=meta)
        self._next_id = 0
        self._walk_predicted: set[tuple[int, int]] = set()  # (AV, pedestrian)
        self._in_contact: set[tuple[int, int]] = set()  # (AV, pedestrian) or (AV, -1) with the AV ahead
        self._emergency: set[int] = set()  # AVs the emergency layer braked at the last step
        for s in self.traffic.initial():
            self._spawn(s.x, s.v, 0.0)

    # -- who is in the scene ------------------------------------------------------------------
    def _spawn(self, x: float, v: float, t: float) -> None:
        i = self._next_id
        self.avs[i] = AV(i, x, v)
        self.log.avs[i] = AVTrack(spawn_t=t)
        self.controllers[i] = self._shared if self._shared is not None else build(self.kind, self.cfg)
        self._next_id += 1

    @property
    def present(self) -> list[Walker]:
        return [w for w in self.walkers if w.present]

    @property
    def pedestrians_done(self) -> bool:
        return all(w.present and w.truth.done for w in self.walkers)

    def _event(self, kind: str, t: float, text: str, av: int = -1, ped: int = -1, value: float = float("nan"), **kw) -> None:
        self.log.events.append(Event(kind, t, av, ped, float(value), text, **kw))

    # -- one step -----------------------------------------------------------------------------
    def step(self, k: int) -> None:
        cfg = self.cfg
        t = round(k * cfg.dt, 10)
        for w in self.walkers:
            if not w.present and w.arrival_t <= t + 1e-9:
                w.present = True
        ids = np.fromiter(self.avs.keys(), dtype=np.int64, count=len(self.avs))
        xs = np.array([av.x for av in self.avs.values()])
        vs = np.array([av.v for av in self.avs.values()])
        walkers = self.present
        for w in walkers:
            if w.observed_t is None and (w.visible is None or w.visible(w.truth.position, xs)):
                w.observed_t = t
        seen = [w for w in walkers if w.observed_t is not None]
        for w in seen:
            self._observe_and_predict(w, t, ids, xs, vs)
        obstacles = Obstacles(cfg, seen)
        for w in walkers:
            _log_pedestrian(w, t, obstacles.retained.get(w.id, ()))
        plans = self._plan(t, obstacles)
        before = ({i: av.x for i, av in self.avs.items()}, {w.id: w.truth.position for w in walkers})  # for the swept contact test
        for w in walkers:  # move
            decision = w.truth.step(t, ids, xs, vs)
            if decision is not None:
                verdict = "accepted" if decision.accepted else "rejected"
                text = f"pedestrian {w.id}: gap {decision.features[0]:.2f} s {verdict} (p_true {decision.p_true:.2f})"
                self._event("decision", t, text, ped=w.id, value=decision.features[0], accepted=decision.accepted)
        for av_id, av in self.avs.items():
            av.step(cfg.dt, plans[av_id].accel)
        self._events(round((k + 1) * cfg.dt, 10), before)

    def _observe_and_predict(self, w: Walker, t: float, ids, xs, vs) -> None:
        px, py = w.truth.position
        z = np.array([px, py]) + w.measurement.normal(0.0, self.cfg.predictor.measurement_sd, size=2)
        t0 = time.perf_counter()
        w.prediction = pred = w.predictor.update(t, z, ids, xs, vs)
        if self.probe is not None:
            self.probe.predicted(time.perf_counter() - t0, pred.gap_started)
        if pred.gap_started:
            self._event("gap_start", t, f"pedestrian {w.id}: gap starts, p = {pred.gap_p:.2f}", ped=w.id, value=pred.gap_p)

    def _plan(self, t: float, obstacles: Obstacles) -> dict[int, Plan]:
        """Every AV's plan, front-most first, each seeing the plan of the AV ahead."""
        plans: dict[int, Plan] = {}
        leader_plan: Plan | None = None
        shared = {}  # a shared B-MPC prepares the step's obstacles once for every AV
        if isinstance(self._shared, BMPC) and self.avs:
            shared["prepared"] = self._shared.prepare(obstacles.rects, obstacles.on_course)
        for av_id, av in self.avs.items():
            ego = EgoState(av.x, av.v, av.a)
            leader = leader_plan.x[1:] if leader_plan is not None else None
            plan = self.controllers[av_id].plan(ego, obstacles.rects, leader, obstacles.pedestrians, obstacles.on_course, **shared)
            braking = av_id in self._emergency
            plan, trigger = emergency.check(self.cfg, ego, plan, obstacles.estimates, braking)
            if trigger is not None and not braking:  # one event per intervention, at its onset
                self._event("emergency", t, plan.reason, av=av_id, ped=trigger.ped, value=ego.v)
            (self._emergency.add if trigger is not None else self._emergency.discard)(av_id)
            if self.probe is not None:
                self.probe.planned(ego, obstacles.rects, leader, obstacles.pedestrians, plan, obstacles.on_course)
            self._walk_predictions(t, av_id, plan, obstacles)
            if plan.status == "fallback":
                self._event("fallback", t, plan.reason, av=av_id, value=ego.v)
            _log_av(self.log.avs[av_id], t, ego, plan, self.cfg.dt)
            self.log.control_steps += 1
            plans[av_id] = leader_plan = plan
        return plans

    def _walk_predictions(self, t: float, av_id: int, plan: Plan, obstacles: Obstacles) -> None:
        """The AV predicts a pedestrian's walk when a predicted crossing of theirs first enters its
        constraints (a crossing mode has an active window within its horizon). Only B-MPC predicts."""
        if not REGISTRY[self.kind].predicts:
            return
        for side, cross, ped in zip(plan.sides, obstacles.is_cross, obstacles.owner, strict=True):
            if side != "none" and cross and (av_id, ped) not in self._walk_predicted:
                self._walk_predicted.add((av_id, ped))
                p_cross = next(w.prediction.p_cross for w in self.walkers if w.id == ped)
                self._event("walk_predicted", t, f"AV {av_id} predicts the walk of pedestrian {ped}", av=av_id, ped=ped, value=p_cross)

    def _events(self, t: float, before: tuple[dict, dict]) -> None:
        """After the move, at time ``t``: contacts (at any moment of the step just made: both moved
        linearly from their positions ``before`` it), arrivals, spawns, pedestrians leaving."""
        cfg, log = self.cfg, self.log
        present = self.present
        av_before, ped_before = before
        pairs = [(av_id, av, w) for av_id, av in self.avs.items() for w in present]
        position = {w.id: w.truth.position for w in present}  # after the move
        if all(lane_clear(cfg, ped_before.get(w.id, position[w.id])[1], position[w.id][1]) for w in present):
            hits = [False] * len(pairs)  # nobody near the lane (most steps)
        else:
            now = np.array([position[w.id] for _, _, w in pairs]).reshape(-1, 2)
            then = np.array([ped_before.get(w.id, position[w.id]) for _, _, w in pairs]).reshape(-1, 2)
            x0 = np.array([av_before.get(av_id, av.x) for av_id, av, _ in pairs])
            x1 = np.array([av.x for _, av, _ in pairs])
            hits = swept_overlap(cfg, x0, x1, (then[:, 0], then[:, 1]), (now[:, 0], now[:, 1])).tolist()  # every pair at once
        for (av_id, av, w), hit in zip(pairs, hits, strict=True):
            key = (av_id, w.id)
            if hit and key not in self._in_contact:
                px, py = position[w.id]
                text = f"collision at AV speed {av.v:.2f} m/s, x {av.x:.2f}, pedestrian {w.id} ({px:.2f}, {py:.2f})"
                self._event("collision", t, text, av=av_id, ped=w.id, value=av.v)
            (self._in_contact.add if hit else self._in_contact.discard)(key)
        for lead, av in itertools.pairwise(self.avs.values()):  # front-most first
            hit = overlaps_leader(cfg, av.x, lead.x)
            key = (av.id, -1)
            if hit and key not in self._in_contact:
                text = f"AV {av.id} overlaps AV {lead.id} ahead at spacing {av.x - lead.x:.2f} m"
                self._event("av_overlap", t, text, av=av.id, value=av.x - lead.x)
            (self._in_contact.add if hit else self._in_contact.discard)(key)
        for av_id in [i for i, av in self.avs.items() if arrived(cfg, av.x)]:
            log.avs[av_id].arrival_t = t
            del self.avs[av_id]
        if not self.pedestrians_done:
            rear = list(self.avs.values())[-1] if self.avs else None
            new = self.traffic.poll(t, (rear.x, rear.v) if rear is not None else None)
            if new is not None:
                self._spawn(new.x, new.v, t)
        for w in present:
            if w.truth.done and w.exit_t is None:
                w.exit_t = t

    @property
    def finished(self) -> bool:
        return self.pedestrians_done and not self.avs

    def close(self, time_capped: bool, wall_s: float) -> EpisodeLog:
        """The episode's log, with every pedestrian's outcome."""
        log = self.log
        nan = float("nan")
        for w in self.walkers:
            truth = w.truth
            w.track.info.update(
                {
                    "accepted_gap": nan if truth.accepted_gap is None else truth.accepted_gap,
                    "walk_start": nan if truth.walk_start is None else truth.walk_start,
                    "exit_t": nan if w.exit_t is None else w.exit_t,
                    "observed_t": nan if w.observed_t is None else w.observed_t,
                }
            )
            log.peds[w.id] = w.track
        last = max((w.track.t[-1] for w in self.walkers if w.track.t), default=0.0)
        log.meta.update({"n_avs": len(log.avs), "time_capped": time_capped, "duration_s": last})
        log.wall_time_s = wall_s
        return log


def _log_pedestrian(w: Walker, t: float, retained: tuple) -> None:
    track, truth, pred = w.track, w.truth, w.prediction
    track.t.append(t)
    (x, y), (vx, vy) = truth.position, truth.velocity
    for key, value in (("x", x), ("y", y), ("vx", vx), ("vy", vy), ("state", int(truth.state))):
        track.truth[key].append(value)
    est = track.estimate
    if pred is None:  # not observed yet: no AV knows of them
        for values in est.values():
            values.append(float("nan") if values is not est["state"] else -1)
        track.boxes.append(np.zeros((0, 4)))
        track.box_cross.append(np.zeros(0, bool))
        return
    est["x"].append(pred.position[0])
    est["y"].append(pred.position[1])
    est["vx"].append(pred.velocity[0])
    est["vy"].append(pred.velocity[1])
    est["state"].append(int(pred.state))
    est["p_cross"].append(pred.p_cross)
    est["gap_p"].append(pred.gap_p)
    rows = [m.rects[PREDICTION_STRIDE - 1 :: PREDICTION_STRIDE] for m in retained]
    track.boxes.append(np.concatenate(rows) if rows else np.zeros((0, 4)))
    per_mode = len(rows[0]) if rows else 0  # every mode logs the same rows of its horizon
    track.box_cross.append(np.repeat(np.array([m.name != "keep" for m in retained], bool), per_mode))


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
    track.plan_x.append(np.asarray(plan.x[PREDICTION_STRIDE::PREDICTION_STRIDE], dtype=float))
