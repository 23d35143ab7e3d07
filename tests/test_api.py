"""The Python API: ``bmpc.simulate`` in this process, ``bmpc.load_run`` and ``EpisodeLog.to_frames``."""

import numpy as np
import pandas as pd
import pytest

import bmpc
from bmpc import record
from bmpc.analysis import frames
from bmpc.analysis.definitions import interactions
from bmpc.config import load_config
from bmpc.pedestrian.gap_model import save_model
from bmpc.sim.episode import run_episode


def test_the_package_exports_the_api_lazily():
    assert bmpc.load_run.__module__ == "bmpc.api" and bmpc.simulate.__module__ == "bmpc.api"
    assert bmpc.Config is load_config(None, {}).__class__
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        bmpc.nothing  # noqa: B018


def test_an_episode_log_gives_the_frames_its_recording_gives(model, tmp_path):
    cfg = load_config(None, {"sim.pedestrians": 3, "sim.time_cap": 40.0})
    for controller in ("bmpc", "baseline"):
        log = run_episode(cfg, model, controller, 0, 2)
        assert log.count("decision") > 0  # a decision's "accepted" column is compared too
        path = tmp_path / f"{controller}.rrd"
        path.write_bytes(record.encode(cfg, log))
        rec, frames = record.read(path), log.to_frames()
        for name in ("pedestrian", "avs", "events", "peds"):
            pd.testing.assert_frame_equal(getattr(frames, name), getattr(rec, name), check_exact=True)
        assert frames.path is None and frames.meta["index"] == 2
        # the definitions read the recording's columns as they read its frames: the same rows
        columns = record.read_columns(path)
        by_columns, by_frames = (pd.DataFrame(interactions(cfg, r)) for r in (columns, frames))
        assert len(by_columns) == 3 and by_columns["crossed"].any()
        pd.testing.assert_frame_equal(by_columns, by_frames, check_exact=True)


def test_simulate_in_this_process_and_read_the_run_back(model, tmp_path, monkeypatch):
    save_model(model, tmp_path / "m.skops")
    cfg = load_config(None, {"sim.time_cap": 30.0})
    run = bmpc.simulate(2, tmp_path / "run", seed=4, config=cfg, model=tmp_path / "m.skops", scheduler="synchronous")
    assert sorted(run.episodes[["controller", "index"]].itertuples(index=False)) == [
        ("baseline", 0),
        ("baseline", 1),
        ("bmpc", 0),
        ("bmpc", 1),
    ]
    assert (run.episodes["seed"] == 4).all() and run.manifest["seed"] == 4 and run.manifest["complete"]
    assert len(run.interactions) == 4 and run.config == cfg
    for frame in (run.avs, run.pedestrians, run.events):
        assert list(frame.columns[:2]) == ["controller", "index"] and len(frame)
    # one AV row per control step, as the interactions count them
    steps = run.avs.groupby(["controller", "index"]).size()
    counted = run.interactions.groupby(["controller", "index"])["control_steps"].first()
    assert steps.sort_index().tolist() == counted.sort_index().tolist()
    pred = run.predictions()
    assert {"x_min", "x_max", "y_min", "y_max", "cross", "mode", "row"} <= set(pred.columns)
    assert (pred["x_min"] <= pred["x_max"]).all() and pred["row"].max() == cfg.horizon_steps // record.PREDICTION_STRIDE - 1
    again = bmpc.load_run(tmp_path / "run")
    pd.testing.assert_frame_equal(again.interactions, run.interactions)
    assert np.isfinite(run.interactions["t_des"]).any()
    # read in two processes (as a large run is), with a bad file among them: the same frames and warnings
    (tmp_path / "run" / "recordings" / "bmpc" / "bad.rrd").write_bytes(b"not a recording")
    monkeypatch.setattr(frames, "PARALLEL_FROM", 1)
    monkeypatch.setattr(frames, "BATCH", 1)  # a file at a time: this process and the worker each read some
    with pytest.warns(UserWarning, match="skipping .*bad.rrd") as seen:
        two = frames.load_run(tmp_path / "run", workers=2)
    with pytest.warns(UserWarning) as seen_one:
        one = frames.load_run(tmp_path / "run", workers=1)
    assert [str(w.message) for w in seen] == [str(w.message) for w in seen_one] and two.skipped == one.skipped
    for name in ("interactions", "episodes", "avs", "pedestrians", "events", "decisions"):
        pd.testing.assert_frame_equal(getattr(two, name), getattr(one, name), check_exact=True)
    pd.testing.assert_frame_equal(one.interactions, run.interactions)
    # what the report reads: no per-step frames, the same tables it uses
    with pytest.warns(UserWarning, match="skipping .*bad.rrd"):
        lean = frames.load_run(tmp_path / "run", workers=2, steps=False)
    assert lean.avs.empty and lean.pedestrians.empty and lean.events.empty and lean.paths == one.paths
    for name in ("interactions", "episodes", "decisions"):
        pd.testing.assert_frame_equal(getattr(lean, name), getattr(one, name), check_exact=True)
    assert len(one.decisions) and lean.config == one.config and lean.skipped == one.skipped


def test_scenarios_returns_the_table_it_writes(model, tmp_path):
    save_model(model, tmp_path / "m.skops")
    table = bmpc.scenarios(tmp_path / "sc", only=["ncap-near-25@30"], model=tmp_path / "m.skops")
    assert sorted(table["controller"]) == ["baseline", "bmpc"] and (table["run"] == "ncap-near-25@30").all()
    pd.testing.assert_frame_equal(table, pd.read_csv(tmp_path / "sc" / "scenarios.csv"), check_dtype=False)


def test_chunks_of_one_kind_with_different_columns_stack_row_for_row():
    import pyarrow as pa

    first = pa.RecordBatch.from_pydict({"sim_time": pa.array([1, 2], pa.duration("ns")), "x": pa.array([[1.0], [2.0]])})
    second = pa.RecordBatch.from_pydict(
        {"sim_time": pa.array([3], pa.duration("ns")), "x": pa.array([[3.0]]), "y": pa.array([[4.0]]), "s": pa.array([["a"]])}
    )
    cols = record._stacked([0, 1], [first, second], "av")
    assert cols["av"].tolist() == [0, 0, 1] and cols["x"].tolist() == [1.0, 2.0, 3.0] and np.allclose(cols["t"], [1e-9, 2e-9, 3e-9])
    assert np.isnan(cols["y"][:2]).all() and cols["y"][2] == 4.0 and cols["s"].tolist() == [None, None, "a"]
    assert set(record._stacked([0, 1], [first, second], "av", {"av", "t", "x"})) == {"av", "t", "x"}
