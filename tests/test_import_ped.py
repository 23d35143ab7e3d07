"""bmpc import-ped: the authors' VR gap-wise workbook (synthesized here in its FullData layout) into
the gap_decisions schema; training and evaluating on data without p_true, grouped by subject."""

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from bmpc.pedestrian.datasets import import_vr_gapwise
from bmpc.pedestrian.gap_model import splits, train
from tests.conftest import assert_user_error, run_cli

SUB = ["", "", "", "", ""]  # the five unlabelled sub-columns after a six-way feature
COLUMNS = [
    "SubjectID",
    "ScenarioID",
    "Crossing ID",
    "Crossing Decision",
    "WCExpectedGapStartGap",
    "Cumulative Wait time",
    "Pedestrian distance to curb",
    *SUB,
    "Pedestrian distance to CW",
    *SUB,
    "Pedestrian Speed Start Gap",
    "ActualGap",
    "Same Lane Vehicle Speed",
    "GapDuration",
    "Gaze ratio",
]


def _six(start):
    """mean over the gap, SD, at the gap's start, at its end, first 1.5 s, last 1.5 s: all different."""
    return [start - 0.7, 0.05, start, start - 1.9, start + 0.2, start - 1.1]


def _row(subject, scenario, crossing, decision, gap, wait=0.0, curb=0.5, along=0.4, speed=1.1, actual=None, v=12.0):
    """One gap: ``wait`` is the cumulative wait at the gap's end, ``curb`` and ``along`` (the
    distance along the road; its sign the side) at the gap's start; the crosswalk distance is 2-D."""
    actual = gap if actual is None else actual
    cw = float(np.copysign(np.hypot(along, max(curb, 0.0)), along))
    return [subject, scenario, crossing, decision, gap, wait, *_six(curb), *_six(cw), speed, actual, v, actual, 0.3]


def _workbook(path, rows, sheet="FullData", columns=COLUMNS):
    """The workbook as openpyxl writes it: one header row, blank above the sub-columns."""
    import openpyxl

    book = openpyxl.Workbook()
    ws = book.active
    ws.title = sheet
    ws.append([c or None for c in columns])
    for r in rows:
        ws.append(r)
    book.create_sheet("Results").append(["results", 1, 2])  # ignored
    book.save(path)
    return path


SMALL = [  # two subjects, three crossings, every decision code
    _row(1, 1, 1, 0, 2.5, 0.0, 0.6, -0.5, 1.2),
    _row(1, 1, 1, 1, 3.0, 2.1, 0.4, 0.3, 0.0),
    _row(1, 1, 1, 2, 6.2, 5.0, -0.2, 0.1, 0.4, actual=6.0),
    _row(1, 2, 1, 2, 7.5, 0.0, 0.5, 1.5, 1.3),
    _row(2, 1, 1, 0, 1.8, 0.0, 0.7, -1.0, 1.0),
    _row(2, 1, 1, 2, 5.1, 3.2, 0.2, 0.0, 0.2),
]


def test_workbook_gives_exactly_the_expected_parquet(tmp_path):
    book = _workbook(tmp_path / "book.xlsx", SMALL)
    proc = run_cli("import-ped", str(book), "--out", str(tmp_path / "vr"))
    assert proc.returncode == 0, proc.stderr
    got = pq.read_table(tmp_path / "vr" / "gap_decisions.parquet").to_pandas()
    expected = pd.DataFrame(
        {
            "session": np.array([0, 0, 0, 1, 2, 2], dtype=np.int32),
            "group": np.array([1, 1, 1, 1, 2, 2], dtype=np.int64),
            "gap_s": [2.5, 3.0, 6.2, 7.5, 1.8, 5.1],
            "wait_time_s": [0.0, 0.0, 2.1, 0.0, 0.0, 0.0],  # the previous gap's cumulative wait
            "curb_distance_m": [0.6, 0.4, -0.2, 0.5, 0.7, 0.2],
            "crosswalk_distance_m": [0.5, 0.3, 0.1, 1.5, 1.0, 0.0],
            "speed_mps": [1.2, 0.0, 0.4, 1.3, 1.0, 0.2],
            "actual_gap_s": [2.5, 3.0, 6.0, 7.5, 1.8, 5.1],
            "vehicle_speed_mps": [12.0] * 6,
            "accepted": [False, False, True, True, False, True],
        }
    )
    pd.testing.assert_frame_equal(got, expected, atol=1e-12)
    assert "p_true" not in got.columns
    source = json.loads((tmp_path / "vr" / "source.json").read_text())
    assert source["rows"] == 6 and source["crossings"] == 3 and source["subjects"] == 2 and source["scenarios"] == 2
    assert source["decision_codes"] == {"0": 2, "1": 1, "2": 3} and source["sheet"] == "FullData"
    assert len(source["sha256"]) == 64 and source["file"] == "book.xlsx"
    assert "sub-column 3 of 6: at the gap's start" in source["columns"]["curb_distance_m"]
    assert "sub-column 3 of 6" in source["columns"]["crosswalk_distance_m"] and "previous gap" in source["columns"]["wait_time_s"]


