"""``bmpc fit-behaviour``: the ground-truth behaviour's parameters by maximum likelihood.

The behaviour (``bmpc.pedestrian.behaviour``) accepts a gap g iff g > t_c with
t_c = mu(f) + u + sigma e, e ~ N(0, 1) drawn at every decision and u ~ N(0, tau^2) one offset per
person (the ``group`` column, e.g. the subject; without it the ``session``, which is one person in
synthesized data; without either every decision is its own person and tau, not identified, is
fixed at 0). The mean is linear in the Table I features,

    mu = b0 + b_curb max(curb, 0) + b_cw |x| - b_speed speed + b_wait wait,

the HCM form of the behaviour: b_curb = 1/S_p, b0 = (lane width + clear margin)/S_p + t_s,
b_speed the rolling gain, b_cw the crosswalk penalty, b_wait the linear wait term (impatience
would make it negative). The likelihood of one person's decisions integrates u out by
Gauss-Hermite quadrature; statsmodels' ``GenericLikelihoodModel`` maximises it and gives standard
errors from the numerical Hessian (sigma and tau are fitted on the log scale; their errors by the
delta method).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.special import log_ndtr
from statsmodels.base.model import GenericLikelihoodModel

from bmpc.config import Config
from bmpc.errors import InputError
from bmpc.pedestrian.features import FEATURES

NAMES = ("b0", "b_curb", "b_cw", "b_speed", "b_wait", "sigma", "tau")
QUADRATURE_POINTS = 24


def _design(decisions: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(gap, X) with X's columns 1, max(curb, 0), |x|, -speed, wait."""
    f = decisions[list(FEATURES)].to_numpy(dtype=float)
    gap, wait, curb, xdist, speed = f.T
    X = np.column_stack([np.ones(len(f)), np.maximum(curb, 0.0), np.abs(xdist), -speed, wait])
    return gap, X


class _CriticalGap(GenericLikelihoodModel):
    """Random-offset probit in seconds: P(accept | f, u) = Phi((g - x b - u) / sigma)."""

    def __init__(self, accepted: np.ndarray, gap: np.ndarray, X: np.ndarray, groups: np.ndarray, random_offset: bool) -> None:
        super().__init__(accepted.astype(float), X)
        self._gap, self._X, self._random = gap, X, random_offset
        self._groups = pd.factorize(groups)[0]
        self._n_groups = int(self._groups.max()) + 1
        nodes, weights = np.polynomial.hermite_e.hermegauss(QUADRATURE_POINTS)
        self._nodes, self._logw = nodes, np.log(weights / math.sqrt(2 * math.pi))
        self._sign = np.where(accepted, 1.0, -1.0)

    def loglike(self, params: np.ndarray) -> float:
        """params: the five b, log sigma and (with a random offset) log tau."""
        b, sigma = params[:5], math.exp(params[5])
        z0 = self._gap - self._X @ b
        if not self._random:
            return float(log_ndtr(self._sign * z0 / sigma).sum())
        tau = math.exp(params[6])
        # per decision and node: log Phi(sign (z0 - tau node) / sigma), summed per person
        ll = log_ndtr(self._sign[:, None] * (z0[:, None] - tau * self._nodes[None, :]) / sigma)
        per_group = np.zeros((self._n_groups, len(self._nodes)))
        np.add.at(per_group, self._groups, ll)
        a = per_group + self._logw[None, :]
        m = a.max(axis=1, keepdims=True)
        return float((m[:, 0] + np.log(np.exp(a - m).sum(axis=1))).sum())

    def nloglikeobs(self, params: np.ndarray) -> np.ndarray:  # statsmodels asks for it; only the sum is used
        return np.full(len(self._gap), -self.loglike(params) / len(self._gap))


