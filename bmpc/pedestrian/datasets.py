"""Gap-decision datasets from outside bmpc: a small registry of importers into the schema of
``gap_decisions.parquet`` (docs/formats.md).

The schema: one row per gap offered to a deciding pedestrian; ``session`` (int, one crossing:
the gaps up to and including the one accepted), ``group`` (the unit that cross-validation keeps
together: the subject for real data, the session for synthesized data), the five Table I features
(``FEATURES``) and ``accepted`` (bool). Synthesized data also has ``p_true`` (the exact acceptance
probability); real data has none, since nobody knows it.

Formats (``FORMATS``):

- ``vr-gapwise``: the gap-wise compiled data of the authors' virtual-reality study
  (``GapWiseCompiledDataV6_and_results.xlsx`` in ``jskumaar/pedestrianHybridModel``, sheet
  ``FullData``, one row per gap). ``Crossing Decision`` 2 = crossed in this gap (accepted);
  0 = did not; 1 = did not either (``GapDuration`` equals ``ActualGap`` in those rows, as in the
  0 rows), so 1 is read as not accepted. Every feature is read as the pedestrian knew it when the
  gap started (decision time): ``WCExpectedGapStartGap`` (the gap from the approaching vehicle's
  speed and distance when the previous vehicle passed: the paper's gap); the wait at the gap's
  start, which is the *previous* gap's ``Cumulative Wait time`` in the same crossing (that column
  runs to the gap's end), 0 for a crossing's first gap; ``Pedestrian distance to curb`` and
  ``Pedestrian distance to CW``, each the first of six sub-columns (mean over the gap, SD, at the
  gap's start, at its end, first 1.5 s, last 1.5 s), read from the third (``VR_SUBCOLUMN``: the
  mean leaks the outcome, since an accepted gap includes stepping onto the road); ``Pedestrian
  Speed Start Gap``. The study's crosswalk distance is 2-D (it includes the curb offset); bmpc's
  feature is the distance along the road, so it is converted on import,
  sqrt(max(d^2 - max(curb, 0)^2, 0)) (``study.along_road``). Also ``ActualGap`` and ``Same Lane
  Vehicle Speed``, kept as ``actual_gap_s`` and ``vehicle_speed_mps``. A crossing is
  (``SubjectID``, ``ScenarioID``, ``Crossing ID``), its gaps in the sheet's order; the group is
  ``SubjectID``. Other columns and sheets are ignored; ``source.json`` names the column and
  sub-column of every feature.

The workbook carries no licence: bmpc ships no copy of it; a user downloads it and imports it.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from bmpc.errors import InputError
from bmpc.io import atomic_path, read_parquet
from bmpc.pedestrian.features import FEATURES
from bmpc.pedestrian.study import along_road
from bmpc.pedestrian.synth import DECISION_FILE

SOURCE_FILE = "source.json"
VR_SHEET = "FullData"
VR_KEYS = ("SubjectID", "ScenarioID", "Crossing ID")
VR_DECISION = "Crossing Decision"
VR_DECISIONS = {0: False, 1: False, 2: True}
VR_COLUMNS = {  # schema column <- workbook column
    "gap_s": "WCExpectedGapStartGap",
    "wait_time_s": "Cumulative Wait time",
    "curb_distance_m": "Pedestrian distance to curb",
    "crosswalk_distance_m": "Pedestrian distance to CW",
    "speed_mps": "Pedestrian Speed Start Gap",
    "actual_gap_s": "ActualGap",
    "vehicle_speed_mps": "Same Lane Vehicle Speed",
}
VR_SUBCOLUMNS = ("mean over the gap", "SD over the gap", "at the gap's start", "at the gap's end", "first 1.5 s", "last 1.5 s")
VR_SUBCOLUMN = 2  # 0-based: "at the gap's start", the value known when the pedestrian decides
VR_SPLIT = ("curb_distance_m", "crosswalk_distance_m")  # the features with six sub-columns


def _read_sheet(path: Path, sheet: str) -> pd.DataFrame:
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    if not zipfile.is_zipfile(path):
        raise InputError(f"{path}: not an Excel workbook (.xlsx)")
    try:
        sheets = pd.ExcelFile(path, engine="openpyxl")
    except Exception as exc:  # openpyxl raises many types for broken files
        raise InputError(f"{path}: not a readable Excel workbook ({type(exc).__name__})") from None
    with sheets:
        if sheet not in sheets.sheet_names:
            raise InputError(f"{path}: no sheet {sheet!r} (sheets: {', '.join(map(repr, sheets.sheet_names))})")
        return pd.read_excel(sheets, sheet_name=sheet, dtype=object)  # object: a TRUE cell stays a boolean, not 1.0


VR_MINIMUM = {
    "gap_s": 0.0,
    "wait_time_s": 0.0,
    "speed_mps": 0.0,
    "actual_gap_s": 0.0,
    "vehicle_speed_mps": 0.0,
}  # lowest value that means something


def _numeric(path: Path, sheet: str, df: pd.DataFrame, column: str, minimum: float | None = None) -> np.ndarray:
    """A column's numbers; an empty, non-numeric or boolean cell (TRUE would read as 1), or one below
    ``minimum``, is one line naming the row and column."""
    raw = df[column]
    flags = np.nonzero(raw.map(lambda v: isinstance(v, bool | np.bool_)).to_numpy())[0]
    if len(flags):
        i = int(flags[0])
        raise InputError(f"{path}: sheet {sheet!r}, row {i + 2}, column {column!r}: a boolean ({raw.iloc[i]!r}), not a number")
    values = pd.to_numeric(raw, errors="coerce")
    bad = np.nonzero(~np.isfinite(values.to_numpy(dtype=float)))[0]
    if len(bad):
        i = int(bad[0])
        cell = raw.iloc[i]
        what = (
            "empty (a formula cell without a saved value? open and save the workbook in a spreadsheet program)"
            if cell is None or (isinstance(cell, float | np.floating) and np.isnan(cell))
            else f"not a number ({str(cell)[:40]!r})"
        )
        raise InputError(f"{path}: sheet {sheet!r}, row {i + 2}, column {column!r}: {what}")
    out = values.to_numpy(dtype=float)
    if minimum is not None and (out < minimum).any():
        i = int(np.nonzero(out < minimum)[0][0])
        raise InputError(f"{path}: sheet {sheet!r}, row {i + 2}, column {column!r}: {out[i]:g} is below {minimum:g}")
    return out


def import_vr_gapwise(path: Path) -> tuple[pd.DataFrame, dict]:
    """The ``vr-gapwise`` workbook as a decisions frame, and what ``source.json`` says of it."""
    df = _read_sheet(path, VR_SHEET)
    missing = [c for c in (*VR_KEYS, VR_DECISION, *VR_COLUMNS.values()) if c not in df.columns]
    if missing:
        raise InputError(f"{path}: sheet {VR_SHEET!r} has no column {missing[0]!r}")
    if df.empty:
        raise InputError(f"{path}: sheet {VR_SHEET!r} has no rows")
    decision = _numeric(path, VR_SHEET, df, VR_DECISION)
    unknown = np.nonzero(~np.isin(decision, list(VR_DECISIONS)))[0]
    if len(unknown):
        i = int(unknown[0])
        raise InputError(f"{path}: sheet {VR_SHEET!r}, row {i + 2}, column {VR_DECISION!r}: {decision[i]:g} is not 0, 1 or 2")
    accepted = decision == 2
    if not accepted.any():
        raise InputError(f"{path}: sheet {VR_SHEET!r}: no accepted gap ({VR_DECISION} = 2) in {len(df)} rows")
    for key in VR_KEYS:
        if df[key].isna().any():
            i = int(np.nonzero(df[key].isna().to_numpy())[0][0])
            raise InputError(f"{path}: sheet {VR_SHEET!r}, row {i + 2}, column {key!r}: empty")
    crossing = pd.MultiIndex.from_frame(df[list(VR_KEYS)].astype(str))
    session = pd.factorize(crossing)[0].astype(np.int32)
    subject = df["SubjectID"]
    as_number = pd.to_numeric(subject, errors="coerce")  # read as objects: whole numbers become int64 groups
    whole = bool(as_number.notna().all() and (as_number == np.round(as_number)).all())
    group = as_number.astype(np.int64) if whole else subject.astype(str)
    out = pd.DataFrame({"session": session, "group": group.to_numpy()})
    read_from: dict[str, str] = {}
    for name, column in VR_COLUMNS.items():
        source_column = column
        if name in VR_SPLIT:
            first = df.columns.get_loc(column)
            if not isinstance(first, int) or first + len(VR_SUBCOLUMNS) > len(df.columns):
                raise InputError(f"{path}: sheet {VR_SHEET!r}: column {column!r} must be the first of {len(VR_SUBCOLUMNS)} sub-columns")
            source_column = df.columns[first + VR_SUBCOLUMN]
            read_from[name] = f"{column} [sub-column {VR_SUBCOLUMN + 1} of {len(VR_SUBCOLUMNS)}: {VR_SUBCOLUMNS[VR_SUBCOLUMN]}]"
        out[name] = _numeric(path, VR_SHEET, df, source_column, VR_MINIMUM.get(name))
    # The wait when the gap started: the previous gap's cumulative wait in the same crossing.
    cumulative = out["wait_time_s"].to_numpy()
    previous = pd.Series(cumulative).groupby(session).shift(1).fillna(0.0).to_numpy()
    out["wait_time_s"] = previous
    read_from["wait_time_s"] = f"{VR_COLUMNS['wait_time_s']} of the crossing's previous gap (0 for its first): the wait at this gap's start"
    out["crosswalk_distance_m"] = along_road(np.abs(out["crosswalk_distance_m"].to_numpy()), out["curb_distance_m"].to_numpy())
    read_from["crosswalk_distance_m"] += ", 2-D, converted to the distance along the road: sqrt(max(d^2 - max(curb, 0)^2, 0))"
    out["accepted"] = accepted
    codes = pd.Series(decision.astype(int)).value_counts().sort_index()
    source = {
        "file": Path(path).name,
        "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest(),
        "format": "vr-gapwise",
        "sheet": VR_SHEET,
        "rows": len(df),
        "crossings": int(session.max()) + 1,
        "subjects": int(subject.nunique()),
        "scenarios": int(df["ScenarioID"].nunique()),
        "decision_codes": {str(k): int(v) for k, v in codes.items()},
        "decision_mapping": {"2": "accepted (crossed in this gap)", "0": "not accepted", "1": "not accepted (did not cross either)"},
        "columns": VR_COLUMNS | read_from | {"group": "SubjectID"},
        "decision_time": "every feature as known when the gap started",
    }
    return out, source


FORMATS: dict[str, Callable[[Path], tuple[pd.DataFrame, dict]]] = {"vr-gapwise": import_vr_gapwise}


def import_dataset(path: Path, fmt: str, out_dir: Path, decision_file: str) -> tuple[pd.DataFrame, dict]:
    """Import ``path`` in format ``fmt`` and write ``out_dir/decision_file`` and ``out_dir/source.json``
    (both or neither)."""
    if fmt not in FORMATS:
        raise InputError(f"--format {fmt!r}: unknown (known: {', '.join(FORMATS)})")
    frame, source = FORMATS[fmt](Path(path))
    extra = [c for c in frame.columns if c not in ("session", "group", *FEATURES, "accepted")]
    columns = ["session", "group", *FEATURES, *extra, "accepted"]
    table = pa.Table.from_pandas(frame[columns], preserve_index=False)
    try:
        with atomic_path(out_dir / decision_file) as tmp_dec, atomic_path(out_dir / SOURCE_FILE) as tmp_src:
            pq.write_table(table, tmp_dec, compression="zstd")
            tmp_src.write_text(json.dumps(source, indent=2))
    except OSError as exc:
        raise InputError(f"--out {out_dir}: cannot write ({exc.strerror})") from None
    return frame[columns], source


def read_decisions(folder: Path) -> pd.DataFrame:
    """``gap_decisions.parquet`` of a dataset folder (synthesized or imported): ``session``, the five
    Table I features and ``accepted``, with ``group``, ``p_true`` and ``p_features`` where present;
    a missing file, column or a non-finite value is an :class:`~bmpc.errors.InputError` naming it."""
    path = Path(folder) / DECISION_FILE
    try:
        names = pq.read_schema(path).names
    except (OSError, ValueError):  # missing or unreadable: read_parquet says which, in one line
        names = []
    optional = [c for c in ("group", "p_true", "p_features") if c in names]
    finite = [*FEATURES, *(c for c in ("p_true", "p_features") if c in optional)]
    return read_parquet(path, ["session", *FEATURES, "accepted", *optional], finite=finite)
