"""The simulation of Section IV: episodes, recordings, reproducibility, the paper's Fig. 7."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from bmpc import record
from bmpc.control import BMPC
from bmpc.sim.episode import run_episode

FIG7 = (7, 34)  # (seed, index): a pedestrian who waits, then accepts a 3.9 s gap


@pytest.fixture(scope="module")
def bmpc_ctrl(cfg):
    return BMPC(cfg)


@pytest.fixture(scope="module")
def fig7(cfg, model, bmpc_ctrl):
    return {c: run_episode(cfg, model, c, *FIG7, bmpc_ctrl if c == "bmpc" else None) for c in ("bmpc", "baseline")}


def _interacting_av(log):
    """The AV whose gap the pedestrian accepted: the nearest one approaching at the walk start."""
    ws = log.peds[0].info["walk_start"]
    best = None
    for av, tr in log.avs.items():
        t = np.asarray(tr.t)
        k = np.searchsorted(t, ws)
        if k < len(t) and tr.x[k] > 0 and (best is None or tr.x[k] < best[1]):
            best = (av, tr.x[k])
    return log.avs[best[0]]


def test_fig7_bmpc_slows_before_the_walk_and_accelerates_before_the_lane_is_clear(cfg, fig7):
    log = fig7["bmpc"]
    ped = log.peds[0]
    ws = ped.info["walk_start"]
    assert ped.info["intent"] and np.isfinite(ws)
    truth_t, truth_y, state = np.asarray(ped.t), np.asarray(ped.truth["y"]), np.asarray(ped.truth["state"])
    assert (state[truth_t < ws] == 2).sum() >= 10  # waited at least a second
    av = _interacting_av(log)
    t, a = np.asarray(av.t), np.asarray(av.a)
    first_slow = t[a < -0.5][0]
    assert first_slow < ws
    left_lane = truth_t[(truth_y - cfg.pedestrian.body_size / 2 > cfg.road.lane_y[1]) & (truth_t > ws)][0]
    first_accel = t[(a > 0) & (t > first_slow)][0]
    assert first_accel < left_lane
    assert not log.count("collision")


def test_fig7_baseline_reacts_only_once_the_pedestrian_walks(fig7):
    log = fig7["baseline"]
    ws = log.peds[0].info["walk_start"]
    for tr in log.avs.values():
        t, a = np.asarray(tr.t), np.asarray(tr.a)
        assert (a[t <= ws] >= -0.5).all()  # no braking for the pedestrian before they walk
    av = _interacting_av(log)
    assert (np.asarray(av.a)[np.asarray(av.t) > ws] < -0.5).any()


def test_common_random_numbers_and_reproducibility(cfg, model, bmpc_ctrl, fig7):
    again = run_episode(cfg, model, "bmpc", *FIG7, bmpc_ctrl)
    first = fig7["bmpc"]
    assert again.peds[0].t == first.peds[0].t and again.peds[0].truth == first.peds[0].truth
    assert [tr.a for tr in again.avs.values()] == [tr.a for tr in first.avs.values()]
    base = fig7["baseline"]
    same = ("intent", "speed", "side", "direction", "arrival_t")
    assert [base.peds[0].info[k] for k in same] == [first.peds[0].info[k] for k in same]
    spawn = lambda log: [(tr.spawn_t, tr.x[0]) for tr in log.avs.values()][:2]  # noqa: E731
    assert spawn(base) == spawn(first)


def test_recording_schema_rows_and_verify(cfg, tmp_path, fig7):
    log = fig7["bmpc"]
    path = tmp_path / "ped-000034.rrd"
    path.write_bytes(record.encode(cfg, log))
    rerun = Path(sys.executable).with_name("rerun")
    proc = subprocess.run([str(rerun), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows: dict[str, int] = {}
    for ch in RrdReader(path).store().stream().to_chunks():
        rows[ch.entity_path.lstrip("/")] = rows.get(ch.entity_path.lstrip("/"), 0) + ch.num_rows
    n = len(log.peds[0].t)
    for entity in ("true", "estimate"):
        assert rows[f"{record.PEDS}/0/{entity}"] == n, entity
    for entity, style in (("true", 1), ("estimate", 1), ("prediction", 0)):
        assert rows[f"{record.PED_WORLD}/0/{entity}"] == n + style, entity  # + the static style row
    assert rows[f"{record.PEDS}/0/info"] == 1
    for scene in ("ground", "lines", "crosswalk", "decision_zone", "labels"):
        assert rows[f"{record.SCENE}/{scene}"] == 2  # the instances, and their draw order
    assert rows[record.EPISODE] == 1
    for av, tr in log.avs.items():
        assert rows[f"{record.AVS}/{av}"] == len(tr.t)
        assert rows[f"{record.AV_BOX}/{av}"] == len(tr.t) + 1 == rows[f"{record.AV_BOX}/{av}/plan"]  # + the static style row
        for plot in ("speed", "accel", "solve_time_ms"):
            assert rows[f"{record.PLOTS}/{plot}/{av}"] == len(tr.t) + 1  # the series, and its colour and name
    kinds = {e.kind for e in log.events}
    assert {"gap_start", "decision", "walk_predicted"} <= kinds
    for kind in kinds:
        assert rows[f"{record.EVENTS}/{kind}"] == 2 * log.count(kind)  # text + values
    back = record.read(path)
    assert back.meta["index"] == 34 and back.meta["controller"] == "bmpc" and back.meta["schema_version"] == record.SCHEMA_VERSION
    assert bool(back.peds.loc[0, "intent"]) and back.peds.loc[0, "side"] == "near" and back.peds.loc[0, "direction"] == 1
    assert len(back.pedestrian) == n and np.allclose(back.pedestrian["x"], log.peds[0].truth["x"])
    assert len(back.avs) == sum(len(tr.t) for tr in log.avs.values())
    assert set(back.avs.columns) >= {"av", "t", "x", "v", "a", "jerk", "status", "state", "sides", "cost", "solve_time_s", "iterations"}


RISK_CASE = (3, 2)  # (seed, index): a pedestrian who accepts a short gap (about 3 s with every mode an obstacle)


def _slow_lead(cfg, model, rule_cfg, tmp_path):
    """The report's slow lead of one B-MPC episode, through a recording and the report's definitions."""
    from bmpc.analysis.definitions import interaction

    log = run_episode(rule_cfg, model, "bmpc", *RISK_CASE, BMPC(rule_cfg))
    path = tmp_path / f"{rule_cfg.predictor.mode_rule}.rrd"
    path.write_bytes(record.encode(rule_cfg, log))
    row = interaction(rule_cfg, record.read(path))
    assert row["crossed"] and row["collisions"] == 0
    return row["slow_lead"]


def test_every_mode_brakes_before_the_walk_a_threshold_does_not(cfg, model, tmp_path):
    """Risk budget 0 (the paper's "all pedestrians intend to cross"): the AV starts braking before the
    walk. The old threshold tau = 0.5 keeps only "keep waiting" for this short gap: it brakes after."""
    from bmpc.config import load_config

    assert cfg.predictor.mode_rule == "risk-budget" and cfg.predictor.risk_budget == 0.0
    lead = _slow_lead(cfg, model, cfg, tmp_path)
    assert lead < -1.0
    tau = load_config(None, {"predictor.mode_rule": "threshold", "predictor.mode_threshold": 0.5})
    late = _slow_lead(cfg, model, tau, tmp_path)
    assert not late < 0  # NaN (never below -0.5 m/s^2 in the window) or after the walk start
