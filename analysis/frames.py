"""Recordings into pandas: one row per AV step, one row per interaction (``interactions``).

Everything is computed from the .rrd files alone, read with Rerun's own reader
(``bmpc.record.read``); nothing comes from side files of the simulator.

The definitions (interacting AV, interaction window, metrics) live in ``bmpc.analysis.definitions``.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from bmpc.analysis.definitions import interactions
from bmpc.config import Config, from_dict
from bmpc.errors import InputError
from bmpc.record import RECORDINGS, Recording, read


@dataclass
class RunFrames:
    config: Config
    config_hash: str
    interactions: pd.DataFrame  # one row per (controller, index, ped)
    av_steps: pd.DataFrame  # one row per AV step: controller, index, av, t, x, v, a, jerk, ...
    decisions: pd.DataFrame  # one row per gap offered to a deciding pedestrian: controller, index, ped, t, gap, accepted
    skipped: list[str]
    seed: int = 0
    model_sha256: str = "unknown"
    n_read: int = 0  # recordings read (before selecting one configuration)


def find_recordings(run_dir: Path) -> list[Path]:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: folder not found")
    files = sorted((run_dir / RECORDINGS).rglob("*.rrd")) if (run_dir / RECORDINGS).is_dir() else sorted(run_dir.rglob("*.rrd"))
    if not files:
        raise InputError(f"{run_dir}: no recordings (*.rrd) found; run `bmpc simulate --out {run_dir}` first")
    return files


def misplacement(run_dir: Path, path: Path, meta: dict) -> str | None:
    """Why a recording is not where its own metadata says it belongs in a run folder
    (``recordings/<controller>/ped-<index>.rrd``), or None. A copy under another episode's name, a
    recording of one controller in the other's folder and a nested old run are all left out."""
    top = run_dir / RECORDINGS
    if top not in path.parents:
        return None  # a loose folder of recordings (not a run folder): nothing to check against
    if path.parent.parent != top:
        return f"nested below {top}/<controller>/ (an old run?)"
    want = f"{meta.get('controller')}/ped-{int(meta.get('index', -1)):06d}.rrd"
    have = f"{path.parent.name}/{path.name}"
    if have != want:
        return (
            f"it records {meta.get('controller')} episode {meta.get('index')}, which belongs at {top}/{want} (a copy or a misplaced file?)"
        )
    return None


def load_run(run_dir: Path, config_hash: str | None = None, progress: Callable[[int, int], None] | None = None) -> RunFrames:
    """Read every recording of a run; bad files are skipped with a warning naming them."""
    files = find_recordings(run_dir)
    recs, skipped = [], []
    for i, path in enumerate(files):
        try:
            rec = read(path)
        except InputError as exc:
            warnings.warn(f"skipping {exc}", stacklevel=2)
            skipped.append(str(path))
        else:
            misplaced = misplacement(Path(run_dir), path, rec.meta)
            if misplaced:
                warnings.warn(f"leaving out {path}: {misplaced}", stacklevel=2)
                skipped.append(str(path))
            else:
                recs.append(rec)
        if progress:
            progress(i + 1, len(files))
    if not recs:
        raise InputError(f"{run_dir}: none of the {len(files)} recordings could be read")
    n_read = len(recs)
    hashes = pd.Series([r.meta["config_hash"] for r in recs]).value_counts()
    if config_hash is None and len(hashes) > 1:
        listing = ", ".join(f"{h} ({n} recordings)" for h, n in hashes.items())
        raise InputError(f"{run_dir}: recordings from different configurations are mixed: {listing}; choose one with --config-hash")
    chosen = config_hash if config_hash is not None else hashes.index[0]
    if chosen not in hashes.index:
        raise InputError(f"--config-hash {chosen}: no recording in {run_dir} has it (found {', '.join(hashes.index)})")
    recs = [r for r in recs if r.meta["config_hash"] == chosen]
    groups = pd.Series([provenance(r.meta) for r in recs]).value_counts()
    if len(groups) > 1:  # one configuration, but several seeds or models: never mixed
        listing = "; ".join(f"seed {seed}, model {model[:12]} ({n} recordings)" for (seed, model), n in groups.items())
        raise InputError(f"{run_dir}: recordings of config {chosen} come from different seeds or models: {listing}")
    cfg = from_dict(json.loads(recs[0].meta["config"]))
    rows = [row for r in recs for row in interactions(cfg, r)]
    av_steps = pd.concat([r.avs.assign(controller=r.meta["controller"], index=int(r.meta["index"])) for r in recs], ignore_index=True)
    frame = pd.DataFrame(rows).sort_values(["controller", "index", "ped"], ignore_index=True)
    seed, model = provenance(recs[0].meta)
    return RunFrames(cfg, chosen, frame, av_steps, decisions(recs), skipped, seed, model, n_read)


def provenance(meta: dict) -> tuple[int, str]:
    """(seed, model sha256) of a recording; "unknown" for recordings made before the model was recorded."""
    return int(meta["seed"]), str(meta.get("model_sha256", "unknown"))


def decisions(recs: list[Recording]) -> pd.DataFrame:
    """The gaps offered to pedestrians deciding in the zone (the ``decision`` events), accepted or not."""
    parts = []
    for r in recs:
        ev = r.events
        d = ev[ev["kind"] == "decision"] if len(ev) else ev
        if len(d):
            parts.append(
                pd.DataFrame(
                    {
                        "controller": r.meta["controller"],
                        "index": int(r.meta["index"]),
                        "ped": d["ped"].to_numpy(dtype=int),
                        "t": d["t"].to_numpy(dtype=float),
                        "gap": d["value"].to_numpy(dtype=float),
                        "accepted": d["accepted"].to_numpy(dtype=bool),
                    }
                )
            )
    if not parts:
        return pd.DataFrame(columns=["controller", "index", "ped", "t", "gap", "accepted"])
    return pd.concat(parts, ignore_index=True).sort_values(["controller", "index", "t", "ped"], ignore_index=True)
