"""The gap-acceptance classifier: an SVM with Platt-scaled probabilities on the Table I features.

Model: ``CalibratedClassifierCV(Pipeline(StandardScaler, SVC), method="sigmoid", ensemble=False)``
(Platt scaling of one SVC fitted on all training data). The kernel, C and gamma are chosen by
cross-validation grouped by session (``GroupKFold``; by ``group``, e.g. the subject, when the data
has that column), scored by the Brier score of the calibrated probabilities; a held-out 20 % of the
groups is never seen in training and gives ``metrics.json``.

Saved with skops; loading trusts only the fixed type list ``TRUSTED_TYPES`` below and checks the
loaded object's type, so a tampered or foreign file is refused.

``GapModel.p_accept`` evaluates the fitted SVC and sigmoid in vectorized NumPy
(``GapModel.probability``, a ``bmpc.pedestrian.gap_probability.GapProbability``; a test checks it
against ``predict_proba``): a single call costs microseconds instead of ~0.7 ms, which is what lets
the predictor look at every gap that may start within its 5 s horizon at every step.
"""

from __future__ import annotations

import contextlib
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import skops.io as sio
from sklearn.calibration import CalibratedClassifierCV
from sklearn.metrics import accuracy_score, brier_score_loss, log_loss, roc_auc_score
from sklearn.model_selection import GridSearchCV, GroupKFold, GroupShuffleSplit
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from bmpc.errors import InputError
from bmpc.io import atomic_path
from bmpc.pedestrian.features import FEATURES
from bmpc.pedestrian.gap_probability import KERNELS, GapProbability, model_file_bytes, save_arrays

MODEL_FILE = "gap_acceptance.skops"
METRICS_FILE = "metrics.json"
ACCEPTANCE_FILE = "acceptance.png"

TRUSTED_TYPES: list[str] = [
    "sklearn.calibration.CalibratedClassifierCV",
    "sklearn.calibration._CalibratedClassifier",
    "sklearn.calibration._SigmoidCalibration",
    "sklearn.pipeline.Pipeline",
    "sklearn.preprocessing._data.StandardScaler",
    "sklearn.svm._classes.SVC",
    "sklearn.model_selection._split.StratifiedKFold",
    "numpy.ndarray",
    "numpy.dtype",
    "builtins.slice",
]

PARAM_GRID: list[dict[str, list[Any]]] = [
    {"estimator__svc__kernel": ["rbf"], "estimator__svc__C": [0.3, 1.0, 3.0], "estimator__svc__gamma": [0.05, 0.2, "scale"]},
    {"estimator__svc__kernel": ["linear"], "estimator__svc__C": [1.0]},
]


def _make_estimator(seed: int) -> CalibratedClassifierCV:
    pipe = Pipeline([("scale", StandardScaler()), ("svc", SVC(kernel="rbf", random_state=seed))])
    return CalibratedClassifierCV(pipe, method="sigmoid", ensemble=False, cv=5)


@dataclass
class GapModel:
    """A fitted gap-acceptance classifier with a fast, equivalent probability evaluator."""

    estimator: CalibratedClassifierCV

    def __post_init__(self) -> None:
        cal = self.estimator.calibrated_classifiers_[0]
        pipe: Pipeline = cal.estimator
        scaler: StandardScaler = pipe.named_steps["scale"]
        svc: SVC = pipe.named_steps["svc"]
        # SVC's positive class is classes_[1]; the decision function is positive for it.
        if list(svc.classes_) != [False, True] and list(svc.classes_) != [0, 1]:
            raise InputError("gap model: classes must be (rejected, accepted)")
        if svc.kernel not in KERNELS:
            raise InputError(f"gap model: kernel must be one of {KERNELS}, got {svc.kernel!r}")
        linear = svc.kernel == "linear"
        calibrator = cal.calibrators[0]
        self.probability = GapProbability(
            mean=np.asarray(scaler.mean_, dtype=float),
            scale=np.asarray(scaler.scale_, dtype=float),
            kernel=svc.kernel,
            support_vectors=np.zeros((0, len(scaler.mean_))) if linear else np.asarray(svc.support_vectors_, dtype=float),
            dual=np.zeros(0) if linear else np.asarray(svc.dual_coef_, dtype=float).ravel(),
            coef=np.asarray(svc.coef_, dtype=float).ravel() if linear else np.zeros(0),
            intercept=float(svc.intercept_[0]),
            gamma=float(svc._gamma),
            a=float(calibrator.a_),
            c=float(calibrator.b_),
        )

    def decision_function(self, features: np.ndarray) -> np.ndarray:
        return self.probability.decision_function(features)

    def p_accept(self, features: np.ndarray) -> np.ndarray:
        """P(gap accepted) for features of shape (n, 5) or (5,) in ``FEATURES`` order."""
        return self.probability.p_accept(features)


