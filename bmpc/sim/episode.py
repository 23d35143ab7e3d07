"""One simulated episode of Section IV-A: a stream of AVs and the pedestrians of ``bmpc.sim.world``,
stepped until everyone has left or ``sim.time_cap``."""

from __future__ import annotations

import time

from bmpc.config import Config
from bmpc.control import BMPC
from bmpc.controllers import CONTROLLERS
from bmpc.pedestrian.gap_probability import Acceptance
from bmpc.record import EpisodeLog
from bmpc.sim.world import Probe, Traffic, Walker, World

__all__ = ["CONTROLLERS", "Probe", "World", "run_episode"]


def run_episode(
    cfg: Config,
    model: Acceptance,
    controller: str,
    seed: int,
    index: int,
    bmpc: BMPC | None = None,
    probe: Probe | None = None,
    walkers: list[Walker] | None = None,
    traffic: Traffic | None = None,
) -> EpisodeLog:
    """Simulate episode ``index`` of run ``seed`` with ``controller`` ("bmpc" or "baseline");
    ``walkers`` replaces the episode's pedestrians (``bmpc.sim.world.walker``), ``traffic`` its AVs."""
    wall0 = time.perf_counter()
    world = World(cfg, model, controller, seed, index, bmpc, probe, walkers, traffic)
    for k in range(round(cfg.sim.time_cap / cfg.dt)):
        world.step(k)
        if world.finished:
            return world.close(time_capped=False, wall_s=time.perf_counter() - wall0)
    return world.close(time_capped=True, wall_s=time.perf_counter() - wall0)
