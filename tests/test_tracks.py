"""The predictor judged on tracks: the ETH/UCY importer, eval-predictor, fit-predictor and the
curb-bounded 'drift' growth. The real scenes never enter the project: every file here is
synthesized in their format."""

import dataclasses
import tomllib

import numpy as np
import pandas as pd
import pytest

from bmpc.config import Config, load_config
from bmpc.errors import InputError
from bmpc.pedestrian.predictor import Predictor, curb_bounded
from bmpc.pedestrian.states import State
from bmpc.pedestrian.track_eval import covariances, fit_growth, summarize, windows
from bmpc.pedestrian.tracks import TRACK_FILE, import_tracks, read_ethucy
from tests.conftest import assert_user_error, run_cli


def _write(path, rows):
    path.write_text("".join(f"{f:.1f}\t{i:.1f}\t{x:.3f}\t{y:.3f}\n" for f, i, x, y in rows))
    return path


def test_importer_splits_at_missing_frames_and_interpolates(tmp_path):
    # person 1 at frames 0..40 (step 10 at 2.5 Hz), then missing 50, back at 60..80; person 2 once only
    rows = [(f, 1, 0.4 * f / 10, 1.0) for f in (0, 10, 20, 30, 40, 60, 70, 80)] + [(20, 2, 5.0, 5.0)]
    df = read_ethucy(_write(tmp_path / "scene_a.txt", rows), hz=2.5, dt=0.1)
    assert sorted(df.groupby("track").size()) == [9, 17]  # 0-1.6 s and 2.4-3.2 s at 0.1 s; person 2 dropped
    first = df[df["t"] <= 1.6 + 1e-9]
    np.testing.assert_allclose(np.diff(first["t"]), 0.1, atol=1e-9)
    np.testing.assert_allclose(first["x"], first["t"], atol=1e-9)  # 0.4 m per 0.4 s: x = t
    assert set(df["scene"]) == {"scene_a"} and set(df["person"]) == {1}


def test_import_tracks_writes_both_files(tmp_path):
    a = _write(tmp_path / "a.txt", [(f, 1, 0.04 * f, 0.0) for f in range(0, 200, 10)])
    b = _write(tmp_path / "b.txt", [(f, 7, 0.0, 0.05 * f) for f in range(0, 200, 10)])
    df = import_tracks([a, b], tmp_path / "out", "ethucy", 2.5, 0.1)
    assert df["track"].nunique() == 2 and set(df["scene"]) == {"a", "b"}
    assert (tmp_path / "out" / TRACK_FILE).is_file() and (tmp_path / "out" / "source.json").is_file()


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ("0 1 0.0\n", ("bad.txt:1", "4 fields")),
        ("0 1 0.0 abc\n", ("bad.txt:1", "not a number")),
        ("0 1 0.0 nan\n10 1 0 0\n", ("bad.txt:1", "non-finite")),
        ("0.5 1 0.0 0.0\n", ("bad.txt:1", "whole numbers")),
        ("0 1 0 0\n0 1 1 1\n10 1 0 0\n", ("bad.txt", "twice")),
        ("", ("bad.txt", "no annotations")),
    ],
)
def test_bad_track_files_are_one_line_errors(tmp_path, content, words):
    bad = tmp_path / "bad.txt"
    bad.write_text(content)
    proc = run_cli("import-tracks", str(bad), "--out", str(tmp_path / "out"))
    assert_user_error(proc, *words)
    assert not (tmp_path / "out").exists()  # nothing written


def test_import_tracks_cli_refuses_unknown_format_and_missing_file(tmp_path):
    assert_user_error(run_cli("import-tracks", str(tmp_path / "none.txt"), "--out", str(tmp_path / "o")), "none.txt", "not found")
    good = _write(tmp_path / "g.txt", [(0, 1, 0, 0), (10, 1, 1, 0)])
    assert_user_error(run_cli("import-tracks", str(good), "--format", "sdd", "--out", str(tmp_path / "o")), "--format")


def _cv_tracks(rng, n, speed=1.3, accel_sd=0.0, meas_sd=0.0, dt=0.1, length_s=12.0):
    """Tracks at constant velocity in random directions (white acceleration ``accel_sd``), observed with ``meas_sd``."""
    frames, k = [], round(length_s / dt)
    for i in range(n):
        heading = rng.uniform(0, 2 * np.pi)
        v = speed * np.array([np.cos(heading), np.sin(heading)]) + np.cumsum(rng.normal(0, accel_sd * dt, (k, 2)), axis=0)
        p = np.cumsum(v * dt, axis=0) + rng.normal(0, meas_sd, (k, 2))
        frames.append(pd.DataFrame({"scene": f"s{i % 2}", "track": i, "t": dt * np.arange(k), "x": p[:, 0], "y": p[:, 1]}))
    return pd.concat(frames, ignore_index=True)