def _reliability(y: np.ndarray, p: np.ndarray, bins: int = 10) -> list[dict[str, float]]:
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    table = []
    for b in range(bins):
        m = idx == b
        table.append(
            {
                "bin_lo": float(edges[b]),
                "bin_hi": float(edges[b + 1]),
                "count": int(m.sum()),
                "mean_predicted": float(p[m].mean()) if m.any() else float("nan"),
                "observed_rate": float(y[m].mean()) if m.any() else float("nan"),
            }
        )
    return table


def score(y: np.ndarray, p: np.ndarray) -> dict[str, Any]:
    """Held-out accuracy, ROC AUC, Brier score, log loss and a 10-bin reliability table."""
    p = np.clip(p, 1e-12, 1 - 1e-12)
    both = len(np.unique(y)) == 2  # ROC AUC needs both outcomes
    return {
        "accuracy": float(accuracy_score(y, p >= 0.5)),
        "roc_auc": float(roc_auc_score(y, p)) if both else None,
        **({} if both else {"roc_auc_undefined": "the decisions scored have only one outcome"}),
        "brier": float(brier_score_loss(y, p)),
        "log_loss": float(log_loss(y, p, labels=[False, True])),
        "reliability": _reliability(y.astype(float), p),
    }


NO_GROUND_TRUTH = "no ground truth: the dataset has no p_true (real decisions); only the model is scored"


def group_column(decisions: pd.DataFrame) -> str:
    """The column cross-validation keeps together: ``group`` when the data has one (the subject of
    real data), else ``session`` (synthesized data)."""
    return "group" if "group" in decisions.columns else "session"


def acceptance_bins(
    decisions: pd.DataFrame, p_model: np.ndarray, width: float = 1.0, others: dict[str, np.ndarray] | None = None
) -> list[dict[str, float]]:
    """Acceptance against the gap: per ``width``-second gap bin the decisions, the observed share
    accepted with its 95 % Clopper-Pearson interval, the model's mean prediction, (synthesized data)
    the mean ``p_true`` and the mean of every array in ``others`` (as ``<name>_mean``); empty bins
    are left out."""
    from scipy.stats import beta

    gap = decisions["gap_s"].to_numpy(dtype=float)
    y = decisions["accepted"].to_numpy(dtype=bool)
    truth = decisions["p_true"].to_numpy(dtype=float) if "p_true" in decisions.columns else None
    edges = np.arange(0.0, np.floor(max(gap.max(), 0.0) / width) * width + 2 * width - 1e-9, width)
    idx = np.clip(np.digitize(gap, edges) - 1, 0, len(edges) - 2)
    out = []
    for b in range(len(edges) - 1):
        m = idx == b
        n, k = int(m.sum()), int(y[m].sum())
        if n == 0:
            continue
        lo = float(beta.ppf(0.025, k, n - k + 1)) if k > 0 else 0.0
        hi = float(beta.ppf(0.975, k + 1, n - k)) if k < n else 1.0
        row = {"gap_lo": float(edges[b]), "gap_hi": float(edges[b + 1]), "count": n, "accepted": k, "share": k / n, "share_lo": lo}
        row |= {"share_hi": hi, "model_mean": float(p_model[m].mean())}
        if truth is not None:
            row["p_true_mean"] = float(truth[m].mean())
        for name, values in (others or {}).items():
            row[f"{name}_mean"] = float(np.asarray(values)[m].mean())
        out.append(row)
    return out


MIN_SPREAD: dict[str, tuple[float, str]] = {  # below this SD a feature cannot be learned, only its noise
    "gap_s": (0.1, "s"),
    "wait_time_s": (0.1, "s"),
    "curb_distance_m": (0.05, "m"),
    "crosswalk_distance_m": (0.05, "m"),
    "speed_mps": (0.02, "m/s"),
}


def check_spread(decisions: pd.DataFrame) -> None:
    """Refuse training data in which a feature barely varies: its weight would be fitted to noise
    (bmpc's old synthesized curb distance, 0.50 +- 0.03 m, took either sign with the split seed and
    decided the model on real data that lies far outside that range)."""
    for name, (least, unit) in MIN_SPREAD.items():
        sd = float(np.std(decisions[name].to_numpy(dtype=float)))
        if sd < least:
            raise InputError(
                f"gap_decisions: feature {name!r} barely varies (SD {sd:.3g} {unit} < {least:g} {unit}): "
                "a model would learn its noise; synthesize data in which it varies (e.g. synth.traffic = 'study')"
            )


