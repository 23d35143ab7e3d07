"""The Rerun recording schema: every entity path and the timeline, in one place.

The simulator turns an ``EpisodeLog`` into one .rrd recording (``encode``); the analysis reads the
same names back into pandas (``read``). Everything is written in columns (Rerun's chunks of Arrow
columns, as ``Chunk.from_columns`` makes them, the chunk-level twin of ``send_columns``), one chunk
per entity at the end of an episode, not one call per scalar per step. This module imports nothing
from ``bmpc.sim``.

Schema version ``SCHEMA_VERSION`` (in ``episode``); ``read`` refuses recordings of any other
version. Timeline ``sim_time`` (seconds since the first pedestrian appeared). Entities (``<j>``: a
pedestrian of the episode, 0 the first; ``<id>``: an AV):

| path | kind | content |
|---|---|---|
| ``episode`` | static AnyValues | schema_version, seed, index, controller, config_hash, config (JSON), pedestrians, n_avs, ... |
| ``pedestrians/<j>/info`` | static AnyValues | intent, speed, side, direction, arrival_t, accepted_gap, walk_start, exit_t, observed_t |
| ``world/scene/{ground,crosswalk,lines,decision_zone,labels,occluder}`` | static | the map (and a scenario's parked vehicle) |
| ``world/pedestrians/<j>/true`` | Boxes2D | the true body |
| ``world/pedestrians/<j>/estimate`` | Points2D | the filtered position |
| ``world/pedestrians/<j>/prediction`` | Boxes2D | retained predicted rectangles, every 0.5 s of the horizon |
| ``world/avs/<id>`` | Boxes2D | AV footprint and, as a second box, its uncertainty box |
| ``pedestrians/<j>/true`` | AnyValues | x, y, vx, vy, state (world frame) |
| ``pedestrians/<j>/estimate`` | AnyValues | x, y, vx, vy, state, p_cross, gap_p |
| ``avs/<id>`` | AnyValues | x v a jerk status controller_state sides cost solve_time_s iterations windows combinations spawn_t arrival_t |
| ``plots/{speed,accel,solve_time_ms}/<id>`` | Scalars | time series for the viewer |
| ``events/<kind>`` | TextLog + AnyValues | one entity per kind of ``EVENT_KINDS``: av ped value (decision: accepted) |

Bodies (``world/pedestrians/<j>/true``, the scene's ground) are drawn as filled boxes: the stored
half size is the outline's centre line and the line radius covers the rest (``_filled``), so the
drawn extent is half size + radius (a pedestrian: 0.125 + 0.125 m, the full ``body_size`` of 0.5
m); measure bodies from ``pedestrian.body_size`` (or half size + radius), not the half size alone.

A pedestrian is logged from their arrival to the end of the episode. ``windows``: active windows of
the step before merging; ``combinations``: side combinations solved for after merging
(``bmpc.control.collision.merge``); both 0 for the baseline. ``side`` (near/far) and
``direction`` (+1/-1 along x) give the pedestrian's frame (``bmpc.frame``).

Recording ids are deterministic (``<controller>-<seed>-<index>``); Rerun's row ids carry wall-clock
time, so two runs with the same seed give recordings with identical *content* (what ``read``
returns), not identical bytes.
"""

from __future__ import annotations

import functools
import itertools
import json
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import rerun as rr
from rerun._send_columns import build_column_args
from rerun.chunk import Chunk, ChunkStore
from rerun_bindings import ChunkInternal

from bmpc.config import Config, from_dict, per_config, to_dict
from bmpc.controllers import CONTROLLERS, REGISTRY
from bmpc.errors import InputError
from bmpc.frame import Frame

# The run-folder layout: DIR/manifest.json and DIR/recordings/<controller>/ped-<index:06d>.rrd.
MANIFEST = "manifest.json"
RECORDINGS = "recordings"


def recording_path(run_dir: Path, controller: str, index: int) -> Path:
    return Path(run_dir) / RECORDINGS / controller / f"ped-{index:06d}.rrd"


MANIFEST_FIELDS: dict[str, tuple[type, ...]] = {  # field -> the JSON types it may have
    "config_hash": (str,),
    "config": (dict,),
    "seed": (int,),
    "n": (int,),
    "controllers": (list,),
}


