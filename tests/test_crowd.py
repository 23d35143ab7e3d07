"""Several pedestrians at once: scripted crossings from opposite sides, a walker who only walks away,
and a random 3-pedestrian episode through its recording and the report."""

import numpy as np
import pytest

from bmpc import record
from bmpc.analysis.definitions import interactions
from bmpc.config import load_config
from bmpc.control import BMPC
from bmpc.frame import Frame
from bmpc.pedestrian.scripted import ScriptedPedestrian
from bmpc.sim.episode import run_episode
from bmpc.sim.world import walker

# Regular traffic: an AV every 4.5 s at 16 m/s (72 m apart); the scripted pedestrians start crossing
# as an AV passes them, in a gap of about 4 s, so the next AV has to yield to every crossing.
REGULAR = {"traffic.spawn_gap_min": 4.5, "traffic.spawn_gap_max": 4.5, "traffic.spawn_speed_min": 16.0, "traffic.spawn_speed_max": 16.0}


@pytest.fixture(scope="module")
def regular():
    return load_config(None, REGULAR)


def _scripted(cfg, model, j, arrival, cross_at, side, direction, start_x=None):
    """A scripted pedestrian (crossing as an AV passes them after ``cross_at``); one who appears
    mid-scene (``start_x``) is seen walking, so the AVs know which way."""
    rng = np.random.default_rng(100 + j)
    truth = ScriptedPedestrian(cfg, rng, cross_at, start_x=start_x, frame=Frame.of(cfg, side, direction), on_gap=True)
    return walker(cfg, model, j, arrival, truth, np.random.default_rng(200 + j), frame_seen=start_x is not None)


def _in_lane(cfg, y):
    lo, hi = cfg.road.lane_y
    half_b = cfg.pedestrian.body_size / 2
    return (y + half_b > lo) & (y - half_b < hi)


@pytest.mark.parametrize("controller", ["bmpc", "baseline"])
def test_two_crossings_from_opposite_sides_every_av_yields_to_both(regular, model, controller):
    cfg = regular
    walkers = [
        _scripted(cfg, model, 0, 0.0, 8.0, "near", 1),  # in the AV lane about 8.4-11.4 s
        _scripted(cfg, model, 1, 6.0, 18.0, "far", -1),  # reaches the AV lane after the other lane: about 21-24 s
    ]
    log = run_episode(cfg, model, controller, 0, 0, BMPC(cfg) if controller == "bmpc" else None, walkers=walkers)
    assert log.count("collision") == 0 and not log.meta["time_capped"]
    half = cfg.vehicle.length / 2 + cfg.pedestrian.body_size / 2
    for j, ped in log.peds.items():
        assert np.isfinite(ped.info["walk_start"]), f"pedestrian {j} did not cross"
        t, x, y = np.asarray(ped.t), np.asarray(ped.truth["x"]), np.asarray(ped.truth["y"])
        lane_t = set(np.round(t[_in_lane(cfg, y)], 6))
        braked = 0
        for tr in log.avs.values():
            ta, xa = np.round(np.asarray(tr.t), 6), np.asarray(tr.x)
            at = {tt: xx for tt, xx in zip(ta, xa, strict=True)}
            # yield: no AV's footprint spans the pedestrian's x while they are in the AV lane (at 13 m/s
            # an AV moves 1.3 m a step, its footprint spans 5 m: a pass would be seen)
            for k in np.nonzero(_in_lane(cfg, y))[0]:
                tk = round(float(t[k]), 6)
                if tk in at:
                    assert abs(at[tk] - x[k]) > half, (j, tk, at[tk], x[k])
            in_window = [a for tt, a in zip(ta, tr.a, strict=True) if tt in lane_t or ped.info["walk_start"] - 3 <= tt <= min(lane_t)]
            braked += bool(in_window and min(in_window) < -0.5)
        assert braked >= 1, f"no AV braked for pedestrian {j}"


