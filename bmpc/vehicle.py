"""An AV as the simulator, the synthesized sessions and the analysis all see it.

The AV drives along the lane toward -x (Section IV-A): state (x, v) with the acceleration a of the
last step, Euler-stepped as x <- x - dt v, v <- max(v + dt a, 0) (the controllers' model, eq. 2).
Its footprint is the L x W rectangle centred on (x, lane centre); it leaves the road when its
front (x - L/2) reaches the destination ``road.destination_x``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bmpc.config import Config


@dataclass
class AV:
    id: int
    x: float  # centre [m]
    v: float  # speed [m/s], >= 0
    a: float = 0.0  # acceleration applied over the last step [m/s^2]

    def step(self, dt: float, accel: float) -> None:
        """Apply ``accel`` for one step of ``dt``."""
        self.a = accel
        self.x -= dt * self.v
        self.v = max(self.v + dt * accel, 0.0)


def step_positions(dt: float, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Centres after one step at constant speed (AVs that never brake, as in the synthesized sessions)."""
    return np.asarray(x) - dt * np.asarray(v)


def arrived(cfg: Config, x) -> np.ndarray | bool:
    """Has the AV's front reached the destination (it leaves the road)?"""
    return np.asarray(x) - cfg.vehicle.length / 2 <= cfg.road.destination_x


def footprint_distance(cfg: Config, av_x, ped_x, ped_y) -> np.ndarray:
    """Distance between the AV's footprint and the pedestrian's body (0 on contact) [m]."""
    veh, half_b = cfg.vehicle, cfg.pedestrian.body_size / 2
    dx = np.maximum(np.abs(np.asarray(av_x) - ped_x) - (veh.length / 2 + half_b), 0.0)
    dy = np.maximum(np.abs(np.asarray(ped_y) - cfg.road.lane_center_y) - (veh.width / 2 + half_b), 0.0)
    return np.hypot(dx, dy)


def footprints_overlap(cfg: Config, av_x, ped_x, ped_y) -> np.ndarray | bool:
    """Do the AV's footprint and the pedestrian's body touch (a collision)?"""
    veh, half_b = cfg.vehicle, cfg.pedestrian.body_size / 2
    return (np.abs(np.asarray(av_x) - ped_x) <= veh.length / 2 + half_b) & (
        np.abs(np.asarray(ped_y) - cfg.road.lane_center_y) <= veh.width / 2 + half_b
    )


def overlaps_leader(cfg: Config, x: float, x_leader: float) -> bool:
    """Do an AV and the AV ahead of it overlap (centre spacing below one length)?"""
    return x - x_leader < cfg.vehicle.length
