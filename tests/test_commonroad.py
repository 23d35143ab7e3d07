"""Exchange with CommonRoad (the ``commonroad`` extra): a recording out and back in commonroad-io's
reader, scenarios in (exported by bmpc, and built with commonroad-io's own API), refusals of what
bmpc does not model, and CommonRoad-CriMe's criticality beside ours on hand-built cases."""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("commonroad")  # the extra (CI installs it; without it only the hint test below applies)

import bmpc
from bmpc import commonroad as cr
from bmpc.analysis.scenarios import pair_metrics
from bmpc.config import Config, to_dict
from bmpc.errors import InputError
from bmpc.record import Recording, read, recording_path
from tests.conftest import assert_user_error, run_cli


@pytest.fixture(scope="module")
def far50(tmp_path_factory, model_file):
    """The library's ncap-far-50 at 40 km/h through both controllers (B-MPC collides, the baseline stops)."""
    out = tmp_path_factory.mktemp("scenarios") / "sc"
    table = bmpc.scenarios(out, only=["ncap-far-50@40"], model=model_file)
    return out, table


def test_a_recording_round_trips_through_commonroads_reader(far50, tmp_path):
    out, _ = far50
    rec = read(recording_path(out, "bmpc", 12))
    done = cr.export(rec, tmp_path / "far50.xml")
    scenario, problems = cr.read(done.path)
    assert "ncap-far-50@40" in scenario.source and "seed 0" in scenario.source and rec.meta["config_hash"] in scenario.source
    for av, track in rec.avs.groupby("av"):
        obstacle = scenario.obstacle_by_id(cr.AV_ID + int(av))
        states = [obstacle.initial_state, *obstacle.prediction.trajectory.state_list]
        assert [s.time_step for s in states] == np.rint(track["t"].to_numpy() / 0.1).astype(int).tolist()
        np.testing.assert_allclose([s.position[0] for s in states], track["x"], atol=2e-6)
        np.testing.assert_allclose([s.velocity for s in states], track["v"], atol=2e-6)
    for ped, track in rec.pedestrian.groupby("ped"):
        obstacle = scenario.obstacle_by_id(cr.PED_ID + int(ped))
        states = obstacle.prediction.trajectory.state_list
        np.testing.assert_allclose([s.position for s in states], track[["x", "y"]].to_numpy()[1:], atol=2e-6)
        np.testing.assert_allclose([(s.velocity, s.velocity_y) for s in states], track[["vx", "vy"]].to_numpy()[1:], atol=2e-6)
        assert obstacle.obstacle_type.value == "pedestrian"
    (problem,) = problems.planning_problem_dict.values()
    assert problem.initial_state.position[0] == pytest.approx(float(rec.avs["x"].iloc[0]), abs=2e-6)
    assert {ll.lanelet_id for ll in scenario.lanelet_network.lanelets} == {cr.AV_LANE, cr.OTHER_LANE, cr.CROSSWALK}


def test_an_exported_scenario_run_comes_back_with_its_verdicts(far50, tmp_path, model_file):
    out, table = far50
    xml = tmp_path / "far50.xml"
    proc = run_cli("export", "commonroad", str(out), "--scenario", "ncap-far-50@40", "--out", str(xml))
    assert proc.returncode == 0, proc.stderr
    again = bmpc.scenarios(tmp_path / "in", commonroad=xml, model=model_file)
    cols = ["controller", "collision", "pass", "pass_moving", "pass_ncap"]
    assert again[cols].to_dict("records") == table[cols].to_dict("records")
    assert bool(table.loc[table.controller == "bmpc", "collision"].iloc[0])  # the case is not trivial
    # the pedestrian follows the exported trajectory (the AVs differ by the measurement noise, drawn per run index)
    a = read(recording_path(out, "bmpc", 12)).pedestrian
    b = read(recording_path(tmp_path / "in", "bmpc", 0)).pedestrian
    both = a.merge(b, on=["ped", "t"])
    assert len(both) >= 0.95 * len(a)
    assert float((both.x_x - both.x_y).abs().max()) < 1e-5 and float((both.y_x - both.y_y).abs().max()) < 1e-5


