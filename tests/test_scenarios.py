"""The scenario library (``bmpc scenarios``): validation, scripted pedestrians, occlusion, the table,
the safety options' promise on the library, the command line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from bmpc.analysis.scenarios import run_index, write_tables
from bmpc.config import Config, load_config
from bmpc.pedestrian.gap_model import save_model
from bmpc.scenario.pedestrian import ScenarioPedestrian, line_of_sight
from bmpc.scenario.spec import LIBRARY, ScenarioError, load_library, runs
from bmpc.sim.scenarios import av_spawns, run_library, run_one
from tests.conftest import assert_user_error, run_cli

CFG = Config()
OPTIONS = {"mpc.crosswalk_right_of_way": True, "mpc.pass_margin_s": 1.0, "vehicle.v_max": 17.0}

BASE = """
[[scenario]]
name = "x"
speeds_kmh = [30]
[[scenario.pedestrian]]
start = [0.0, -4.0]
speed_kmh = 5
script = [{ walk = [0.0, 4.0] }]
"""


def test_the_library_has_every_case_of_the_issue():
    lib = load_library(CFG)
    names = [s.name for s in lib]
    for name in ("ncap-near-25", "ncap-near-75", "ncap-far-50", "ncap-child-parked", "long-wait-short-gap", "turn-back"):
        assert name in names
    for name in ("false-start", "runner", "outside-before", "outside-past", "two-in-a-row"):
        assert name in names
    every = runs(lib)
    assert [r.index for r in every] == list(range(len(every)))
    assert all(s.speeds_kmh == (20, 30, 40, 50, 60) for s in lib if s.name.startswith("ncap"))
    assert next(s for s in lib if s.name == "ncap-far-50").pedestrians[0].side == "far"
    assert len(next(s for s in lib if s.name == "two-in-a-row").pedestrians) == 2
    assert runs(lib, ["runner", "ncap-far-50@30"])[0].name == "ncap-far-50@30"


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("speeds_kmh = [30]", "speeds_kmh = [30]\nspeed = 3", "'speed' is not a scenario key"),
        ("speed_kmh = 5", "speed_kmh = 5\ncolour = 'red'", "unknown key(s) colour"),
        ("{ walk = [0.0, 4.0] }", "{ walk = [0.0, 4.0], run = true }", "unknown key(s) run"),
        ("start = [0.0, -4.0]", "start = [0.0, -2.0]", "is on the road"),
        ("speeds_kmh = [30]", "speeds_kmh = [30]\noccluder = [0, 5, -3, -1]", "overlaps the AV lane"),
        ("[{ walk = [0.0, 4.0] }]", "[{ impact = 0.5 }, { walk = [3.0, -4.0] }]", "walk legs across the AV lane"),
        ("[{ walk = [0.0, 4.0] }]", "[{ wait = 2.0 }]", "no walk leg"),
        ("speed_kmh = 5", "speed_kmh = 5\nhidden = true", "nothing hides them"),
        ("speeds_kmh = [30]", "speeds_kmh = [0]", "must be > 0"),
        ("{ walk = [0.0, 4.0] }", "{ walk = [0.0, 400.0] }", "outside the scene"),
        ("speeds_kmh = [30]", 'speeds_kmh = [30]\nset = { "mpc.nope" = 1 }', "unknown config key 'mpc.nope'"),
        ("speeds_kmh = [30]", 'speeds_kmh = [30]\ncriterion = "vibes"', "must be one of"),
        ("speeds_kmh = [30]", "speeds_kmh = [30]\noccluder = [-1, 1, -6, -4.5]", "is inside the occluder"),
        ('name = "x"', 'name = "two words"', "'name' must be a name"),
        ("speeds_kmh = [30]", "speeds_kmh = [30, 30]", "30 km/h is listed twice"),
        ("speed_kmh = 5", "speed_kmh = 5\narrival_s = 70", "is not before time_cap_s (60 s)"),
        ("speeds_kmh = [30]", "speeds_kmh = [30]\nlead_gaps_s = [0.001]", "overlaps the AV ahead"),
    ],
)
def test_invalid_entries_are_refused_naming_the_file_entry_and_key(tmp_path, old, new, message):
    text = BASE.replace(old, new)
    if "inside the occluder" in message:
        text = text.replace("start = [0.0, -4.0]", "start = [0.0, -5.0]")
    assert text != BASE
    path = tmp_path / "lib.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_library(CFG, path)
    text = str(err.value)
    assert message in text and str(path) in text and "\n" not in text


def test_library_level_errors(tmp_path):
    path = tmp_path / "lib.toml"
    path.write_text(BASE + BASE)
    with pytest.raises(ScenarioError, match="used twice: x"):
        load_library(CFG, path)
    path.write_text("[scenarios]\n")
    with pytest.raises(ScenarioError, match="unknown top-level key"):
        load_library(CFG, path)
    with pytest.raises(ScenarioError, match="not found"):
        load_library(CFG, tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="--only: unknown scenario 'nope'"):
        runs(load_library(CFG), ["nope"])


@pytest.mark.parametrize("fraction", [0.25, 0.75])
def test_impact_legs_meet_the_av_path_at_the_declared_fraction(fraction):
    """Had the AV kept its speed, the pedestrian is at that fraction of its width when its front reaches them."""
    lib = load_library(CFG)
    run = next(r for r in runs(lib) if r.name == f"ncap-near-{round(fraction * 100)}@40")
    cfg = run.scenario.config(CFG, run.speed_kmh)
    (av,) = av_spawns(run)
    ped = ScenarioPedestrian(cfg, run.scenario.pedestrians[0], (av.x, av.v))
    ids = np.array([0])
    for k in range(400):
        t = k * cfg.dt
        x = av.x - av.v * t
        if x - cfg.vehicle.length / 2 <= ped.position[0]:
            break
        ped.step(t, ids, np.array([x]), np.array([av.v]))
    target = cfg.road.lane_center_y - cfg.vehicle.width / 2 + fraction * cfg.vehicle.width
    assert abs(ped.position[1] - target) <= ped.traits.speed * cfg.dt + 1e-9
    assert ped.walk_start is not None and ped.walk_start > 1.0  # they stood, then walked


def test_the_child_behind_the_parked_vehicle_is_not_seen_before_emerging(model):
    run = next(r for r in runs(load_library(CFG)) if r.name == "ncap-child-parked@40")
    cfg, log = run_one(CFG, model, run, "bmpc")
    track, box = log.peds[0], run.scenario.occluder
    t, y = np.asarray(track.t), np.asarray(track.truth["y"])
    seen = track.info["observed_t"]
    assert np.isfinite(seen) and seen > track.info["walk_start"]  # walking for a while, unseen
    before = t < seen - 1e-9
    assert np.isnan(np.asarray(track.estimate["x"])[before]).all()  # no AV knew of them
    assert all(len(b) == 0 for b, hidden in zip(track.boxes, before, strict=True) if hidden)
    assert np.isfinite(np.asarray(track.estimate["x"])[~before]).all()
    k = int(np.argmax(~before))
    assert y[k] > box[3] - 0.2 and y[k - 1] < box[3]  # seen as they step out past the vehicle's side
    visible = line_of_sight(cfg, box)
    av_x = np.asarray(log.avs[0].x)
    assert not any(visible((0.0, yy), np.array([ax])) for yy, ax in zip(y[before], av_x[before], strict=True))


@pytest.fixture(scope="module")
def library_runs(tmp_path_factory, model):
    """The whole library with the options on, and the Euro NCAP far-side runs without (B-MPC)."""
    root = tmp_path_factory.mktemp("scenarios")
    lib_text = LIBRARY.read_text()
    lib = load_library(CFG)
    with_options = load_config(None, OPTIONS)
    run_library(with_options, model, runs(lib), ("bmpc",), root / "options", lib_text)
    run_library(CFG, model, runs(lib, ["ncap-far-50"]), ("bmpc",), root / "paper", lib_text)
    return {k: write_tables(root / k) for k in ("options", "paper")}, root


def test_with_the_options_no_close_pass_where_braking_from_the_seen_crossing_stops_short(library_runs):
    tables, _ = library_runs
    opt = tables["options"]
    assert len(opt) == len(runs(load_library(CFG)))
    stoppable = opt[opt["stops_short_from_seen"]]
    assert len(stoppable) >= 20
    assert (stoppable["close_passes"] == 0).all(), stoppable.loc[stoppable["close_passes"] > 0, "run"].tolist()
    assert not stoppable["collision"].any()
    assert opt["time_lost"].notna().all()  # every AV got through: the options never deadlock a scenario
    # the paper's formulation does pass the fast far-side pedestrian close (and hits them), though braking could stop
    paper = tables["paper"]
    bad = paper[paper["stops_short_from_seen"] & (paper["close_passes"] > 0)]
    assert len(bad) >= 1


def test_the_table_columns_and_files(library_runs):
    tables, root = library_runs
    opt = tables["options"]
    for col in ("collision", "impact_speed", "min_distance", "min_ttc", "pet", "peak_decel", "peak_jerk", "time_lost", "fallbacks"):
        assert col in opt.columns
    assert opt["pass"].dtype == bool and opt["pass"].any()
    assert (opt.loc[opt["collision"], "min_distance"] == 0).all()
    assert (opt.loc[~opt["collision"], "min_distance"] > 0).all()
    assert (root / "options" / "scenarios.md").read_text().startswith("# Scenarios")
    csv = pd.read_csv(root / "options" / "scenarios.csv")
    assert list(csv["run"]) == list(opt["run"])
    assert run_index(root / "options", "runner") == int(opt.index[opt["run"] == "runner@50"][0])


def test_sigterm_leaves_no_hidden_folder(tmp_path, model):
    """SIGTERM (as a job scheduler sends it) mid-run: exit 143, one line, the staged folder removed."""
    model_file = tmp_path / "gap.skops"
    save_model(model, model_file)
    cmd = [sys.executable, "-m", "bmpc.cli", "scenarios", "--model", str(model_file), "--out", str(tmp_path / "sc")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob(".sc-*/recordings/*/*.rrd")) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        assert list(tmp_path.glob(".sc-*")), "the staged folder never appeared"
        os.killpg(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143 and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gap.skops", "gap.skops.arrays.npz"]  # the model and its arrays only


@pytest.mark.slow
def test_cli_runs_a_scenario_and_refuses_bad_input(tmp_path, model):
    model_file = tmp_path / "gap.skops"
    save_model(model, model_file)
    out = tmp_path / "sc"
    proc = run_cli("scenarios", "--only", "false-start", "--controller", "baseline", "--model", str(model_file), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    index = json.loads((out / "scenarios.json").read_text())
    assert [r["name"] for r in index["runs"]] == ["false-start@50"]
    assert (out / "recordings" / "baseline" / f"ped-{index['runs'][0]['index']:06d}.rrd").is_file()
    assert "false-start@50" in (out / "scenarios.md").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("speed_kmh = 5", "speed_kmh = 5\ncolour = 1"))
    proc = run_cli("scenarios", "--library", str(bad), "--model", str(model_file), "--out", str(tmp_path / "none"))
    assert_user_error(proc, str(bad), "colour")
    assert not (tmp_path / "none").exists()
    proc = run_cli("scenarios", "--only", "nope", "--model", str(model_file), "--out", str(tmp_path / "none"))
    assert_user_error(proc, "--only", "nope")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "keep.txt").write_text("mine")
    proc = run_cli("scenarios", "--only", "runner", "--model", str(model_file), "--out", str(tmp_path / "other"))
    assert_user_error(proc, "not a scenario folder")
    assert (tmp_path / "other" / "keep.txt").read_text() == "mine"
    proc = run_cli("view", str(out), "--scenario", "ncap-near-25")
    assert_user_error(proc, "--scenario", "not in")


def test_compare_puts_scenario_folders_side_by_side(library_runs):
    from bmpc.analysis.compare import compare_scenarios, write
    from bmpc.errors import InputError

    tables, root = library_runs
    summary, verdicts = compare_scenarios([root / "paper", root / "options"])
    assert list(summary["folder"]) == ["paper", "options"]
    assert summary.loc[1, "settings"].count("=") == 3 and summary.loc[0, "settings"] == "(reference)"
    assert summary.loc[1, "collisions"] == int(tables["options"]["collision"].sum())
    assert set(verdicts.columns) == {"paper bmpc", "options bmpc"}
    assert verdicts.loc["ncap-far-50@40", "options bmpc"] == "pass"
    assert verdicts.loc["ncap-far-50@40", "paper bmpc"].startswith("FAIL (")
    a_run = root / "not-scenarios"
    a_run.mkdir(exist_ok=True)
    with pytest.raises(InputError, match=r"is a folder of bmpc scenarios, .* is not"):  # not "run bmpc report" first
        write([root / "paper", a_run], root / "mixed.md")
    assert not (root / "mixed.md").exists()


def test_the_same_seed_gives_the_same_run_and_another_seed_another(model):
    run = next(r for r in runs(load_library(CFG)) if r.name == "turn-back@50")
    logs = [run_one(CFG, model, run, "bmpc", seed)[1] for seed in (0, 0, 1)]
    a, b, c = [np.asarray(log.peds[0].estimate["x"]) for log in logs]
    assert np.array_equal(a, b) and np.array_equal(np.asarray(logs[0].avs[0].a), np.asarray(logs[1].avs[0].a))
    assert not np.array_equal(a, c)  # the measurement noise comes from the seed