def read_manifest(run_dir: Path) -> dict:
    """``DIR/manifest.json``, checked against ``MANIFEST_FIELDS`` (an object; seed and n whole
    numbers >= 0, not booleans; controllers a list of known names): anything else is one line
    naming the file and field."""
    path = Path(run_dir) / MANIFEST
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no manifest (not a bmpc run folder?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InputError(f"{path}: not valid JSON") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: must be a JSON object, not {type(data).__name__}")
    for key, types in MANIFEST_FIELDS.items():
        value = data.get(key)
        if key not in data or not isinstance(value, types) or isinstance(value, bool):
            raise InputError(f"{path}: field {key!r} must be {' or '.join(t.__name__ for t in types)}, got {value!r}"[:200])
    if data["seed"] < 0 or data["n"] < 0:
        raise InputError(f"{path}: fields 'seed' and 'n' must be >= 0")
    if not data["controllers"] or any(c not in REGISTRY for c in data["controllers"]):
        raise InputError(f"{path}: field 'controllers' must list some of {', '.join(CONTROLLERS)}, got {data['controllers']!r}")
    return data


def present(run_dir: Path, controller: str, n: int | None = None) -> set[int]:
    """Episode indices (below ``n``) with a finished recording of ``controller`` in ``run_dir``."""
    folder = Path(run_dir) / RECORDINGS / controller
    found = set()
    for f in folder.glob("ped-*.rrd") if folder.is_dir() else ():
        stem = f.stem.removeprefix("ped-")
        if stem.isdigit() and (n is None or int(stem) < n):
            found.add(int(stem))
    return found


def completeness(run_dir: Path, manifest: dict) -> dict[str, int]:
    """Per controller of the manifest, how many of its ``n`` episodes have a recording."""
    return {c: len(present(run_dir, c, manifest["n"])) for c in manifest["controllers"]}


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
    plan_x: list[np.ndarray] = field(default_factory=list)  # per step the planned centres every 0.5 s of the horizon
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

    info: dict  # intent, speed, side, direction, arrival_t, accepted_gap, walk_start, exit_t, observed_t
    t: list[float] = field(default_factory=list)
    truth: dict[str, list] = field(default_factory=lambda: {k: [] for k in ("x", "y", "vx", "vy", "state")})
    estimate: dict[str, list] = field(default_factory=lambda: {k: [] for k in ("x", "y", "vx", "vy", "state", "p_cross", "gap_p")})
    boxes: list[np.ndarray] = field(default_factory=list)  # per step (n, 4) retained rectangles
    box_cross: list[np.ndarray] = field(default_factory=list)  # per step (n,) whether each rectangle is of a cross mode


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

    def to_frames(self) -> Recording:
        """The episode as the frames ``read`` gives back from its recording (the same columns, in
        the same order, and values), straight from the log: no .rrd round trip. ``path`` is None,
        ``meta`` the log's own (without the configuration and schema version ``encode`` adds), and times
        as the recording keeps them (whole nanoseconds: 4.1 s reads back as 4.099999999)."""
        by_name = sorted  # Rerun keeps a chunk's AnyValues components in name order; so does read
        ped_parts, info_parts, av_parts = [], [], []
        for j, p in self.peds.items():
            info_parts.append({"ped": np.array([j]), **{k: np.array([p.info[k]]) for k in by_name(PED_INFO)}})
            if not p.t:
                continue
            cols = {"ped": np.full(len(p.t), j), "t": _as_recorded(p.t)}
            cols |= {k: np.asarray(p.truth[k]) for k in by_name(p.truth)}
            cols |= {f"est_{k}": np.asarray(p.estimate[k]) for k in by_name(p.estimate)}
            ped_parts.append(cols)
        for av_id, tr in self.avs.items():
            if not tr.t:
                continue
            n = len(tr.t)
            fields = _av_values(tr)
            cols = {"av": np.full(n, av_id), "t": _as_recorded(tr.t)}
            cols |= {("state" if k == AV_STATE_FIELD else k): fields[k] for k in by_name(fields)}
            av_parts.append(cols)
        event_parts = []
        for kind in EVENT_KINDS:
            evs = [e for e in self.events if e.kind == kind]
            if evs:
                extra = {
                    "av": np.array([e.av for e in evs]),
                    "ped": np.array([e.ped for e in evs]),
                    "value": np.array([e.value for e in evs]),
                }
                if kind == "decision":
                    extra["accepted"] = np.array([e.accepted for e in evs])
                cols = {"kind": np.full(len(evs), kind, dtype=object), "t": _as_recorded([e.t for e in evs])}
                event_parts.append(cols | {k: extra[k] for k in by_name(extra)})
        pedestrian = _table(ped_parts, "ped").sort_values(["ped", "t"], ignore_index=True, kind="stable")
        avs = _table(av_parts, "av").sort_values(["av", "t"], ignore_index=True) if av_parts else pd.DataFrame()
        peds = _table(info_parts, "ped").sort_values("ped", ignore_index=True)
        events = _table(event_parts, "kind", ["kind", "t", "av", "ped", "value"])
        return Recording(None, dict(self.meta), pedestrian, avs, events, peds)


APP_ID = "bmpc"
TIMELINE = "sim_time"
EPISODE = "episode"
SCENE = "world/scene"
PREDICTION_STRIDE = 5  # rows of the horizon kept in the recording: every 0.5 s
SCHEMA_VERSION = 2  # 1: one pedestrian under pedestrian/ (no version recorded); 2: pedestrians/<j>/
PED_WORLD = "world/pedestrians"  # /<j>/{true,estimate,prediction}
AV_BOX = "world/avs"
PEDS = "pedestrians"  # /<j>/{info,true,estimate}
PED_INFO = ("intent", "speed", "side", "direction", "arrival_t", "accepted_gap", "walk_start", "exit_t", "observed_t")
AVS = "avs"
PLOTS = "plots"
EVENTS = "events"
EVENT_KINDS = ("gap_start", "decision", "walk_predicted", "collision", "fallback", "emergency", "av_overlap")
"""value: gap_start the gap model's p; decision the gap [s]; walk_predicted p_cross; collision,
fallback and emergency (the emergency layer's hard braking, its text the reason) the AV's speed
[m/s]; av_overlap the centre spacing [m]."""
AV_FIELDS = ("x", "v", "a", "jerk", "status", "state", "sides", "cost", "solve_time_s", "iterations", "windows", "combinations")
# Rerun keys AnyValues components by name across entities: the controller's state gets its own name.
AV_STATE_FIELD = "controller_state"


AV_TEXT_FIELDS = ("status", "state", "sides")  # the AnyValues of an AV that are strings


def _av_values(track: AVTrack, arrow_text: bool = False) -> dict[str, np.ndarray]:
    """The ``avs/<id>`` AnyValues of one AV, by their recorded names (``encode`` and ``to_frames``).
    ``arrow_text``: the string columns as Arrow arrays straight from their lists (what ``encode``
    hands Rerun: the same ``string`` arrays, without a numpy array of them in between)."""
    n = len(track.t)

    def column(f: str):
        values = getattr(track, f)
        return pa.array(values, pa.string()) if arrow_text and f in AV_TEXT_FIELDS else np.asarray(values)

    out = {(AV_STATE_FIELD if f == "state" else f): column(f) for f in AV_FIELDS}
    return out | {"spawn_t": np.full(n, track.spawn_t), "arrival_t": np.full(n, np.nan if track.arrival_t is None else track.arrival_t)}


def _as_recorded(t) -> np.ndarray:
    """Times [s] as a recording gives them back: Rerun keeps durations in whole nanoseconds."""
    return (np.asarray(t, dtype=float) * 1e9).astype(np.int64) / 1e9


def _time(t) -> dict[str, pa.Array]:
    """A chunk's timeline: times [s] as Rerun's durations (``rr.TimeColumn``'s array)."""
    return {TIMELINE: rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float)).as_arrow_array()}


