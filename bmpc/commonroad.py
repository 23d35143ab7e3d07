"""Exchange with CommonRoad: a recorded episode out as a CommonRoad scenario, and criticality
measures of CommonRoad-CriMe beside bmpc's own.

Needs the optional extra (``pip install 'bmpc[commonroad]'``: commonroad-io, commonroad-crime);
without it every function here raises an :class:`~bmpc.errors.InputError` that says so.

The scenario (``to_scenario``), in the paper's frame (x along the road, y across, metres, the
recording's ``dt`` as the time step):

- lanelets: ``1`` the AVs' lane (centre y = ``road.lane_center_y``, driven toward −x from
  ``traffic.x_spawn`` to ``road.destination_x``), ``2`` the opposite lane, ``3`` the crosswalk
  (``LaneletType.CROSSWALK``, ``road.crosswalk_width`` wide, sidewalk to sidewalk);
- every AV as a dynamic obstacle ``100 + av`` (``ObstacleType.CAR``, the vehicle's length and
  width): its recorded states from its first step (position, orientation π, speed, acceleration);
- every pedestrian as ``200 + ped`` (``ObstacleType.PEDESTRIAN``, a square of
  ``pedestrian.body_size``, axis-aligned as bmpc's body): its true position and velocity
  (``PMState``: ``velocity`` and ``velocity_y`` are the x and y components);
- the AV under test (a scenario run's ``av_under_test``, else the AV of pedestrian 0's interaction)
  also as planning problem ``300``: its first recorded state, the goal a 5 m box at the
  destination. Its solution is the trajectory of its obstacle (CommonRoad keeps solutions in
  their own files; bmpc writes none);
- the source attribute names bmpc's version, the recording, seed, configuration hash, model hash,
  controller and episode.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from bmpc import __version__
from bmpc.config import Config
from bmpc.errors import InputError
from bmpc.io import atomic_path
from bmpc.record import Recording

if TYPE_CHECKING:
    import pandas as pd

EXTRA = "the CommonRoad extra is not installed: pip install 'bmpc[commonroad]' (commonroad-io and commonroad-crime)"
AV_LANE, OTHER_LANE, CROSSWALK = 1, 2, 3
AV_ID, PED_ID, PLANNING_PROBLEM_ID = 100, 200, 300


def require() -> None:
    """An :class:`~bmpc.errors.InputError` naming the extra to install when commonroad-io is missing."""
    try:
        import commonroad  # noqa: F401
    except ImportError:
        raise InputError(EXTRA) from None


@dataclass(frozen=True)
class Exported:
    """What ``export`` wrote: the file, the scenario's obstacle ids and the ego's."""

    path: Path
    av_ids: list[int]
    ped_ids: list[int]
    ego_id: int


def ego_av(cfg: Config, rec: Recording) -> int:
    """The AV under test: the scenario run's, else the AV of pedestrian 0's interaction."""
    if "av_under_test" in rec.meta:
        return int(rec.meta["av_under_test"])
    from bmpc.analysis.definitions import interaction

    return int(interaction(cfg, rec, 0)["av"])


def _lanelets(cfg: Config, x_from: float, x_to: float):
    """The AVs' lane (from ``x_from`` to ``x_to``: toward -x, or +x mirrored), the opposite lane and
    the crosswalk. A lanelet's left bound is on its left in its direction of travel."""
    from commonroad.scenario.lanelet import Lanelet, LaneletType

    r = cfg.road
    w, y, half = r.lane_width, r.lane_center_y, r.crosswalk_width / 2

    def lanelet(ident: int, start: tuple, end: tuple, left: tuple, kind) -> Lanelet:
        """Straight from ``start`` to ``end`` (centre points), ``left`` the offset to the left bound."""
        centre = np.array([start, end], dtype=float)
        offset = np.array(left, dtype=float)
        return Lanelet(centre + offset, centre, centre - offset, ident, lanelet_type={kind})

    d = float(np.sign(x_to - x_from))  # the AVs' direction of travel along x; left of it is +d in y
    return [
        lanelet(AV_LANE, (x_from, y), (x_to, y), (0.0, d * w / 2), LaneletType.URBAN),
        lanelet(OTHER_LANE, (x_to, -y), (x_from, -y), (0.0, -d * w / 2), LaneletType.URBAN),
        lanelet(CROSSWALK, (0.0, r.sidewalk_y), (0.0, r.far_sidewalk_y), (-half, 0.0), LaneletType.CROSSWALK),
    ]


