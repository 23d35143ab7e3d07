"""Where an episode's time goes, by block: the profile table of docs/speed.md.

    python examples/profile_blocks.py [N] [--model PATH]

runs N episodes per controller (seed 0, default configuration) in this process, after one warm-up
episode each, with light timers around each block of a step, and prints each block's share of the
episode time and its milliseconds per episode. Run it with one BLAS thread (``OMP_NUM_THREADS=1``,
as on the workers). The timers wrap methods by name and skip the ones a version lacks, so the same
script times an older checkout too (``PYTHONPATH=<checkout> python examples/profile_blocks.py``):
that is how the table's "before" column was made. On a machine whose speed drifts, run the two
versions at once, one per core (``taskset -c 0 env PYTHONPATH=<checkout> python
examples/profile_blocks.py 15 & taskset -c 1 python examples/profile_blocks.py 15``), so both see the
same slow and fast moments. When the two cores do not run at the same speed either, run both on
one core at once with ``--cpu`` (each times its own CPU time, ``time.process_time``; the scheduler
interleaves them every few milliseconds, so both see the same core): ``taskset -c 0 env
PYTHONPATH=<checkout> python examples/profile_blocks.py 15 --cpu & taskset -c 0 python
examples/profile_blocks.py 15 --cpu`` (the B-MPC phases overlap; the faster version reaches its
baseline episodes first). It also prints how many of the B-MPC's QPs DAQP solved.

Blocks: DAQP's own calls (``setup``/``update``/``solve`` of its workspace); the Python around them
(the rest of ``BMPC.solve_qp``); the rest of the controller (``plan`` of either controller,
``BMPC.prepare``, the emergency layer); the predictor (observing and predicting each pedestrian, the
step's obstacles from the predictions); the recording (the episode log's rows and the encoding to
.rrd); world bookkeeping (everything else of the episode).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import time
from pathlib import Path

CLOCK = time.perf_counter


class _Timers:
    def __init__(self) -> None:
        self.seconds: collections.Counter[str] = collections.Counter()
        self.calls: collections.Counter[str] = collections.Counter()
        self._restore: list[tuple[object, str, object]] = []

    def wrap(self, owner: object, attr: str, block: str) -> None:
        if not hasattr(owner, attr):
            return
        inner = getattr(owner, attr)
        seconds, calls = self.seconds, self.calls

        def timed(*args, **kwargs):
            calls[block] += 1
            t0 = CLOCK()
            try:
                return inner(*args, **kwargs)
            finally:
                seconds[block] += CLOCK() - t0

        self._restore.append((owner, attr, inner))
        setattr(owner, attr, timed)

    def restore(self) -> None:
        for owner, attr, inner in reversed(self._restore):
            setattr(owner, attr, inner)
        self._restore.clear()


class _TimedDaqp:
    """DAQP's workspace with its three calls timed (the rest passed through)."""

    def __init__(self, solver, seconds: collections.Counter, calls: collections.Counter) -> None:
        self._solver, self._seconds, self._calls = solver, seconds, calls

    def __getattr__(self, name):
        return getattr(self._solver, name)

    def _timed(self, name, *args, **kwargs):
        t0 = CLOCK()
        try:
            return getattr(self._solver, name)(*args, **kwargs)
        finally:
            self._seconds["daqp"] += CLOCK() - t0

    def setup(self, *args, **kwargs):
        return self._timed("setup", *args, **kwargs)

    def update(self, *args, **kwargs):
        return self._timed("update", *args, **kwargs)

    def solve(self, *args, **kwargs):
        self._calls["daqp"] += 1
        return self._timed("solve", *args, **kwargs)


def _load_model(path: Path):
    try:
        from bmpc.pedestrian.gap_probability import GapProbability
        from bmpc.sim.runner import worker_model

        return GapProbability.from_arrays(worker_model(path))
    except ImportError:  # an older checkout
        from bmpc.pedestrian.gap_model import load_model

        return load_model(path)