# -- Rerun's columns as Arrow arrays ---------------------------------------------------------------
# ``rr.<Archetype>.columns`` and ``Chunk.from_columns`` check and convert every column on each call,
# about half of an episode's encoding. A recording's columns are few and fixed, so they are made
# here directly: in the Arrow types Rerun gives them, under the descriptors Rerun's own columns carry
# (taken once; tests/test_record.py checks both against Rerun's API). ``build_column_args`` and
# ``ChunkInternal`` are rerun-sdk 0.41's own path from columns to a chunk (pinned below 0.42).

Components = dict  # a chunk's component columns: Rerun's ComponentDescriptor -> its Arrow array
_VEC2 = pa.list_(pa.field("item", pa.float32(), nullable=False), 2)  # Rerun's 2D vectors (Vec2D)


def _args(columns) -> Components:
    """The descriptors and arrays of an archetype's ``columns`` as ``Chunk.from_columns`` hands them on."""
    return build_column_args((), columns)[1]


@functools.cache
def _descriptor(archetype: str, component: str) -> rr.ComponentDescriptor:
    """Rerun's descriptor of ``archetype``'s ``component``, from Rerun's own column of one sample
    value; ``"AnyValues"``: the value named ``component`` (a name alone: a sample would make Rerun
    remember its type for that name in this process)."""
    if archetype == "AnyValues":
        return rr.ComponentDescriptor(component)
    sample = {"centers": [[0.0, 0.0]], "half_sizes": [[0.0, 0.0]], "positions": [[0.0, 0.0]], "text": ["-"]}.get(component, [0.0])
    (out,) = _args(getattr(rr, archetype).columns(**{component: sample}))
    return out


def _rows(values, offsets: np.ndarray | None = None) -> pa.ListArray:
    """A component column whose row i holds ``values[offsets[i]:offsets[i + 1]]`` (default: one value
    per row). ``values``: an Arrow array, a numpy array (n,), or (n, 2) points (Rerun's float32 Vec2D)."""
    if not isinstance(values, pa.Array):
        v = np.asarray(values)
        values = pa.FixedSizeListArray.from_arrays(pa.array(v.astype(np.float32).reshape(-1)), type=_VEC2) if v.ndim == 2 else pa.array(v)
    if offsets is None:
        offsets = np.arange(len(values) + 1, dtype=np.int32)
    return pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), values)


def _one_row(values: Mapping[str, Any]) -> Components:
    """AnyValues of one row from Python values (each as Arrow infers its type, as Rerun does)."""
    return _components("AnyValues", **{k: pa.array([v]) for k, v in values.items()})


def _offsets(sizes) -> np.ndarray:
    """Row offsets of rows of ``sizes`` instances each (``partition``'s)."""
    out = np.zeros(len(sizes) + 1, dtype=np.int32)
    np.cumsum(sizes, out=out[1:])
    return out


def _components(archetype: str, **values) -> Components:
    """The columns of ``archetype`` (``"AnyValues"``: values by name), each as ``_rows`` (an
    (array, offsets) pair: rows of several instances)."""
    return {_descriptor(archetype, k): _rows(*v) if isinstance(v, tuple) else _rows(v) for k, v in values.items()}


def _new_chunk(entity: str, times: dict[str, pa.Array], columns: Components) -> Chunk:
    """A chunk of its own (fresh chunk and row ids): ``Chunk.from_columns``'s native call."""
    return Chunk(ChunkInternal.from_columns(entity, times, columns))


def _box(x0: float, x1: float, y0: float, y1: float) -> tuple[list[float], list[float]]:
    return [(x0 + x1) / 2, (y0 + y1) / 2], [(x1 - x0) / 2, (y1 - y0) / 2]