@dataclass
class Built:
    """A recording as CommonRoad objects: the ``scenario``, its ``problems`` (the ego's planning
    problem), the ``source`` text, and the obstacle ids."""

    scenario: object
    problems: object
    source: str
    av_ids: list[int]
    ped_ids: list[int]
    ego_id: int


def to_scenario(cfg: Config, rec: Recording, ego: int | None = None, mirror: bool = False) -> Built:
    """The recording as a CommonRoad ``Scenario`` and ``PlanningProblemSet`` (module docstring);
    ``mirror``: mirrored about x = 0 (the AVs toward +x), for CriMe (``crime_criticality``)."""
    require()
    from commonroad.common.util import Interval
    from commonroad.geometry.shape import Rectangle
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.lanelet import LaneletNetwork
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.scenario import Scenario, ScenarioID, Tag
    from commonroad.scenario.state import CustomState, ExtendedPMState, InitialState, PMState
    from commonroad.scenario.trajectory import Trajectory

    dt, meta = cfg.dt, rec.meta
    scenario = Scenario(dt=dt, scenario_id=ScenarioID(country_id="ZAM", map_name="BmpcCrosswalk", map_id=1), tags={Tag.URBAN})
    reach = cfg.vehicle.length + 1.0  # the lanelets hold every recorded footprint
    xs = rec.avs["x"].to_numpy(dtype=float)
    x_from = max(cfg.traffic.x_spawn, float(xs.max(initial=cfg.traffic.x_spawn))) + reach
    x_to = min(cfg.road.destination_x, float(xs.min(initial=cfg.road.destination_x))) - reach
    sx, heading = (-1.0, 0.0) if mirror else (1.0, math.pi)  # x's sign, the AVs' orientation
    x_from, x_to = sx * x_from, sx * x_to
    scenario.add_objects(LaneletNetwork.create_from_lanelet_list(_lanelets(cfg, x_from, x_to)))
    ego = ego_av(cfg, rec) if ego is None else ego
    ego_init = None

    def add(ident: int, kind, shape, init, states) -> bool:
        """One dynamic obstacle; a trajectory needs one state after the initial one."""
        if not states:
            return False
        prediction = TrajectoryPrediction(Trajectory(states[0].time_step, states), shape)
        scenario.add_objects(DynamicObstacle(ident, kind, shape, init, prediction))
        return True

    def initial(position, orientation: float, velocity: float, acceleration: float, step: int) -> InitialState:
        init = InitialState(
            position=position, orientation=orientation, velocity=velocity, acceleration=acceleration, yaw_rate=0.0, slip_angle=0.0
        )
        init.time_step = step
        return init

    av_shape, y = Rectangle(cfg.vehicle.length, cfg.vehicle.width), cfg.road.lane_center_y
    av_ids = []
    for av, track in rec.avs.groupby("av", sort=True):
        steps = np.rint(track["t"].to_numpy() / dt).astype(int)
        x, v, a = (track[c].to_numpy(dtype=float) for c in ("x", "v", "a"))
        x = sx * x
        init = initial(np.array([x[0], y]), heading, v[0], a[0], int(steps[0]))
        states = [
            ExtendedPMState(position=np.array([x[k], y]), velocity=v[k], orientation=heading, acceleration=a[k], time_step=int(steps[k]))
            for k in range(1, len(steps))
        ]
        if add(AV_ID + int(av), ObstacleType.CAR, av_shape, init, states):
            av_ids.append(AV_ID + int(av))
            ego_init = init if int(av) == ego else ego_init
    body = Rectangle(cfg.pedestrian.body_size, cfg.pedestrian.body_size)
    ped_ids = []
    for ped, track in rec.pedestrian.groupby("ped", sort=True):
        steps = np.rint(track["t"].to_numpy() / dt).astype(int)
        x, py, vx, vy = (track[c].to_numpy(dtype=float) for c in ("x", "y", "vx", "vy"))
        x, vx = sx * x, sx * vx
        init = initial(np.array([x[0], py[0]]), math.atan2(vy[0], vx[0]), math.hypot(vx[0], vy[0]), 0.0, int(steps[0]))
        states = [
            PMState(position=np.array([x[k], py[k]]), velocity=vx[k], velocity_y=vy[k], time_step=int(steps[k]))
            for k in range(1, len(steps))
        ]
        if add(PED_ID + int(ped), ObstacleType.PEDESTRIAN, body, init, states):
            ped_ids.append(PED_ID + int(ped))
    if ego_init is None:
        raise InputError(f"{rec.path}: AV {ego} (the AV under test) has no recorded states to export")
    goal = GoalRegion(
        [
            CustomState(
                time_step=Interval(ego_init.time_step, ego_init.time_step + round(cfg.sim.time_cap / dt)),
                position=Rectangle(5.0, cfg.road.lane_width, np.array([sx * (cfg.road.destination_x + 2.5), cfg.road.lane_center_y])),
            )
        ]
    )
    problems = PlanningProblemSet([PlanningProblem(PLANNING_PROBLEM_ID, ego_init, goal)])
    source = (
        f"bmpc {__version__}; recording {rec.path}; seed {meta.get('seed')}; config {meta.get('config_hash')}; "
        f"model {str(meta.get('model_sha256', ''))[:12]}; controller {meta.get('controller')}; episode {meta.get('index')}"
    )
    if "scenario" in meta:
        source += f"; scenario {meta['scenario']}"
    return Built(scenario, problems, source, av_ids, ped_ids, AV_ID + ego)


