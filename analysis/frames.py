"""Recordings into pandas: one row per AV step, one row per interaction (``interactions``).

Everything is computed from the .rrd files alone, read with Rerun's own reader
(``bmpc.record.read``); nothing comes from side files of the simulator.

The definitions (interacting AV, interaction window, metrics) live in ``bmpc.analysis.definitions``.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from bmpc.analysis.definitions import READS, interactions
from bmpc.config import Config
from bmpc.errors import InputError
from bmpc.record import MANIFEST, PREDICTION_STRIDE, RECORDINGS, Columns, Recording, config_of, read_columns, read_geometry, read_manifest


@dataclass
class Run:
    """A run folder read into pandas (``bmpc.load_run``): every frame has ``controller`` and
    ``index`` (the episode) first; times ``t`` are seconds of the episode's ``sim_time``.

    Attributes
    ----------
    config : Config
        The configuration the recordings were made with.
    interactions : DataFrame
        One row per (controller, index, ped): the report's metrics (``analysis/definitions.py``).
    episodes : DataFrame
        One row per recording: its metadata (seed, n_avs, time_capped, duration_s, model, ...).
    avs : DataFrame
        One row per AV and control step: x, v, a, jerk, status, state, sides, cost, solve_time_s, ...
    pedestrians : DataFrame
        One row per pedestrian and step: the truth (x, y, vx, vy, state) and the AVs' estimate (est_*).
    events : DataFrame
        One row per event: kind, t, av, ped, value (decisions: accepted).
    decisions : DataFrame
        One row per gap offered to a deciding pedestrian: ped, t, gap, accepted.
    manifest : dict or None
        ``DIR/manifest.json`` (None for a loose folder of recordings).
    paths : list of Path
        The recordings used, in the order of ``episodes``.
    """

    config: Config
    config_hash: str
    interactions: pd.DataFrame
    av_steps: pd.DataFrame  # the same as ``avs`` (the report's name)
    decisions: pd.DataFrame
    skipped: list[str]
    seed: int = 0
    model_sha256: str = "unknown"
    n_read: int = 0  # recordings read (before selecting one configuration)
    episodes: pd.DataFrame = field(default_factory=pd.DataFrame)
    pedestrians: pd.DataFrame = field(default_factory=pd.DataFrame)
    events: pd.DataFrame = field(default_factory=pd.DataFrame)
    manifest: dict | None = None
    paths: list[Path] = field(default_factory=list)

    @property
    def avs(self) -> pd.DataFrame:
        return self.av_steps

    def predictions(self) -> pd.DataFrame:
        """The retained predicted rectangles every 0.5 s of the horizon, per pedestrian and step
        (read on demand: it decodes the recordings' boxes): controller, index, ped, t, mode (0, 1,
        ... in the order the step retained them, 0 "keep"), row (0 at t + 0.5 s), x_min, x_max,
        y_min, y_max, cross (a crossing mode's rectangle)."""
        per_mode = max(self.config.horizon_steps // PREDICTION_STRIDE, 1)
        parts = []
        for (controller, index), path in zip(self.episodes[["controller", "index"]].itertuples(index=False), self.paths, strict=True):
            for ped, (times, rects, cross) in read_geometry(path).rects.items():
                for t, r, c in zip(times, rects, cross, strict=True):
                    if len(r):
                        part = pd.DataFrame(r, columns=["x_min", "x_max", "y_min", "y_max"])
                        part.insert(0, "row", np.arange(len(r)) % per_mode)
                        part.insert(0, "mode", np.arange(len(r)) // per_mode)
                        part.insert(0, "t", t)
                        part.insert(0, "ped", ped)
                        part["cross"] = c
                        parts.append(part.assign(controller=controller, index=index))
        if not parts:
            return pd.DataFrame(columns=["controller", "index", "ped", "t", "mode", "row", "x_min", "x_max", "y_min", "y_max", "cross"])
        out = pd.concat(parts, ignore_index=True)
        return out[["controller", "index", *[c for c in out.columns if c not in ("controller", "index")]]]


def find_recordings(run_dir: Path) -> list[Path]:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: folder not found")
    files = sorted((run_dir / RECORDINGS).rglob("*.rrd")) if (run_dir / RECORDINGS).is_dir() else sorted(run_dir.rglob("*.rrd"))
    if not files:
        raise InputError(f"{run_dir}: no recordings (*.rrd) found; run `bmpc simulate --out {run_dir}` first")
    return files


def misplacement(run_dir: Path, path: Path, meta: dict) -> str | None:
    """Why a recording is not where its own metadata says it belongs in a run folder
    (``recordings/<controller>/ped-<index>.rrd``), or None. A copy under another episode's name, a
    recording of one controller in the other's folder and a nested old run are all left out."""
    top = run_dir / RECORDINGS
    if top not in path.parents:
        return None  # a loose folder of recordings (not a run folder): nothing to check against
    if path.parent.parent != top:
        return f"nested below {top}/<controller>/ (an old run?)"
    want = f"{meta.get('controller')}/ped-{int(meta.get('index', -1)):06d}.rrd"
    have = f"{path.parent.name}/{path.name}"
    if have != want:
        return (
            f"it records {meta.get('controller')} episode {meta.get('index')}, which belongs at {top}/{want} (a copy or a misplaced file?)"
        )
    return None


READ_WORKERS = 2  # processes that read a large run's recordings, this one included (decoding and metrics are per recording)
PARALLEL_FROM = 64  # recordings: fewer are read in this process alone (a worker's start-up costs more)
BATCH = 8  # recordings handed out at a time


class _Read(NamedTuple):
    """What a worker sends back for one recording: little unless the per-step frames are asked for."""

    path: Path
    meta: dict | None  # None: left out (``why``)
    rows: list[dict]  # its interaction rows
    decisions: dict[str, np.ndarray] | None  # its rows of ``Run.decisions`` as columns (None: no decision)
    rec: Recording | None  # the recording itself (``steps``)
    why: str | None = None


def _read_one(run_dir: Path, path: Path, steps: bool = True) -> _Read:
    """One recording's interaction rows and decisions (``steps``: and the recording), or why it is
    left out."""
    try:
        cols = read_columns(path, None if steps else READS)
    except InputError as exc:
        return _Read(path, None, [], None, None, f"skipping {exc}")
    misplaced = misplacement(run_dir, path, cols.meta)
    if misplaced:
        return _Read(path, None, [], None, None, f"leaving out {path}: {misplaced}")
    return _Read(path, cols.meta, interactions(cols.config, cols), _decisions_of(cols), cols.frames() if steps else None)


def _read_batch(read: Callable[[Path], _Read], paths: list[Path]) -> list[_Read]:
    """``read`` (``_read_one`` with its run folder) for each of ``paths``: a worker's task."""
    return [read(path) for path in paths]


def _read_all(run_dir: Path, files: list[Path], workers: int, steps: bool) -> Iterator[_Read]:
    """``_read_one`` for every file, in order. A large run is read by this process and ``workers -
    1`` spawned ones: each takes the next batch of files when it is free, so this process reads
    while they start."""
    read = functools.partial(_read_one, run_dir, steps=steps)
    if workers < 2 or len(files) < PARALLEL_FROM:
        yield from map(read, files)
        return
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    batches = [files[i : i + BATCH] for i in range(0, len(files), BATCH)]
    done: dict[int, list[_Read]] = {}
    queued: dict[Future, int] = {}
    taken = emitted = 0
    with ProcessPoolExecutor(workers - 1, mp_context=multiprocessing.get_context("spawn")) as pool:
        while emitted < len(batches):
            while len(queued) < 2 * (workers - 1) and taken < len(batches):  # keep each worker two batches ahead
                queued[pool.submit(_read_batch, read, batches[taken])] = taken
                taken += 1
            if taken < len(batches):  # this process reads the next batch itself
                done[taken] = _read_batch(read, batches[taken])
                taken += 1
            elif emitted not in done:  # all handed out: wait for a worker
                wait(queued, return_when=FIRST_COMPLETED)
            for future in [f for f in queued if f.done()]:
                done[queued.pop(future)] = future.result()
            while emitted in done:
                yield from done.pop(emitted)
                emitted += 1


def load_run(
    run_dir: Path,
    config_hash: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    workers: int = READ_WORKERS,
    steps: bool = True,
) -> Run:
    """Read every recording of a run (a large run in ``workers`` processes; the result does not
    depend on how many); bad files are skipped with a warning naming them. ``steps=False`` leaves
    the per-step frames out (``avs``, ``pedestrians`` and ``events`` empty): what ``bmpc report``
    reads, the interactions, decisions and episodes the same."""
    files = find_recordings(run_dir)
    reads, skipped = [], []
    for i, got in enumerate(_read_all(Path(run_dir), files, workers, steps)):
        if got.meta is None:
            warnings.warn(got.why, stacklevel=2)
            skipped.append(str(got.path))
        else:
            reads.append(got)
        if progress:
            progress(i + 1, len(files))
    if not reads:
        raise InputError(f"{run_dir}: none of the {len(files)} recordings could be read")
    n_read = len(reads)
    hashes = pd.Series([r.meta["config_hash"] for r in reads]).value_counts()
    if config_hash is None and len(hashes) > 1:
        listing = ", ".join(f"{h} ({n} recordings)" for h, n in hashes.items())
        raise InputError(f"{run_dir}: recordings from different configurations are mixed: {listing}; choose one with --config-hash")
    chosen = config_hash if config_hash is not None else hashes.index[0]
    if chosen not in hashes.index:
        raise InputError(f"--config-hash {chosen}: no recording in {run_dir} has it (found {', '.join(hashes.index)})")
    reads = [r for r in reads if r.meta["config_hash"] == chosen]
    groups = pd.Series([provenance(r.meta) for r in reads]).value_counts()
    if len(groups) > 1:  # one configuration, but several seeds or models: never mixed
        listing = "; ".join(f"seed {seed}, model {model[:12]} ({n} recordings)" for (seed, model), n in groups.items())
        raise InputError(f"{run_dir}: recordings of config {chosen} come from different seeds or models: {listing}")
    cfg = config_of(reads[0].meta)
    rows = [row for r in reads for row in r.rows]  # each from its own (equal) configuration
    frame = pd.DataFrame(rows).sort_values(["controller", "index", "ped"], ignore_index=True)
    seed, model = provenance(reads[0].meta)
    episodes = pd.DataFrame([_episode_row(r.meta) for r in reads])
    recs = [r.rec for r in reads if r.rec is not None]
    av_steps = pd.concat([_keyed(r, r.avs) for r in recs], ignore_index=True) if steps else pd.DataFrame()
    pedestrians = pd.concat([_keyed(r, r.pedestrian) for r in recs], ignore_index=True) if steps else pd.DataFrame()
    events = pd.concat([_keyed(r, r.events) for r in recs if len(r.events)] or [pd.DataFrame()], ignore_index=True)
    manifest = read_manifest(run_dir) if (Path(run_dir) / MANIFEST).exists() else None
    return Run(
        cfg,
        chosen,
        frame,
        av_steps,
        _decisions([r.decisions for r in reads if r.decisions is not None]),
        skipped,
        seed,
        model,
        n_read,
        episodes,
        pedestrians,
        events,
        manifest,
        [r.path for r in reads],
    )


def _keyed(rec: Recording, frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with the episode's controller and index as its first columns."""
    out = frame.copy()
    out.insert(0, "index", int(rec.meta["index"]))
    out.insert(0, "controller", rec.meta["controller"])
    return out


def _episode_row(meta: dict) -> dict:
    """A recording's metadata as one row (the configuration's JSON left out: ``Run.config``)."""
    row = {"controller": meta["controller"], "index": int(meta["index"])}
    return row | {k: v for k, v in meta.items() if k not in ("config", "controller", "index")}


def provenance(meta: dict) -> tuple[int, str]:
    """(seed, model sha256) of a recording; "unknown" for recordings made before the model was recorded."""
    return int(meta["seed"]), str(meta.get("model_sha256", "unknown"))


DECISION_COLUMNS = ("controller", "index", "ped", "t", "gap", "accepted")


def _decisions_of(cols: Columns) -> dict[str, np.ndarray] | None:
    """The gaps offered to pedestrians deciding in the zone (the ``decision`` events) of one
    recording, accepted or not, as the columns of ``Run.decisions``; None without any."""
    d = cols.events("decision")
    if not d:
        return None
    n = len(d["t"])
    return {
        "controller": np.full(n, cols.meta["controller"], dtype=object),
        "index": np.full(n, int(cols.meta["index"])),
        "ped": d["ped"].astype(int),
        "t": d["t"].astype(float),
        "gap": d["value"].astype(float),
        "accepted": d["accepted"].astype(bool),
    }


def _decisions(parts: list[dict[str, np.ndarray]]) -> pd.DataFrame:
    """``Run.decisions`` from the recordings' ``_decisions_of``: one frame, in time order per episode."""
    if not parts:
        return pd.DataFrame(columns=list(DECISION_COLUMNS))
    frame = pd.DataFrame({c: np.concatenate([p[c] for p in parts]) for c in DECISION_COLUMNS})
    return frame.sort_values(["controller", "index", "t", "ped"], ignore_index=True)
