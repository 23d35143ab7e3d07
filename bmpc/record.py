"""The Rerun recording schema: every entity path and the timeline, in one place.

The simulator turns an ``EpisodeLog`` into one .rrd recording (``encode``); the analysis reads the
same names back into pandas (``read``). Everything is written in columns (``Chunk.from_columns``,
the chunk-level twin of ``send_columns``), one chunk per entity at the end of an episode, not one
call per scalar per step. This module imports nothing from ``bmpc.sim``.

Schema version ``SCHEMA_VERSION`` (in ``episode``); ``read`` refuses recordings of any other
version. Timeline ``sim_time`` (seconds since the first pedestrian appeared). Entities (``<j>``: a
pedestrian of the episode, 0 the first; ``<id>``: an AV):

| path | kind | content |
|---|---|---|
| ``episode`` | static AnyValues | schema_version, seed, index, controller, config_hash, config (JSON), pedestrians, n_avs, ... |
| ``pedestrians/<j>/info`` | static AnyValues | intent, speed, side, direction, arrival_t, accepted_gap, walk_start, exit_t |
| ``world/scene/{road,lane,crosswalk,decision_zone}`` | static Boxes2D | the map, for the viewer |
| ``world/pedestrians/<j>/true`` | Boxes2D | the true body |
| ``world/pedestrians/<j>/estimate`` | Points2D | the filtered position |
| ``world/pedestrians/<j>/prediction`` | Boxes2D | retained predicted rectangles, every 0.5 s of the horizon |
| ``world/avs/<id>`` | Boxes2D | AV footprint and, as a second box, its uncertainty box |
| ``pedestrians/<j>/true`` | AnyValues | x, y, vx, vy, state (world frame) |
| ``pedestrians/<j>/estimate`` | AnyValues | x, y, vx, vy, state, p_cross, gap_p |
| ``avs/<id>`` | AnyValues | x v a jerk status controller_state sides cost solve_time_s iterations windows combinations spawn_t arrival_t |
| ``plots/{speed,accel,solve_time_ms}/<id>`` | Scalars | time series for the viewer |
| ``events/<kind>`` | TextLog + AnyValues | gap_start decision walk_predicted collision fallback av_overlap: av ped value accepted |

A pedestrian is logged from their arrival to the end of the episode. ``windows``: active windows of
the step before merging; ``combinations``: side combinations solved for after merging
(``bmpc.control.collision.merge``); both 0 for the baseline. ``side`` (near/far) and
``direction`` (+1/-1 along x) give the pedestrian's frame (``bmpc.frame``).

Recording ids are deterministic (``<controller>-<seed>-<index>``); Rerun's row ids carry wall-clock
time, so two runs with the same seed give recordings with identical *content* (what ``read``
returns), not identical bytes.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import rerun as rr
from rerun.chunk import Chunk, ChunkStore

from bmpc.config import Config, to_dict
from bmpc.errors import InputError

# The run-folder layout: DIR/manifest.json and DIR/recordings/<controller>/ped-<index:06d>.rrd.
MANIFEST = "manifest.json"
RECORDINGS = "recordings"


def recording_path(run_dir: Path, controller: str, index: int) -> Path:
    return Path(run_dir) / RECORDINGS / controller / f"ped-{index:06d}.rrd"


# -- what the simulator logs and ``encode`` writes -----------------------------------------------


@dataclass
class AVTrack:
    """One AV's logged steps."""

    spawn_t: float
    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    a: list[float] = field(default_factory=list)
    jerk: list[float] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    state: list[str] = field(default_factory=list)
    sides: list[str] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    solve_time_s: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    windows: list[int] = field(default_factory=list)
    combinations: list[int] = field(default_factory=list)
    arrival_t: float | None = None


@dataclass(frozen=True)
class Event:
    """Something that happened at time ``t``: who (an AV, a pedestrian, or both; -1 for none),
    a value (its unit depends on the kind, see ``EVENT_KINDS``) and a line of text."""

    kind: str
    t: float
    av: int = -1
    ped: int = -1
    value: float = float("nan")
    text: str = ""
    accepted: bool = False  # decisions only: the gap was accepted