def export(rec: Recording, out: Path, ego: int | None = None) -> Exported:
    """Write the recording ``rec`` as a CommonRoad scenario file ``out`` (XML), atomically."""
    require()
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.scenario.scenario import Tag

    cfg = rec.config
    built = to_scenario(cfg, rec, ego)
    out = Path(out)
    with atomic_path(out) as tmp, _quiet():
        writer = CommonRoadFileWriter(
            built.scenario,
            built.problems,
            author="bmpc",
            affiliation="bmpc",
            source=built.source,
            tags={Tag.URBAN},
            decimal_precision=DECIMALS,
        )
        writer.write_to_file(str(tmp), OverwriteExistingFile.ALWAYS, check_validity=False)
    return Exported(out, built.av_ids, built.ped_ids, built.ego_id)


def read(path: Path):
    """A CommonRoad file's ``(Scenario, PlanningProblemSet)``; an unreadable file is one line."""
    require()
    from commonroad.common.file_reader import CommonRoadFileReader

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        with _quiet():
            return CommonRoadFileReader(str(path)).open()
    except Exception as e:  # the reader raises what lxml or its own parser raise
        raise InputError(f"{path}: not a CommonRoad scenario ({type(e).__name__}: {str(e)[:120]})") from None


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """CommonRoad's and CriMe's packages print and log per call: silenced while they work."""
    logging.disable(logging.WARNING)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        logging.disable(logging.NOTSET)


