"""The authors' VR gap-acceptance study as published figures, and a decisions dataset beside them.

bmpc never holds the study's rows (its workbook carries no licence); these are the figures of
``shared/reference/vr-gap-study.md``, measured at decision time (the gap's start) on its 2,645
gaps. ``compare`` puts any dataset in the ``gap_decisions`` schema beside them: acceptance per gap
bin and the quantiles of every feature per outcome. The study's crosswalk distance is 2-D (from
the pedestrian to the crosswalk, the curb offset included); bmpc's feature is the distance along
the road, so a dataset's 2-D distance is ``hypot(crosswalk_distance_m, max(curb_distance_m, 0))``
here, the inverse of the importer's conversion.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

GAP_BINS: tuple[tuple[float, float, int, int], ...] = (  # lower, upper [s], accepted, offered
    (1, 2, 24, 403),
    (2, 3, 153, 1436),
    (3, 4, 99, 279),
    (4, 5, 155, 375),
    (5, 6, 37, 80),
    (6, np.inf, 72, 72),
)
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
FEATURE_QUANTILES: dict[str, dict[str, tuple[float, ...]]] = {  # at the gap's start
    "gap_s": {"accepted": (2.07, 2.91, 3.94, 4.97, 7.98), "rejected": (1.84, 2.25, 2.91, 2.98, 4.96)},
    "wait_time_s": {"accepted": (0, 0, 1.5, 8.8, 36.9), "rejected": (0, 0, 2.3, 15.6, 69.0)},
    "curb_distance_m": {"accepted": (-0.03, 0.37, 0.66, 0.99, 1.67), "rejected": (0.33, 0.67, 1.06, 1.59, 3.69)},
    "crosswalk_2d_m": {"accepted": (0.23, 0.56, 0.86, 1.41, 4.60), "rejected": (0.44, 0.83, 1.25, 5.33, 10.37)},
    "speed_mps": {"accepted": (0.01, 0.06, 0.29, 1.12, 2.48), "rejected": (0.00, 0.01, 0.05, 0.94, 2.19)},
}
ACCEPTED_SHARE = 540 / 2645
MIN_BIN = 80  # bins with fewer decisions are shown, not judged
BIN_TOLERANCE = 0.05  # acceptance within 5 points of the study's
MEDIAN_TOLERANCE = 0.25  # medians within 25 %


def crosswalk_2d(decisions: pd.DataFrame) -> np.ndarray:
    """The study's 2-D crosswalk distance of bmpc's features [m]."""
    return np.hypot(decisions["crosswalk_distance_m"].to_numpy(float), np.maximum(decisions["curb_distance_m"].to_numpy(float), 0.0))


def along_road(distance_2d: np.ndarray, curb: np.ndarray) -> np.ndarray:
    """bmpc's along-road crosswalk distance from the study's 2-D one [m] (the importer's conversion)."""
    return np.sqrt(np.maximum(np.asarray(distance_2d, float) ** 2 - np.maximum(np.asarray(curb, float), 0.0) ** 2, 0.0))


def gap_table(decisions: pd.DataFrame) -> pd.DataFrame:
    """Per study gap bin: the dataset's decisions and acceptance beside the study's, and whether
    the bin (>= ``MIN_BIN`` study decisions) is within ``BIN_TOLERANCE``."""
    gap, y = decisions["gap_s"].to_numpy(float), decisions["accepted"].to_numpy(bool)
    rows = []
    for lo, hi, k, n in GAP_BINS:
        m = (gap >= lo) & (gap < hi)
        share = float(y[m].mean()) if m.any() else float("nan")
        judged = n >= MIN_BIN
        rows.append(
            {
                "gap": f"{lo:g}-{hi:g} s" if np.isfinite(hi) else f">= {lo:g} s",
                "study_offered": n,
                "study_share": k / n,
                "offered": int(m.sum()),
                "share": share,
                "difference": share - k / n,
                "within": bool(abs(share - k / n) <= BIN_TOLERANCE) if judged else None,
            }
        )
    return pd.DataFrame(rows)


def quantile_table(decisions: pd.DataFrame) -> pd.DataFrame:
    """Per feature and outcome: the study's quantiles and the dataset's, and whether the median is
    within ``MEDIAN_TOLERANCE`` of the study's (an absolute 0.05 for medians below 0.2)."""
    values = {name: decisions[name].to_numpy(float) for name in ("gap_s", "wait_time_s", "curb_distance_m", "speed_mps")}
    values["crosswalk_2d_m"] = crosswalk_2d(decisions)
    y = decisions["accepted"].to_numpy(bool)
    rows = []
    for name, study in FEATURE_QUANTILES.items():
        for outcome, mask in (("accepted", y), ("rejected", ~y)):
            ours = np.quantile(values[name][mask], QUANTILES) if mask.any() else np.full(len(QUANTILES), np.nan)
            ref = study[outcome][2]
            tol = max(MEDIAN_TOLERANCE * abs(ref), 0.05 if abs(ref) < 0.2 else 0.0)
            rows.append(
                {
                    "feature": name,
                    "outcome": outcome,
                    "study": " / ".join(f"{v:g}" for v in study[outcome]),
                    "dataset": " / ".join(f"{v:.2f}" for v in ours),
                    "study_median": ref,
                    "median": float(ours[2]),
                    "within": bool(abs(ours[2] - ref) <= tol),
                }
            )
    return pd.DataFrame(rows)