AV_COLORS = [(31, 119, 180), (44, 160, 44), (148, 103, 189), (23, 190, 207), (188, 189, 34), (140, 86, 75), (227, 119, 194)]
PED_COLOR = (214, 39, 40)  # the true body; the estimate is a black point
KEEP_COLOR, CROSS_COLOR = (70, 130, 230), (255, 140, 0)  # predicted rectangles by mode, faded along the horizon


def av_color(av_id: int) -> tuple[int, int, int]:
    """One colour per AV, the same in the scene and in every plot."""
    return AV_COLORS[av_id % len(AV_COLORS)]


def _filled(x0: float, x1: float, y0: float, y1: float) -> tuple[list[float], list[float], float]:
    """A Boxes2D drawn filled: the outline's thickness covers the inside (centre, half sizes, radius)."""
    r = min(x1 - x0, y1 - y0) / 4
    return [(x0 + x1) / 2, (y0 + y1) / 2], [(x1 - x0) / 2 - r, (y1 - y0) / 2 - r], r


Row = tuple[str, Any]
"""A static row (no time: Rerun applies it at every time) as (entity, its component columns). Rows
that are the same in every episode (the map, each AV's and pedestrian's colours and labels) are
built once per process (their columns cached; each recording gets chunks of its own)."""


def _static_row(entity: str, archetype, **fields) -> Row:
    """One static row of ``archetype`` whose instances are the lists in ``fields``."""
    n = len(next(iter(fields.values())))
    return entity, _args(archetype.columns(**fields).partition([n]))


def _static(entity: str, archetype, draw_order: float, **fields) -> list[Row]:
    """One static row of ``archetype`` with every instance in ``fields`` (lists of equal length),
    and its draw order (a component of its own row)."""
    return [_static_row(entity, archetype, **fields), (entity, _args(archetype.columns(draw_order=[draw_order])))]


def _chunk(row: Row) -> Chunk:
    """A chunk of its own for a (cached) static row."""
    return _new_chunk(row[0], {}, row[1])


def _chunks_of(rows: tuple[Row, ...] | list[Row]) -> list[Chunk]:
    return [_chunk(row) for row in rows]


@functools.lru_cache(maxsize=4096)
def _ped_rows(j: int, half_b: float) -> tuple[Row, ...]:
    """Pedestrian ``j``'s box and estimate: what does not change over time."""
    box = _static_row(
        f"{PED_WORLD}/{j}/true", rr.Boxes2D, half_sizes=[[half_b / 2] * 2], radii=[half_b / 2], colors=[PED_COLOR], labels=[f"P{j}"]
    )
    return box, _static_row(f"{PED_WORLD}/{j}/estimate", rr.Points2D, radii=[0.12], colors=[(0, 0, 0)])


@functools.lru_cache(maxsize=4096)
def _av_rows(av_id: int) -> tuple[Row, Row, tuple[Row, ...]]:
    """AV ``av_id``'s box, its plan's points and its three plot series: colours and labels."""
    color = av_color(av_id)
    box = _static_row(f"{AV_BOX}/{av_id}", rr.Boxes2D, colors=[(*color, 255), (*color, 90)], labels=[f"AV {av_id}", ""], radii=[0.12, 0.04])
    plan = _static_row(f"{AV_BOX}/{av_id}/plan", rr.Points2D, radii=[0.25], colors=[color])
    lines = tuple(
        (f"{PLOTS}/{name}/{av_id}", _args(rr.SeriesLines.columns(colors=[color], names=[f"AV {av_id}"])))
        for name in ("speed", "accel", "solve_time_ms")
    )
    return box, plan, lines


@functools.lru_cache(maxsize=64)
def _scene(cfg: Config, frames: tuple[Frame, ...]) -> tuple[Row, ...]:
    """The map to scale: sidewalks, road, lane lines, crosswalk stripes, the decision zone of every
    pedestrian's frame, and labels placed apart from each other."""
    road, cw = cfg.road, cfg.road.crosswalk_width / 2
    x_lo, x_hi = road.destination_x, cfg.traffic.x_spawn
    near, far = road.near_curb_y, road.far_curb_y
    walk = (200, 200, 190)
    fills = [((x_lo, x_hi, road.sidewalk_y - 1.5, near), walk), ((x_lo, x_hi, far, road.far_sidewalk_y + 1.5), walk)]
    fills.append(((x_lo, x_hi, near, far), (85, 85, 85)))
    parts = [_filled(*box) for box, _ in fills]
    out = _static(
        f"{SCENE}/ground",
        rr.Boxes2D,
        -30.0,
        centers=[c for c, _, _ in parts],
        half_sizes=[h for _, h, _ in parts],
        radii=[r for _, _, r in parts],
        colors=[c for _, c in fills],
    )
    stripes = np.arange(near + 0.25, far, 1.0)
    out += _static(
        f"{SCENE}/crosswalk",
        rr.Boxes2D,
        -20.0,
        centers=[[0.0, y + 0.25] for y in stripes],
        half_sizes=[[cw - 0.125, 0.125]] * len(stripes),
        radii=[0.125] * len(stripes),
        colors=[(240, 240, 240)] * len(stripes),
    )
    divider = near + road.lane_width
    lines = [[[x_lo, y], [x_hi, y]] for y in (near, divider, far)]
    out += _static(f"{SCENE}/lines", rr.LineStrips2D, -25.0, strips=lines, colors=[(250, 250, 250)] * 3, radii=[0.06] * 3)
    zones = []
    for fr in dict.fromkeys(frames):  # each frame once
        xs = sorted((fr.x(road.decision_zone_start), fr.x(road.decision_zone_end)))
        ys = sorted((fr.y(road.sidewalk_y - 0.6), fr.y(near)))
        zones.append(_box(xs[0], xs[1], ys[0], ys[1]))
    if zones:
        out += _static(
            f"{SCENE}/decision_zone",
            rr.Boxes2D,
            -10.0,
            centers=[z[0] for z in zones],
            half_sizes=[z[1] for z in zones],
            colors=[(60, 170, 60)] * len(zones),
            radii=[0.12] * len(zones),
        )
    labels = {
        "AV lane (AVs drive toward -x)": (40.0, road.lane_center_y),
        "other lane": (40.0, divider + road.lane_width / 2),
        "crosswalk": (0.0, far + 0.9),
        "decision zone": ((road.decision_zone_start + road.decision_zone_end) / 2, road.sidewalk_y - 2.3),
        "near sidewalk": (-40.0, road.sidewalk_y - 0.6),
        "far sidewalk": (-40.0, road.far_sidewalk_y + 0.6),
    }
    out += _static(
        f"{SCENE}/labels",
        rr.Points2D,
        50.0,
        positions=list(labels.values()),
        labels=list(labels),
        radii=[0.01] * len(labels),
        colors=[(20, 20, 20)] * len(labels),
    )
    return tuple(out)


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


