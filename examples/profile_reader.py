"""Where the report's reading time goes, per recording: the reader's table of docs/speed.md.

    python examples/profile_reader.py RUN_DIR [--every K]

reads every K-th recording of a run folder (default 10) in this process, once to warm up and then
timed, and prints the milliseconds per recording of each stage of what a report's worker does with
it (``bmpc.analysis.frames._read_one``): Rerun's own work (opening the file, its chunk store and
the analysed chunks, their Arrow batches), their conversion to numpy columns (``bmpc.record.read_columns``
less Rerun's part), the interaction rows (``bmpc.analysis.definitions.interactions``) and the
decisions. CPU time, one process; a report reads in two. On a checkout from before the lean reader
(``PYTHONPATH=<checkout>``) it times that version's ``read`` (its frames) and ``decisions`` instead:
that is how the table's "before" column was made.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

PROCESS_CLOCK = time.process_time


def profile(run_dir: Path, every: int = 10) -> dict[str, float]:
    """Milliseconds per recording of each stage, and ``"recordings"``: how many were timed."""
    from rerun.chunk import RrdReader

    from bmpc.analysis import frames
    from bmpc.analysis.definitions import interactions
    from bmpc.record import ANALYSED

    try:
        from bmpc.analysis.definitions import READS
        from bmpc.record import read_columns

        def columns_of(path):
            return read_columns(path, READS)

        def decisions_of(columns):
            return frames._decisions_of(columns)
    except ImportError:  # a checkout from before the lean reader: its frames, its decisions
        from bmpc.record import read as columns_of

        def decisions_of(recording):
            return frames.decisions([recording])

    files = frames.find_recordings(Path(run_dir))[::every]
    stages = dict.fromkeys(("Rerun: open, chunks, batches", "conversion", "interaction rows", "decisions"), 0.0)
    for timed in (False, True):
        for path in files:
            t0 = PROCESS_CLOCK()
            reader = RrdReader(path)
            reader.recordings()
            [ch.to_record_batch() for ch in reader.store().stream().filter(content=ANALYSED).to_chunks()]
            t1 = PROCESS_CLOCK()
            columns = columns_of(path)  # Rerun's part again, then the columns
            t2 = PROCESS_CLOCK()
            interactions(columns.config, columns)
            t3 = PROCESS_CLOCK()
            decisions_of(columns)
            t4 = PROCESS_CLOCK()
            if timed:
                stages["Rerun: open, chunks, batches"] += t1 - t0
                stages["conversion"] += max((t2 - t1) - (t1 - t0), 0.0)
                stages["interaction rows"] += t3 - t2
                stages["decisions"] += t4 - t3
    out = {name: 1e3 * s / len(files) for name, s in stages.items()}
    return out | {"recordings": float(len(files))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path, help="a run folder written by bmpc simulate")
    parser.add_argument("--every", type=int, default=10, help="time every K-th recording (default 10)")
    args = parser.parse_args()
    result = profile(args.run_dir, args.every)
    n = int(result.pop("recordings"))
    total = sum(result.values())
    print(f"{n} recordings of {args.run_dir}, CPU ms per recording:")
    for name, ms in result.items():
        print(f"  {name:32s} {ms:6.2f}  ({100 * ms / total:4.1f} %)")
    print(f"  {'total':32s} {total:6.2f}")


if __name__ == "__main__":
    main()