def _road(cfg: Config, curved: bool = False):
    from commonroad.scenario.lanelet import Lanelet, LaneletNetwork, LaneletType

    x = np.linspace(150.0, -120.0, 4)
    y = cfg.road.lane_center_y + (np.array([0.0, 0.5, 0.0, 0.0]) if curved else np.zeros(4))
    centre, half = np.c_[x, y], np.array([0.0, cfg.road.lane_width / 2])
    lane = Lanelet(centre - half, centre, centre + half, 1, lanelet_type={LaneletType.URBAN})
    return LaneletNetwork.create_from_lanelet_list([lane])


def _hand_built(tmp_path: Path, cfg: Config, *, curved=False, pedestrian=True, ego_y=None) -> Path:
    """A crossing built with commonroad-io's API alone: a near-side pedestrian crossing at 1.4 m/s
    from t = 1 s, an ego at 30 km/h 40 m before the crosswalk."""
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.common.util import Interval
    from commonroad.geometry.shape import Rectangle
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.scenario import Scenario, ScenarioID
    from commonroad.scenario.state import CustomState, InitialState, PMState
    from commonroad.scenario.trajectory import Trajectory

    scenario = Scenario(dt=0.1, scenario_id=ScenarioID(country_id="DEU", map_name="Test", map_id=1))
    scenario.add_objects(_road(cfg, curved))
    if pedestrian:
        k0, pts = 10, [np.array([0.0, -4.0 + 0.14 * k]) for k in range(58)]  # to y = 3.98
        body = Rectangle(0.5, 0.5)
        init = InitialState(position=pts[0], orientation=math.pi / 2, velocity=1.4, acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)
        init.time_step = k0
        states = [PMState(position=p, velocity=0.0, velocity_y=1.4, time_step=k0 + k) for k, p in enumerate(pts) if k]
        scenario.add_objects(
            DynamicObstacle(7, ObstacleType.PEDESTRIAN, body, init, TrajectoryPrediction(Trajectory(k0 + 1, states), body))
        )
    start = InitialState(
        position=np.array([40.0, cfg.road.lane_center_y if ego_y is None else ego_y]),
        orientation=math.pi,
        velocity=30 / 3.6,
        acceleration=0.0,
        yaw_rate=0.0,
        slip_angle=0.0,
        time_step=0,
    )
    goal = GoalRegion([CustomState(time_step=Interval(0, 400), position=Rectangle(5.0, 3.5, np.array([-117.5, -1.75])))])
    path = tmp_path / "built.xml"
    CommonRoadFileWriter(scenario, PlanningProblemSet([PlanningProblem(9, start, goal)]), "test", "test", "test", set()).write_to_file(
        str(path), OverwriteExistingFile.ALWAYS, check_validity=False
    )
    return path


def test_a_scenario_built_with_commonroad_io_runs_through_both_controllers(tmp_path, model_file, cfg):
    path = _hand_built(tmp_path, cfg)
    text = cr.to_library(cfg, path)
    assert "speeds_kmh = [30.0]" in text and "arrival_s = 1.0" in text
    table = bmpc.scenarios(tmp_path / "out", commonroad=path, model=model_file)
    assert table["run"].tolist() == ["commonroad-built@30"] * 2 and table["controller"].tolist() == ["bmpc", "baseline"]
    rec = read(recording_path(tmp_path / "out", "baseline", 0))
    walked = rec.pedestrian[rec.pedestrian.t >= 1.0]
    assert walked.y.max() > 3.9 and walked.x.abs().max() < 1e-6  # the scripted walker followed the track across
    assert (table["collision"] == False).all()  # noqa: E712  (30 km/h, 40 m: both stop)


