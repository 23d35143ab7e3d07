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

from pathlib import Path

import numpy as np
import pandas as pd

from bmpc.analysis.tables import bootstrap_ci, to_markdown
from bmpc.config import ConfigError, differences, from_dict, to_dict
from bmpc.errors import InputError
from bmpc.record import MANIFEST, read_manifest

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


def _config(manifest: dict, run_dir: Path) -> dict:
    try:
        return to_dict(from_dict(manifest["config"]))
    except ConfigError as exc:
        raise InputError(f"{Path(run_dir) / MANIFEST}: field 'config': {exc}") from None


def mixed(runs: list[Path], manifests: list[dict]) -> dict[int, str]:
    """Per run (by position) what makes its episodes other pedestrians than the reference's: its
    seed or its model."""
    ref, notes = manifests[0], {}
    for i, (run, m) in enumerate(zip(runs, manifests, strict=True)):
        if m["seed"] != ref["seed"]:
            notes[i] = f"{run} has seed {m['seed']}, the reference {runs[0]} seed {ref['seed']}"
        elif m.get("model_sha256") != ref.get("model_sha256"):
            notes[i] = f"{run} has model {str(m.get('model_sha256'))[:12]}, the reference {str(ref.get('model_sha256'))[:12]}"
    return notes


def compare(runs: list[Path], controller: str = "bmpc", seed: int = 0, allow_mixed: bool = False) -> pd.DataFrame:
    """One row per run; the paired differences pair episodes by (index, ped), so runs of another
    seed or model are refused unless ``allow_mixed`` (then the table says so)."""
    if len(runs) < 2:
        raise InputError("compare: give at least two run folders, the first the reference")
    rng = np.random.default_rng(seed)
    manifests = [read_manifest(r) for r in runs]
    notes = mixed(runs, manifests)
    if notes and not allow_mixed:
        first = next(iter(notes.values()))
        raise InputError(f"compare: {first}: its episodes are other pedestrians, so pairing means nothing (--allow-mixed pairs anyway)")
    frames = [_interactions(r, controller) for r in runs]
    configs = [_config(m, r) for m, r in zip(manifests, runs, strict=True)]
    ref = frames[0].set_index(["index", "ped"])
    rows = []
    for i, (run, frame, cfg) in enumerate(zip(runs, frames, configs, strict=True)):
        e = frame.drop_duplicates("index")
        row = {
            "run": Path(run).name,
            "settings": ", ".join(differences(configs[0], cfg)) or "(reference)",
            "paired with": "(reference)" if i == 0 else ("other pedestrians" if i in notes else "the same pedestrians"),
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


def write(runs: list[Path], out_file: Path, controller: str = "bmpc", allow_mixed: bool = False) -> pd.DataFrame:
    from bmpc.io import write_bytes_atomic
    from bmpc.scenario.spec import INDEX_FILE

    kinds = {Path(r): (Path(r) / INDEX_FILE).is_file() for r in runs}
    if len(set(kinds.values())) > 1:
        scen = next(r for r, k in kinds.items() if k)
        other = next(r for r, k in kinds.items() if not k)
        raise InputError(f"compare: {scen} is a folder of bmpc scenarios, {other} is not; compare folders of one kind")
    if all(kinds.values()):
        table, verdicts = compare_scenarios(runs)
        text = (
            f"# Scenario folders side by side (reference: {Path(runs[0]).name})\n\n{to_markdown(table, index=False)}\n\n"
            f"Verdict per run (impact speed in m/s on a collision):\n\n{to_markdown(verdicts)}\n"
        )
    else:
        table = compare(runs, controller, allow_mixed=allow_mixed)
        text = f"# {controller} across runs (reference: {Path(runs[0]).name})\n\n{to_markdown(table, index=False)}\n\n{__doc__}"
    out_file.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out_file, text.encode())
    write_bytes_atomic(out_file.with_suffix(".csv"), table.to_csv(index=False).encode())
    return table
