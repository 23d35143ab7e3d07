"""A scripted pedestrian: the ground-truth motion of ``behaviour.TruePedestrian`` with the decision
replaced by a script, for tests and named scenarios.

The pedestrian approaches in their frame (``bmpc.frame``), stops at ``wait_x`` and starts crossing
at time ``cross_at`` (if they are in the decision zone by then; without a ``cross_at`` they have no
intent and walk past); with ``on_gap`` they start at the first gap start (an AV passing them,
Assumption 3) at or after ``cross_at`` instead. Motion noise is the behaviour's own (``pedestrian.motion_noise``, from the
motion generator). The AVs still see them only through the predictor.
"""

from __future__ import annotations

import numpy as np

from bmpc.config import Config
from bmpc.frame import NEAR, Frame
from bmpc.pedestrian.behaviour import Decision, Traits, TruePedestrian
from bmpc.pedestrian.states import State


class ScriptedPedestrian(TruePedestrian):
    def __init__(
        self,
        cfg: Config,
        motion_rng: np.random.Generator,
        cross_at: float | None,
        speed: float = 1.25,
        wait_x: float = -0.25,
        start_x: float | None = None,
        frame: Frame = NEAR,
        on_gap: bool = False,
    ) -> None:
        traits = Traits(speed=speed, intent=cross_at is not None, wait_x=wait_x)
        super().__init__(cfg, traits, motion_rng, np.random.default_rng(0), frame)
        self.cross_at = cross_at
        self.on_gap = on_gap
        if start_x is not None:
            self.x = start_x
            if not traits.intent and start_x > cfg.road.decision_zone_end:
                self.state = State.WALK_AWAY

    def step(self, t: float, av_ids: np.ndarray, av_x: np.ndarray, av_v: np.ndarray) -> Decision | None:
        tr = self.traits
        gap_started = self._gaps.update(av_ids, av_x, self.frame.x(self.x))
        due = tr.intent and t + 1e-9 >= self.cross_at and (gap_started or not self.on_gap)
        if due and self.state in (State.APPROACH, State.WAIT) and self.in_decision_zone():
            self.state, self.walk_start = State.CROSS, t
            self.accepted_gap = float(self.features(t, av_x, av_v)[0])
        elif self.state == State.APPROACH and tr.intent and self.x >= tr.wait_x:
            self._start_wait(t)
        self._move()
        return None