def crime_criticality(cfg: Config, rec: Recording, ped: int, ego: int | None = None) -> dict[str, float]:
    """CommonRoad-CriMe's measures of the AV under test (``ego``) against pedestrian ``ped`` over
    the ego's whole trajectory: the least TTC over its time steps, TTCE and DCE (time to and
    distance of the closest encounter, from its first step) and PET.

    CriMe evaluates the recording mirrored about x = 0 (the AVs toward +x): its state conversion
    takes an ego driving toward -x (orientation pi) as moving backwards along its lanelet, which
    gives no finite TTC; mirroring changes no distance or time."""
    require()
    from commonroad_crime.data_structure.configuration import CriMeConfiguration
    from commonroad_crime.measure import DCE, PET, TTC, TTCE

    built = to_scenario(cfg, rec, ego, mirror=True)
    scenario, other = built.scenario, PED_ID + int(ped)
    with _quiet():
        scenario.assign_obstacles_to_lanelets()
        config = CriMeConfiguration()
        config.update(ego_id=built.ego_id, sce=scenario)
        obstacle = scenario.obstacle_by_id(built.ego_id)
        first, last = obstacle.initial_state.time_step, obstacle.prediction.final_time_step
        ttc = TTC(config)
        values = [ttc.compute(other, k, verbose=False) for k in range(first, last + 1)]
        finite = [float(v) for v in values if v is not None and np.isfinite(v) and v >= 0]
        out = {"TTC": min(finite) if finite else math.inf}
        for name, cls in (("TTCE", TTCE), ("DCE", DCE), ("PET", PET)):
            try:
                out[name] = float(cls(config).compute(other, first, verbose=False))
            except Exception:  # a measure outside its own assumptions (e.g. no conflict area) gives none
                out[name] = math.nan
    return out


# -- in: a CommonRoad scenario of pedestrians crossing a straight road as a bmpc scenario --------
STEADY = 1e-5  # [m] per step: a pedestrian moving less stands
MERGE = 2.5e-4  # [m] per step: steps whose displacements differ less are one walk leg (a file's 4 decimals round each end)
DECIMALS = 6  # decimals of the written file (CommonRoad's default, 4, is coarser than a recording's float32)


def _refuse(path: Path, what: str) -> InputError:
    return InputError(f"{path}: {what}")


def _straight_road(cfg: Config, path: Path, scenario) -> None:
    """Refuse what bmpc does not model: intersections, curved or slanted road lanelets, a road
    other than bmpc's (``road.*``)."""
    from commonroad.scenario.lanelet import LaneletType

    net = scenario.lanelet_network
    if net.intersections:
        raise _refuse(path, f"has {len(net.intersections)} intersection(s); bmpc models one straight road with a crosswalk")
    road = [ll for ll in net.lanelets if LaneletType.CROSSWALK not in ll.lanelet_type and LaneletType.SIDEWALK not in ll.lanelet_type]
    if not road:
        raise _refuse(path, "has no road lanelet")
    for ll in road:
        c = ll.center_vertices
        if np.ptp(c[:, 1]) > 1e-6 or np.any(np.diff(c[:, 0]) == 0) or np.any(np.diff(np.sign(np.diff(c[:, 0]))) != 0):
            raise _refuse(path, f"lanelet {ll.lanelet_id} is not straight along x (bmpc models a straight road along x)")
        width = float(np.linalg.norm(ll.left_vertices[0] - ll.right_vertices[0]))
        if abs(width - cfg.road.lane_width) > 0.05:
            raise _refuse(path, f"lanelet {ll.lanelet_id} is {width:.2f} m wide; bmpc's road.lane_width is {cfg.road.lane_width:g} m")


