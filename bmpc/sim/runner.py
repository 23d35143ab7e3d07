"""Many episodes in parallel on Dask, one recording per episode, streamed to disk.

Episodes are (controller, index) pairs, a few per task (``episodes_per_task``); both controllers
run the same episodes (same seed and index, so the same traffic and pedestrian: common random
numbers). Each worker process keeps one ``BMPC`` (on the QP data the client compiled once and
shipped, beside the predictor's Kalman gain table) and one gap model's arrays, and returns each finished recording's bytes to the client,
which writes it atomically, so a remote cluster needs no shared disk. A worker that dies
mid-task is replaced by its nanny and the scheduler reruns the task's episodes.

Layout of a run folder ``DIR``:
``DIR/manifest.json`` (config, its hash, seed, n, controllers, package versions, git revision) and
``DIR/recordings/<controller>/ped-<index:06d>.rrd``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import gc
import hashlib
import importlib
import itertools
import json
import logging
import os
import resource
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from bmpc.config import Config, config_hash, differences, from_dict, to_dict
from bmpc.controllers import CONTROLLERS, check
from bmpc.errors import InputError
from bmpc.io import folder_lock, write_bytes_atomic
from bmpc.record import MANIFEST, RECORDINGS, completeness, present, read_manifest, recording_path
from bmpc.sim.constants import worker_constants

MAX_WORKERS = 256
DEATH_TIMEOUT = 10  # [s] a worker whose scheduler is gone (the client was killed) closes itself
IN_FLIGHT_PER_WORKER = 4  # tasks submitted ahead per worker: memory stays flat for any --n
# Episodes per task, at most: each task costs the client (the embedded scheduler runs in it) about
# 10 ms of CPU beside its results, a tenth of a worker's episode, which on two cores the workers
# lose (`examples/client_cpu.py OUT 250`: the client's CPU 13 -> 6 ms an episode at 4 a task). A run that
# would give a worker fewer than TASKS_PER_WORKER_AT_LEAST tasks at that size gets smaller ones, so
# a short run still spreads over every worker (``episodes_per_task``).
EPISODES_PER_TASK = 4
TASKS_PER_WORKER_AT_LEAST = 8


# -- on the workers ------------------------------------------------------------------------------

_WORKER_STATE: list[tuple[dict, str, tuple]] = []  # the last run's (configuration's dict, model digest, state)


def _worker_state(cfg_data: dict, model: dict, constants: dict | None):
    """The configuration, gap model and B-MPC of a worker's tasks, built for the first task of a run
    and kept while the tasks' configuration and model stay the same (not parsed again per task);
    ``constants`` (``bmpc.sim.constants.worker_constants``, from the client) installed."""
    from bmpc.control import BMPC
    from bmpc.pedestrian.gap_probability import GapProbability
    from bmpc.pedestrian.predictor import install_gains

    digest = str(model[MODEL_DIGEST])
    if _WORKER_STATE and _WORKER_STATE[0][1] == digest and _WORKER_STATE[0][0] == cfg_data:
        return _WORKER_STATE[0][2]
    cfg = from_dict(cfg_data)
    if constants is not None and constants["kalman"] is not None:
        install_gains(constants["kalman"])
    state = (cfg, GapProbability.from_arrays(model), BMPC(cfg, compiled=None if constants is None else constants["qp"]))
    _WORKER_STATE[:] = [(cfg_data, digest, state)]
    # What the worker holds from now on (its imports, Dask's state, this state) lives as long as the
    # worker: out of the cyclic collector's sight, so that its full collections during the episodes
    # do not walk it (a one-off count: they took about 2 % of an episode on a worker).
    gc.freeze()
    return state


MODEL_DIGEST = "sha256"  # the model file's, beside its arrays in what the workers get


def worker_model(model_path: Path) -> dict:
    """What a worker needs of the gap model file: its probability's plain arrays
    (``GapProbability.to_arrays``) and the file's sha256 (a worker imports neither scikit-learn
    nor skops). The arrays ``save_model`` kept beside this very file are used when they are there
    (checked; no scikit-learn here either); otherwise the file is loaded, and so checked, here, and
    its arrays kept beside it for the next time (where the folder can be written)."""
    from bmpc.pedestrian.gap_probability import cached_arrays, model_file_bytes, save_arrays

    path = Path(model_path)
    data = model_file_bytes(path)
    digest = hashlib.sha256(data).hexdigest()
    arrays = cached_arrays(path, digest)
    if arrays is None:
        from bmpc.pedestrian.gap_model import load_model_bytes

        probability = load_model_bytes(data, str(path)).probability
        arrays = probability.to_arrays()
        with contextlib.suppress(OSError, InputError):  # a read-only folder: no cache, the same arrays
            save_arrays(probability, digest, path)
    return {**arrays, MODEL_DIGEST: digest}


def run_task(
    cfg_data: dict, model: dict, controller: str, seed: int, index: int, provenance: dict | None = None, constants: dict | None = None
) -> dict:
    """One episode on a worker: its recording's bytes and a few numbers for the progress bar.

    ``model``: ``worker_model``'s dict. ``provenance`` (model sha256, git revision, dirty flag)
    goes into the recording's metadata. ``constants``: ``worker_constants`` of the configuration, made on
    the client, so that a worker neither compiles the QP nor imports cvxpy or filterpy; None: made
    here."""
    from bmpc import record
    from bmpc.sim.episode import run_episode

    cfg, gap_model, bmpc = _worker_state(cfg_data, model, constants)
    log = run_episode(cfg, gap_model, controller, seed, index, bmpc)
    log.meta.update(provenance or {})
    t0 = time.perf_counter()
    data = record.encode(cfg, log)
    return {
        "controller": controller,
        "index": index,
        "pid": os.getpid(),
        "maxrss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,  # Linux: KiB
        "rrd": data,
        "collisions": log.count("collision"),
        "episode_s": log.wall_time_s,
        "record_s": time.perf_counter() - t0,
        "steps": log.control_steps,
    }


def run_episodes(
    cfg_data: dict, model: dict, episodes: list[tuple[str, int]], seed: int, provenance: dict | None = None, constants: dict | None = None
) -> list[dict]:
    """Several episodes ((controller, index) pairs) on a worker, one task: ``run_task``'s results
    in that order."""
    return [run_task(cfg_data, model, c, seed, i, provenance, constants) for c, i in episodes]


# -- on the client -------------------------------------------------------------------------------


@dataclass
class RunStats:
    done: int = 0
    skipped: int = 0
    collisions: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CONTROLLERS, 0))
    episode_s: float = 0.0
    record_s: float = 0.0
    steps: int = 0
    wall_s: float = 0.0
    worker_maxrss: dict[int, int] = field(default_factory=dict)  # pid -> peak resident bytes
    client_maxrss: int = 0

    @property
    def peak_rss(self) -> int:
        """Peak resident memory of the client plus every worker process [bytes]."""
        return self.client_maxrss + sum(self.worker_maxrss.values())


def _versions() -> dict[str, str]:
    out = {}
    for name in ("bmpc", "numpy", "cvxpy", "clarabel", "daqp", "scikit-learn", "filterpy", "rerun-sdk", "dask", "distributed", "pandas"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[name] = metadata.version(name)
    return out


def git_revision() -> tuple[str, bool]:
    """(HEAD of the source tree this package runs from, whether tracked files had uncommitted changes);
    ("unknown", False) outside a git work tree (an installed wheel)."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if head.returncode != 0:
            return "unknown", False
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, timeout=10
        )
        return head.stdout.strip(), bool(status.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return "unknown", False


def check_run_dir(run_dir: Path, cfg: Config, resume: bool, seed: int | None = None, model_sha256: str | None = None) -> None:
    """Refuse a folder that holds recordings unless resuming the same run: the same configuration,
    seed and model (a larger --n extends it)."""
    run_dir = Path(run_dir)
    has_recordings = any((run_dir / RECORDINGS).rglob("*.rrd")) if (run_dir / RECORDINGS).is_dir() else False
    if has_recordings and not resume:
        raise InputError(f"--out {run_dir}: already holds recordings; pass --resume to finish that run or choose another folder")
    if resume and has_recordings and not (run_dir / MANIFEST).exists():
        raise InputError(f"--resume: {run_dir} holds recordings but no {MANIFEST}, so nothing says how they were made; use another folder")
    if resume and (run_dir / MANIFEST).exists():
        manifest = read_manifest(run_dir)
        if manifest.get("config_hash") != config_hash(cfg):
            diff = differences(manifest.get("config", {}), to_dict(cfg))
            what = f" ({', '.join(diff[:4])}{', ...' if len(diff) > 4 else ''})" if diff else ""
            raise InputError(
                f"--resume: {run_dir} was run with config {manifest.get('config_hash')}, this config is {config_hash(cfg)}{what}"
            )
        if seed is not None and manifest.get("seed") != seed:
            raise InputError(f"--resume: {run_dir} was run with --seed {manifest.get('seed')}, this run has --seed {seed}")
        if model_sha256 is not None and manifest.get("model_sha256") not in (None, model_sha256):
            raise InputError(
                f"--resume: {run_dir} was run with model sha256 {manifest['model_sha256'][:12]}, --model has {model_sha256[:12]}"
            )
    if resume and has_recordings:  # the recordings themselves, not only the (editable) manifest
        from bmpc.record import read

        first = min((run_dir / RECORDINGS).rglob("*.rrd"))
        meta = read(first).meta
        for key, want in (("seed", seed), ("config_hash", config_hash(cfg)), ("model_sha256", model_sha256)):
            if want is not None and meta.get(key) is not None and meta[key] != want:
                raise InputError(f"--resume: {first} was made with {key} {str(meta[key])[:16]}, this run has {str(want)[:16]}")
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(f"--out {run_dir}: exists and is not a folder")
    missing = [p for p in (run_dir, *run_dir.parents) if not p.exists()]
    try:  # create it to see that we can, and take back what we created
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".bmpc-write-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise InputError(f"--out {run_dir}: not writable ({exc.strerror})") from None
    finally:
        for p in missing:
            with contextlib.suppress(OSError):
                p.rmdir()


@contextlib.contextmanager
def dask_client(workers: int, scheduler: str | None, dashboard: bool = False, announce: Callable[[str], None] | None = None) -> Iterator:
    """An embedded LocalCluster with ``workers`` processes, or a client of an existing scheduler.

    The embedded scheduler and workers listen on 127.0.0.1 only, on free ports (no "port 8787 is
    in use" warnings); the dashboard is served only with ``dashboard`` (its address is announced).
    Workers close themselves when the scheduler (this process) has been gone for DEATH_TIMEOUT s."""
    from distributed import Client

    from bmpc.sim.quiet import QuietHeartbeat

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="5s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler}: no Dask scheduler answers ({type(exc).__name__})") from None
        try:
            yield client
        finally:
            client.close()
        return
    # Workers ignore Ctrl-C: a terminal sends it to the whole process group, and the client alone
    # decides what an interrupt means (it stops the run, keeps what finished and closes the cluster).
    # An ignored SIGINT survives the workers' spawn, and Python then installs no handler of its own.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if threading.current_thread() is threading.main_thread() else None
    try:
        cluster = _local_cluster(workers, dashboard)
    except OSError as exc:  # e.g. "No valid workers found": processes could not be started
        raise InputError(f"--workers {workers}: the Dask cluster did not start ({exc.strerror or exc})") from None
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    client = Client(cluster)
    try:
        client.register_plugin(QuietHeartbeat(), name="bmpc-quiet-heartbeat")  # on every worker, a restarted one too
        client.run(_import_episode_modules)  # a worker a nanny restarts later imports them at its first task
        if dashboard and announce is not None:
            announce(f"Dask dashboard: {client.dashboard_link}")
        yield client
    finally:
        client.close()
        cluster.close()


