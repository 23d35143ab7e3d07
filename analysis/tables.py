"""Tables III and IV and the verdicts on the claims of Section V, from the interaction frame."""

from __future__ import annotations

import numpy as np
import pandas as pd

METRICS = ("t_int", "t_des", "d_ped", "v_m", "a_m", "j_m")
UNITS = {"t_int": "s", "t_des": "s", "d_ped": "m", "v_m": "m/s", "a_m": "m/s^2", "j_m": "m/s^3"}
PAPER_IV = {  # Table IV of the paper: (B-MPC, baseline) per group; None where the paper says NA
    "no intent": {
        "t_int": (6.44, 3.38),
        "t_des": (8.74, 8.27),
        "d_ped": (None, None),
        "v_m": (13.9, 14.8),
        "a_m": (-0.10, -0.04),
        "j_m": (0.04, 0.04),
    },
    "overall": {
        "t_int": (6.08, 4.01),
        "t_des": (9.47, 11.14),
        "d_ped": (33.7, 20.1),
        "v_m": (13.3, 9.3),
        "a_m": (-0.51, -1.90),
        "j_m": (0.11, 0.18),
    },
}
PAPER_III = {"pedestrians": (500, 500), "AVs": (1434, 1401), "crossings (accepted gaps)": (411, 405), "without crossing intent": (89, 95)}
CONTROLLERS = ("bmpc", "baseline")
N_BOOT = 2000