def _ego(cfg: Config, path: Path, problems):
    """The planning problem's initial state: on bmpc's AV lane, driving toward -x, from t = 0."""
    if problems is None or not problems.planning_problem_dict:
        raise _refuse(path, "has no planning problem (its initial state is the ego's start)")
    if len(problems.planning_problem_dict) > 1:
        raise _refuse(path, f"has {len(problems.planning_problem_dict)} planning problems; bmpc runs one ego")
    init = next(iter(problems.planning_problem_dict.values())).initial_state
    x, y = (float(c) for c in init.position)
    if abs(y - cfg.road.lane_center_y) > 0.05:
        raise _refuse(path, f"the ego starts at y = {y:g}; bmpc's AV lane is at road.lane_center_y = {cfg.road.lane_center_y:g}")
    if abs(math.remainder(float(getattr(init, "orientation", math.pi)) - math.pi, 2 * math.pi)) > 0.01:
        raise _refuse(path, "the ego does not drive toward -x (orientation pi), the direction of bmpc's AV lane")
    if int(init.time_step) != 0:
        raise _refuse(path, f"the ego starts at time step {init.time_step}; bmpc's scenarios start every AV at t = 0")
    v = float(init.velocity)
    if v <= 0 or x <= 0:
        raise _refuse(path, f"the ego must approach the crosswalk (x = {x:g} m > 0, speed {v:g} m/s > 0)")
    return x, v, int(init.time_step)


def _goal_time(problems, dt: float) -> float:
    """The latest time [s] of the planning problem's goal (0 if it names none)."""
    problem = next(iter(problems.planning_problem_dict.values()))
    ends = [getattr(getattr(g, "time_step", None), "end", None) for g in problem.goal.state_list]
    return max((float(e) * dt for e in ends if e is not None), default=0.0)


