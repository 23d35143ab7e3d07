"""Check the hybrid predictor against the ground truth, beside a plain constant-velocity filter.

For every step of every held-out session, with seeded measurement noise on the observed positions,
at horizons of 1, 3 and 5 s: coverage (the true position lies in a retained mode's rectangle),
the rectangles' extents along x and y, and the position error of the most probable retained mode.
Errors are averaged per pedestrian first; the paired difference (hybrid - constant velocity) gets a
95 % t-interval over pedestrians, overall and for those who wait and then cross.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from bmpc.config import Config
from bmpc.errors import InputError
from bmpc.pedestrian.gap_probability import Acceptance
from bmpc.pedestrian.predictor import ConstantVelocityPredictor, Predictor
from bmpc.pedestrian.states import State

HORIZONS_S = (1.0, 3.0, 5.0)


def _inside(rect: np.ndarray, p: np.ndarray) -> bool:
    return bool(rect[0] <= p[0] <= rect[1] and rect[2] <= p[1] <= rect[3])


def evaluate_sessions(cfg: Config, model: Acceptance, traj: pd.DataFrame, rng: np.random.Generator) -> tuple[pd.DataFrame, list[float]]:
    """Per (session, horizon, predictor) sums; also the wall time of every hybrid ``update`` [s]."""
    if cfg.horizon_s + 1e-9 < max(HORIZONS_S):
        raise InputError(
            f"horizon_steps = {cfg.horizon_steps} gives a {cfg.horizon_s:g} s horizon; eval-ped judges the predictor at "
            f"{', '.join(f'{h:g}' for h in HORIZONS_S)} s, so it needs horizon_steps >= {round(max(HORIZONS_S) / cfg.dt)}"
        )
    ks = [round(h / cfg.dt) - 1 for h in HORIZONS_S]
    records, call_times = [], []
    for session, g in traj.groupby("session", sort=True):
        true = g[["x", "y"]].to_numpy()
        states = g["state"].to_numpy()
        obs = true + rng.normal(0.0, cfg.predictor.measurement_sd, size=true.shape)
        hybrid, cv = Predictor(cfg, model), ConstantVelocityPredictor(cfg)
        acc = {(h, name): np.zeros(5) for h in HORIZONS_S for name in ("hybrid", "cv")}
        av_id, av_x, av_v, ts = g["av_id"].to_numpy(), g["av_x"].to_numpy(), g["av_v"].to_numpy(), g["t"].to_numpy()
        for i in range(len(g)):
            t0 = time.perf_counter()
            pred = hybrid.update(ts[i], obs[i], np.asarray(av_id[i]), np.asarray(av_x[i], dtype=float), np.asarray(av_v[i], dtype=float))
            call_times.append(time.perf_counter() - t0)
            cv_mean, cv_rects = cv.update(obs[i])
            kept, best = pred.retained(cfg.predictor), pred.most_probable()
            for h, k in zip(HORIZONS_S, ks, strict=True):
                j = i + k + 1
                if j >= len(g):
                    continue
                p = true[j]
                cover = any(_inside(m.rects[k], p) for m in kept)
                dx = np.mean([m.rects[k, 1] - m.rects[k, 0] for m in kept])
                dy = np.mean([m.rects[k, 3] - m.rects[k, 2] for m in kept])
                acc[(h, "hybrid")] += (1, cover, dx, dy, np.hypot(*(best.mean[k] - p)))
                r = cv_rects[k]
                acc[(h, "cv")] += (1, _inside(r, p), r[1] - r[0], r[3] - r[2], np.hypot(*(cv_mean[k] - p)))
        waited = np.nonzero(states == State.WAIT)[0]
        wait_then_cross = bool(len(waited) and (states[waited[0] :] == State.CROSS).any())
        for (h, name), (n, cover, dx, dy, err) in acc.items():
            records.append(
                {
                    "session": session,
                    "horizon_s": h,
                    "predictor": name,
                    "n": n,
                    "covered": cover,
                    "dx": dx,
                    "dy": dy,
                    "err": err,
                    "wait_then_cross": wait_then_cross,
                }
            )
    return pd.DataFrame.from_records(records), call_times


def _paired_ci(diff: np.ndarray) -> tuple[float, float, float]:
    m = float(diff.mean())
    half = 1.96 * float(diff.std(ddof=1)) / np.sqrt(len(diff)) if len(diff) > 1 else float("inf")
    return m, m - half, m + half


def summarize(per: pd.DataFrame) -> pd.DataFrame:
    """One row per horizon: coverage, extents and errors of both predictors, paired differences."""
    per = per[per["n"] > 0]
    rows = []
    for h, g in per.groupby("horizon_s"):
        wide = g.pivot(index="session", columns="predictor", values=["n", "covered", "dx", "dy", "err"])
        wtc = g.groupby("session")["wait_then_cross"].first()
        row: dict[str, float] = {"horizon_s": h}
        for name in ("hybrid", "cv"):
            n = wide["n"][name].sum()
            row[f"coverage_{name}"] = wide["covered"][name].sum() / n
            row[f"rect_dx_{name}_m"] = wide["dx"][name].sum() / n
            row[f"rect_dy_{name}_m"] = wide["dy"][name].sum() / n
            row[f"error_{name}_m"] = (wide["err"][name] / wide["n"][name]).mean()
        diff = (wide["err"]["hybrid"] / wide["n"]["hybrid"] - wide["err"]["cv"] / wide["n"]["cv"]).to_numpy()
        row["diff_mean_m"], row["diff_lo_m"], row["diff_hi_m"] = _paired_ci(diff)
        d_wtc = diff[wtc.reindex(wide.index).to_numpy(dtype=bool)]
        row["n_wait_then_cross"] = len(d_wtc)
        row["diff_wtc_mean_m"], row["diff_wtc_lo_m"], row["diff_wtc_hi_m"] = _paired_ci(d_wtc)
        row["pedestrians"] = len(wide)
        rows.append(row)
    return pd.DataFrame(rows)
