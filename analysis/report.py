"""``bmpc report DIR``: read the recordings, compute the tables, judge the claims, draw the figures."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from bmpc.analysis import definitions
from bmpc.analysis import frames as frames_mod
from bmpc.analysis.figures import fig8, fig9, fig_gaps
from bmpc.analysis.tables import claims, table3, table4, table4_display, to_markdown
from bmpc.io import LOCK_FILE, folder_lock, staged_folder, write_bytes_atomic


@dataclass
class Report:
    table3: pd.DataFrame
    table4: pd.DataFrame
    table4_text: pd.DataFrame
    claims: pd.DataFrame
    read_s: float
    n_files: int
    skipped: list[str]
    config_hash: str
    n_used: int = 0
    seed: int = 0
    model_sha256: str = "unknown"
    n_pedestrians: int = 0
    incomplete: str | None = None  # what the run folder still lacks, by its manifest


def missing_episodes(run_dir: Path) -> str | None:
    """None for a complete run; else which episodes its manifest asks for that have no recording,
    and the command that finishes it."""
    from bmpc.record import MANIFEST, completeness, read_manifest

    if not (Path(run_dir) / MANIFEST).exists():
        return None
    m = read_manifest(run_dir)
    short = {c: k for c, k in completeness(run_dir, m).items() if k < m["n"]}
    if not short:
        return None
    have = ", ".join(f"{c} {k} of {m['n']}" for c, k in short.items())
    return (
        f"incomplete run ({have} episodes recorded); finish it with bmpc simulate --resume --out {run_dir} --n {m['n']} --seed {m['seed']}"
    )


def make_report(run_dir: Path, config_hash: str | None = None, progress: Callable[[int, int], None] | None = None) -> Report:
    run_dir = Path(run_dir)
    if not (run_dir / LOCK_FILE).exists():  # a folder no bmpc command has written: refused without leaving a lock behind
        frames_mod.find_recordings(run_dir)  # a missing folder or one without recordings: one line, nothing made
    with folder_lock(run_dir, "report"):  # not while simulate writes the folder, even before its first recording
        frames_mod.find_recordings(run_dir)
        return _make_report(run_dir, config_hash, progress)


def _make_report(run_dir: Path, config_hash: str | None, progress: Callable[[int, int], None] | None) -> Report:
    incomplete = missing_episodes(run_dir)
    t0 = time.perf_counter()
    run = frames_mod.load_run(run_dir, config_hash, progress, steps=False)  # the report uses the interactions and decisions
    read_s = time.perf_counter() - t0
    frame = run.interactions
    t3 = table3(frame, run.decisions, run.config.traffic.min_time_gap, run.config.safety.emergency_brake)
    t4 = table4(frame)
    verdicts = claims(frame, t4)
    t4_text = table4_display(t4)
    n_files = run.n_read + len(run.skipped)
    n_used = int(frame[["controller", "index"]].drop_duplicates().shape[0])
    with staged_folder(run_dir / "report") as out:  # the whole new report replaces the old one, or nothing does
        t3_csv = t3.copy()
        t3_csv.index.name = "quantity"
        write_bytes_atomic(out / "table3.csv", t3_csv.to_csv().encode())
        write_bytes_atomic(out / "table3.md", (to_markdown(t3_csv) + "\n").encode())
        write_bytes_atomic(out / "table4.csv", t4.to_csv(index=False).encode())
        write_bytes_atomic(out / "table4.md", (to_markdown(t4_text, index=False) + "\n").encode())
        fig8(frame, out / "fig8.png")
        fig9(frame, out / "fig9.png")
        fig_gaps(run.decisions, out / "gaps.png", run.config.traffic.min_time_gap)
        write_bytes_atomic(out / "interactions.csv", frame.to_csv(index=False).encode())
        text = "\n\n".join(
            [
                f"# bmpc report: {run_dir}",
                f"{n_used} of {n_files} recordings used, {len(frame)} pedestrians "
                f"(config {run.config_hash}, seed {run.seed}, model {run.model_sha256[:12]}), "
                f"read in {read_s:.1f} s"
                + (f"; {len(run.skipped)} unreadable skipped: {', '.join(run.skipped)}" if run.skipped else "")
                + ". Everything below is computed from the .rrd recordings alone."
                + (f"\n\n**Warning: {incomplete}.**" if incomplete else ""),
                "## Definitions\n\n" + (definitions.__doc__ or "").split("\n\n", 1)[1].strip(),
                "## Table III: simulation runs\n\n" + to_markdown(t3_csv),
                "## Table IV: performance (mean [95 % bootstrap CI])\n\n" + to_markdown(t4_text, index=False),
                "## Claims of Section V\n\n" + definitions.RULES + "\n\n" + to_markdown(verdicts, index=False),
                "## Figures\n\n![Fig. 8](fig8.png)\n\n![Fig. 9](fig9.png)\n\n![Gaps offered and accepted](gaps.png)",
            ]
        )
        write_bytes_atomic(out / "report.md", (text + "\n").encode())
    return Report(
        t3, t4, t4_text, verdicts, read_s, n_files, run.skipped, run.config_hash, n_used, run.seed, run.model_sha256, len(frame), incomplete
    )
