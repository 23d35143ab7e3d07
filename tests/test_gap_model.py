import fractions

import numpy as np
import pytest
import skops.io as sio
from sklearn.linear_model import LogisticRegression

from bmpc.errors import InputError
from bmpc.pedestrian.features import FEATURES
from bmpc.pedestrian.gap_model import load_model, save_model, train
from bmpc.pedestrian.synth import synthesize


def test_meets_targets_against_the_behaviour(trained):
    _, metrics = trained
    m, b, g = metrics["model"], metrics["behaviour"], metrics["ground_truth"]
    assert m["brier"] <= 1.10 * b["brier"]
    assert m["roc_auc"] >= b["roc_auc"] - 0.03
    # the ground truth knows each person's offset, so it beats the behaviour given the features; the
    # model may beat both: at a gap's start the features already show the stepping off of those who
    # decided ahead of it (synth.anticipation), as the VR study's do
    assert g["brier"] < b["brier"] and g["roc_auc"] > b["roc_auc"]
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


def test_the_workers_arrays_give_the_same_probabilities_and_bad_ones_are_refused(model, dataset):
    """What the simulation's workers get (``GapProbability.to_arrays``) evaluates bit for bit as the
    model; a worker imports neither scikit-learn nor skops; a broken dict is refused by name."""
    import subprocess
    import sys

    from bmpc.pedestrian.gap_probability import GapProbability

    X = dataset[1].to_pandas()[list(FEATURES)].to_numpy()[:500]
    again = GapProbability.from_arrays(model.probability.to_arrays())
    assert np.array_equal(again.p_accept(X), model.p_accept(X))
    code = "import sys, bmpc.sim.runner, bmpc.sim.episode, bmpc.record; print(sorted({'sklearn', 'skops'} & set(sys.modules)))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "[]"
    arrays = model.probability.to_arrays()
    for broken, words in (
        ({k: v for k, v in arrays.items() if k != "dual"}, "missing dual"),
        ({**arrays, "kernel": np.asarray("poly")}, "kernel"),
        ({**arrays, "scale": np.ones(3)}, "inconsistent shapes"),
        ({**arrays, "gamma": np.asarray(np.nan)}, "NaN"),
    ):
        with pytest.raises(InputError, match=words):
            GapProbability.from_arrays(broken, "the model")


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


@pytest.mark.slow
def test_predictions_do_not_depend_on_the_split_seed(cfg, dataset):
    dec = dataset[1].to_pandas()
    dec = dec[dec["session"] < 500]  # half the default set: the less data, the more a noise weight would show
    held_out = synthesize(cfg, 150, 1234)[1].to_pandas()[list(FEATURES)].to_numpy()
    p = np.array([train(dec, seed=s)[0].p_accept(held_out) for s in range(5)])
    corr = np.corrcoef(p)
    assert corr.min() >= 0.95, corr


def test_a_feature_that_barely_varies_is_refused(dataset):
    dec = dataset[1].to_pandas()
    dec["curb_distance_m"] = 0.5 + 0.03 * np.random.default_rng(0).standard_normal(len(dec))  # the old sidewalk
    with pytest.raises(InputError, match=r"'curb_distance_m' barely varies \(SD 0.0299 m < 0.05 m\)"):
        train(dec)


def test_metrics_stay_valid_json_when_a_metric_is_undefined():
    # issue 24, case 15: one outcome only -> ROC AUC undefined: null with the reason, never NaN
    import json

    from bmpc.io import json_bytes
    from bmpc.pedestrian.gap_model import score

    s = score(np.ones(20, dtype=bool), np.full(20, 0.7))
    assert s["roc_auc"] is None and "one outcome" in s["roc_auc_undefined"]
    text = json_bytes({"model": s, "other": float("nan"), "inf": [np.float64("inf")]}).decode()
    back = json.loads(text)  # the standard parser accepts it: no NaN token anywhere
    assert "NaN" not in text and back["other"] is None and back["inf"] == [None]


def test_the_clients_arrays_come_from_beside_the_model_file_only_for_that_file(tmp_path, model):
    """``save_model`` keeps the probability's arrays beside the file; ``worker_model`` uses them,
    without importing scikit-learn or skops, only when they carry that file's sha256 and read back
    as a model; otherwise it loads the file and writes them again."""
    import hashlib
    import subprocess
    import sys

    from bmpc.pedestrian.gap_model import save_model
    from bmpc.pedestrian.gap_probability import DIGEST_FIELD, arrays_path
    from bmpc.sim.runner import MODEL_DIGEST, worker_model

    path = tmp_path / "gap.skops"
    save_model(model, path)
    sidecar = arrays_path(path)
    assert sidecar.is_file()
    want = {**model.probability.to_arrays(), MODEL_DIGEST: hashlib.sha256(path.read_bytes()).hexdigest()}

    def same(got: dict) -> bool:
        return sorted(got) == sorted(want) and all(np.array_equal(got[k], want[k]) for k in want)

    assert same(worker_model(path))
    code = f"import sys; from bmpc.sim.runner import worker_model; worker_model({str(path)!r}); "
    code += "print(sorted({'sklearn', 'skops'} & set(sys.modules)))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "[]"
    # arrays of another file (a digest that is not this file's) and a file that is not an npz: not used, made again
    with np.load(sidecar) as npz:
        other = {k: npz[k] for k in npz.files}
    other[DIGEST_FIELD] = np.asarray("0" * 64)
    other["intercept"] = np.asarray(123.0)
    np.savez(sidecar.with_suffix(".tmp.npz"), **other)
    sidecar.with_suffix(".tmp.npz").replace(sidecar)
    assert same(worker_model(path))
    for junk in (b"not an npz", b"", sidecar.read_bytes()[:200]):
        sidecar.write_bytes(junk)
        assert same(worker_model(path))
        with np.load(sidecar) as npz:
            assert str(npz[DIGEST_FIELD]) == want[MODEL_DIGEST]
