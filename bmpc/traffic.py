"""The stream of AVs of Section IV-A: spawn times and speeds (Table II).

Spawns are drawn as (time gap ~ U(t_spawn), speed ~ U(spawn speed)) pairs in a fixed order from the
stream's own generator, so two controllers driven by the same seed meet the same traffic. A spawn
is held until it is at least ``t_min`` after the previous one *and* the previous AV is at least
``v * t_min + L`` beyond the spawn point. Before t = 0 the stream is rolled forward at constant
speeds so that the road between the spawn point and the crosswalk is already populated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bmpc.config import Config


@dataclass(frozen=True)
class Spawn:
    x: float  # [m]
    v: float  # [m/s]


class TrafficStream:
    def __init__(self, cfg: Config, rng: np.random.Generator) -> None:
        self._cfg = cfg
        self._rng = rng
        tr = cfg.traffic
        preroll = (tr.x_spawn - cfg.road.decision_zone_start + 10.0) / max(tr.spawn_speed_min, 1.0)
        self._initial: list[Spawn] = []
        t = -preroll
        gap, speed = self._draw()
        t_next = t + gap
        last: tuple[float, float] | None = None  # (spawn time, speed) of the previous AV
        while True:
            if last is not None:  # hold until the previous AV is far enough ahead
                t_next = max(t_next, last[0] + (speed * tr.min_time_gap + cfg.vehicle.length) / last[1])
            if t_next > 0:
                break
            self._initial.append(Spawn(tr.x_spawn - speed * (0.0 - t_next), speed))
            last = (t_next, speed)
            gap, speed = self._draw()
            t_next = t_next + gap
        self._next_time = t_next
        self._next_speed = speed  # spawned earliest = travelled furthest: the list is front-most first

    def _draw(self) -> tuple[float, float]:
        tr = self._cfg.traffic
        gap = max(self._rng.uniform(tr.spawn_gap_min, tr.spawn_gap_max), tr.min_time_gap)
        return gap, self._rng.uniform(tr.spawn_speed_min, tr.spawn_speed_max)

    def initial(self) -> list[Spawn]:
        """AVs on the road at t = 0, front-most (lowest x) first."""
        return list(self._initial)

    def poll(self, t: float, last_x: float | None) -> Spawn | None:
        """The AV that spawns at time ``t``, if any; ``last_x`` is the rearmost AV's position."""
        cfg = self._cfg
        if t + 1e-9 < self._next_time:
            return None
        need = self._next_speed * cfg.traffic.min_time_gap + cfg.vehicle.length
        if last_x is not None and cfg.traffic.x_spawn - last_x < need:
            return None  # held: the previous AV is still too close
        spawn = Spawn(cfg.traffic.x_spawn, self._next_speed)
        gap, self._next_speed = self._draw()
        self._next_time = t + gap
        return spawn
