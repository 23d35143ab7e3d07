"""The rule-based baseline of Section IV-B (Fig. 6): Maintain Speed, Accelerate, Yield, Hard Stop.

InCW is 1 from when a pedestrian ahead starts walking laterally to cross (estimated lateral speed
above ``baseline.cross_vy``, or already on the road) until they have completely crossed the AV lane.
With InCW = 1 the AV stops ``stop_margin`` before the pedestrian's near edge with
a = -v^2 / (2 dist_stop): in Yield when that is within the comfortable deceleration d_comf, with
the comfortable jerk limits; otherwise in Hard Stop, with the hard bounds. With InCW = 0 it
accelerates back to v_ref (Accelerate) or holds it (Maintain Speed). A car-following term keeps the
spacing L + gap_0 + h v to the AV ahead. The baseline ignores the predicted rectangles: it reacts
only to the pedestrians' current estimates (x, y, vx, vy[, crossing sign]): the sign is +1 for a
pedestrian from the near sidewalk (crossing toward +y, the default) and -1 for one from the far
sidewalk, for whom the test is mirrored (``bmpc.frame``). It yields to every pedestrian whose InCW is
set. One instance per AV (it keeps its FSM state).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from bmpc.config import Config
from bmpc.control.types import EgoState, Plan, rollout, validate
from bmpc.frame import Frame


class BaselineFSM:
    def __init__(self, config: Config | None = None) -> None:
        self.config = config if config is not None else Config()
        self.state = "maintain"
        frames = {side: Frame.of(self.config, side) for side in ("near", "far")}
        # per side: the frame and the far edge of the AV lane in it (what a crossing has cleared)
        self._frames = {side: (f, f.lane_y(self.config)[1]) for side, f in frames.items()}

    def in_crosswalk(self, ego: EgoState, ped: np.ndarray) -> bool:
        """InCW for one pedestrian estimate (x, y, vx, vy[, crossing sign])."""
        cfg = self.config
        road, half_body = cfg.road, cfg.pedestrian.body_size / 2
        est = np.asarray(ped, dtype=float).tolist()  # floats: cheaper than numpy's scalars, the same arithmetic
        x, y, _, vy = est[:4]
        frame, lane_far = self._frames["far" if len(est) > 4 and est[4] < 0 else "near"]
        y, vy = frame.y(y), frame.vy(vy)  # as if from the near sidewalk
        ahead = x + half_body < ego.x - cfg.vehicle.length / 2  # not yet reached by the AV's front
        walking = vy > cfg.baseline.cross_vy or y > road.near_curb_y
        cleared = y - half_body > lane_far
        return bool(ahead and walking and not cleared)

    def plan(
        self,
        ego: EgoState,
        obstacles: Sequence[np.ndarray] = (),
        leader: np.ndarray | None = None,
        pedestrians: Sequence[Sequence[float]] = (),
        on_course: Sequence[bool] | None = None,  # B-MPC only
    ) -> Plan:
        t0 = time.perf_counter()
        cfg = self.config
        ego, obs, lead, peds = validate(cfg, ego, obstacles, leader, pedestrians)
        veh, b, dt = cfg.vehicle, cfg.baseline, cfg.dt
        crossing = [p for p in peds if self.in_crosswalk(ego, p)]
        if crossing:
            nearest = max(p[0] for p in crossing)  # the first one the AV would reach
            dist = (ego.x - veh.length / 2 - veh.dx_uncertainty) - (nearest + cfg.pedestrian.body_size / 2 + b.stop_margin)
            a_req = -(ego.v**2) / (2 * dist) if dist > 0.01 else veh.a_min_hard
            if ego.v < 0.05 and dist > -0.5:
                a_req = 0.0  # stopped: hold
            self.state = "yield" if a_req >= veh.a_min_comf else "hard-stop"
            target = max(a_req, veh.a_min_hard)
        else:
            self.state = "accelerate" if ego.v < veh.v_ref - 0.1 else "maintain"
            target = min(veh.a_max_comf, b.speed_gain * (veh.v_ref - ego.v))
        if lead is not None:
            v_lead = max((lead[0] - lead[1]) / dt, 0.0)
            spacing = ego.x - (lead[0] + dt * v_lead)  # lead[0] is at t + dt; the leader drives toward -x
            desired = veh.length + veh.standstill_gap + cfg.traffic.min_time_gap * ego.v
            target = min(target, b.gap_gain * (spacing - desired) + b.rel_speed_gain * (v_lead - ego.v))
        _, _, lo, hi = veh.limits(self.state == "hard-stop")
        target = min(max(target, veh.a_min_hard), veh.a_max_comf)
        accel = float(min(max(target, ego.a + lo * dt), ego.a + hi * dt))  # np.clip's order, on floats
        accels = np.empty(cfg.horizon_steps)
        accels.fill(accel)
        x, v, a = rollout(cfg, ego, accels)
        return Plan(float(a[0]), x, v, a, float("nan"), ("none",) * len(obs), "rule", self.state, "", time.perf_counter() - t0, 0, 0)
