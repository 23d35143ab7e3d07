"""The discrete states (actions) of the hybrid automaton, Fig. 2."""

from __future__ import annotations

from enum import IntEnum


class State(IntEnum):
    APPROACH = 1  # q1, approach crosswalk
    WAIT = 2  # q2
    CROSS = 3  # q3
    WALK_AWAY = 4  # q4