@contextlib.contextmanager
def _instrumented():
    import bmpc.sim.world as world
    from bmpc.control import BMPC
    from bmpc.control.baseline import BaselineFSM

    timers = _Timers()
    timers.wrap(world.World, "_observe_and_predict", "predictor")
    timers.wrap(world.Obstacles, "__init__", "predictor")
    timers.wrap(BMPC, "plan", "controller")
    timers.wrap(BMPC, "prepare", "controller")
    timers.wrap(BMPC, "solve_qp", "qp")
    timers.wrap(BaselineFSM, "plan", "controller")
    timers.wrap(world.emergency, "check", "controller")
    timers.wrap(world, "_log_pedestrian", "recording")
    timers.wrap(world, "_log_av", "recording")
    try:
        yield timers
    finally:
        timers.restore()


def profile(n: int, model_path: Path, qps: dict[str, float] | None = None) -> dict[str, dict[str, float]]:
    """{controller: {block: milliseconds per episode}}, with "episode" the whole. ``qps``, if
    given, gets the B-MPC's QPs per episode ("qps") and those DAQP solved ("daqp"); the others took
    the unconstrained optimum (``DaqpQP.free``)."""
    from bmpc import record
    from bmpc.config import Config
    from bmpc.control import BMPC
    from bmpc.sim.episode import run_episode

    cfg, model = Config(), _load_model(model_path)
    out = {}
    with _instrumented() as timers:
        seconds, calls = timers.seconds, timers.calls
        ctrl = BMPC(cfg)
        for fast in ctrl._fast.values():
            if hasattr(fast, "_solver"):
                fast._solver = _TimedDaqp(fast._solver, seconds, calls)
        for controller in ("bmpc", "baseline"):
            run_episode(cfg, model, controller, 0, 0, ctrl)  # warm-up
            seconds.clear()
            calls.clear()
            total = 0.0
            for i in range(n):
                t0 = CLOCK()
                log = run_episode(cfg, model, controller, 0, i, ctrl)
                t1 = CLOCK()
                record.encode(cfg, log)
                seconds["recording"] += CLOCK() - t1
                total += CLOCK() - t0
            blocks = {
                "DAQP's own calls": seconds["daqp"],
                "Python around DAQP": seconds["qp"] - seconds["daqp"],
                "other controller code": seconds["controller"] - seconds["qp"],
                "predictor": seconds["predictor"],
                "world bookkeeping": total - seconds["predictor"] - seconds["controller"] - seconds["recording"],
                "recording": seconds["recording"],
                "episode": total,
            }
            out[controller] = {k: 1000.0 * v / n for k, v in blocks.items()}
            if controller == "bmpc" and qps is not None:
                qps.update(qps=calls["qp"] / n, daqp=calls["daqp"] / n)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("n", nargs="?", type=int, default=15, help="episodes per controller (default 15)")
    parser.add_argument("--model", type=Path, default=Path("data/models/gap_acceptance.skops"), help="the gap model (bmpc train-ped)")
    parser.add_argument("--cpu", action="store_true", help="time this process's CPU time, not the wall clock (two versions on one core)")
    args = parser.parse_args()
    if args.n < 1:
        parser.error(f"N must be at least 1, got {args.n}")
    if not args.model.is_file():
        parser.error(f"--model {args.model}: no such file (bmpc train-ped makes it)")
    if args.cpu:
        global CLOCK
        CLOCK = time.process_time
    qps: dict[str, float] = {}
    for controller, blocks in profile(args.n, args.model, qps).items():
        episode = blocks.pop("episode")
        print(f"{controller}: {episode:.0f} ms per episode ({args.n} episodes)")
        for name, ms in blocks.items():
            print(f"  {name:24s} {100.0 * ms / episode:5.1f} %  {ms:7.1f} ms")
    if qps.get("qps"):
        free = 100.0 * (1.0 - qps["daqp"] / qps["qps"])
        print(f"bmpc QPs: {qps['qps']:.0f} per episode, {free:.1f} % without DAQP (the unconstrained optimum met every row)")


if __name__ == "__main__":
    main()
