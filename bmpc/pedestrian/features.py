"""The five gap-acceptance features of Table I, in the order the classifier takes them."""

from __future__ import annotations

from collections import deque

import numpy as np

from bmpc.config import Config

FEATURES: tuple[str, ...] = ("gap_s", "wait_time_s", "curb_distance_m", "crosswalk_distance_m", "speed_mps")
"""gap_s: Table I gap duration; wait_time_s: time since the pedestrian started waiting (0 if not
waiting); curb_distance_m: lateral distance to the near road edge (positive on the sidewalk);
crosswalk_distance_m: |x| to the crosswalk centre; speed_mps: mean speed over the previous second
(displacement over 1 s divided by 1 s)."""


class SpeedWindow:
    """Positions of the last second, for the mean speed of Table I."""

    def __init__(self, cfg: Config) -> None:
        self._dt = cfg.dt
        self._buf: deque[tuple[float, float]] = deque(maxlen=round(1.0 / cfg.dt) + 1)

    def push(self, x: float, y: float) -> None:
        self._buf.append((x, y))

    def speed(self) -> float:
        if len(self._buf) < 2:
            return 0.0
        (x0, y0), (x1, y1) = self._buf[0], self._buf[-1]
        return float(np.hypot(x1 - x0, y1 - y0) / ((len(self._buf) - 1) * self._dt))


def feature_vector(cfg: Config, gap_s: float, wait_time_s: float, x: float, y: float, speed_mps: float) -> np.ndarray:
    curb = cfg.road.near_curb_y - y
    return np.array([gap_s, wait_time_s, curb, abs(x), speed_mps], dtype=float)
