import fractions

import numpy as np
import pytest
import skops.io as sio
from sklearn.linear_model import LogisticRegression

from bmpc.errors import InputError
from bmpc.pedestrian.features import FEATURES
from bmpc.pedestrian.gap_model import load_model, save_model


def test_meets_targets_against_ground_truth(trained):
    _, metrics = trained
    m, g = metrics["model"], metrics["ground_truth"]
    assert m["brier"] <= 1.10 * g["brier"]
    assert m["roc_auc"] >= g["roc_auc"] - 0.03
    assert len(m["reliability"]) == 10 and sum(b["count"] for b in m["reliability"]) == metrics["n_test"]


def test_fast_path_equals_predict_proba(model, dataset):
    X = dataset[1].to_pandas()[list(FEATURES)].to_numpy()[:500]
    np.testing.assert_allclose(model.p_accept(X), model.estimator.predict_proba(X)[:, 1], atol=1e-10)


def test_round_trip(model, tmp_path, dataset):
    path = tmp_path / "m.skops"
    save_model(model, path)
    again = load_model(path)
    X = dataset[1].to_pandas()[list(FEATURES)].to_numpy()[:50]
    np.testing.assert_allclose(again.p_accept(X), model.p_accept(X))


def test_foreign_and_tampered_files_are_refused(tmp_path):
    other = tmp_path / "lr.skops"
    sio.dump(LogisticRegression().fit(np.eye(2), [0, 1]), other)
    with pytest.raises(InputError, match=r"lr\.skops"):
        load_model(other)
    untrusted = tmp_path / "frac.skops"
    sio.dump({"x": fractions.Fraction(1, 3)}, untrusted)
    with pytest.raises(InputError, match=r"frac\.skops"):
        load_model(untrusted)
    junk = tmp_path / "junk.skops"
    junk.write_bytes(b"not a zip")
    with pytest.raises(InputError, match=r"junk\.skops"):
        load_model(junk)
    with pytest.raises(InputError, match="train-ped"):
        load_model(tmp_path / "missing.skops")