@dataclass(frozen=True)
class Fit:
    estimates: dict[str, float]
    std_errors: dict[str, float]
    n_decisions: int
    n_groups: int
    log_likelihood: float
    random_offset: bool

    def fragment(self, cfg: Config) -> str:
        """A TOML fragment of the behaviour's keys, for ``--config``."""
        e = self.estimates
        if e["b_curb"] <= 1.0 / 3.0:
            raise InputError(
                f"fit-behaviour: the curb coefficient {e['b_curb']:.3f} s/m is below 1/3 (S_p = 1/b_curb must be at most 3 m/s)"
            )
        s_p = 1.0 / e["b_curb"]
        startup = e["b0"] - (cfg.road.lane_width + cfg.pedestrian.clear_margin) * e["b_curb"]
        keys = {
            "walk_speed_nominal": s_p,
            "startup_time": startup,
            "rolling_gain": e["b_speed"],
            "crosswalk_penalty": e["b_cw"],
            "wait_gain": e["b_wait"],
            "impatience": 0.0,
            "critical_gap_sd": e["sigma"],
            "person_sd": e["tau"],
        }
        lines = [
            f"# bmpc fit-behaviour: {self.n_decisions} decisions, {self.n_groups} people, log-likelihood {self.log_likelihood:.2f}",
            "[pedestrian]",
        ]
        lines += [f"{k} = {v:.6g}" for k, v in keys.items()]
        return "\n".join(lines) + "\n"


def fit_behaviour(decisions: pd.DataFrame) -> Fit:
    """Maximum-likelihood estimates of the behaviour's parameters on a decisions dataset."""
    missing = [c for c in (*FEATURES, "accepted") if c not in decisions.columns]
    if missing:
        raise InputError(f"gap_decisions: no column {missing[0]!r}")
    y = decisions["accepted"].to_numpy(dtype=bool)
    if y.all() or not y.any():
        raise InputError("gap_decisions: 'accepted' must contain both accepted and rejected gaps")
    if len(decisions) < 50:
        raise InputError(f"gap_decisions: need at least 50 decisions to fit the behaviour, got {len(decisions)}")
    gap, X = _design(decisions)
    column = "group" if "group" in decisions.columns else "session" if "session" in decisions.columns else None
    random_offset = column is not None  # one person per group (real data) or per session (synthesized)
    groups = decisions[column].to_numpy() if column is not None else np.arange(len(decisions))
    n_groups = len(pd.unique(groups))
    if random_offset and n_groups < 5:
        raise InputError(f"gap_decisions: need at least 5 groups (people) to fit their spread, got {n_groups}")
    model = _CriticalGap(y, gap, X, groups, random_offset)
    start = np.zeros(7 if random_offset else 6)
    start[:5] = np.linalg.lstsq(X, np.full(len(gap), np.median(gap)), rcond=None)[0]
    start[5] = math.log(max(float(np.std(gap)), 0.5))
    if random_offset:
        start[6] = math.log(0.5)
    model.exog_names[:] = list(NAMES[:5])
    with warnings.catch_warnings():  # statsmodels' degrees-of-freedom bookkeeping assumes one column per parameter
        warnings.simplefilter("ignore", UserWarning)
        result = model.fit(start_params=start, method="bfgs", maxiter=2000, disp=0)
    params = np.asarray(result.params, dtype=float)
    se = np.sqrt(np.clip(np.diag(np.asarray(result.cov_params(), dtype=float)), 0.0, None))
    if not np.all(np.isfinite(params)) or not np.all(np.isfinite(se)):
        raise InputError("fit-behaviour: the likelihood has no finite maximum on this dataset (are the features constant?)")
    est = dict(zip(NAMES[:5], params[:5], strict=True))
    err = dict(zip(NAMES[:5], se[:5], strict=True))
    est["sigma"], err["sigma"] = math.exp(params[5]), math.exp(params[5]) * se[5]
    est["tau"] = math.exp(params[6]) if random_offset else 0.0
    err["tau"] = est["tau"] * se[6] if random_offset else 0.0
    return Fit(
        {k: float(v) for k, v in est.items()},
        {k: float(v) for k, v in err.items()},
        len(decisions),
        n_groups,
        float(result.llf),
        random_offset,
    )