@pytest.mark.parametrize("controller", ["bmpc", "baseline"])
def test_a_walker_walking_away_changes_nothing_for_the_avs(regular, model, controller):
    """Pedestrian 0 is past the crosswalk, walking away; pedestrian 1 crosses from the far side. The
    AVs yield to pedestrian 1 exactly as if pedestrian 0 were not there."""
    cfg = regular

    def run(with_walker: bool):
        ws = [_scripted(cfg, model, 1, 0.0, 9.0, "far", 1)]
        if with_walker:
            ws.insert(0, _scripted(cfg, model, 0, 0.0, None, "near", 1, start_x=2.0))
        return run_episode(cfg, model, controller, 0, 0, BMPC(cfg) if controller == "bmpc" else None, walkers=ws)

    both, alone = run(True), run(False)
    assert both.count("collision") == 0
    assert np.isfinite(both.peds[1].info["walk_start"]) and not np.isfinite(both.peds[0].info["walk_start"])
    assert [tr.a for tr in both.avs.values()] == [tr.a for tr in alone.avs.values()]
    assert min(min(tr.a) for tr in both.avs.values()) < -0.5  # they did yield to the crossing one
    assert not [e for e in both.events if e.kind == "walk_predicted" and e.ped == 0]


def test_three_pedestrians_in_the_recording_and_the_report(model, tmp_path):
    cfg = load_config(None, {"sim.pedestrians": 3, "sim.arrival_window": 10.0})
    log = run_episode(cfg, model, "baseline", 0, 1)
    assert sorted(log.peds) == [0, 1, 2]
    assert log.peds[0].info["arrival_t"] == 0.0 and all(0 <= log.peds[j].info["arrival_t"] <= 10 for j in (1, 2))
    path = tmp_path / "three.rrd"
    path.write_bytes(record.encode(cfg, log))
    rec = record.read(path)
    assert list(rec.peds["ped"]) == [0, 1, 2] and set(rec.pedestrian["ped"]) == {0, 1, 2}
    for j in (0, 1, 2):
        assert (rec.pedestrian["ped"] == j).sum() == len(log.peds[j].t)
    rows = interactions(cfg, rec)
    assert [r["ped"] for r in rows] == [0, 1, 2]
    assert [r["side"] for r in rows] == [log.peds[j].info["side"] for j in (0, 1, 2)]


def test_the_first_pedestrian_is_the_same_with_company(model):
    """Adding pedestrians never changes the first one's traits or where they start."""
    one = run_episode(load_config(None, {}), model, "baseline", 0, 2)
    three = run_episode(load_config(None, {"sim.pedestrians": 3}), model, "baseline", 0, 2)
    keys = ("intent", "speed", "side", "direction", "arrival_t")
    assert [one.peds[0].info[k] for k in keys] == [three.peds[0].info[k] for k in keys]
    assert one.peds[0].truth["x"][:5] == three.peds[0].truth["x"][:5]


def test_recordings_of_another_schema_version_are_refused(cfg, model, tmp_path, monkeypatch):
    from bmpc.errors import InputError

    log = run_episode(cfg, model, "baseline", 0, 0)
    monkeypatch.setattr(record, "SCHEMA_VERSION", 1)
    data = record.encode(cfg, log)
    monkeypatch.undo()
    path = tmp_path / "old.rrd"
    path.write_bytes(data)
    with pytest.raises(InputError, match="schema version 1, this bmpc reads version 2"):
        record.read(path)


def test_crowd_bench_replays_every_step(cfg, model):
    from bmpc.bench import run_crowd_bench

    result = run_crowd_bench(cfg, model, (1, 2), n=1)
    one, two = result["per_pedestrians"]["1"], result["per_pedestrians"]["2"]
    for st in (one, two):
        assert st["steps"] > 100 and st["n"] == st["steps"] and st["raised"] == 0 and st["qps_per_step"] >= 1
        assert st["median_ms"] <= st["p95_ms"] <= st["p99_ms"]
    assert two["max_obstacles"] > one["max_obstacles"]  # the second pedestrian's modes are obstacles too
    assert result["targets"] == {}  # the targets are for K = 4


def test_bench_pedestrians_flag_is_checked(tmp_path):
    from tests.conftest import assert_user_error, run_cli

    assert_user_error(run_cli("bench", "--pedestrians", "0,2", "--out", str(tmp_path / "b.json")), "--pedestrians")
    assert not (tmp_path / "b.json").exists()
