"""Random streams: an episode or session is reproducible from (seed, index).

Each gets independent generators from ``numpy.random.SeedSequence(seed, spawn_key=(index,))`` for
the spawn schedule, the pedestrian's traits, motion noise, decisions and measurement noise, so that
runs of different controllers see the same traffic and the same pedestrian (common random numbers).
Pedestrian j >= 1 of an episode (``sim.pedestrians`` > 1) has its own generators from
``SeedSequence(seed, spawn_key=(index, PEDESTRIAN_KEY + j))`` (apart from the first's) for its placement (arrival time, side, direction),
traits, motion, decisions and measurement noise, so adding pedestrians changes nothing of the first.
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


PEDESTRIAN_KEY = 2**16  # spawn keys (index, 0..4) are the first pedestrian's streams
PEDESTRIAN_STREAMS = ("placement", "traits", "motion", "decision", "measurement")


@dataclass(frozen=True)
class PedestrianStreams:
    placement: np.random.Generator
    traits: np.random.Generator
    motion: np.random.Generator
    decision: np.random.Generator
    measurement: np.random.Generator


def pedestrian_streams(seed: int, index: int, j: int) -> PedestrianStreams:
    """The generators of pedestrian ``j`` >= 1 of episode ``index`` (pedestrian 0 uses ``streams``)."""
    if j < 1:
        raise ValueError(f"pedestrian 0 uses streams(seed, index); got j = {j}")
    children = np.random.SeedSequence(seed, spawn_key=(index, PEDESTRIAN_KEY + j)).spawn(len(PEDESTRIAN_STREAMS))
    return PedestrianStreams(*(np.random.default_rng(c) for c in children))
