"""The VR study's figures beside a dataset (bmpc study-check) and the 2-D crosswalk distance."""

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from bmpc.pedestrian.study import along_road, crosswalk_2d, gap_table, quantile_table
from tests.conftest import run_cli


def _frame(gaps, accepted, curb=0.5, along=1.0):
    n = len(gaps)
    return pd.DataFrame(
        {
            "session": np.arange(n),
            "gap_s": gaps,
            "wait_time_s": np.zeros(n),
            "curb_distance_m": np.full(n, curb),
            "crosswalk_distance_m": np.full(n, along),
            "speed_mps": np.zeros(n),
            "accepted": accepted,
        }
    )


def test_gap_table_counts_shares_per_study_bin():
    gaps = [1.5, 1.5, 2.5, 2.5, 2.5, 2.5, 3.5, 4.5, 5.5, 7.0]
    accepted = [False, False, True, False, False, False, True, True, False, True]
    t = gap_table(_frame(gaps, accepted)).set_index("gap")
    assert t.loc["1-2 s", "offered"] == 2 and t.loc["1-2 s", "share"] == 0.0
    assert t.loc["2-3 s", "share"] == 0.25 and abs(t.loc["2-3 s", "study_share"] - 153 / 1436) < 1e-12
    assert t.loc["2-3 s", "within"] is not None and not t.loc["2-3 s", "within"]  # 25 % against 10.7 %
    assert t.loc[">= 6 s", "within"] is None  # 72 study decisions: shown, not judged
    assert abs(t.loc["1-2 s", "difference"] + 24 / 403) < 1e-12


def test_crosswalk_distance_conversions_invert():
    curb = np.array([0.5, 1.2, -0.2, 0.0])
    along = np.array([0.0, 2.0, 1.5, 0.7])
    d2 = crosswalk_2d(pd.DataFrame({"crosswalk_distance_m": along, "curb_distance_m": curb}))
    assert (d2 >= np.maximum(curb, 0)).all()  # the study's distance is never below the curb distance
    np.testing.assert_allclose(along_road(d2, curb), along, atol=1e-12)


def test_quantile_table_judges_medians():
    rng = np.random.default_rng(0)
    n = 400
    df = _frame(rng.uniform(2, 5, n), rng.random(n) < 0.3, curb=1.06, along=0.0)
    q = quantile_table(df).set_index(["feature", "outcome"])
    assert bool(q.loc[("curb_distance_m", "rejected"), "within"])  # 1.06 m, the study's median
    assert not bool(q.loc[("curb_distance_m", "accepted"), "within"])  # against 0.66 m
    assert q.loc[("speed_mps", "rejected"), "median"] == 0.0 and bool(q.loc[("speed_mps", "rejected"), "within"])


def test_command_writes_the_comparison(tmp_path):
    df = _frame([1.5, 2.5, 3.5, 4.5] * 30, [False, False, True, True] * 30)
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp_path / "gap_decisions.parquet")
    proc = run_cli("study-check", "--data", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "study_check.md").read_text()
    assert "| 2-3 s | 1436 |" in text and "curb_distance_m" in text
    assert "gap bins" in proc.stdout


def test_the_default_training_set_follows_the_study(dataset):
    """The calibration's check on the default training set (1,000 sessions, seed 7): every gap bin
    the study judges within 5 points of its share, and every median but the waits' within 25 %
    (the waits' medians sit beside the point mass at 0 and move by about a second between 1,000-
    session seeds; docs/pedestrian.md checks them on 4,000 sessions)."""
    decisions = dataset[1].to_pandas()
    bins = gap_table(decisions)
    judged = bins[bins["within"].notna()]
    assert len(judged) == 5 and judged["within"].all(), judged[["gap", "share", "study_share"]]
    q = quantile_table(decisions)
    others = q[q["feature"] != "wait_time_s"]
    assert others["within"].all(), others[["feature", "outcome", "median", "study_median"]]
