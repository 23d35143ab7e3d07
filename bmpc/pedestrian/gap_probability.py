"""P(gap accepted) of a fitted gap model, in NumPy alone: what the predictor evaluates.

The gap model (``bmpc.pedestrian.gap_model``: scikit-learn's SVC with Platt scaling, saved with
skops) is fitted and loaded once; its fitted numbers (the scaler's mean and scale, the support
vectors and dual coefficients or the linear weights, the intercept, gamma, the sigmoid's a and b)
are all the predictor needs. ``GapProbability`` holds them as plain arrays, evaluates the SVC's
decision function and the sigmoid exactly as before (the same arithmetic: a test checks it
against ``predict_proba``), and travels to the simulation's workers as a dict of arrays
(``to_arrays`` / ``from_arrays``, types and shapes checked), so that a worker imports neither
scikit-learn nor skops. ``save_model`` also writes these arrays beside the model file
(``arrays_path``: ``<model>.arrays.npz``, with the sha256 of the model file they were taken from),
so that a simulation's client need not load the skops file (and import scikit-learn, about 3 s)
either: ``cached_arrays`` returns them only for the very file they came from.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from bmpc.errors import InputError


def model_file_bytes(path: Path) -> bytes:
    """The bytes of a gap model file; a missing one is an InputError that says how to make it."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: model not found; run `bmpc train-ped` first")
    return path.read_bytes()


KERNELS = ("rbf", "linear")


class Acceptance(Protocol):
    """What the predictor asks of a gap model."""

    def p_accept(self, features: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class GapProbability:
    """A fitted SVC with Platt scaling as arrays (``kernel`` "rbf" or "linear")."""

    mean: np.ndarray  # (5,) the scaler's
    scale: np.ndarray  # (5,)
    kernel: str
    support_vectors: np.ndarray  # (n_sv, 5) (rbf; empty for linear)
    dual: np.ndarray  # (n_sv,)
    coef: np.ndarray  # (5,) (linear; empty for rbf)
    intercept: float
    gamma: float
    a: float  # sigmoid: p = 1 / (1 + exp(a d + c))
    c: float
    sv_sq: np.ndarray = field(init=False, repr=False)  # squared norm of each support vector

    def __post_init__(self) -> None:
        object.__setattr__(self, "sv_sq", np.einsum("ij,ij->i", self.support_vectors, self.support_vectors))  # frozen: set once

    def decision_function(self, features: np.ndarray) -> np.ndarray:
        z = (np.atleast_2d(features) - self.mean) / self.scale
        if self.kernel == "linear":
            return z @ self.coef + self.intercept
        sv = self.support_vectors
        d2 = self.sv_sq[None, :] - 2.0 * z @ sv.T + np.einsum("ij,ij->i", z, z)[:, None]
        return np.exp(-self.gamma * np.maximum(d2, 0.0)) @ self.dual + self.intercept

    def p_accept(self, features: np.ndarray) -> np.ndarray:
        """P(gap accepted) for features of shape (n, 5) or (5,) in ``FEATURES`` order."""
        return 1.0 / (1.0 + np.exp(self.a * self.decision_function(features) + self.c))

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays (strings and floats as 0-d arrays), for ``from_arrays``."""
        out = {k: np.asarray(getattr(self, k)) for k in ARRAY_FIELDS}
        out["kernel"] = np.asarray(self.kernel)
        return out

    @classmethod
    def from_arrays(cls, data: dict[str, np.ndarray], name: str = "gap model") -> GapProbability:
        """The inverse of ``to_arrays``; anything else is an InputError naming ``name``."""
        missing = [k for k in (*ARRAY_FIELDS, "kernel") if k not in data]
        if missing:
            raise InputError(f"{name}: missing {', '.join(missing)}")
        kernel = str(np.asarray(data["kernel"]))
        if kernel not in KERNELS:
            raise InputError(f"{name}: kernel must be one of {KERNELS}, got {kernel!r}")
        f = {k: np.asarray(data[k], dtype=float) for k in ARRAY_FIELDS}
        n_feat = f["mean"].shape
        sv = f["support_vectors"].reshape(-1, n_feat[0]) if f["support_vectors"].size else np.zeros((0, n_feat[0]))
        if f["scale"].shape != n_feat or len(sv) != f["dual"].size or (kernel == "linear" and f["coef"].shape != n_feat):
            raise InputError(f"{name}: inconsistent shapes")
        if not all(np.isfinite(v).all() for v in f.values()):
            raise InputError(f"{name}: NaN or infinite values")
        scalars = {k: float(f[k]) for k in ("intercept", "gamma", "a", "c")}
        return cls(f["mean"], f["scale"], kernel, sv, f["dual"].ravel(), f["coef"].ravel(), **scalars)


ARRAY_FIELDS = ("mean", "scale", "support_vectors", "dual", "coef", "intercept", "gamma", "a", "c")


DIGEST_FIELD = "model_sha256"  # in the arrays file: the sha256 of the model file's bytes


def arrays_path(model_path: Path) -> Path:
    """Where ``save_arrays`` keeps a model file's arrays: ``<model file>.arrays.npz`` beside it."""
    model_path = Path(model_path)
    return model_path.with_name(model_path.name + ".arrays.npz")


def save_arrays(probability: GapProbability, model_sha256: str, model_path: Path) -> None:
    """``probability.to_arrays()`` and the model file's sha256, as a plain npz beside the model file
    (written whole or not at all)."""
    from bmpc.io import write_bytes_atomic

    buffer = io.BytesIO()
    np.savez(buffer, **probability.to_arrays(), **{DIGEST_FIELD: np.asarray(model_sha256)})
    write_bytes_atomic(arrays_path(model_path), buffer.getvalue())


def cached_arrays(model_path: Path, model_sha256: str) -> dict[str, np.ndarray] | None:
    """The arrays ``save_arrays`` kept for the model file whose bytes have ``model_sha256``, checked by
    ``GapProbability.from_arrays``; None if there are none, they are of another file, or they do not
    read (the caller then loads the model file itself)."""
    path = arrays_path(model_path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
        if str(data.pop(DIGEST_FIELD, "")) != model_sha256:
            return None
        GapProbability.from_arrays(data, str(path))
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, InputError):  # not an npz, cut short, bad arrays: not a cache
        return None
    return data