@pytest.mark.parametrize(
    ("case", "words"),
    [
        ("curved", ["lanelet 1 is not straight along x"]),
        ("no-pedestrian", ["has no pedestrian"]),
        ("off-lane", ["the ego starts at y = 1.75"]),
        ("not-xml", ["not a CommonRoad scenario"]),
    ],
)
def test_what_bmpc_does_not_model_is_refused_in_one_line(tmp_path, cfg, case, words):
    if case == "not-xml":
        path = tmp_path / "bad.xml"
        path.write_text("<commonRoad")
    else:
        path = _hand_built(
            tmp_path, cfg, curved=case == "curved", pedestrian=case != "no-pedestrian", ego_y=1.75 if case == "off-lane" else None
        )
    with pytest.raises(InputError) as err:
        cr.to_library(cfg, path)
    assert all(w in str(err.value) for w in words) and str(path) in str(err.value)
    assert_user_error(run_cli("scenarios", "--commonroad", str(path), "--out", str(tmp_path / "o")), *words)
    assert not (tmp_path / "o").exists()


def _recording(cfg: Config, av_x: np.ndarray, v: float, ped_xy: tuple[float, float]) -> Recording:
    """An AV at constant speed ``v`` through ``av_x`` and a pedestrian standing at ``ped_xy``."""
    t = np.round(np.arange(len(av_x)) * cfg.dt, 9)
    avs = pd.DataFrame({"av": 0, "t": t, "x": av_x, "v": v, "a": 0.0})
    ped = pd.DataFrame({"ped": 0, "t": t, "x": ped_xy[0], "y": ped_xy[1], "vx": 0.0, "vy": 0.0})
    meta = {"config": json.dumps(to_dict(cfg)), "av_under_test": 0, "seed": 0, "config_hash": "test", "controller": "bmpc", "index": 0}
    return Recording(None, meta, ped, avs, pd.DataFrame(), pd.DataFrame({"ped": [0]}))


def test_crime_agrees_with_ours_where_the_definitions_meet(cfg):
    """Standing in the lane ahead of an AV at constant speed: both TTCs are the bumper-to-body gap
    over the speed (least over the run); passing a pedestrian on the curb: both closest distances
    are the gap between footprint and body. PET needs an intersection's conflict area in CriMe."""
    v = 10.0
    x = 60.0 - v * cfg.dt * np.arange(40)  # stops short of the pedestrian at x = 0
    rec = _recording(cfg, x, v, (0.0, cfg.road.lane_center_y))
    ours = pair_metrics(cfg, rec, 0, 0)
    theirs = cr.crime_criticality(cfg, rec, 0)
    expected = (x[-1] - cfg.vehicle.length / 2 - cfg.pedestrian.body_size / 2) / v
    assert ours["min_ttc"] == pytest.approx(expected, abs=1e-9)
    assert theirs["TTC"] == pytest.approx(ours["min_ttc"], abs=0.011)  # CriMe rounds to 0.01 s
    assert math.isinf(theirs["PET"])
    x = 60.0 - v * cfg.dt * np.arange(120)  # drives past a pedestrian standing 0.3 m beside its lane edge
    edge = cfg.road.lane_center_y - cfg.vehicle.width / 2
    rec = _recording(cfg, x, v, (0.0, edge - 0.3 - cfg.pedestrian.body_size / 2))
    ours = pair_metrics(cfg, rec, 0, 0)
    theirs = cr.crime_criticality(cfg, rec, 0)
    assert ours["min_distance"] == pytest.approx(0.3, abs=1e-6)
    assert theirs["DCE"] == pytest.approx(ours["min_distance"], abs=0.011)


def test_criticality_table_of_a_scenario_folder(far50):
    out, _ = far50
    table = cr.write_criticality(out)
    assert list(table["controller"]) == ["bmpc", "baseline"]
    bm, bl = table.iloc[0], table.iloc[1]
    assert bm.min_distance == 0 and bm.crime_dce == pytest.approx(0.0, abs=0.011)  # both see the collision
    assert bl.crime_dce == pytest.approx(bl.min_distance, abs=0.06)
    assert (out / "criticality.md").read_text().startswith("# Criticality")
