"""Speed work must not move a result: a small run's interactions against the ones recorded before.

``tests/data/interactions-seed0-n3.csv``: ``bmpc.simulate(3, ..., scheduler="synchronous")`` with the
session's model (the default training set, seed 0), written by the code before issue 21's last
round (commit 7a01c6a) with ``float_format="%.17g"``. Every column but the solve times must agree
within 1e-9. A change that is meant to move results regenerates the file and says so."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

import bmpc

GOLDEN = Path(__file__).parent / "data" / "interactions-seed0-n3.csv"
TIMING = ("solve_ms_mean",)


def test_a_small_run_gives_the_recorded_interactions(tmp_path, model_file):
    got = bmpc.simulate(3, tmp_path / "run", scheduler="synchronous", model=model_file).interactions.reset_index(drop=True)
    want = pd.read_csv(GOLDEN)
    assert list(got.columns) == list(want.columns)
    assert len(got) == len(want) == 6
    for col in want.columns:
        if col in TIMING:
            continue
        if pd.api.types.is_numeric_dtype(want[col]) and not pd.api.types.is_bool_dtype(want[col]):
            np.testing.assert_allclose(got[col].to_numpy(float), want[col].to_numpy(float), rtol=0, atol=1e-9, err_msg=col)
        else:
            assert got[col].astype(str).tolist() == want[col].astype(str).tolist(), col
