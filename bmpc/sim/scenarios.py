"""Running the scenario library (``bmpc scenarios``): each run of ``bmpc.scenario.spec`` against
each controller, one recording per run in the run-folder layout (``bmpc.record.recording_path``,
index = the run's place in the library), and ``scenarios.json`` naming them.

A run: the configuration with the entry's ``set`` and the test speed as ``vehicle.v_ref``
(``Scenario.config``); the AV under test on the road at t = 0 at the test speed, its centre
``av_start_s`` seconds (at that speed) before the crosswalk centre, and any lead AVs ahead of it
at the entry's time gaps, all driven by the controller; the scripted pedestrians
(``ScenarioPedestrian``), observed through the predictor (with their frame known: they may start
mid-scene), the hidden ones only once an AV has a line of sight past the occluder. Measurement
noise is drawn from ``pedestrian_streams(seed, index, j + 1)``: the same seed gives the same runs.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from bmpc import record
from bmpc.config import Config, config_hash, to_dict
from bmpc.control import BMPC
from bmpc.controllers import REGISTRY, build
from bmpc.errors import InputError
from bmpc.io import staged_folder, write_bytes_atomic
from bmpc.pedestrian.gap_probability import Acceptance
from bmpc.record import EpisodeLog
from bmpc.scenario.pedestrian import ScenarioPedestrian, line_of_sight
from bmpc.scenario.spec import INDEX_FILE, LIBRARY_COPY, Run
from bmpc.seeding import pedestrian_streams
from bmpc.sim.episode import run_episode
from bmpc.sim.world import walker
from bmpc.traffic import FixedTraffic, Spawn


def av_spawns(run: Run) -> list[Spawn]:
    """The AVs at t = 0, front-most first: the leads, then the AV under test (the last id)."""
    v, sc = run.speed, run.scenario
    x = v * sc.av_start_s
    xs = [x]
    for g in sc.lead_gaps_s:
        x -= v * g
        xs.append(x)
    return [Spawn(xi, v) for xi in reversed(xs)]


def run_one(
    base: Config, model: Acceptance, run: Run, controller: str, seed: int = 0, bmpc: BMPC | None = None
) -> tuple[Config, EpisodeLog]:
    cfg = run.scenario.config(base, run.speed_kmh)
    spawns = av_spawns(run)
    under_test = spawns[-1]
    walkers = []
    for j, spec in enumerate(run.scenario.pedestrians):
        truth = ScenarioPedestrian(cfg, spec, (under_test.x, under_test.v))
        sight = line_of_sight(cfg, run.scenario.occluder) if spec.hidden else None
        rng = pedestrian_streams(seed, run.index, j + 1)
        walkers.append(walker(cfg, model, j, spec.arrival_s, truth, rng.measurement, frame_seen=True, visible=sight))
    log = run_episode(cfg, model, controller, seed, run.index, bmpc, walkers=walkers, traffic=FixedTraffic(spawns))
    sc = run.scenario
    log.meta.update(
        {
            "scenario": run.name,
            "speed_kmh": run.speed_kmh,
            "av_under_test": len(spawns) - 1,
            "occluder": json.dumps(list(sc.occluder) if sc.occluder else []),
        }
    )
    return cfg, log


def run_library(
    base: Config,
    model: Acceptance,
    runs: list[Run],
    controllers: tuple[str, ...],
    out_dir: Path,
    library_text: str,
    seed: int = 0,
    on_run: Callable[[Run, str, EpisodeLog], None] | None = None,
) -> list[Path]:
    """Run every (run, controller), write the recordings and ``scenarios.json``; returns the files.

    Everything is written to a fresh folder beside ``out_dir`` that replaces it only once complete:
    an interrupted run leaves the previous results as they were. A non-empty ``out_dir`` that is not
    a scenario folder is refused."""
    out_dir = Path(out_dir)
    check_out_dir(out_dir)
    with staged_folder(out_dir) as work:
        _run_all(base, model, runs, controllers, work, library_text, seed, on_run)
    return [record.recording_path(out_dir, c, r.index) for r in runs for c in controllers]


def check_out_dir(out_dir: Path) -> None:
    if out_dir.exists() and (not out_dir.is_dir() or (any(out_dir.iterdir()) and not (out_dir / INDEX_FILE).is_file())):
        raise InputError(f"--out {out_dir}: exists and is not a scenario folder (no {INDEX_FILE}); choose another folder")


def _run_all(base, model, runs, controllers, out_dir: Path, library_text: str, seed: int, on_run) -> None:
    compiled: dict[tuple[str, str], object] = {}  # a shared controller (B-MPC's compiled QP) per configuration
    for run in runs:
        cfg = run.scenario.config(base, run.speed_kmh)
        for c in controllers:
            ctrl = None
            if REGISTRY[c].shared:
                key = (c, config_hash(cfg))
                if key not in compiled:
                    compiled[key] = build(c, cfg)
                ctrl = compiled[key]
            cfg, log = run_one(base, model, run, c, seed, ctrl)
            path = record.recording_path(out_dir, c, run.index)
            path.parent.mkdir(parents=True, exist_ok=True)
            write_bytes_atomic(path, record.encode(cfg, log))
            if on_run is not None:
                on_run(run, c, log)
    index = {
        "seed": seed,
        "controllers": list(controllers),
        "config": to_dict(base),
        "runs": [{"index": r.index, "name": r.name, "scenario": r.scenario.name, "speed_kmh": r.speed_kmh} for r in runs],
    }
    write_bytes_atomic(out_dir / LIBRARY_COPY, library_text.encode())
    write_bytes_atomic(out_dir / INDEX_FILE, json.dumps(index, indent=2).encode())