def test_constant_velocity_tracks_with_the_models_noise_are_covered_as_nominal(cfg):
    rng = np.random.default_rng(5)
    # the filter's own model: white acceleration of process_accel_sd, observed with measurement_sd
    noisy = _cv_tracks(rng, 80, accel_sd=cfg.predictor.process_accel_sd, meas_sd=cfg.predictor.measurement_sd)
    w = windows(cfg, noisy)
    row = summarize(cfg, w).iloc[-1]
    # the errors are as large as the filter's covariance says: E|e| of N(0, C) is about
    # sqrt(pi/2) sqrt(trace C / 2) for a nearly isotropic C
    cov = covariances(cfg, w, "filter")
    expected = np.sqrt(np.pi / 2) * np.sqrt((cov[..., 0, 0] + cov[..., 1, 1]) / 2)
    assert 0.8 < row["ade"] / expected.mean() < 1.2
    # and its rectangles cover the true position as k = 3 promises on both axes (0.9973^2 = 0.995)
    for h in ("1s", "2s", "3s", "4.8s"):
        assert row[f"filter_cov_{h}"] > 0.96, h
    assert row["along_cov_4.8s"] < row["filter_cov_4.8s"]  # the narrow across growth does not cover weaving
    # without the acceleration noise the filter beats the last-displacement baseline, which takes
    # the measurement noise of two positions 0.4 s apart as velocity
    quiet = summarize(cfg, windows(cfg, _cv_tracks(rng, 20, meas_sd=cfg.predictor.measurement_sd))).iloc[-1]
    assert quiet["ade"] < row["ade"] and quiet["ade_baseline"] > 1.5 * quiet["ade"]


def _turning_tracks(rng, n, drift_sd, dt=0.1, steps=80):
    """Tracks of 3.2 s straight at 1.3 m/s along +x, then a constant sideways velocity ~ N(0,
    drift_sd^2) that the observed part cannot show; with the default 80 steps, one window each."""
    frames = []
    for i in range(n):
        v_side = rng.normal(0.0, drift_sd)
        t = dt * np.arange(steps)
        y = np.where(t > 3.1 + 1e-9, v_side * (t - 3.1), 0.0)
        frames.append(pd.DataFrame({"scene": f"s{i % 3}", "track": i, "t": t, "x": 1.3 * t, "y": y}))
    return pd.concat(frames, ignore_index=True)


@pytest.mark.parametrize("drift_sd", [0.1, 0.25])
def test_fit_growth_recovers_a_known_drift(cfg, drift_sd):
    w = windows(cfg, _turning_tracks(np.random.default_rng(11), 600, drift_sd))
    assert len(w.scene) == 600  # one window per track
    # k = 3: covering 99.7 % of N(0, s^2) sideways velocities needs an across SD of s
    along, across = fit_growth(cfg, w, target=0.997)
    assert along <= 0.02  # the speed along the way never changed
    assert abs(across - drift_sd) <= 0.15 * drift_sd + 0.01


@pytest.mark.slow
def test_fit_predictor_writes_a_fragment_that_config_takes(tmp_path):
    df = _turning_tracks(np.random.default_rng(2), 45, 0.2, steps=120)
    lines = []
    for i, g in df.groupby("track"):
        lines += [(round(t / 0.4) * 10, i, x, y) for t, x, y in zip(g["t"], g["x"], g["y"], strict=True) if round(t * 10) % 4 == 0]
    files = [_write(tmp_path / f"scene{s}.txt", [r for r in lines if r[1] % 3 == s]) for s in range(3)]
    assert run_cli("import-tracks", *map(str, files), "--out", str(tmp_path / "tr")).returncode == 0
    proc = run_cli("fit-predictor", "--tracks", str(tmp_path / "tr"), "--coverage", "0.95")
    assert proc.returncode == 0, proc.stderr
    frag = tomllib.loads((tmp_path / "tr" / "predictor.toml").read_text())["predictor"]
    assert frag["rectangle_growth"] == "drift" and 0.05 < frag["drift_sd"] < 0.4
    cfg = load_config(tmp_path / "tr" / "predictor.toml")
    assert cfg.predictor.drift_sd == frag["drift_sd"]
    assert "held_out_cov_4.8s" in (tmp_path / "tr" / "fit_predictor.md").read_text()
    proc = run_cli("eval-predictor", "--tracks", str(tmp_path / "tr"), "--config", str(tmp_path / "tr" / "predictor.toml"))
    assert proc.returncode == 0, proc.stderr
    table = pd.read_csv(tmp_path / "tr" / "predictor_eval.csv")
    assert list(table["scene"]) == ["scene0", "scene1", "scene2", "mean over scenes"]
    assert_user_error(run_cli("eval-predictor"), "--tracks", "--sessions")
    assert_user_error(run_cli("fit-predictor", "--tracks", str(tmp_path / "none")), "tracks.parquet")


