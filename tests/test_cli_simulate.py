"""bmpc simulate as a user runs it: the run folder, resume, refusals, a remote cluster that loses a worker."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from bmpc import record
from tests.conftest import assert_user_error, run_cli


def _recordings(run: Path) -> list[Path]:
    return sorted((run / "recordings").rglob("*.rrd"))


@pytest.mark.slow
def test_simulate_resume_and_refusals(tmp_path, model_file):
    run = tmp_path / "run"
    proc = run_cli("simulate", "--n", "2", "--out", str(run), "--model", str(model_file), "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    names = [p.relative_to(run).as_posix() for p in _recordings(run)]
    assert names == [f"recordings/{c}/ped-{i:06d}.rrd" for c in ("baseline", "bmpc") for i in range(2)]
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["n"] == 2 and manifest["seed"] == 0 and len(manifest["config_hash"]) == 16
    assert manifest["complete"] is True and manifest["controllers"] == ["bmpc", "baseline"]
    assert {"numpy", "cvxpy", "rerun-sdk", "dask"} <= set(manifest["versions"]) and manifest["git_revision"]
    for p in _recordings(run):
        rec = record.read(p)
        assert rec.meta["config_hash"] == manifest["config_hash"]
    before = {p: p.stat().st_mtime_ns for p in _recordings(run)}
    assert_user_error(run_cli("simulate", "--n", "2", "--out", str(run), "--model", str(model_file)), "--resume")
    for change in ("mpc.w_speed=0.02", "sim.pedestrians=2"):  # another number of pedestrians is another configuration
        assert_user_error(
            run_cli("simulate", "--n", "3", "--out", str(run), "--model", str(model_file), "--resume", "--set", change), "config", change
        )
    proc = run_cli(
        "simulate", "--n", "3", "--out", str(run), "--model", str(model_file), "--resume", "--controller", "baseline", "--workers", "1"
    )
    assert proc.returncode == 0, proc.stderr
    assert (run / "recordings/baseline/ped-000002.rrd").exists() and not (run / "recordings/bmpc/ped-000002.rrd").exists()
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())  # finished episodes are not redone
    manifest = json.loads((run / "manifest.json").read_text())  # true to the folder: both controllers, bmpc short of 3
    assert manifest["controllers"] == ["bmpc", "baseline"] and manifest["n"] == 3 and manifest["complete"] is False
    proc = run_cli("report", str(run))
    assert proc.returncode == 0 and "incomplete run (bmpc 2 of 3 episodes recorded)" in proc.stderr
    assert "--resume" in proc.stderr and "incomplete run" in (run / "report" / "report.md").read_text()
    proc = run_cli("simulate", "--n", "1", "--out", str(run), "--model", str(model_file), "--resume", "--workers", "1")
    assert proc.returncode == 0, proc.stderr  # a smaller --n finishes nothing new and forgets nothing
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["n"] == 3 and manifest["complete"] is False


@pytest.mark.slow
def test_one_writer_per_run_folder_and_resume_checks_the_recordings(tmp_path, model_file):
    """A second simulate into a folder being written is refused naming the first one's pid; a
    hand-edited manifest cannot make --resume accept recordings of another seed."""
    run = tmp_path / "run"
    # the first writer must outlast both refusals (each a whole command's start): far more episodes than it
    # gets to run before it is killed (50 finished first once the workers started ready to run)
    cmd = [sys.executable, "-m", "bmpc.cli", "simulate", "--n", "1000", "--controller", "baseline", "--workers", "1"]
    first = subprocess.Popen([*cmd, "--out", str(run), "--model", str(model_file)], stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (run / "manifest.json").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        proc = run_cli("simulate", "--n", "2", "--controller", "baseline", "--out", str(run), "--model", str(model_file), "--resume")
        assert_user_error(proc, str(run), f"pid {first.pid}")
        assert_user_error(run_cli("report", str(run)), f"pid {first.pid}")
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait()
    while not _recordings(run):
        proc = run_cli("simulate", "--n", "1", "--controller", "baseline", "--out", str(run), "--model", str(model_file), "--resume")
        assert proc.returncode == 0, proc.stderr  # the killed writer's lock went with it
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["seed"] = 9
    (run / "manifest.json").write_text(json.dumps(manifest))
    proc = run_cli(
        "simulate", "--n", "2", "--seed", "9", "--controller", "baseline", "--out", str(run), "--model", str(model_file), "--resume"
    )
    assert_user_error(proc, "was made with seed 0", "--resume")


def test_a_huge_n_starts_at_once_and_stops_cleanly(tmp_path, model_file):
    """Submission is bounded: --n 1,000,000 writes its first episodes as soon as a small run would,
    and Ctrl-C (to the whole process group, as a terminal sends it) ends it with a short message."""
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "bmpc.cli", "simulate", "--n", "1000000", "--controller", "baseline", "--workers", "1"]
    proc = subprocess.Popen(
        [*cmd, "--out", str(run), "--model", str(model_file)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while len(_recordings(run)) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert len(_recordings(run)) >= 2, "no episode finished within 120 s"
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130
    assert len(err.strip().splitlines()) <= 3, err
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["n"] == 1000000 and manifest["complete"] is False


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--n", "0"], ["--n"]),
        (["--workers", "0"], ["--workers"]),
        (["--controller", "mpc"], ["--controller"]),
        (["--model", "MISSING"], ["MISSING", "train-ped"]),
        (["--scheduler", "tcp://127.0.0.1:9"], ["--scheduler"]),
        (["--set", "vehicle.v_ref=-3"], ["vehicle.v_ref"]),
        (["--set", "sim.pedestrians=0"], ["sim.pedestrians"]),
        (["--set", "sim.arrival_window=-5"], ["sim.arrival_window"]),
    ],
)
def test_bad_input_writes_nothing(tmp_path, model_file, args, words):
    run = tmp_path / "run"
    base = ["simulate", "--n", "1", "--out", str(run), "--model", str(model_file)]
    proc = run_cli(*base, *args)
    assert_user_error(proc, *words)
    assert not run.exists()


def test_unwritable_out(tmp_path, model_file):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert_user_error(run_cli("simulate", "--n", "1", "--out", str(blocker / "run"), "--model", str(model_file)), "--out")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_remote_cluster_survives_a_killed_worker(tmp_path, model_file):
    """A separately started scheduler and worker; one worker process is killed mid-run."""
    dask = str(Path(sys.executable).with_name("dask"))
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    sched = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = subprocess.Popen(
        [dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    run = tmp_path / "remote"
    try:
        time.sleep(5)
        sim = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "bmpc.cli",
                "simulate",
                "--n",
                "6",
                "--controller",
                "bmpc",
                "--scheduler",
                address,
                "--out",
                str(run),
                "--model",
                str(model_file),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.time() + 120
        while not _recordings(run) and time.time() < deadline and sim.poll() is None:
            time.sleep(0.2)
        assert _recordings(run), "no episode finished"
        victims = [p for p in psutil.Process(worker.pid).children(recursive=True) if "python" in p.name().lower()]
        assert victims
        os.kill(victims[0].pid, signal.SIGKILL)  # a worker dies mid-episode; its nanny replaces it
        _, err = sim.communicate(timeout=300)
        assert sim.returncode == 0, err
        assert len(_recordings(run)) == 6
        for p in _recordings(run):
            assert record.read(p).meta["controller"] == "bmpc"
    finally:
        for proc in (worker, sched):
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


GOOD_MANIFEST = {"config_hash": "0123456789abcdef", "config": {}, "seed": 0, "n": 2, "controllers": ["bmpc", "baseline"]}


@pytest.mark.parametrize(
    ("manifest", "words"),
    [
        ([], ["JSON object"]),
        ({**GOOD_MANIFEST, "n": "abc"}, ["'n'"]),
        ({**GOOD_MANIFEST, "config": None}, ["'config'"]),
        ({**GOOD_MANIFEST, "seed": "0"}, ["'seed'"]),
        ({**GOOD_MANIFEST, "seed": True}, ["'seed'"]),
        ({**GOOD_MANIFEST, "controllers": ["mpc"]}, ["'controllers'"]),
    ],
)
def test_a_malformed_manifest_is_one_line(tmp_path, manifest, words):
    # issue 24, case 6: these used to give tracebacks, or "run with --seed 0, this run has --seed 0"
    from bmpc.errors import InputError
    from bmpc.record import read_manifest

    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match=r"manifest\.json") as err:
        read_manifest(tmp_path)
    assert all(w in str(err.value) for w in words) and "\n" not in str(err.value)


def test_resume_onto_a_malformed_manifest_is_refused(tmp_path, model_file):
    run = tmp_path / "run"
    run.mkdir()
    (run / "manifest.json").write_text(json.dumps({**GOOD_MANIFEST, "seed": "zero"}))
    proc = run_cli("simulate", "--n", "1", "--out", str(run), "--model", str(model_file), "--resume")
    assert_user_error(proc, "manifest.json", "'seed'")
    assert not (run / "recordings").exists()
