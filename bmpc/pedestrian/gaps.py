"""Gaps (Table I): the time the approaching AV, at its current speed, needs to reach the pedestrian.

An AV has *passed* the pedestrian once its rear (x + L/2, it drives toward -x) is below the
pedestrian's x. A gap *starts* when an AV passes (Assumption 3; Fig. 3). The approaching AV is the
nearest one that has not passed. A gap is capped at ``pedestrian.max_gap`` when no AV approaches or
it is (nearly) stopped, so the feature is always finite.
"""

from __future__ import annotations

import numpy as np

from bmpc.config import Config


def not_passed(cfg: Config, av_x: np.ndarray, ped_x: float) -> np.ndarray:
    """Mask of the AVs whose rear has not yet passed the pedestrian's x."""
    return av_x + cfg.vehicle.length / 2 >= ped_x


def gap_duration(cfg: Config, av_x: np.ndarray, av_v: np.ndarray, ped_x: float) -> float:
    """The current gap [s] for a pedestrian at x = ``ped_x``."""
    cap = cfg.pedestrian.max_gap
    mask = not_passed(cfg, av_x, ped_x)
    if not mask.any():
        return cap
    i = int(np.argmin(np.where(mask, av_x, np.inf)))
    dist = max(av_x[i] - cfg.vehicle.length / 2 - ped_x, 0.0)
    v = float(av_v[i])
    if v <= 1e-3:
        return cap
    return min(dist / v, cap)


class GapTracker:
    """Detects gap starts: an AV that had not passed the pedestrian at the last step now has."""

    def __init__(self, cfg: Config) -> None:
        self._cfg = cfg
        self._approaching: set[int] = set()

    def update(self, av_ids: np.ndarray, av_x: np.ndarray, ped_x: float) -> bool:
        ids = np.asarray(av_ids).tolist()  # a few AVs: Python's sets
        now = {i for i, coming in zip(ids, not_passed(self._cfg, np.asarray(av_x, dtype=float), ped_x).tolist(), strict=True) if coming}
        started = bool((self._approaching - now) & set(ids))
        self._approaching = now
        return started
