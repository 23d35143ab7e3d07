"""Synthesized crossing sessions, the stand-in for the paper's virtual-reality data.

A session is one pedestrian (ground-truth behaviour, ``behaviour``) approaching the crosswalk while
a stream of AVs (moving and leaving by ``bmpc.vehicle``) passes at constant speed: in these
sessions the traffic never yields. Sampled at 1/dt = 10 Hz. The conditions are ``synth.traffic``:

- ``"study"`` (default), the VR study's: gaps drawn from the study's offered gaps
  (``traffic.StudyTraffic``; 40 % of the sessions open with a 4-6 s gap that starts 4.5-11.5 s
  before the pedestrian reaches their spot, so while they still approach, and in half of them the
  first gap 2.5-5.5 s after they reach it is a 3.4-4.0 s one); pedestrians who all
  mean to cross, appear 2.5-10.5 m before the crosswalk, decide on every gap from there on, walk
  (slowing down over the last 1.25 m) to a standing spot log-normally about 0.78 m from the curb
  (up to 3 m) or just on the road (``behaviour.draw_study_traits``), sway while they stand, decide
  on a coming gap up to ``synth.anticipation`` s before it starts and, accepting, step off at once
  (so the features at the gap's start show it, as the study's do), for up to ``synth.time_cap``.
  This is what a gap model must see to transfer to real decisions;
- ``"table2"``: the simulation's (Table II's stream, the sidewalk of "The world",
  ``sim.time_cap``), which ``eval-ped`` uses to judge the predictor where it is used.

Two parquet files come out (schemas in docs/formats.md): ``trajectories.parquet`` (one row per step)
and ``gap_decisions.parquet`` (one row per decision).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from rich.progress import track

from bmpc.config import Config
from bmpc.errors import InputError
from bmpc.io import atomic_path
from bmpc.pedestrian.behaviour import TruePedestrian, arrival_time, draw_study_traits, draw_traits
from bmpc.pedestrian.features import FEATURES
from bmpc.seeding import streams
from bmpc.traffic import StudyTraffic, TrafficStream
from bmpc.vehicle import arrived, step_positions

TRAJECTORY_FILE = "trajectories.parquet"
DECISION_FILE = "gap_decisions.parquet"


@dataclass
class Session:
    rows: dict[str, list]
    decisions: dict[str, list]


def _empty_rows() -> dict[str, list]:
    keys = ("session", "t", "x", "y", "vx", "vy", "state", "intent", "av_id", "av_x", "av_v")
    return {k: [] for k in keys}


def _empty_decisions() -> dict[str, list]:
    return {k: [] for k in ("session", "t", *FEATURES, "accepted", "p_true", "p_features")}


def run_session(
    cfg: Config, seed: int, index: int, rows: dict[str, list], decisions: dict[str, list], conditions: str | None = None
) -> None:
    """Simulate one session and append its rows to ``rows`` and ``decisions``; ``conditions``
    overrides ``synth.traffic``."""
    rng = streams(seed, index)
    if (conditions or cfg.synth.traffic) == "study":
        sy = cfg.synth
        traits = draw_study_traits(cfg, rng.traits)
        stream: StudyTraffic | TrafficStream = StudyTraffic(cfg, rng.traffic, arrival_time(cfg, traits))
        ped = TruePedestrian(
            cfg,
            traits,
            rng.motion,
            rng.decision,
            decide_from=-sy.approach_max,
            wait_sway=sy.wait_sway,
            slow_down=sy.slow_down,
            anticipation=sy.anticipation,
        )
        time_cap = sy.time_cap
    else:
        stream = TrafficStream(cfg, rng.traffic)
        ped = TruePedestrian(cfg, draw_traits(cfg, rng.traits), rng.motion, rng.decision)
        time_cap = cfg.sim.time_cap
    ids = [i for i in range(len(stream.initial()))]
    xs = [s.x for s in stream.initial()]
    vs = [s.v for s in stream.initial()]
    next_id = len(ids)
    n_steps = round(time_cap / cfg.dt)
    for k in range(n_steps):
        t = k * cfg.dt
        av_id, av_x, av_v = np.array(ids, dtype=np.int64), np.array(xs), np.array(vs)
        rows["session"].append(index)
        rows["t"].append(round(t, 6))
        for key, value in (("x", ped.x), ("y", ped.y), ("vx", ped.vx), ("vy", ped.vy)):
            rows[key].append(value)
        rows["state"].append(int(ped.state))
        rows["intent"].append(ped.traits.intent)
        rows["av_id"].append(ids.copy())
        rows["av_x"].append(xs.copy())
        rows["av_v"].append(vs.copy())
        if ped.done:
            break
        d = ped.step(t, av_id, av_x, av_v)
        if d is not None:
            decisions["session"].append(index)
            decisions["t"].append(round(d.t, 6))
            for name, value in zip(FEATURES, d.features, strict=True):
                decisions[name].append(float(value))
            decisions["accepted"].append(d.accepted)
            decisions["p_true"].append(d.p_true)
            decisions["p_features"].append(d.p_features)
        xs = step_positions(cfg.dt, np.array(xs), np.array(vs)).tolist()  # the traffic never yields here
        keep = [i for i, x in enumerate(xs) if not arrived(cfg, x)]
        ids, xs, vs = [ids[i] for i in keep], [xs[i] for i in keep], [vs[i] for i in keep]
        spawn = stream.poll(t + cfg.dt, (xs[-1], vs[-1]) if xs else None)
        if spawn is not None:
            ids.append(next_id)
            xs.append(spawn.x)
            vs.append(spawn.v)
            next_id += 1


def synthesize(cfg: Config, sessions: int, seed: int, progress: bool = False, conditions: str | None = None) -> tuple[pa.Table, pa.Table]:
    """Both tables for ``sessions`` sessions, reproducible from ``seed``; ``conditions`` overrides
    ``synth.traffic``."""
    if sessions < 1:
        raise InputError(f"--sessions must be at least 1, got {sessions}")
    rows, decisions = _empty_rows(), _empty_decisions()
    indices = range(sessions)
    for i in track(indices, description="synthesizing sessions", transient=True) if progress else indices:
        run_session(cfg, seed, i, rows, decisions, conditions)
    traj_schema = pa.schema(
        [
            ("session", pa.int32()),
            ("t", pa.float64()),
            ("x", pa.float64()),
            ("y", pa.float64()),
            ("vx", pa.float64()),
            ("vy", pa.float64()),
            ("state", pa.int8()),
            ("intent", pa.bool_()),
            ("av_id", pa.list_(pa.int32())),
            ("av_x", pa.list_(pa.float64())),
            ("av_v", pa.list_(pa.float64())),
        ]
    )
    dec_schema = pa.schema(
        [("session", pa.int32()), ("t", pa.float64())]
        + [(f, pa.float64()) for f in FEATURES]
        + [("accepted", pa.bool_()), ("p_true", pa.float64()), ("p_features", pa.float64())]
    )
    return pa.Table.from_pydict(rows, schema=traj_schema), pa.Table.from_pydict(decisions, schema=dec_schema)


def write_dataset(cfg: Config, out: Path, sessions: int, seed: int, progress: bool = False) -> tuple[int, int]:
    """Synthesize and write both files; neither appears unless both were written. Returns (rows, decisions)."""
    traj, dec = synthesize(cfg, sessions, seed, progress)
    out = Path(out)
    try:
        with atomic_path(out / DECISION_FILE) as tmp_dec, atomic_path(out / TRAJECTORY_FILE) as tmp_traj:
            pq.write_table(dec, tmp_dec, compression="zstd")
            pq.write_table(traj, tmp_traj, compression="zstd")
    except OSError as exc:
        raise InputError(f"--out {out}: cannot write ({exc.strerror})") from None
    return traj.num_rows, dec.num_rows