def splits(decisions: pd.DataFrame, seed: int = 0, test_size: float = 0.2) -> tuple[np.ndarray, np.ndarray, list]:
    """(train rows, held-out rows, the grouped 5 folds of the train rows as (fit, validate) rows):
    no group is in two of them."""
    groups = decisions[group_column(decisions)].to_numpy()
    n_groups = len(np.unique(groups))
    if n_groups < 10:
        raise InputError(f"gap_decisions: need decisions from at least 10 {group_column(decisions)}s, got {n_groups}")
    X = np.zeros((len(decisions), 1))
    train_idx, test_idx = next(GroupShuffleSplit(n_splits=1, test_size=test_size, random_state=seed).split(X, groups=groups))
    folds = [(train_idx[a], train_idx[b]) for a, b in GroupKFold(n_splits=5).split(X[train_idx], groups=groups[train_idx])]
    return train_idx, test_idx, folds


def train(decisions: pd.DataFrame, seed: int = 0, test_size: float = 0.2) -> tuple[GapModel, dict[str, Any]]:
    """Fit on all but a held-out share of the groups; return the model and the metrics dict.

    Synthesized data is also scored by its ground truth: ``metrics["ground_truth"]`` (``p_true``,
    which knows each person's offset: no model of the features can reach it) and
    ``metrics["behaviour"]`` (``p_features``, the behaviour given the five features alone: the
    model's target). Without them (real data) both are None and ``metrics["note"]`` says so."""
    X = decisions[list(FEATURES)].to_numpy(dtype=float)
    y = decisions["accepted"].to_numpy(dtype=bool)
    if len(np.unique(y)) < 2:
        raise InputError("gap_decisions: 'accepted' must contain both accepted and rejected gaps")
    check_spread(decisions)
    train_idx, test_idx, folds = splits(decisions, seed, test_size)
    local = {int(i): k for k, i in enumerate(train_idx)}  # GridSearchCV indexes the rows it is given
    cv = [(np.array([local[int(i)] for i in a]), np.array([local[int(i)] for i in b])) for a, b in folds]
    search = GridSearchCV(_make_estimator(seed), PARAM_GRID, scoring="neg_brier_score", cv=cv, n_jobs=1)
    search.fit(X[train_idx], y[train_idx])
    model = GapModel(search.best_estimator_)
    p_model = model.p_accept(X[test_idx])
    has_truth = "p_true" in decisions.columns
    best = {k.replace("estimator__svc__", ""): v for k, v in search.best_params_.items()}
    column = group_column(decisions)
    metrics = {
        "model": score(y[test_idx], p_model),
        "ground_truth": score(y[test_idx], decisions["p_true"].to_numpy(dtype=float)[test_idx]) if has_truth else None,
        "behaviour": score(y[test_idx], decisions["p_features"].to_numpy(dtype=float)[test_idx]) if "p_features" in decisions else None,
        "selected": {"kernel": best.get("kernel"), "C": best.get("C"), "gamma": best.get("gamma")},
        "n_train": len(train_idx),
        "n_test": len(test_idx),
        "n_test_sessions": len(np.unique(decisions["session"].to_numpy()[test_idx])),
        "group_column": column,
        "n_test_groups": len(np.unique(decisions[column].to_numpy()[test_idx])),
        "features": list(FEATURES),
        "acceptance": acceptance_bins(decisions.iloc[test_idx], p_model),
    }
    if not has_truth:
        metrics["note"] = NO_GROUND_TRUTH
    return model, metrics


def save_model(model: GapModel, path: Path) -> None:
    """The model as a skops file, and its probability's arrays beside it (``gap_probability.save_arrays``)."""
    with atomic_path(Path(path)) as tmp:
        sio.dump(model.estimator, tmp)
    with contextlib.suppress(InputError):  # the arrays are a cache (``bmpc.sim.runner.worker_model`` makes them again)
        save_arrays(model.probability, hashlib.sha256(Path(path).read_bytes()).hexdigest(), path)


def load_model(path: Path) -> GapModel:
    """Load a model saved by ``save_model``; anything else is an InputError naming the file."""
    return load_model_file(path)[0]


def load_model_file(path: Path) -> tuple[GapModel, bytes]:
    """``load_model`` and the file's bytes, read once (for its digest)."""
    data = model_file_bytes(path)
    return load_model_bytes(data, str(path)), data


def load_model_bytes(data: bytes, name: str = "model") -> GapModel:
    """Load a model from the bytes of a skops file, trusting only ``TRUSTED_TYPES``."""
    try:
        obj = sio.loads(data, trusted=TRUSTED_TYPES)
    except Exception as exc:  # skops raises many types for foreign or tampered files
        raise InputError(f"{name}: not a bmpc gap-acceptance model ({type(exc).__name__}: {exc})".splitlines()[0]) from None
    if not isinstance(obj, CalibratedClassifierCV) or not hasattr(obj, "calibrated_classifiers_"):
        raise InputError(f"{name}: not a fitted CalibratedClassifierCV")
    try:
        return GapModel(obj)
    except (AttributeError, KeyError, IndexError) as exc:
        raise InputError(f"{name}: not a bmpc gap-acceptance model ({exc})") from None