@dataclass
class PedTrack:
    """One pedestrian's logged steps (world frame) and facts."""

    info: dict  # intent, speed, side, direction, arrival_t, accepted_gap, walk_start, exit_t
    t: list[float] = field(default_factory=list)
    truth: dict[str, list] = field(default_factory=lambda: {k: [] for k in ("x", "y", "vx", "vy", "state")})
    estimate: dict[str, list] = field(default_factory=lambda: {k: [] for k in ("x", "y", "vx", "vy", "state", "p_cross", "gap_p")})
    boxes: list[np.ndarray] = field(default_factory=list)  # per step (n, 4) retained rectangles


@dataclass
class EpisodeLog:
    meta: dict
    peds: dict[int, PedTrack] = field(default_factory=dict)
    avs: dict[int, AVTrack] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)
    wall_time_s: float = 0.0
    control_steps: int = 0

    def count(self, kind: str) -> int:
        return sum(e.kind == kind for e in self.events)


APP_ID = "bmpc"
TIMELINE = "sim_time"
EPISODE = "episode"
SCENE = "world/scene"
SCHEMA_VERSION = 2  # 1: one pedestrian under pedestrian/ (no version recorded); 2: pedestrians/<j>/
PED_WORLD = "world/pedestrians"  # /<j>/{true,estimate,prediction}
AV_BOX = "world/avs"
PEDS = "pedestrians"  # /<j>/{info,true,estimate}
PED_INFO = ("intent", "speed", "side", "direction", "arrival_t", "accepted_gap", "walk_start", "exit_t")
AVS = "avs"
PLOTS = "plots"
EVENTS = "events"
EVENT_KINDS = ("gap_start", "decision", "walk_predicted", "collision", "fallback", "av_overlap")
"""value: gap_start the gap model's p; decision the gap [s]; walk_predicted p_cross; collision and
fallback the AV's speed [m/s]; av_overlap the centre spacing [m]."""
AV_FIELDS = ("x", "v", "a", "jerk", "status", "state", "sides", "cost", "solve_time_s", "iterations", "windows", "combinations")
# Rerun keys AnyValues components by name across entities: the controller's state gets its own name.
AV_STATE_FIELD = "controller_state"


def _time(t) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float))]


def _box(x0: float, x1: float, y0: float, y1: float) -> tuple[list[float], list[float]]:
    return [(x0 + x1) / 2, (y0 + y1) / 2], [(x1 - x0) / 2, (y1 - y0) / 2]


def _scene(cfg: Config) -> list[Chunk]:
    road, cw = cfg.road, cfg.road.crosswalk_width / 2
    x_lo, x_hi = road.destination_x, cfg.traffic.x_spawn
    items = {
        "road": (_box(x_lo, x_hi, road.near_curb_y, road.far_curb_y), [90, 90, 90, 255]),
        "lane": (_box(x_lo, x_hi, *road.lane_y), [120, 120, 120, 255]),
        "crosswalk": (_box(-cw, cw, road.near_curb_y, road.far_curb_y), [230, 230, 230, 255]),
        "decision_zone": (
            _box(road.decision_zone_start, road.decision_zone_end, road.sidewalk_y - 1, road.near_curb_y),
            [80, 160, 80, 255],
        ),
    }
    return [
        Chunk.from_columns(f"{SCENE}/{name}", [], rr.Boxes2D.columns(centers=[center], half_sizes=[half], colors=[color], labels=[name]))
        for name, ((center, half), color) in items.items()
    ]


def encode(cfg: Config, log: EpisodeLog) -> bytes:
    """The .rrd bytes of one episode (with footer and chunk manifest).

    The chunks are built directly and written by a ``ChunkStore``: a ``RecordingStream`` per
    episode leaks about a megabyte each in rerun-sdk 0.41, which a worker running hundreds of
    episodes cannot afford."""
    meta = log.meta
    chunks = _chunks(cfg, log)
    with tempfile.TemporaryDirectory(prefix="bmpc-") as folder:
        path = Path(folder) / "episode.rrd"
        recording_id = f"{meta['controller']}-{meta['seed']}-{meta['index']}"
        ChunkStore.from_chunks(chunks).write_rrd(path, application_id=APP_ID, recording_id=recording_id)
        return path.read_bytes()


