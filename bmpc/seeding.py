"""Random streams: an episode or session is reproducible from (seed, index).

Each gets independent generators from ``numpy.random.SeedSequence(seed, spawn_key=(index,))`` for
the spawn schedule, the pedestrian's traits, motion noise, decisions and measurement noise, so that
runs of different controllers see the same traffic and the same pedestrian (common random numbers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STREAMS = ("traffic", "traits", "motion", "decision", "measurement")


@dataclass(frozen=True)
class Streams:
    traffic: np.random.Generator
    traits: np.random.Generator
    motion: np.random.Generator
    decision: np.random.Generator
    measurement: np.random.Generator


def streams(seed: int, index: int) -> Streams:
    children = np.random.SeedSequence(seed, spawn_key=(index,)).spawn(len(STREAMS))
    return Streams(*(np.random.default_rng(c) for c in children))
