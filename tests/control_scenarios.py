"""Seeded scenario generators shared by the controller tests."""

from __future__ import annotations

import numpy as np

from bmpc.config import Config
from bmpc.control import EgoState


def crossing_rect(cfg: Config, x_c: float, y0: float, vy: float, half: float = 0.5, growth: float = 0.05) -> np.ndarray:
    """A pedestrian crossing at x = x_c from y0 at vy, rectangle growing with the horizon."""
    ts = np.arange(1, cfg.horizon_steps + 1) * cfg.dt
    h = half + growth * ts
    y = y0 + vy * ts
    return np.stack([x_c - h, x_c + h, y - h, y + h], axis=1)


def random_scenario(cfg: Config, rng: np.random.Generator) -> tuple[EgoState, np.ndarray]:
    ego = EgoState(float(rng.uniform(8, 90)), float(rng.uniform(4, 16)), float(rng.uniform(-2, 1)))
    rect = crossing_rect(cfg, float(rng.uniform(-2, 2)), float(rng.uniform(-6, -2.5)), float(rng.uniform(0.8, 1.5)))
    return ego, rect
