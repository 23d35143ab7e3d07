"""Runs side by side (``bmpc compare``): the safety options against the paper's formulation.

Run folders of ``bmpc simulate``: ``compare``. Folders of ``bmpc scenarios``: ``compare_scenarios``
(per folder and controller: runs, passes, collisions, close passes, fallbacks, mean time lost, and
one row per scenario run with its verdict and impact speed).

For run folders, reads each run's ``report/interactions.csv`` (written by ``bmpc report``) and, for one controller,
tabulates per run: pedestrians, collisions, close passes (``definitions.close_pass_steps``),
fallbacks (once per episode), t_des from the shared origin and v_m (means with 95 % bootstrap
intervals over episodes), and their paired differences (by episode and pedestrian) to the first
run, which should be the paper's formulation on the same seed. The runs' configuration differences
from the first are listed beside them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from bmpc.analysis.tables import bootstrap_ci, to_markdown
from bmpc.config import differences, from_dict, to_dict
from bmpc.errors import InputError
from bmpc.record import MANIFEST

METRICS = ("t_des", "v_m")


def _interactions(run_dir: Path, controller: str) -> pd.DataFrame:
    path = Path(run_dir) / "report" / "interactions.csv"
    if not path.is_file():
        raise InputError(f"{run_dir}: no report/interactions.csv; run `bmpc report {run_dir}` first")
    frame = pd.read_csv(path)
    if "close_passes" not in frame:
        raise InputError(f"{path}: made by an older bmpc (no close_passes); run `bmpc report {run_dir}` again")
    frame = frame[frame["controller"] == controller]
    if frame.empty:
        raise InputError(f"{path}: no {controller} rows")
    return frame


def _config(run_dir: Path) -> dict:
    try:
        return to_dict(from_dict(json.loads((Path(run_dir) / MANIFEST).read_text())["config"]))
    except (FileNotFoundError, KeyError, json.JSONDecodeError):
        raise InputError(f"{run_dir}: no readable {MANIFEST} (not a run folder of bmpc simulate)") from None


def compare(runs: list[Path], controller: str = "bmpc", seed: int = 0) -> pd.DataFrame:
    if len(runs) < 2:
        raise InputError("compare: give at least two run folders, the first the reference")
    rng = np.random.default_rng(seed)
    frames = [_interactions(r, controller) for r in runs]
    configs = [_config(r) for r in runs]
    ref = frames[0].set_index(["index", "ped"])
    rows = []
    for run, frame, cfg in zip(runs, frames, configs, strict=True):
        e = frame.drop_duplicates("index")
        row = {
            "run": Path(run).name,
            "settings": ", ".join(differences(configs[0], cfg)) or "(reference)",
            "pedestrians": len(frame),
            "collisions": int(frame["collisions"].sum()),
            "close passes": int(frame["close_passes"].sum()),
            "fallbacks": int(e["fallbacks"].sum()),
        }
        joined = frame.set_index(["index", "ped"]).join(ref[list(METRICS)], rsuffix="_ref", how="inner")
        episodes = joined.index.get_level_values("index").to_numpy()
        for m in METRICS:
            mean, lo, hi = bootstrap_ci(frame[m].to_numpy(), rng, groups=frame["index"].to_numpy())
            row[m] = f"{mean:.2f} [{lo:.2f}, {hi:.2f}]"
            d, dlo, dhi = bootstrap_ci((joined[m] - joined[f"{m}_ref"]).to_numpy(), rng, groups=episodes)
            row[f"Δ{m}"] = f"{d:+.2f} [{dlo:+.2f}, {dhi:+.2f}]"
        rows.append(row)
    return pd.DataFrame(rows)


def compare_scenarios(folders: list[Path]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(summary per folder and controller, verdict per scenario run and folder/controller)."""
    from bmpc.analysis.scenarios import load_index

    tables, settings = [], []
    ref = load_index(folders[0])["config"]
    for f in folders:
        path = Path(f) / "scenarios.csv"
        if not path.is_file():
            raise InputError(f"{f}: no scenarios.csv; run `bmpc scenarios --out {f}` first")
        tables.append(pd.read_csv(path))
        settings.append(", ".join(differences(ref, load_index(f)["config"])) or "(reference)")
    rows, cells = [], {}
    for f, t, setting in zip(folders, tables, settings, strict=True):
        for c, g in t.groupby("controller", sort=False):
            label = f"{Path(f).name} {c}"
            rows.append(
                {
                    "folder": Path(f).name,
                    "controller": c,
                    "settings": setting,
                    "runs": len(g),
                    "pass": int(g["pass"].sum()),
                    "pass from moving": int(g["pass_moving"].sum()) if "pass_moving" in g else np.nan,
                    "pass NCAP-style": int(g["pass_ncap"].sum()) if "pass_ncap" in g else np.nan,
                    "collisions": int(g["collision"].sum()),
                    "close passes": int(g["close_passes"].sum()),
                    "fallbacks": int(g["fallbacks"].sum()),
                    "emergency brakes": int(g["emergencies"].sum()) if "emergencies" in g else np.nan,
                    "mean time lost [s]": round(float(g["time_lost"].mean()), 2),
                }
            )
            cells[label] = {
                r: ("pass" if ok else "FAIL") + (f" ({v:.1f})" if hit else "")
                for r, ok, hit, v in zip(g["run"], g["pass"], g["collision"], g["impact_speed"], strict=True)
            }
    return pd.DataFrame(rows), pd.DataFrame(cells).rename_axis("run")


def write(runs: list[Path], out_file: Path, controller: str = "bmpc") -> pd.DataFrame:
    from bmpc.io import write_bytes_atomic
    from bmpc.scenario.spec import INDEX_FILE

    if all((Path(r) / INDEX_FILE).is_file() for r in runs):
        table, verdicts = compare_scenarios(runs)
        text = (
            f"# Scenario folders side by side (reference: {Path(runs[0]).name})\n\n{to_markdown(table, index=False)}\n\n"
            f"Verdict per run (impact speed in m/s on a collision):\n\n{to_markdown(verdicts)}\n"
        )
    else:
        table = compare(runs, controller)
        text = f"# {controller} across runs (reference: {Path(runs[0]).name})\n\n{to_markdown(table, index=False)}\n\n{__doc__}"
    out_file.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out_file, text.encode())
    write_bytes_atomic(out_file.with_suffix(".csv"), table.to_csv(index=False).encode())
    return table