# What a worker does beside its tasks, which every episode of a few hundred ms pays for: Dask's
# statistical profiler samples the task's thread every 10 ms (on one worker, `bmpc simulate --n 50
# --workers 1` printed 0.13-0.14 s per episode with it, 0.12 s without), the system monitor samples
# the process every 500 ms, the event loop's tick runs every 20 ms. Only the dashboard shows what
# they gather: without it, none or seldom.
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.tick.interval": "1s",
}


# What a worker's first task would import (about 1.7 s: the episode's modules, filterpy's scipy,
# Rerun), imported on every worker of the embedded cluster as soon as it is up (``dask_client``),
# while the client still compiles the QP (``simulate``'s thread), not at the first task. Not in the
# workers' start itself (Dask's ``preload``): a nanny gives its worker DEATH_TIMEOUT s to start, and
# on a loaded machine the imports took longer (seen in make test-slow: "failure-to-start").
WORKER_IMPORTS = ("bmpc.sim.episode", "bmpc.record")


def _import_episode_modules() -> None:
    for name in WORKER_IMPORTS:
        importlib.import_module(name)


def _local_cluster(workers: int, dashboard: bool):
    import dask
    from distributed import LocalCluster

    with dask.config.set({} if dashboard else QUIET_CLUSTER):  # the nannies hand their workers this configuration
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            scheduler_port=0,
            dashboard_address="127.0.0.1:0",  # the scheduler's HTTP server binds anyway: keep it local, on a free port
            scheduler_kwargs={"dashboard": dashboard},
            worker_dashboard_address=None,
            death_timeout=DEATH_TIMEOUT,
            silence_logs=logging.ERROR,
        )