def bootstrap_ci(values: np.ndarray, rng: np.random.Generator, n_boot: int = N_BOOT) -> tuple[float, float, float]:
    """Mean and 95 % percentile-bootstrap interval (nan when there are no values)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return (np.nan, np.nan, np.nan)
    means = v[rng.integers(0, len(v), size=(n_boot, len(v)))].mean(axis=1)
    return float(v.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def table3(frame: pd.DataFrame) -> pd.DataFrame:
    rows = {}
    for c in CONTROLLERS:
        f = frame[frame["controller"] == c]
        rows[c] = {
            "pedestrians": len(f),
            "AVs": int(f["n_avs"].sum()),
            "crossings (accepted gaps)": int(f["crossed"].sum()),
            "without crossing intent": int((~f["intent"]).sum()),
            "collisions": int(f["collisions"].sum()),
            "fallbacks": int(f["fallbacks"].sum()),
            "time-capped episodes": int(f["time_capped"].sum()),
        }
    out = pd.DataFrame(rows)
    out["paper B-MPC"] = [PAPER_III.get(k, (None, None))[0] for k in out.index]
    out["paper baseline"] = [PAPER_III.get(k, (None, None))[1] for k in out.index]
    return out


def paired(frame: pd.DataFrame, metric: str, mask: pd.Series | None = None) -> pd.DataFrame:
    """B-MPC and baseline values of ``metric`` side by side, one row per episode index."""
    f = frame if mask is None else frame[mask]
    wide = f.pivot_table(index="index", columns="controller", values=metric, aggfunc="first")
    return wide.reindex(columns=list(CONTROLLERS)).dropna()


def table4(frame: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    groups = {"no intent": ~frame["intent"], "overall": pd.Series(True, index=frame.index)}
    for group, mask in groups.items():
        for m in METRICS:
            row = {"group": group, "metric": m, "unit": UNITS[m]}
            for c in CONTROLLERS:
                vals = frame.loc[mask & (frame["controller"] == c), m].to_numpy()
                row[f"{c}_mean"], row[f"{c}_lo"], row[f"{c}_hi"] = bootstrap_ci(vals, rng)
            pairs = paired(frame, m, mask)
            row["diff_mean"], row["diff_lo"], row["diff_hi"] = bootstrap_ci((pairs["bmpc"] - pairs["baseline"]).to_numpy(), rng)
            row["pairs"] = len(pairs)
            row["paper_bmpc"], row["paper_baseline"] = PAPER_IV[group][m]
            rows.append(row)
    return pd.DataFrame(rows)


def _verdict(sign: int, lo: float, hi: float) -> str:
    if not np.isfinite(lo) or not np.isfinite(hi):
        return "inconclusive"
    if lo <= 0 <= hi:
        return "inconclusive"
    return "reproduced" if (lo > 0) == (sign > 0) else "contradicted"


def claims(frame: pd.DataFrame, t4: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """The claims of Section V, each judged by the rule fixed in advance (see report.md)."""
    rng = np.random.default_rng(seed + 1)
    overall = t4[t4["group"] == "overall"].set_index("metric")
    rows = []
    bm = frame[frame["controller"] == "bmpc"]
    n_col = int(bm["collisions"].sum())
    rows.append(("B-MPC has no collisions", f"{n_col} collisions in {len(bm)} episodes", "reproduced" if n_col == 0 else "contradicted"))
    for metric, sign, text in (
        ("d_ped", +1, "B-MPC keeps a larger minimum distance d_ped"),
        ("t_des", -1, "B-MPC reaches the destination sooner (lower t_des)"),
        ("v_m", +1, "B-MPC drives faster during the interaction (higher v_m)"),
        ("j_m", -1, "B-MPC is smoother (lower j_m)"),
        ("t_int", +1, "B-MPC interacts longer (higher t_int)"),
    ):
        r = overall.loc[metric]
        rows.append(
            (
                text,
                f"paired diff {r['diff_mean']:+.3g} [{r['diff_lo']:+.3g}, {r['diff_hi']:+.3g}] {UNITS[metric]}",
                _verdict(sign, r["diff_lo"], r["diff_hi"]),
            )
        )
    abs_a = frame.assign(abs_a=frame["a_m"].abs())
    pairs = paired(abs_a, "abs_a")
    m, lo, hi = bootstrap_ci((pairs["bmpc"] - pairs["baseline"]).to_numpy(), rng)
    rows.append(
        (
            "B-MPC needs less acceleration effort (smaller |a_m|)",
            f"paired diff of |a_m| {m:+.3g} [{lo:+.3g}, {hi:+.3g}] m/s^2",
            _verdict(-1, lo, hi),
        )
    )
    base = frame[frame["controller"] == "baseline"]
    gaps = frame.loc[frame["crossed"], "accepted_gap"]
    median = float(gaps.median()) if len(gaps) else np.nan
    hits = base[base["collisions"] > 0]
    if len(hits) == 0:
        rows.append(("Baseline collides at short gaps", f"0 baseline collisions (median accepted gap {median:.2f} s)", "contradicted"))
    else:
        short = bool((hits["accepted_gap"] < median).all())
        rows.append(
            (
                "Baseline collides at short gaps",
                f"{len(hits)} episodes with collisions, gaps {sorted(np.round(hits['accepted_gap'], 2))} vs median {median:.2f} s",
                "reproduced" if short else "contradicted",
            )
        )
    cross = bm[bm["crossed"]]
    lead = cross["first_slow"] - cross["walk_start"]
    lead = lead[np.isfinite(lead) & (cross["first_slow"] >= cross["walk_start"] - 5.0) & (cross["first_slow"] <= cross["t_end"])]
    m, lo, hi = bootstrap_ci(lead.to_numpy(), rng)
    rows.append(
        (
            "B-MPC slows before the pedestrian walks",
            f"mean (first a < -0.5 m/s^2) - walk start = {m:+.2f} [{lo:+.2f}, {hi:+.2f}] s over {len(lead)} crossings",
            _verdict(-1, lo, hi),
        )
    )
    return pd.DataFrame(rows, columns=["claim", "ours", "verdict"])


def _fmt(v, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "NA"
    if isinstance(v, (float, np.floating)) and float(v).is_integer() and abs(v) < 1e9:
        return str(int(v))
    return f"{v:.{digits}g}" if isinstance(v, (float, np.floating)) else str(v)


def to_markdown(df: pd.DataFrame, index: bool = True) -> str:
    cols = ([df.index.name or ""] if index else []) + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for idx, row in df.iterrows():
        cells = ([str(idx)] if index else []) + [_fmt(v) for v in row.tolist()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table4_display(t4: pd.DataFrame) -> pd.DataFrame:
    """Table IV as strings: mean [95 % CI] per controller, the paired difference, the paper."""

    def ci(m, lo, hi):
        return "NA" if not np.isfinite(m) else f"{m:.3g} [{lo:.3g}, {hi:.3g}]"

    out = pd.DataFrame(
        {
            "group": t4["group"],
            "metric": t4["metric"] + " [" + t4["unit"] + "]",
            "B-MPC": [ci(*r) for r in t4[["bmpc_mean", "bmpc_lo", "bmpc_hi"]].to_numpy()],
            "baseline": [ci(*r) for r in t4[["baseline_mean", "baseline_lo", "baseline_hi"]].to_numpy()],
            "B-MPC - baseline (paired)": [ci(*r) for r in t4[["diff_mean", "diff_lo", "diff_hi"]].to_numpy()],
            "paper B-MPC": [_fmt(v) for v in t4["paper_bmpc"]],
            "paper baseline": [_fmt(v) for v in t4["paper_baseline"]],
        }
    )
    return out