def _study(rng, subjects=14, scenarios=2, crossings=3):
    """A workbook's worth of crossings: each crossing rejects gaps until one is accepted."""
    rows = []
    for s in range(1, subjects + 1):
        for sc in range(1, scenarios + 1):
            for c in range(1, crossings + 1):
                wait = 0.0
                while True:
                    gap = float(rng.uniform(1, 9))
                    take = rng.random() < 1 / (1 + np.exp(-(gap - 4.5)))
                    curb = float(rng.uniform(0.3, 2.0))
                    code = 2 if take else int(rng.integers(0, 2))
                    rows.append(_row(s, sc, c, code, gap, wait, curb, float(rng.normal()), float(rng.uniform(0, 1.5))))
                    wait += gap
                    if take:
                        break
    return rows


def test_training_on_imported_data_groups_folds_by_subject(tmp_path):
    rng = np.random.default_rng(0)
    frame, _ = import_vr_gapwise(_workbook(tmp_path / "study.xlsx", _study(rng)))
    train_idx, test_idx, folds = splits(frame)
    subject = frame["group"].to_numpy()
    assert not set(subject[train_idx]) & set(subject[test_idx])
    seen = [set(subject[b]) for _, b in folds]
    assert all(not (seen[i] & seen[j]) for i in range(5) for j in range(i + 1, 5))  # no subject in two folds
    for a, b in folds:
        assert not set(subject[a]) & set(subject[b])
    _, metrics = train(frame)
    assert metrics["ground_truth"] is None and "no ground truth" in metrics["note"]
    assert metrics["group_column"] == "group" and metrics["n_test_groups"] == len(set(subject[test_idx]))
    assert 0.5 < metrics["model"]["roc_auc"] <= 1.0


def test_train_and_eval_commands_on_imported_data(tmp_path):
    rng = np.random.default_rng(1)
    book = _workbook(tmp_path / "study.xlsx", _study(rng))
    assert run_cli("import-ped", str(book), "--out", str(tmp_path / "vr")).returncode == 0
    proc = run_cli("train-ped", "--data", str(tmp_path / "vr"), "--out", str(tmp_path / "m"))
    assert proc.returncode == 0, proc.stderr
    assert "no ground truth" in " ".join(proc.stdout.split())
    metrics = json.loads((tmp_path / "m" / "metrics.json").read_text())
    assert metrics["ground_truth"] is None and (tmp_path / "m" / "acceptance.png").stat().st_size > 1000
    bins = metrics["acceptance"]
    assert sum(b["count"] for b in bins) == metrics["n_test"] and all(b["share_lo"] <= b["share"] <= b["share_hi"] for b in bins)
    proc = run_cli(
        "eval-ped",
        "--data",
        str(tmp_path / "vr"),
        "--model",
        str(tmp_path / "m" / "gap_acceptance.skops"),
        "--out",
        str(tmp_path / "e.json"),
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads((tmp_path / "e.json").read_text())
    assert set(result["scores"]) == {"model", "synthetic_behaviour"} and (tmp_path / "e.png").exists()


@pytest.mark.parametrize(
    ("case", "words"),
    [
        ("sheet", ["no sheet 'FullData'"]),
        ("column", ["no column 'Pedestrian Speed Start Gap'"]),
        ("cell", ["row 3", "'Cumulative Wait time'", "not a number"]),
        ("formula", ["row 3", "'Cumulative Wait time'", "empty (a formula cell without a saved value"]),
        ("no-accepted", ["no accepted gap"]),
        ("not-a-workbook", ["not an Excel workbook"]),
        ("negative-gap", ["row 2", "'WCExpectedGapStartGap'", "below 0"]),
        ("negative-wait", ["row 4", "'Cumulative Wait time'", "below 0"]),
        ("boolean", ["row 3", "'Pedestrian Speed Start Gap'", "boolean"]),
    ],
)
def test_bad_workbooks(tmp_path, case, words):
    path = tmp_path / "bad.xlsx"
    if case == "sheet":
        _workbook(path, SMALL, sheet="Data")
    elif case == "column":
        i = COLUMNS.index("Pedestrian Speed Start Gap")
        _workbook(path, [r[:i] + r[i + 1 :] for r in SMALL], columns=[c for c in COLUMNS if c != "Pedestrian Speed Start Gap"])
    elif case in ("cell", "formula"):
        rows = [list(r) for r in SMALL]
        rows[1][5] = "abc" if case == "cell" else "=B2+1"  # openpyxl saves a formula without its value
        _workbook(path, rows)
    elif case in ("negative-gap", "negative-wait", "boolean"):  # issue 24, case 14: imported silently before
        rows = [list(r) for r in SMALL]
        row, column, value = {
            "negative-gap": (0, 4, -2.5),
            "negative-wait": (2, 5, -1e6),
            "boolean": (1, COLUMNS.index("Pedestrian Speed Start Gap"), True),
        }[case]
        rows[row][column] = value
        _workbook(path, rows)
    elif case == "no-accepted":
        _workbook(path, [[*r[:3], 0, *r[4:]] for r in SMALL])
    else:
        path.write_text("SubjectID,ScenarioID\n1,1\n")
    out = tmp_path / "vr"
    assert_user_error(run_cli("import-ped", str(path), "--out", str(out)), *words)
    assert not out.exists()