def _chunks(cfg: Config, log: EpisodeLog) -> list[Chunk]:
    meta = log.meta
    out: list[Chunk] = []

    def send(entity: str, times, columns) -> None:
        out.append(Chunk.from_columns(entity, _time(times), columns))

    values = {k: [v] for k, v in meta.items()}
    values["schema_version"] = [SCHEMA_VERSION]
    out.append(Chunk.from_columns(EPISODE, [], rr.AnyValues.columns(**values, config=[json.dumps(to_dict(cfg), sort_keys=True)])))
    out += _scene(cfg)
    half_b = cfg.pedestrian.body_size / 2
    for j, ped in log.peds.items():
        t = np.asarray(ped.t)
        out.append(Chunk.from_columns(f"{PEDS}/{j}/info", [], rr.AnyValues.columns(**{k: [ped.info[k]] for k in PED_INFO})))
        if not len(t):
            continue
        tr, est = ped.truth, ped.estimate
        send(f"{PEDS}/{j}/true", t, rr.AnyValues.columns(**{k: np.asarray(v) for k, v in tr.items()}))
        send(f"{PEDS}/{j}/estimate", t, rr.AnyValues.columns(**{k: np.asarray(v) for k, v in est.items()}))
        centers = np.stack([tr["x"], tr["y"]], axis=1)
        send(f"{PED_WORLD}/{j}/true", t, rr.Boxes2D.columns(centers=centers, half_sizes=np.full((len(t), 2), half_b)))
        send(f"{PED_WORLD}/{j}/estimate", t, rr.Points2D.columns(positions=np.stack([est["x"], est["y"]], axis=1)))
        boxes = np.concatenate(ped.boxes) if ped.boxes else np.zeros((0, 4))
        columns = rr.Boxes2D.columns(
            centers=np.stack([(boxes[:, 0] + boxes[:, 1]) / 2, (boxes[:, 2] + boxes[:, 3]) / 2], axis=1),
            half_sizes=np.stack([(boxes[:, 1] - boxes[:, 0]) / 2, (boxes[:, 3] - boxes[:, 2]) / 2], axis=1),
        )
        send(f"{PED_WORLD}/{j}/prediction", t, columns.partition([len(b) for b in ped.boxes]))
    veh = cfg.vehicle
    for av_id, track in log.avs.items():
        if not track.t:
            continue
        ta, xs = np.asarray(track.t), np.asarray(track.x)
        n = len(ta)
        c = np.repeat(np.stack([xs, np.full(n, cfg.road.lane_center_y)], axis=1), 2, axis=0)
        h = np.tile([[veh.length / 2, veh.width / 2], [veh.length / 2 + veh.dx_uncertainty, veh.width / 2 + veh.dy_uncertainty]], (n, 1))
        send(f"{AV_BOX}/{av_id}", ta, rr.Boxes2D.columns(centers=c, half_sizes=h).partition(np.full(n, 2)))
        fields = {(AV_STATE_FIELD if f == "state" else f): np.asarray(getattr(track, f)) for f in AV_FIELDS}
        arrival = np.full(n, np.nan if track.arrival_t is None else track.arrival_t)
        send(f"{AVS}/{av_id}", ta, rr.AnyValues.columns(**fields, spawn_t=np.full(n, track.spawn_t), arrival_t=arrival))
        for name, series in (("speed", fields["v"]), ("accel", fields["a"]), ("solve_time_ms", fields["solve_time_s"] * 1e3)):
            send(f"{PLOTS}/{name}/{av_id}", ta, rr.Scalars.columns(scalars=series))
    for kind in EVENT_KINDS:
        evs = [e for e in log.events if e.kind == kind]
        if not evs:
            continue
        te = [e.t for e in evs]
        send(f"{EVENTS}/{kind}", te, rr.TextLog.columns(text=[e.text for e in evs]))
        extra = {
            "av": np.array([e.av for e in evs]),
            "ped": np.array([e.ped for e in evs]),
            "value": np.array([e.value for e in evs], dtype=float),
        }
        if kind == "decision":
            extra["accepted"] = np.array([e.accepted for e in evs])
        send(f"{EVENTS}/{kind}", te, rr.AnyValues.columns(**extra))
    return out


# -- reading -------------------------------------------------------------------------------------