def test_drift_growth_stops_at_the_curb_outside_crossing_modes(model):
    base = Config()
    cfg = dataclasses.replace(base, predictor=dataclasses.replace(base.predictor, rectangle_growth="drift", drift_sd=0.3))
    curb, half = cfg.road.near_curb_y, cfg.pedestrian.body_size / 2
    pred, out = Predictor(cfg, model), None
    for k in range(30):  # walking along the sidewalk toward the crosswalk, no AV near
        t = k * cfg.dt
        out = pred.update(t, np.array([-8.0 + 1.3 * t, cfg.road.sidewalk_y]), np.array([0]), np.array([200.0]), np.array([15.0]))
    keep = out.modes[0]
    walking = keep.states != State.CROSS
    assert walking.all() and (keep.rects[:, 3] <= curb + half + 1e-9).all()  # the road-side edge stops at the curb
    assert (keep.rects[:, 3] - keep.mean[:, 1] < keep.mean[:, 1] - keep.rects[:, 2]).any()  # so it is narrower there
    # with the paper's 'along' growth the same rectangles are symmetric
    plain = Predictor(base, model)
    for k in range(30):
        t = k * base.dt
        o = plain.update(t, np.array([-8.0 + 1.3 * t, base.road.sidewalk_y]), np.array([0]), np.array([200.0]), np.array([15.0]))
    np.testing.assert_allclose(o.modes[0].rects[:, 3] - o.modes[0].mean[:, 1], o.modes[0].mean[:, 1] - o.modes[0].rects[:, 2])


def test_drift_growth_stops_at_the_far_curb_too_and_crossings_keep_to_the_crosswalk(model):
    """After a crossing the walker walks away on the far sidewalk: their drift toward the road stops at
    that curb. A crossing mode's growth along the road stays speed_sd_cross (the drift is a sidewalk
    walker's)."""
    cfg = Config()
    far, half, n = cfg.road.far_curb_y, cfg.pedestrian.body_size / 2, 5
    mean = np.stack([np.linspace(2, 7, n), np.full(n, cfg.road.far_sidewalk_y)], axis=1)
    rects = np.stack([mean[:, 0] - 1, mean[:, 0] + 1, mean[:, 1] - 2.0, mean[:, 1] + 2.0], axis=1)
    away = curb_bounded(cfg, rects, mean, np.full(n, int(State.WALK_AWAY)))
    assert (away[:, 2] >= far - half - 1e-12).all() and (away[:, [0, 1, 3]] == rects[:, [0, 1, 3]]).all()
    crossing = curb_bounded(cfg, rects, mean, np.full(n, int(State.CROSS)))
    np.testing.assert_array_equal(crossing, rects)  # a crossing keeps the full growth
    drift = dataclasses.replace(cfg, predictor=dataclasses.replace(cfg.predictor, rectangle_growth="drift", drift_sd=0.3))
    covs = []
    for c in (cfg, drift):
        pred = Predictor(c, model)
        for k in range(20):
            pred.update(k * c.dt, np.array([0.0, c.road.sidewalk_y]), np.array([0]), np.array([200.0]), np.array([15.0]))
        covs.append(pred._mode_cov(np.full(c.horizon_steps, int(State.CROSS))))
    np.testing.assert_allclose(covs[0], covs[1])  # crossing: the same growth with or without the drift


def test_windows_refuse_a_horizon_beyond_the_predictors(cfg):
    with pytest.raises(InputError, match="--horizon"):
        windows(cfg, _turning_tracks(np.random.default_rng(0), 2, 0.1), horizon_s=6.0)