@per_config
def _config_json(cfg: Config) -> str:
    """The configuration as the episode's metadata keeps it (once per configuration)."""
    return json.dumps(to_dict(cfg), sort_keys=True)


def _chunks(cfg: Config, log: EpisodeLog) -> list[Chunk]:
    meta = log.meta
    out: list[Chunk] = []

    def send(entity: str, times: dict[str, pa.Array], columns: Components) -> None:  # times: _time of the entity's steps, made once
        out.append(_new_chunk(entity, times, columns))

    send(EPISODE, {}, _one_row({**meta, "schema_version": SCHEMA_VERSION, "config": _config_json(cfg)}))
    out += _chunks_of(_scene(cfg, tuple(Frame.of(cfg, p.info["side"], p.info["direction"]) for p in log.peds.values())))
    occluder = json.loads(meta.get("occluder", "[]"))
    if occluder:  # a scenario's parked vehicle (bmpc scenarios)
        c, h = _box(*occluder)
        out += _chunks_of(
            _static(f"{SCENE}/occluder", rr.Boxes2D, -5.0, centers=[c], half_sizes=[h], colors=[(70, 70, 90)], labels=["parked vehicle"])
        )
    half_b = cfg.pedestrian.body_size / 2
    for j, ped in log.peds.items():
        t = np.asarray(ped.t)
        send(f"{PEDS}/{j}/info", {}, _one_row({k: ped.info[k] for k in PED_INFO}))
        if not len(t):
            continue
        tr, est = ped.truth, ped.estimate
        steps = _time(t)
        send(f"{PEDS}/{j}/true", steps, _components("AnyValues", **{k: np.asarray(v) for k, v in tr.items()}))
        send(f"{PEDS}/{j}/estimate", steps, _components("AnyValues", **{k: np.asarray(v) for k, v in est.items()}))
        box_row, estimate_row = _chunks_of(_ped_rows(j, half_b))  # what does not change over time: one static row each
        out.append(box_row)
        send(f"{PED_WORLD}/{j}/true", steps, _components("Boxes2D", centers=np.stack([tr["x"], tr["y"]], axis=1)))
        out.append(estimate_row)
        send(f"{PED_WORLD}/{j}/estimate", steps, _components("Points2D", positions=np.stack([est["x"], est["y"]], axis=1)))
        boxes = np.concatenate(ped.boxes) if ped.boxes else np.zeros((0, 4))
        rows = _offsets([len(b) for b in ped.boxes])
        columns = _components(
            "Boxes2D",
            half_sizes=(np.stack([(boxes[:, 1] - boxes[:, 0]) / 2, (boxes[:, 3] - boxes[:, 2]) / 2], axis=1), rows),
            centers=(np.stack([(boxes[:, 0] + boxes[:, 1]) / 2, (boxes[:, 2] + boxes[:, 3]) / 2], axis=1), rows),
            colors=(_packed(_box_colors(cfg, ped)), rows),
            radii=(np.full(len(boxes), 0.05, dtype=np.float32), rows),
        )
        send(f"{PED_WORLD}/{j}/prediction", steps, columns)
    veh = cfg.vehicle
    for av_id, track in log.avs.items():
        if not track.t:
            continue
        ta, xs = np.asarray(track.t), np.asarray(track.x)
        n = len(ta)
        steps = _time(ta)
        c = np.repeat(np.stack([xs, np.full(n, cfg.road.lane_center_y)], axis=1), 2, axis=0)
        h = np.tile([[veh.length / 2, veh.width / 2], [veh.length / 2 + veh.dx_uncertainty, veh.width / 2 + veh.dy_uncertainty]], (n, 1))
        box_row, plan_row, line_rows = _av_rows(av_id)
        out.append(_chunk(box_row))
        two = np.arange(0, 2 * n + 1, 2, dtype=np.int32)  # two boxes a step
        send(f"{AV_BOX}/{av_id}", steps, _components("Boxes2D", half_sizes=(h, two), centers=(c, two)))
        if track.plan_x:
            px = np.concatenate(track.plan_x)
            plan = np.stack([px, np.full(len(px), cfg.road.lane_center_y)], axis=1)
            out.append(_chunk(plan_row))
            send(f"{AV_BOX}/{av_id}/plan", steps, _components("Points2D", positions=(plan, _offsets([len(x) for x in track.plan_x]))))
        fields = _av_values(track, arrow_text=True)
        send(f"{AVS}/{av_id}", steps, _components("AnyValues", **fields))
        series = (fields["v"], fields["a"], fields["solve_time_s"] * 1e3)
        for line_row, values in zip(line_rows, series, strict=True):
            send(line_row[0], steps, _components("Scalars", scalars=np.asarray(values, dtype=float)))
            out.append(_chunk(line_row))
    for kind in EVENT_KINDS:
        evs = [e for e in log.events if e.kind == kind]
        if not evs:
            continue
        te = _time([e.t for e in evs])
        send(f"{EVENTS}/{kind}", te, _components("TextLog", text=pa.array([e.text for e in evs], pa.string())))
        extra = {
            "av": np.array([e.av for e in evs]),
            "ped": np.array([e.ped for e in evs]),
            "value": np.array([e.value for e in evs], dtype=float),
        }
        if kind == "decision":
            extra["accepted"] = np.array([e.accepted for e in evs])
        send(f"{EVENTS}/{kind}", te, _components("AnyValues", **extra))
    return out