SYNCHRONOUS = "synchronous"  # simulate(scheduler=...): in this process, no cluster


def episodes_per_task(total: int, workers: int) -> int:
    """Episodes per task for ``total`` episodes on ``workers`` workers: EPISODES_PER_TASK, or fewer
    so that every worker gets at least TASKS_PER_WORKER_AT_LEAST tasks (1 for a short run)."""
    return max(1, min(EPISODES_PER_TASK, total // (TASKS_PER_WORKER_AT_LEAST * max(1, workers))))


def _submitted(
    client, cfg_data: dict, model: dict, constants: dict, todo: Iterator, seed: int, provenance: dict, total: int
) -> Iterator[dict]:
    """The episodes of ``todo`` (``total`` of them) run on ``client``'s workers, a few per task
    (``episodes_per_task``), each result yielded as its task finishes: at most IN_FLIGHT_PER_WORKER
    tasks per worker in flight (a lazy ``todo`` of any length, flat memory); closed early (an
    error, Ctrl-C), it cancels what is still in flight (a task's episodes are written together or
    not at all)."""
    from distributed import as_completed

    model_future, constants_future = client.scatter([model, constants], broadcast=True)
    live: set = set()  # submitted, not yet handed out
    workers = max(1, sum(client.nthreads().values()))
    per_task = episodes_per_task(total, workers)
    tasks = iter(lambda: list(itertools.islice(todo, per_task)), [])  # lists of (controller, index) until todo runs out

    def submit(episodes: list[tuple[str, int]]):
        (c, i), k = episodes[0], len(episodes)
        args = (cfg_data, model_future, episodes, seed, provenance, constants_future)
        fut = client.submit(run_episodes, *args, key=f"episodes-{seed}-{c}-{i}-{k}", pure=False)
        live.add(fut)
        return fut

    in_flight = as_completed([submit(t) for t in itertools.islice(tasks, IN_FLIGHT_PER_WORKER * workers)])
    try:
        for fut in in_flight:
            results = fut.result()
            live.discard(fut)
            fut.release()
            following = next(tasks, None)
            if following is not None:
                in_flight.add(submit(following))
            yield from results
    finally:
        for fut in live:
            fut.cancel()


def validate_run(
    cfg: Config,
    model_path: Path,
    run_dir: Path,
    n: int,
    controllers,
    workers: int,
    resume: bool,
    scheduler: str | None = None,
    seed: int | None = None,
) -> dict:
    """Check every input before anything is written; returns ``worker_model`` of the model file."""
    if n < 1:
        raise InputError(f"--n must be at least 1, got {n}")
    if not 1 <= workers <= MAX_WORKERS:
        raise InputError(f"--workers must be between 1 and {MAX_WORKERS}, got {workers}")
    check(controllers)
    model = worker_model(model_path)  # a clear error for a missing or foreign model
    check_run_dir(Path(run_dir), cfg, resume, seed, str(model[MODEL_DIGEST]))
    if scheduler is not None and scheduler != SYNCHRONOUS:
        with dask_client(workers, scheduler):
            pass
    return model


def simulate(
    cfg: Config,
    model_path: Path,
    run_dir: Path,
    n: int,
    seed: int,
    controllers: tuple[str, ...] = CONTROLLERS,
    workers: int = 2,
    scheduler: str | None = None,
    resume: bool = False,
    on_result: Callable[[dict, RunStats, int], None] | None = None,
    client=None,
    dashboard: bool = False,
    announce: Callable[[str], None] | None = None,
) -> RunStats:
    """Run ``n`` episodes per controller into ``run_dir``; see the module docstring.

    ``client``: a Dask client to run on (``bmpc sweep`` runs every setting on one cluster);
    without one, a cluster is started (or ``scheduler`` joined) for this run. ``scheduler =
    "synchronous"`` (Dask's name for it) runs every episode in this process, one after the other,
    with no cluster at all (a notebook, a debugger): the same recordings."""
    serial = scheduler == SYNCHRONOUS and client is None
    model = validate_run(cfg, model_path, run_dir, n, controllers, workers, resume, seed=seed)  # scheduler: checked on connect
    run_dir = Path(run_dir)
    stats = RunStats()
    t0 = time.perf_counter()
    # The B-MPC's QP compiled once, and the Kalman gain table run once, here, in a thread while the
    # cluster starts (this process mostly waits for the workers then); the workers get the arrays and
    # import neither cvxpy nor filterpy.
    compiling = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="compile-qp")
    constants_later = compiling.submit(worker_constants, cfg)
    compiling.shutdown(wait=False)
    with (
        folder_lock(run_dir),
        contextlib.nullcontext(client) if client is not None or serial else dask_client(workers, scheduler, dashboard, announce) as client,
    ):
        constants = constants_later.result()
        done_before = {c: present(run_dir, c, n) for c in controllers}
        total = n * len(controllers) - sum(len(v) for v in done_before.values())
        todo = ((c, i) for i in range(n) for c in controllers if i not in done_before[c])  # lazily: --n may be huge
        stats.skipped = n * len(controllers) - total
        revision, dirty = git_revision()
        provenance = {"model_sha256": str(model[MODEL_DIGEST]), "git_revision": revision, "git_dirty": dirty}
        manifest = {
            "config": to_dict(cfg),
            "config_hash": config_hash(cfg),
            "seed": seed,
            "n": n,
            "controllers": list(controllers),
            "complete": False,
            "model": Path(model_path).name,
            "model_sha256": provenance["model_sha256"],
            "versions": _versions(),
            "git_revision": revision,
            "git_dirty": dirty,
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
        }
        if resume and (run_dir / MANIFEST).exists():  # the manifest stays true to the whole folder
            old = read_manifest(run_dir)
            manifest["created"] = old.get("created", manifest["created"])
            held = [max(present(run_dir, c), default=-1) + 1 for c in CONTROLLERS]
            manifest["n"] = max(n, *held)
            manifest["controllers"] = [c for c in CONTROLLERS if c in controllers or c in old["controllers"]]
        run_dir.mkdir(parents=True, exist_ok=True)
        for stale in (run_dir / RECORDINGS).rglob(".*.tmp") if (run_dir / RECORDINGS).is_dir() else ():
            stale.unlink(missing_ok=True)  # a recording cut by a killed client: never counted, its episode reruns
        if not (run_dir / ".gitignore").exists():  # a run is never committed by accident, wherever it is written
            write_bytes_atomic(run_dir / ".gitignore", b"*\n")
        write_bytes_atomic(run_dir / MANIFEST, json.dumps(manifest, indent=2).encode())
        cfg_data = to_dict(cfg)
        tasks = (
            (run_task(cfg_data, model, c, seed, i, provenance, constants) for c, i in todo)
            if serial
            else _submitted(client, cfg_data, model, constants, todo, seed, provenance, total)
        )
        try:
            for res in tasks:
                write_bytes_atomic(recording_path(run_dir, res["controller"], res["index"]), res.pop("rrd"))
                stats.done += 1
                stats.collisions[res["controller"]] += res["collisions"]
                stats.episode_s += res["episode_s"]
                stats.record_s += res["record_s"]
                stats.steps += res["steps"]
                stats.worker_maxrss[res["pid"]] = max(stats.worker_maxrss.get(res["pid"], 0), res["maxrss"])
                if on_result is not None:
                    on_result(res, stats, total)
        finally:
            close = getattr(tasks, "close", None)
            if close is not None:
                close()  # the submitted generator cancels what is still in flight
        counts = completeness(run_dir, manifest)
        manifest["complete"] = all(k == manifest["n"] for k in counts.values())
        write_bytes_atomic(run_dir / MANIFEST, json.dumps(manifest, indent=2).encode())
    stats.wall_s = time.perf_counter() - t0
    stats.client_maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return stats