@dataclass
class Recording:
    """One episode read back: its metadata and per-entity frames (one row per logged time)."""

    path: Path
    meta: dict
    pedestrian: pd.DataFrame  # ped, t, x, y, vx, vy, state, est_x, ..., p_cross, gap_p
    avs: pd.DataFrame  # av, t, x, v, a, jerk, status, state, sides, cost, solve_time_s, iterations, spawn_t, arrival_t
    events: pd.DataFrame  # kind, t, av, ped, value, accepted
    peds: pd.DataFrame  # one row per pedestrian: ped and PED_INFO


def _column(batch: pa.RecordBatch, name: str) -> np.ndarray:
    col = batch.column(name)
    if pa.types.is_duration(col.type):
        return col.cast(pa.int64()).to_numpy(zero_copy_only=False) / 1e9
    if pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
        return pc.list_flatten(col).to_numpy(zero_copy_only=False)
    return col.to_numpy(zero_copy_only=False)


def _frame(batch: pa.RecordBatch) -> pd.DataFrame:
    names = [n for n in batch.schema.names if not n.startswith("rerun.")]
    out = {}
    for n in names:
        key = "t" if n == TIMELINE else n.split(":")[-1]
        out[key] = _column(batch, n)
    return pd.DataFrame(out)


def read(path: Path) -> Recording:
    """Read one recording written by ``encode``; a truncated or foreign file is an InputError."""
    from rerun.chunk import RrdReader

    path = Path(path)
    try:
        reader = RrdReader(path)
        apps = sorted({entry.application_id for entry in reader.recordings()})
        if apps and APP_ID not in apps:
            raise InputError(f"{path}: a recording of the Rerun application {', '.join(map(repr, apps))}, not of {APP_ID!r}")
        chunks = list(reader.store().stream().to_chunks())
    except InputError:
        raise
    except Exception as exc:  # rerun raises several types for unreadable files
        raise InputError(f"{path}: not a readable Rerun recording ({type(exc).__name__})") from None
    parts: dict[str, list[pd.DataFrame]] = {"true": [], "estimate": [], "info": [], AVS: [], EVENTS: []}
    meta: dict | None = None
    for ch in chunks:
        entity = ch.entity_path.lstrip("/")
        head, *rest = entity.split("/")
        if entity == EPISODE:
            row = _frame(ch.to_record_batch()).iloc[0]
            meta = {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
        elif head == PEDS and len(rest) == 2 and rest[1] in parts:
            frame = _frame(ch.to_record_batch())
            frame.insert(0, "ped", int(rest[0]))
            parts[rest[1]].append(frame)
        elif head == AVS:
            frame = _frame(ch.to_record_batch()).rename(columns={AV_STATE_FIELD: "state"})
            frame.insert(0, "av", int(rest[0]))
            parts[AVS].append(frame)
        elif head == EVENTS:
            batch = ch.to_record_batch()
            if "value" in batch.schema.names:  # the AnyValues half; the TextLog half is for the viewer
                frame = _frame(batch)
                frame.insert(0, "kind", rest[0])
                parts[EVENTS].append(frame)
    if meta is None or "config_hash" not in meta:
        raise InputError(f"{path}: not a bmpc recording (no '{EPISODE}' entity)")
    version = meta.get("schema_version", 1)
    if version != SCHEMA_VERSION:
        raise InputError(
            f"{path}: recording schema version {version}, this bmpc reads version {SCHEMA_VERSION}; "
            "re-run `bmpc simulate` into a new folder"
        )
    if not parts["true"] or not parts["estimate"] or not parts["info"]:
        raise InputError(f"{path}: recording has no pedestrian data (truncated?)")
    true = pd.concat(parts["true"], ignore_index=True)
    est = pd.concat(parts["estimate"], ignore_index=True).add_prefix("est_").rename(columns={"est_t": "t", "est_ped": "ped"})
    ped = true.merge(est, on=["ped", "t"], how="outer").sort_values(["ped", "t"], ignore_index=True)
    peds = pd.concat(parts["info"], ignore_index=True).sort_values("ped", ignore_index=True)
    avs = pd.concat(parts[AVS], ignore_index=True).sort_values(["av", "t"], ignore_index=True) if parts[AVS] else pd.DataFrame()
    columns = ["kind", "t", "av", "ped", "value"]
    events = pd.concat(parts[EVENTS], ignore_index=True) if parts[EVENTS] else pd.DataFrame(columns=columns)
    return Recording(path, meta, ped, avs, events, peds)
