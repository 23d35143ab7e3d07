import numpy as np

from bmpc.control import BaselineFSM, EgoState


def closed_loop(cfg, x0: float, v0: float, t_walk: float, steps: int = 300, speed: float = 1.25):
    """An AV under the baseline meets a pedestrian who starts crossing at x = 0 at t_walk."""
    ctrl = BaselineFSM(cfg)
    ego, rows = EgoState(x0, v0, 0.0), []
    y = cfg.road.sidewalk_y
    for k in range(steps):
        t = k * cfg.dt
        vy = speed if t >= t_walk and y < cfg.road.far_sidewalk_y else 0.0
        plan = ctrl.plan(ego, pedestrians=[(0.0, y, 0.0, vy)])
        rows.append((t, ego.x, ego.v, y, plan.state))
        ego = EgoState(ego.x - cfg.dt * ego.v, ego.v + cfg.dt * plan.accel, plan.accel)
        y += cfg.dt * vy
    return rows


def test_stops_short_and_drives_on_after_the_lane_is_clear(cfg):
    rows = closed_loop(cfg, 60.0, 15.0, t_walk=1.0, speed=0.5)  # a slow walker: the AV must stop
    half_l, body = cfg.vehicle.length / 2, cfg.pedestrian.body_size / 2
    lane_top = cfg.road.lane_y[1]
    in_lane = [r for r in rows if cfg.road.near_curb_y - body < r[3] < lane_top + body]
    assert in_lane
    # never reaches the pedestrian while they are in the lane, and comes to a stop
    assert min(r[1] - half_l for r in in_lane) > 0.0 + body
    assert min(r[2] for r in rows) < 0.1
    assert {"yield"} <= {r[4] for r in rows}
    # after the pedestrian has left the lane it accelerates back
    cleared = next(r[0] for r in rows if r[3] - body > lane_top)
    later = [r for r in rows if r[0] > cleared + 4.0]
    assert later[-1][2] > 5.0 and later[-1][4] in ("accelerate", "maintain")


def test_hard_stop_when_comfortable_braking_is_not_enough(cfg):
    rows = closed_loop(cfg, 22.0, 15.0, t_walk=0.0, steps=60)
    assert "hard-stop" in {r[4] for r in rows}


def test_ignores_a_pedestrian_walking_along_the_sidewalk(cfg):
    plan = BaselineFSM(cfg).plan(EgoState(30.0, 16.0, 0.0), pedestrians=[(0.0, cfg.road.sidewalk_y, 1.3, 0.0)])
    assert plan.state == "maintain" and abs(plan.accel) < 1e-9
    assert np.isnan(plan.cost)


def test_follows_a_slower_leader_without_closing_in(cfg):
    """The AV behind a slow AV keeps its spacing (car following), whatever the pedestrian does."""
    ctrl, ego = BaselineFSM(cfg), EgoState(60.0, 15.0, 0.0)
    lead_x, lead_v = 30.0, 8.0
    ts = np.arange(1, cfg.horizon_steps + 1) * cfg.dt
    gaps = []
    for _ in range(150):
        plan = ctrl.plan(ego, leader=lead_x - lead_v * ts)
        ego = EgoState(ego.x - cfg.dt * ego.v, ego.v + cfg.dt * plan.accel, plan.accel)
        lead_x -= cfg.dt * lead_v
        gaps.append(ego.x - lead_x)
    assert min(gaps) > cfg.vehicle.length + cfg.vehicle.standstill_gap
    assert abs(ego.v - lead_v) < 0.5  # settled behind it
