"""Nothing mixed, nothing lost: provenance, resume and report refusals, kill-and-resume, bad input."""

import contextlib
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest

from bmpc import record
from bmpc.pedestrian.gap_model import GapModel, save_model
from tests.conftest import assert_user_error, run_cli

N = 3


@pytest.fixture(scope="module")
def other_model(tmp_path_factory, model):
    """A different, valid model file: the same classifier with its sigmoid's intercept moved."""
    import copy

    other = copy.deepcopy(model.estimator)
    other.calibrated_classifiers_[0].calibrators[0].b_ += 0.25
    path = tmp_path_factory.mktemp("other") / "other.skops"
    save_model(GapModel(other), path)
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory, model_file):
    folder = tmp_path_factory.mktemp("prov") / "run"
    proc = run_cli("simulate", "--n", str(N), "--out", str(folder), "--model", str(model_file), "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    return folder


def _recordings(folder: Path) -> list[Path]:
    return sorted((folder / "recordings").rglob("*.rrd"))


def _snapshot(folder: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*")}


def test_recordings_and_manifest_carry_the_provenance(run, model_file):
    sha = hashlib.sha256(model_file.read_bytes()).hexdigest()
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["model_sha256"] == sha and manifest["model"] == model_file.name  # a name, not a path of this machine
    assert isinstance(manifest["git_dirty"], bool) and manifest["git_revision"]
    for p in _recordings(run):
        meta = record.read(p).meta
        assert meta["model_sha256"] == sha and meta["seed"] == 0
        assert meta["git_revision"] == manifest["git_revision"] and meta["git_dirty"] == manifest["git_dirty"]
    assert (run / ".gitignore").read_text() == "*\n"


def test_resume_refuses_another_seed_or_model(run, model_file, other_model):
    before = _snapshot(run)
    base = ["simulate", "--n", str(N + 1), "--out", str(run), "--resume"]
    assert_user_error(run_cli(*base, "--model", str(model_file), "--seed", "2"), "--seed 0", "--seed 2")
    old, new = (hashlib.sha256(p.read_bytes()).hexdigest()[:12] for p in (model_file, other_model))
    assert_user_error(run_cli(*base, "--model", str(other_model)), old, new)
    assert _snapshot(run) == before  # nothing written


def test_a_larger_n_extends_the_run(run, tmp_path, model_file):
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    proc = run_cli("simulate", "--n", str(N + 1), "--out", str(copy), "--model", str(model_file), "--resume", "--controller", "baseline")
    assert proc.returncode == 0, proc.stderr
    assert (copy / f"recordings/baseline/ped-{N:06d}.rrd").exists() and ": 1 episodes in" in " ".join(proc.stdout.split())
    assert json.loads((copy / "manifest.json").read_text())["n"] == N + 1


def _baseline_recording(model_file: Path, seed: int, index: int = 99) -> bytes:
    """Baseline episode ``index``'s recording, made as a worker makes it (no cluster: quicker);
    it belongs at recordings/baseline/ped-<index>.rrd."""
    from bmpc.config import Config, to_dict
    from bmpc.sim.runner import run_task, worker_model

    sha = hashlib.sha256(model_file.read_bytes()).hexdigest()
    res = run_task(to_dict(Config()), worker_model(model_file), "baseline", seed, index, {"model_sha256": sha})
    return res["rrd"]


def test_report_refuses_mixed_seeds_and_models(run, tmp_path, model_file, other_model):
    for name, (model, seed), words in (("seed", (model_file, 5), ["seed 0", "seed 5"]), ("model", (other_model, 0), ["model"])):
        mixed = tmp_path / f"mixed-{name}"
        shutil.copytree(run, mixed)
        (mixed / "recordings/baseline/ped-000099.rrd").write_bytes(_baseline_recording(model, seed))
        proc = run_cli("report", str(mixed))
        assert_user_error(proc, "different seeds or models", f"({2 * N} recordings)", "(1 recordings)", *words)
        assert not (mixed / "report").exists()


def test_report_says_how_many_it_used(run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    proc = run_cli("report", str(copy))
    assert proc.returncode == 0, proc.stderr
    assert f"used {2 * N}, {2 * N} pedestrians (config" in " ".join(proc.stdout.split())


def _report_csvs(folder: Path) -> dict[str, str]:
    out = {}
    for name in ("table3.csv", "table4.csv", "interactions.csv"):
        text = (folder / "report" / name).read_text()
        if name == "interactions.csv":  # wall-clock columns left out
            frame = pd.read_csv(folder / "report" / name)
            text = frame.drop(columns=["solve_ms_mean"]).to_csv(index=False)
        out[name] = text
    return out


def _kids(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


@pytest.mark.slow
def test_kill_the_client_then_resume_gives_the_same_report(tmp_path, model_file):
    n = "4"
    whole = tmp_path / "whole"
    assert run_cli("simulate", "--n", n, "--out", str(whole), "--model", str(model_file), "--workers", "2").returncode == 0
    assert run_cli("report", str(whole)).returncode == 0
    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "bmpc.cli", "simulate", "--n", n, "--out", str(killed), "--model", str(model_file), "--workers", "2"]
    sim = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while len(_recordings(killed)) < 2 and time.time() < deadline:
        time.sleep(0.05)
    workers = _kids(sim.pid)
    assert workers and len(_recordings(killed)) < 8
    os.kill(sim.pid, signal.SIGKILL)
    sim.wait()
    gone = time.time() + 30  # no worker process outlives the killed client by more than 30 s
    while any(p.is_running() and p.status() != psutil.STATUS_ZOMBIE for p in workers) and time.time() < gone:
        time.sleep(0.5)
    alive = [p.pid for p in workers if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, f"worker processes {alive} outlived the killed client"
    # a recording cut by the kill would be a temporary file, never a *.rrd: a partial one is not counted
    (killed / "recordings" / "bmpc").mkdir(parents=True, exist_ok=True)
    (killed / "recordings" / "bmpc" / ".ped-000003.rrd.x.tmp").write_bytes(b"partial")
    proc = run_cli("simulate", "--n", n, "--out", str(killed), "--model", str(model_file), "--workers", "2", "--resume")
    assert proc.returncode == 0, proc.stderr
    assert len(_recordings(killed)) == 8 and not list((killed / "recordings").rglob("*.tmp"))
    assert run_cli("report", str(killed)).returncode == 0
    assert _report_csvs(killed) == _report_csvs(whole)


@pytest.mark.slow
def test_kill_an_embedded_worker_mid_run(tmp_path, model_file):
    run = tmp_path / "run"
    # enough episodes that the run is still going when its first recording appears (workers start ready to run)
    cmd = [sys.executable, "-m", "bmpc.cli", "simulate", "--n", "10", "--out", str(run), "--model", str(model_file), "--workers", "2"]
    sim = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not _recordings(run) and time.time() < deadline and sim.poll() is None:
        time.sleep(0.05)
    if sim.poll() is not None:  # it ended (or failed) before a worker could be killed: say how
        _, err = sim.communicate()
        pytest.fail(f"simulate ended with {sim.returncode} before the kill: {err[-2000:]}")
    workers = [p for p in _kids(sim.pid) if "python" in p.name().lower() and p.children() == []]
    assert workers, [(p.pid, p.name(), p.children()) for p in _kids(sim.pid)]
    os.kill(workers[-1].pid, signal.SIGKILL)  # its nanny starts a new one; the scheduler reruns its episode
    _, err = sim.communicate(timeout=300)
    assert sim.returncode == 0, err
    assert len(_recordings(run)) == 20


# -- bad input: one line naming the file, flag or key; exit 2; nothing written -----------------------


@pytest.mark.slow
def test_bad_input(tmp_path, run, model_file):
    out = tmp_path / "new"
    base = ["simulate", "--n", "1", "--out", str(out), "--model", str(model_file)]
    (tmp_path / "cfgdir").mkdir()
    assert_user_error(run_cli(*base, "--config", str(tmp_path / "cfgdir")), "cfgdir", "folder")
    assert_user_error(run_cli(*base, "--set", "mpc.w_speed=nan"), "mpc.w_speed", "finite")
    assert_user_error(run_cli(*base, "--set", "mpc.w_speed=fast"), "mpc.w_speed", "number")
    assert_user_error(run_cli(*base, "--set", "predictor.mode_rule=3"), "predictor.mode_rule")
    assert_user_error(run_cli(*base, "--workers", "300"), "--workers", "256")
    assert not out.exists()
    no_manifest = tmp_path / "nomanifest"
    shutil.copytree(run / "recordings", no_manifest / "recordings")
    before = _snapshot(no_manifest)
    assert_user_error(run_cli(*base[:3], "--out", str(no_manifest), "--model", str(model_file), "--resume"), "manifest.json")
    assert _snapshot(no_manifest) == before


@pytest.mark.slow
def test_an_empty_folder_resumes_and_dask_stays_quiet(tmp_path, model_file):
    (tmp_path / "empty").mkdir()
    with socket.socket() as dashboard_port:  # Dask's default dashboard port taken: still no port warning
        dashboard_port.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        with contextlib.suppress(OSError):
            dashboard_port.bind(("127.0.0.1", 8787))
            dashboard_port.listen()
        for folder in (tmp_path / "empty", tmp_path / "absent"):
            args = ["simulate", "--n", "1", "--controller", "baseline", "--out", str(folder), "--model", str(model_file), "--resume"]
            proc = run_cli(*args)
            assert proc.returncode == 0, proc.stderr
            assert len(_recordings(folder)) == 1
            assert "8787" not in proc.stderr and "already in use" not in proc.stderr and "Warning" not in proc.stderr, proc.stderr


# What the client makes for a simulation's workers (``bmpc.sim.constants.worker_constants``): never imported on a
# worker (cvxpy compiles the QP, filterpy runs the Kalman gain table).
CLIENT_ONLY = ("cvxpy", "filterpy")


def _loaded():
    """A function that lists which of the given modules its process has imported; made here, so that
    Dask ships it by value (a function of this module would make a worker import this module)."""

    def loaded(names) -> list[str]:
        import sys

        return sorted(m for m in names if m in sys.modules)

    return loaded


def test_the_embedded_clusters_workers_do_no_background_profiling():
    """Without the dashboard nobody reads Dask's statistical profile: its 10 ms sampling of every
    task (about a tenth of an episode on one worker) is off, the tick slowed; the workers import
    the episode's modules as the cluster comes up (``WORKER_IMPORTS``), before their first task;
    they keep a closing scheduler's unanswered heartbeat off the terminal (``QuietHeartbeat``)."""
    import dask

    from bmpc.sim.runner import dask_client

    def settings():
        return dask.config.get("distributed.worker.profile.enabled"), dask.config.get("distributed.admin.tick.interval")

    def heard():  # the failed heartbeat of a closing cluster is dropped, any other report of the worker kept
        import logging

        from bmpc.sim.quiet import HEARTBEAT_FAILED

        def record(msg):
            return logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, msg, None, None)

        log = logging.getLogger("distributed.worker")
        return bool(log.filter(record(HEARTBEAT_FAILED))), bool(log.filter(record("Compute Failed")))

    with dask_client(1, None) as client:
        assert list(client.run(settings).values()) == [(False, "1s")]
        # before any task: the episode's modules were imported as the cluster came up
        names = ("bmpc.sim.episode", "bmpc.record", *CLIENT_ONLY)
        assert list(client.run(_loaded(), names).values()) == [["bmpc.record", "bmpc.sim.episode"]]
        assert list(client.run(heard).values()) == [(False, True)]
    assert heard() == (True, True)  # the client's own logging is left as it was
    assert dask.config.get("distributed.worker.profile.enabled") is True  # the client's own configuration is left as it was


def test_a_task_of_several_episodes_writes_each_one_as_a_task_of_one_would(tmp_path, model_file, monkeypatch):
    """A long run gives each task several episodes (``episodes_per_task``): each is still its own
    recording, the same as when the episodes run one by one in this process (but for the timings)."""
    from bmpc.config import Config
    from bmpc.sim import runner

    cfg, n = Config(), 3
    monkeypatch.setattr(runner, "TASKS_PER_WORKER_AT_LEAST", 1)  # 3 episodes: one task of 3, as 4 would be in a long run
    assert runner.episodes_per_task(n, 1) == 3 and runner.episodes_per_task(1000, 2) == runner.EPISODES_PER_TASK
    runner.simulate(cfg, model_file, tmp_path / "serial", n, 0, controllers=("baseline",), scheduler="synchronous")
    keys = []
    with runner.dask_client(1, None) as client:
        submit = client.submit

        def spy(*args, key, **kwargs):
            keys.append(key)
            return submit(*args, key=key, **kwargs)

        monkeypatch.setattr(client, "submit", spy)
        runner.simulate(cfg, model_file, tmp_path / "tasks", n, 0, controllers=("baseline",), client=client)
        # the worker got the compiled QP and the Kalman gain table from the client: it made neither
        assert list(client.run(_loaded(), CLIENT_ONLY).values()) == [[]]
    assert keys == ["episodes-0-baseline-0-3"]
    serial, tasks = _recordings(tmp_path / "serial"), _recordings(tmp_path / "tasks")
    assert [p.name for p in serial] == [p.name for p in tasks] == [f"ped-{i:06d}.rrd" for i in range(n)]
    for a, b in zip(map(record.read, serial), map(record.read, tasks), strict=True):
        assert (a.meta["index"], a.meta["controller"]) == (b.meta["index"], b.meta["controller"])
        pd.testing.assert_frame_equal(a.pedestrian, b.pedestrian)
        pd.testing.assert_frame_equal(a.avs.drop(columns="solve_time_s"), b.avs.drop(columns="solve_time_s"))
        pd.testing.assert_frame_equal(a.events, b.events)


@pytest.mark.slow
def test_foreign_and_truncated_recordings(tmp_path, run):
    import rerun as rr
    from rerun.chunk import Chunk, ChunkStore

    foreign = tmp_path / "foreign" / "recordings" / "bmpc"
    foreign.mkdir(parents=True)
    chunk = Chunk.from_columns("points", [rr.TimeColumn("t", duration=[0.0])], rr.Points2D.columns(positions=[[0.0, 0.0]]))
    ChunkStore.from_chunks([chunk]).write_rrd(foreign / "ped-000000.rrd", application_id="someone_else", recording_id="x")
    assert_user_error(run_cli("report", str(tmp_path / "foreign")), "could be read")
    with pytest.raises(Exception, match="someone_else"):
        record.read(foreign / "ped-000000.rrd")
    cut = tmp_path / "cut"
    shutil.copytree(run, cut)
    for p in _recordings(cut):
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    assert_user_error(run_cli("report", str(cut)), str(cut), "none of the")
    assert not (cut / "report").exists()


def test_view_refusals(tmp_path, run):
    gone = tmp_path / "gone"
    shutil.copytree(run, gone)
    shutil.rmtree(gone / "recordings")
    assert_user_error(run_cli("view", str(gone), "--episode", "0"), "no recording of episode 0")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert_user_error(run_cli("view", str(run), "--web", "--port", str(port)), f"--port {port}", "in use")


@pytest.mark.slow
def test_one_worker_and_two_give_the_same_report(run, tmp_path, model_file):
    copy = tmp_path / "two"
    shutil.copytree(run, copy)
    one = tmp_path / "one"
    assert run_cli("simulate", "--n", str(N), "--out", str(one), "--model", str(model_file), "--workers", "1").returncode == 0
    for folder in (one, copy):
        assert run_cli("report", str(folder)).returncode == 0
    assert _report_csvs(one) == _report_csvs(copy)
