"""How much CPU a simulation costs the client beside its workers: the figures of docs/speed.md's
seventh round.

    python examples/client_cpu.py OUT N [--workers W] [--model PATH]

runs ``bmpc simulate --n N`` (both controllers, seed 0, the default configuration) into the new
folder OUT on an embedded cluster of W workers and prints its wall time, the CPU of this process
(the client, where the embedded scheduler runs) and that of its workers (their processes are its
children), each in seconds and per episode. The client's start (imports, the QP's compile) is in its
figure: the difference between two values of N gives its cost per episode. To compare two versions,
run both at once with one worker each (``PYTHONPATH=<checkout> python examples/client_cpu.py ...
--workers 1 & python examples/client_cpu.py ... --workers 1``), so both see the same moments of the
machine.
"""

from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="a new run folder")
    parser.add_argument("n", type=int, help="episodes per controller")
    parser.add_argument("--workers", type=int, default=2, help="embedded workers (default 2)")
    parser.add_argument("--model", type=Path, default=Path("data/models/gap_acceptance.skops"), help="the gap model (bmpc train-ped)")
    args = parser.parse_args()
    if args.n < 1:
        parser.error(f"N must be at least 1, got {args.n}")
    if args.out.exists():
        parser.error(f"{args.out}: already exists (give a new folder)")
    if not args.model.is_file():
        parser.error(f"--model {args.model}: no such file (bmpc train-ped makes it)")

    from bmpc.config import Config
    from bmpc.sim.runner import simulate

    t0 = time.perf_counter()
    stats = simulate(Config(), args.model, args.out, args.n, 0, workers=args.workers)
    wall = time.perf_counter() - t0
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    client, workers = own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime
    per = 1000.0 / max(1, stats.done)
    print(f"{stats.done} episodes in {wall:.1f} s on {args.workers} worker(s)")
    print(f"  client  {client:6.1f} s CPU  {client * per:6.1f} ms an episode")
    print(f"  workers {workers:6.1f} s CPU  {workers * per:6.1f} ms an episode")
    print(f"  both    {client + workers:6.1f} s CPU")


if __name__ == "__main__":
    main()