def _packed(rgba: np.ndarray) -> np.ndarray:
    """(n, 4) uint8 RGBA as Rerun's colours: one uint32 0xRRGGBBAA each."""
    c = np.asarray(rgba, dtype=np.uint32)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3]


def _box_colors(cfg: Config, ped: PedTrack) -> np.ndarray:
    """(n, 4) RGBA per logged rectangle: keep / cross by mode, alpha fading along the horizon."""
    per_mode = max(cfg.horizon_steps // PREDICTION_STRIDE, 1)
    if not ped.box_cross:
        return np.zeros((0, 4), dtype=np.uint8)
    sizes = np.array([len(c) for c in ped.box_cross])
    cross = np.concatenate([np.asarray(c, dtype=bool) for c in ped.box_cross])
    row = (np.arange(len(cross)) - np.repeat(np.cumsum(sizes) - sizes, sizes)) % per_mode  # each step's own row count
    out = np.empty((len(cross), 4), dtype=np.uint8)
    out[:, :3] = np.where(cross[:, None], CROSS_COLOR, KEEP_COLOR)
    out[:, 3] = (230 - 170 * row / max(per_mode - 1, 1)).astype(int)
    return out


# -- reading -------------------------------------------------------------------------------------


@dataclass
class Recording:
    """One episode read back: its metadata and per-entity frames (one row per logged time)."""

    path: Path | None  # None: from ``EpisodeLog.to_frames``
    meta: dict
    pedestrian: pd.DataFrame  # ped, t, x, y, vx, vy, state, est_x, ..., p_cross, gap_p
    avs: pd.DataFrame  # av, t, x, v, a, jerk, status, state, sides, cost, solve_time_s, iterations, spawn_t, arrival_t
    events: pd.DataFrame  # kind, t, av, ped, value, accepted
    peds: pd.DataFrame  # one row per pedestrian: ped and PED_INFO

    @property
    def config(self) -> Config:
        """The configuration the episode ran with (its metadata's ``config``)."""
        return config_of(self.meta)


def _flat(col: pa.Array | pa.ChunkedArray) -> np.ndarray:
    """An Arrow column (a chunk's or a whole table's) as one numpy array: the timeline in seconds,
    each row's one value of a component."""
    if pa.types.is_duration(col.type):
        return pc.cast(col, pa.int64()).to_numpy(zero_copy_only=False) / 1e9
    if pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
        if col.null_count:  # a column some chunks lack (``_stacked`` unified them): missing as NaN/None, row for row
            return pc.list_element(col, 0).to_numpy(zero_copy_only=False)
        return pc.list_flatten(col).to_numpy(zero_copy_only=False)
    return col.to_numpy(zero_copy_only=False)


def _columns(batch: pa.RecordBatch) -> dict[str, np.ndarray]:
    """A chunk's columns as numpy arrays, named as the analysis names them (``t`` for the timeline)."""
    return {("t" if n == TIMELINE else n.split(":")[-1]): _flat(batch.column(n)) for n in batch.schema.names if not n.startswith("rerun.")}


def _table(parts: list[dict[str, np.ndarray]], first: str, columns: list[str] | None = None) -> pd.DataFrame:
    """One frame of the chunks' columns (each part already carrying ``first``, its entity's id),
    column by column with numpy: one DataFrame per table, not one per chunk. Parts with different
    columns (the decision events' ``accepted``) go through ``pd.concat``, which fills the gaps."""
    if not parts:
        return pd.DataFrame(columns=columns) if columns is not None else pd.DataFrame()
    names = list(dict.fromkeys(n for part in parts for n in part))
    names = [first] + [n for n in names if n != first]
    if any(set(part) != set(names) for part in parts):  # unequal chunks: pandas aligns them
        return pd.concat([pd.DataFrame(part)[[n for n in names if n in part]] for part in parts], ignore_index=True)
    return pd.DataFrame({n: np.concatenate([part[n] for part in parts]) for n in names})


def _stacked(ids: list[int], batches: list[pa.RecordBatch], first: str, names: set[str] | None = None) -> dict[str, np.ndarray]:
    """The chunks of one kind (one per pedestrian or AV, ``ids``) as one set of columns: the
    entity's id as ``first``, then the chunks' columns named as ``_columns`` names them (only
    ``names``, if given). Chunks of one kind share their schema; should one differ, pyarrow unifies
    them (missing values null)."""
    try:
        table = pa.Table.from_batches(batches)
    except pa.ArrowInvalid:
        table = pa.concat_tables([pa.Table.from_batches([b]) for b in batches], promote_options="default")
    out = {first: np.repeat(np.asarray(ids, dtype=np.int64), [b.num_rows for b in batches])}
    for name in table.schema.names:
        named = "t" if name == TIMELINE else name.split(":")[-1]
        if not name.startswith("rerun.") and (names is None or named in names):
            out[named] = _flat(table.column(name))
    return out


def _sorted(cols: dict[str, np.ndarray], *keys: str) -> dict[str, np.ndarray]:
    """The columns' rows in order of ``keys`` (the first the primary key)."""
    order = np.lexsort(tuple(cols[k] for k in reversed(keys)))
    return {k: v[order] for k, v in cols.items()}


ANALYSED = [f"/{EPISODE}", f"/{PEDS}/**", f"/{AVS}/**", f"/{EVENTS}/**"]  # what ``read`` decodes


@dataclass
class Columns:
    """One recording's analysed entities as numpy columns (``read_columns``), named as the frames
    of ``Recording`` name them: what ``read`` makes its frames of, and what the report's
    definitions read (``bmpc.analysis.definitions``), without building a frame."""

    path: Path
    meta: dict
    pedestrian: dict[str, np.ndarray]  # ped, t, x, y, vx, vy, state, est_x, ..., by (ped, t)
    avs: dict[str, np.ndarray]  # av, t, x, v, a, ..., by (av, t); empty: no AV steps
    peds: dict[str, np.ndarray]  # ped and PED_INFO, by ped
    event_parts: list[dict[str, np.ndarray]]  # kind, t, av, ped, value (decisions: accepted), one part per chunk

    @property
    def config(self) -> Config:
        return config_of(self.meta)

    def events(self, kind: str | None = None) -> dict[str, np.ndarray]:
        """The events (of ``kind``) as columns kind, t, av, ped, value (and accepted, for decisions
        only); empty without any."""
        parts = [p for p in self.event_parts if kind is None or p["kind"][0] == kind]
        if not parts:
            return {}
        names = [n for n in parts[0] if all(n in p for p in parts)]
        return {n: np.concatenate([p[n] for p in parts]) for n in names}

    def frames(self) -> Recording:
        """The recording as ``read`` gives it: one frame per table."""
        events = _table(self.event_parts, "kind", ["kind", "t", "av", "ped", "value"])
        return Recording(self.path, self.meta, pd.DataFrame(self.pedestrian), pd.DataFrame(self.avs), events, pd.DataFrame(self.peds))


def config_of(meta: dict) -> Config:
    """The configuration a recording ran with, from its metadata's ``config``."""
    return _parsed_config(meta["config"])


@functools.lru_cache(maxsize=8)
def _parsed_config(text: str) -> Config:  # a run's recordings share one configuration: parsed once (it is frozen)
    return from_dict(json.loads(text))


def read(path: Path) -> Recording:
    """Read one recording written by ``encode``; a truncated or foreign file is an InputError.
    Only the entities the analysis uses are decoded (the scene, boxes and plots are for the viewer)."""
    return read_columns(path).frames()


def read_columns(path: Path, only: Mapping[str, Sequence[str]] | None = None) -> Columns:
    """``read``'s columns, before any frame is built (the same errors). ``only``: per kind of
    per-step entity (``"true"`` and ``"estimate"`` of the pedestrians, ``"avs"``), the only columns
    to convert besides the id and ``t`` (a kind it leaves out: none); ``frames`` needs them all."""
    from rerun.chunk import RrdReader

    path = Path(path)
    try:
        reader = RrdReader(path)
        apps = sorted({entry.application_id for entry in reader.recordings()})
        if apps and APP_ID not in apps:
            raise InputError(f"{path}: a recording of the Rerun application {', '.join(map(repr, apps))}, not of {APP_ID!r}")
        chunks = list(reader.store().stream().filter(content=ANALYSED).to_chunks())
    except InputError:
        raise
    except Exception as exc:  # rerun raises several types for unreadable files
        raise InputError(f"{path}: not a readable Rerun recording ({type(exc).__name__})") from None
    kinds: dict[str, tuple[list[int], list[Chunk]]] = {"true": ([], []), "estimate": ([], []), "info": ([], []), AVS: ([], [])}
    event_parts: list[dict[str, np.ndarray]] = []
    meta: dict | None = None
    for ch in chunks:  # one chunk per entity: each kind's chunks are converted together, once
        entity = ch.entity_path.lstrip("/")
        head, *rest = entity.split("/")
        if entity == EPISODE:
            row = {k: v[0] for k, v in _columns(ch.to_record_batch()).items()}
            meta = {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
        elif head == PEDS and len(rest) == 2 and rest[1] in kinds:
            kinds[rest[1]][0].append(int(rest[0]))
            kinds[rest[1]][1].append(ch)
        elif head == AVS:
            kinds[AVS][0].append(int(rest[0]))
            kinds[AVS][1].append(ch)
        elif head == EVENTS:
            batch = ch.to_record_batch()
            if "value" in batch.schema.names:  # the AnyValues half; the TextLog half is for the viewer
                cols = _columns(batch)
                event_parts.append({"kind": np.full(len(cols["t"]), rest[0], dtype=object), **cols})
    if meta is None or "config_hash" not in meta:
        raise InputError(f"{path}: not a bmpc recording (no '{EPISODE}' entity)")
    version = meta.get("schema_version", 1)
    if version != SCHEMA_VERSION:
        raise InputError(
            f"{path}: recording schema version {version}, this bmpc reads version {SCHEMA_VERSION}; "
            "re-run `bmpc simulate` into a new folder"
        )
    if not kinds["true"][1] or not kinds["estimate"][1] or not kinds["info"][1]:
        raise InputError(f"{path}: recording has no pedestrian data (truncated?)")

    def stacked(kind: str, first: str) -> dict[str, np.ndarray]:
        ids, of_kind = kinds[kind]
        names = None if only is None or kind == "info" else {first, "t", *only.get(kind, ())}
        return _stacked(ids, [ch.to_record_batch() for ch in of_kind], first, names)

    true, est = stacked("true", "ped"), stacked("estimate", "ped")
    if len(true["t"]) == len(est["t"]) and all((true[k] == est[k]).all() for k in ("ped", "t")):
        # logged together, step by step: the merge's rows
        ped = _sorted(true | {f"est_{k}": v for k, v in est.items() if k not in ("ped", "t")}, "ped", "t")
    else:  # an outer merge on (ped, t)
        est_frame = pd.DataFrame(est).add_prefix("est_").rename(columns={"est_t": "t", "est_ped": "ped"})
        merged = pd.DataFrame(true).merge(est_frame, on=["ped", "t"], how="outer").sort_values(["ped", "t"], ignore_index=True)
        ped = {c: merged[c].to_numpy() for c in merged.columns}
    peds = _sorted(stacked("info", "ped"), "ped")
    avs = {}
    if kinds[AVS][1]:
        avs = _sorted({("state" if k == AV_STATE_FIELD else k): v for k, v in stacked(AVS, "av").items()}, "av", "t")
    return Columns(path, meta, ped, avs, peds, event_parts)


@dataclass
class Geometry:
    """What the scene shows at each logged time, for figures: every AV's planned centres and every
    pedestrian's retained rectangles (with whether each is of a cross mode)."""

    plans: dict[int, tuple[np.ndarray, list[np.ndarray]]]  # AV -> (times, planned centres x per time)
    rects: dict[int, tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]]  # ped -> (times, (n, 4) rects, (n,) cross)


def _lists(batch: pa.RecordBatch, name: str) -> list[np.ndarray]:
    col = batch.column(name)
    offsets = col.offsets.to_numpy()
    flat = np.asarray(pc.list_flatten(col).to_numpy(zero_copy_only=False))
    if flat.dtype == object:  # fixed-size lists (positions): one (2,) array per instance
        flat = np.stack(flat) if len(flat) else np.zeros((0, 2))
    return [flat[a:b] for a, b in itertools.pairwise(offsets)]


def read_geometry(path: Path) -> Geometry:
    """The plans and predicted rectangles of a recording written by ``encode``."""
    from rerun.chunk import RrdReader

    plans: dict[int, tuple[list, list]] = {}
    rects: dict[int, tuple[list, list, list]] = {}
    cross_rgb = (CROSS_COLOR[0] << 24) | (CROSS_COLOR[1] << 16) | (CROSS_COLOR[2] << 8)
    for ch in RrdReader(Path(path)).store().stream().to_chunks():
        parts = ch.entity_path.lstrip("/").split("/")
        if ch.is_static:  # colours and sizes
            continue
        if len(parts) == 4 and parts[:2] == ["world", "avs"] and parts[3] == "plan":
            batch = ch.to_record_batch()
            t = _flat(batch.column(TIMELINE))
            xs = [p[:, 0] for p in _lists(batch, "Points2D:positions")]
            entry = plans.setdefault(int(parts[2]), ([], []))
            entry[0].extend(t)
            entry[1].extend(xs)
        elif len(parts) == 4 and parts[:2] == ["world", "pedestrians"] and parts[3] == "prediction":
            batch = ch.to_record_batch()
            t = _flat(batch.column(TIMELINE))
            centers, halves = _lists(batch, "Boxes2D:centers"), _lists(batch, "Boxes2D:half_sizes")
            colors = _lists(batch, "Boxes2D:colors")
            entry = rects.setdefault(int(parts[2]), ([], [], []))
            entry[0].extend(t)
            for c, h, col in zip(centers, halves, colors, strict=True):
                entry[1].append(np.column_stack([c[:, 0] - h[:, 0], c[:, 0] + h[:, 0], c[:, 1] - h[:, 1], c[:, 1] + h[:, 1]]))
                entry[2].append((col.astype(np.int64) & 0xFFFFFF00) == cross_rgb)
    return Geometry(
        {k: (np.asarray(t), x) for k, (t, x) in plans.items()},
        {k: (np.asarray(t), r, c) for k, (t, r, c) in rects.items()},
    )