def _track(obstacle, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """An obstacle's states as times [s] and world positions."""
    states = [obstacle.initial_state, *obstacle.prediction.trajectory.state_list]
    t = np.array([s.time_step * dt for s in states], dtype=float)
    p = np.array([np.asarray(s.position, dtype=float) for s in states])
    return t, p


def _script(cfg: Config, t: np.ndarray, p: np.ndarray) -> tuple[dict, list[dict]]:
    """A pedestrian's track as a scenario pedestrian: start, frame, and legs (standing spans as
    ``until``, moving spans as ``walk`` legs at their speed, consecutive steps of one velocity
    merged), in the pedestrian's own frame."""
    from bmpc.frame import Frame

    side = "near" if p[0, 1] < 0 else "far"
    direction = 1 if p[-1, 0] >= p[0, 0] else -1
    fr = Frame.of(cfg, side, direction)
    local = fr.point(p)
    legs: list[dict] = []
    k = 0
    while k < len(t) - 1:
        step = local[k + 1] - local[k]
        j = k + 1
        if np.linalg.norm(step) < STEADY:
            while j < len(t) - 1 and np.linalg.norm(local[j + 1] - local[j]) < STEADY:
                j += 1
            legs.append({"until": round(float(t[j]), 9)})
        else:
            while j < len(t) - 1 and np.linalg.norm(local[j + 1] - local[j] - step) < MERGE:
                j += 1
            # the span's mean speed, a hair faster: the walker covers it in exactly its steps (the last capped at the target)
            speed = float(np.linalg.norm(local[j] - local[k])) / (t[j] - t[k]) * (1 + 1e-9)
            legs.append({"walk": [round(float(v), 9) for v in local[j]], "speed_kmh": round(speed * 3.6, 9)})
        k = j
    while legs and "until" in legs[-1]:  # standing after the last step: done (the recording ended)
        legs.pop()
    speeds = [leg["speed_kmh"] for leg in legs if "walk" in leg]
    head = {
        "side": side,
        "direction": direction,
        "start": [round(float(v), 9) for v in local[0]],
        "speed_kmh": max(speeds) if speeds else 5.0,
        "arrival_s": round(float(t[0]), 9),
    }
    return head, legs


def _toml_value(v) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return repr(float(v)) if isinstance(v, float) else str(v)


def to_library(cfg: Config, path: Path) -> str:
    """A CommonRoad scenario of pedestrians crossing a straight road, as a bmpc scenario library
    (TOML, ``bmpc/scenario/spec.py``) of one entry at the ego's speed: the ego from the planning
    problem's initial state, cars ahead of it in its lane as lead AVs (at its speed, from t = 0),
    every pedestrian a scripted walker following their trajectory. What bmpc does not model is
    refused with one line naming it."""
    require()
    from commonroad.scenario.obstacle import ObstacleType

    path = Path(path)
    scenario, problems = read(path)
    if abs(scenario.dt - cfg.dt) > 1e-9:
        raise _refuse(path, f"time step {scenario.dt:g} s; bmpc's dt is {cfg.dt:g} s (--set dt={scenario.dt:g})")
    _straight_road(cfg, path, scenario)
    x0, v0, _ = _ego(cfg, path, problems)
    pedestrians = [o for o in scenario.dynamic_obstacles if o.obstacle_type == ObstacleType.PEDESTRIAN]
    if not pedestrians:
        raise _refuse(path, "has no pedestrian (a dynamic obstacle of type pedestrian)")
    leads = []
    for o in scenario.dynamic_obstacles:
        if o.obstacle_type == ObstacleType.PEDESTRIAN:
            continue
        t, p = _track(o, scenario.dt)
        if abs(t[0]) < 1e-9 and abs(p[0, 0] - x0) < 1e-6 and abs(float(o.initial_state.velocity) - v0) < 1e-6:
            continue  # the ego itself, written as an obstacle too
        if t[0] > 1e-9 or abs(p[0, 1] - cfg.road.lane_center_y) > 0.05 or p[0, 0] >= x0:
            raise _refuse(path, f"vehicle {o.obstacle_id}: bmpc's scenarios have AVs only ahead of the ego in its lane from t = 0")
        if abs(float(o.initial_state.velocity) - v0) > 0.01:
            raise _refuse(
                path, f"vehicle {o.obstacle_id} starts at {float(o.initial_state.velocity):g} m/s; lead AVs start at the ego's speed"
            )
        leads.append(float(p[0, 0]))
    xs = sorted([x0, *leads], reverse=True)
    gaps = [round((a - b) / v0, 9) for a, b in itertools.pairwise(xs)]
    end = max(float(_track(o, scenario.dt)[0][-1]) for o in scenario.dynamic_obstacles)
    cap = max(end + 10.0, _goal_time(problems, scenario.dt))
    name = "commonroad-" + "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in path.stem)
    lines = [
        f"# From the CommonRoad scenario {path.name} (benchmark {scenario.scenario_id}) by bmpc {__version__}.",
        "[[scenario]]",
        f"name = {_toml_value(name)}",
        f"about = {_toml_value(f'CommonRoad {scenario.scenario_id}: ' + str(getattr(scenario, 'source', '') or '')[:200])}",
        f"speeds_kmh = [{_toml_value(round(v0 * 3.6, 3))}]",  # a file's rounding left out of the run's name
        f"av_start_s = {_toml_value(round(x0 / v0, 9))}",
        f"lead_gaps_s = {_toml_value(gaps)}",
        f"time_cap_s = {_toml_value(round(cap, 1))}",
    ]
    for o in sorted(pedestrians, key=lambda o: o.obstacle_id):
        head, legs = _script(cfg, *_track(o, scenario.dt))
        lines.append("[[scenario.pedestrian]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in head.items()]
        lines.append("script = [\n" + ",\n".join(f"  {_toml_value(leg)}" for leg in legs) + ",\n]")
    return "\n".join(lines) + "\n"


# -- criticality: ours beside CommonRoad-CriMe's ---------------------------------------------------
def criticality(out_dir: Path, on_row=None) -> pd.DataFrame:
    """For every run, controller and pedestrian of a scenario folder: bmpc's min distance, min TTC
    and PET (``bmpc.analysis.scenarios``) of the AV under test beside CommonRoad-CriMe's TTC (least
    over the run), TTCE, DCE and PET, computed on the recording exported as a CommonRoad scenario."""
    import pandas as pd

    from bmpc.analysis.scenarios import pair_metrics, scenario_runs
    from bmpc.record import read as read_recording
    from bmpc.record import recording_path

    require()
    base, runs, index = scenario_runs(Path(out_dir))
    rows = []
    for run in runs:
        cfg = run.scenario.config(base, run.speed_kmh)
        for c in index["controllers"]:
            rec = read_recording(recording_path(Path(out_dir), c, run.index))
            ego = ego_av(cfg, rec)
            for ped in sorted(int(j) for j in rec.pedestrian["ped"].unique()):
                ours = pair_metrics(cfg, rec, ego, ped)
                theirs = crime_criticality(cfg, rec, ped, ego)
                rows.append(
                    {
                        "run": run.name,
                        "controller": c,
                        "ped": ped,
                        "min_distance": ours["min_distance"],
                        "crime_dce": theirs["DCE"],
                        "min_ttc": ours["min_ttc"],
                        "crime_ttc": theirs["TTC"],
                        "crime_ttce": theirs["TTCE"],
                        "pet": ours["pet"],
                        "crime_pet": theirs["PET"],
                    }
                )
            if on_row is not None:
                on_row(run, c)
    return pd.DataFrame(rows)


def write_criticality(out_dir: Path, on_row=None) -> pd.DataFrame:
    """``criticality`` written to ``DIR/criticality.{csv,md}``."""
    from bmpc.analysis.tables import to_markdown
    from bmpc.io import write_bytes_atomic

    table = criticality(out_dir, on_row)
    write_bytes_atomic(Path(out_dir) / "criticality.csv", table.to_csv(index=False).encode())
    text = "# Criticality: bmpc beside CommonRoad-CriMe\n\n" + to_markdown(table.round(3), index=False) + "\n"
    write_bytes_atomic(Path(out_dir) / "criticality.md", text.encode())
    return table


def render(path: Path, png: Path, time_step: int | None = None) -> Path:
    """The CommonRoad file drawn by commonroad-io's renderer (``MPRenderer``) at ``time_step``
    (default: the ego's closest approach to a pedestrian) into ``png``."""
    require()
    import matplotlib.pyplot as plt  # commonroad-io's renderer draws with pyplot
    from commonroad.visualization.mp_renderer import MPRenderer

    scenario, problems = read(path)
    if time_step is None:
        time_step = _closest_step(scenario)
    fig = plt.figure(figsize=(12, 3.2))
    with _quiet():
        rnd = MPRenderer(plot_limits=[-40.0, 60.0, -8.0, 8.0], figsize=(12, 3.2))
        rnd.draw_params.time_begin = time_step
        rnd.draw_params.dynamic_obstacle.draw_icon = True
        scenario.draw(rnd)
        problems.draw(rnd)
        rnd.render()
    plt.title(f"{Path(path).name} at t = {time_step * scenario.dt:.1f} s (drawn by commonroad-io)")
    with atomic_path(png) as tmp:
        plt.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)
    return Path(png)


def _closest_step(scenario) -> int:
    """The time step at which some car and some pedestrian are nearest."""
    from commonroad.scenario.obstacle import ObstacleType

    best, step = math.inf, 0
    cars = [o for o in scenario.dynamic_obstacles if o.obstacle_type != ObstacleType.PEDESTRIAN]
    peds = [o for o in scenario.dynamic_obstacles if o.obstacle_type == ObstacleType.PEDESTRIAN]
    for car in cars:
        for k in range(car.initial_state.time_step, car.prediction.final_time_step + 1):
            a = car.state_at_time(k)
            for ped in peds:
                b = ped.state_at_time(k)
                if a is not None and b is not None:
                    d = float(np.linalg.norm(np.asarray(a.position) - np.asarray(b.position)))
                    if d < best:
                        best, step = d, k
    return step
