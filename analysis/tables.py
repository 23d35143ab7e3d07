"""Tables III and IV and the verdicts on the claims of Section V, from the interaction frame."""

from __future__ import annotations

import numpy as np
import pandas as pd

from bmpc.analysis.definitions import (
    comparison_verdict,
    no_collision_verdict,
    short_gap_collision_verdict,
    slows_before_verdict,
)
from bmpc.controllers import CONTROLLERS

METRICS = ("t_int", "t_des", "t_des_window", "d_ped", "v_m", "a_m", "j_m")
UNITS = {"t_int": "s", "t_des": "s", "t_des_window": "s", "d_ped": "m", "v_m": "m/s", "a_m": "m/s^2", "j_m": "m/s^3"}
LABELS = {"t_des": "t_des from the shared origin", "t_des_window": "t_des from the window start"}
PAPER_IV = {  # Table IV of the paper: (B-MPC, baseline) per group; None where the paper says NA
    "no intent": {
        "t_int": (6.44, 3.38),
        "t_des": (8.74, 8.27),
        "t_des_window": (8.74, 8.27),
        "d_ped": (None, None),
        "v_m": (13.9, 14.8),
        "a_m": (-0.10, -0.04),
        "j_m": (0.04, 0.04),
    },
    "overall": {
        "t_int": (6.08, 4.01),
        "t_des": (9.47, 11.14),
        "t_des_window": (9.47, 11.14),
        "d_ped": (33.7, 20.1),
        "v_m": (13.3, 9.3),
        "a_m": (-0.51, -1.90),
        "j_m": (0.11, 0.18),
    },
}
PAPER_III = {
    "pedestrians": (500, 500),
    "AVs (passing the pedestrian)": (1434, 1401),
    "crossings (accepted gaps)": (411, 405),
    "without crossing intent": (89, 95),
}
N_BOOT = 2000


def bootstrap_ci(
    values: np.ndarray, rng: np.random.Generator, n_boot: int = N_BOOT, groups: np.ndarray | None = None
) -> tuple[float, float, float]:
    """Mean and 95 % percentile-bootstrap interval (nan when there are no values).

    ``groups`` (one label per value, e.g. the episode): resample whole groups (a cluster
    bootstrap), since the pedestrians of one episode share its traffic. With one value per group
    this is the plain bootstrap, draw for draw."""
    v = np.asarray(values, dtype=float)
    finite = np.isfinite(v)
    v = v[finite]
    if len(v) == 0:
        return (np.nan, np.nan, np.nan)
    codes = None
    if groups is not None:
        _, codes, counts = np.unique(np.asarray(groups)[finite], return_inverse=True, return_counts=True)
        if (counts == 1).all():
            codes = None
    if codes is None:
        means = v[rng.integers(0, len(v), size=(n_boot, len(v)))].mean(axis=1)
    else:
        sums, n = np.bincount(codes, weights=v), np.bincount(codes).astype(float)
        idx = rng.integers(0, len(sums), size=(n_boot, len(sums)))
        means = sums[idx].sum(axis=1) / n[idx].sum(axis=1)
    return float(v.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def table3(frame: pd.DataFrame, decisions: pd.DataFrame | None = None, t_min: float = 2.0, emergency: bool = False) -> pd.DataFrame:
    """Table III. Rows are per pedestrian; the episode's own counts (``EPISODE_FIELDS``) once per episode.
    With ``emergency`` (``safety.emergency_brake``) also the emergency layer's interventions."""
    rows = {}
    for c in CONTROLLERS:
        f = frame[frame["controller"] == c]
        e = f.drop_duplicates("index")  # one row per episode
        d = decisions[decisions["controller"] == c] if decisions is not None else pd.DataFrame({"gap": [], "accepted": []})
        rows[c] = {
            "episodes": len(e),
            "pedestrians": len(f),
            "AVs (passing the pedestrian)": int(f["avs_passing"].sum()),
            "AVs simulated": int(e["n_avs"].sum()),
            "crossings (accepted gaps)": int(f["crossed"].sum()),
            "without crossing intent": int((~f["intent"]).sum()),
            "collisions": int(f["collisions"].sum()),
            "close passes (within 1 m, above 3 m/s)": int(f["close_passes"].sum()),
            "fallbacks": int(e["fallbacks"].sum()),
            **(_emergency_rows(e) if emergency else {}),
            "AV-AV overlaps": int(e["av_overlaps"].sum()),
            "most active windows in one step": int(f["max_windows"].max()) if len(f) else 0,
            "most side combinations in one step": int(f["max_combinations"].max()) if len(f) else 0,
            "time-capped episodes": int(e["time_capped"].sum()),
            "gaps offered to deciding pedestrians": len(d),
            f"gaps offered shorter than t_min = {t_min:g} s": int((d["gap"] < t_min).sum()),
            "shortest gap offered [s]": round(float(d["gap"].min()), 2) if len(d) else np.nan,
            "shortest gap accepted [s]": round(float(d.loc[d["accepted"].astype(bool), "gap"].min()), 2) if d["accepted"].any() else np.nan,
        }
    out = pd.DataFrame(rows)
    out["paper B-MPC"] = [PAPER_III.get(k, (None, None))[0] for k in out.index]
    out["paper baseline"] = [PAPER_III.get(k, (None, None))[1] for k in out.index]
    return out


def _emergency_rows(episodes: pd.DataFrame) -> dict[str, float]:
    n = int(episodes["emergencies"].sum()) if "emergencies" in episodes else 0
    steps = int(episodes["control_steps"].sum()) if "control_steps" in episodes else 0
    return {"emergency brakes": n, "emergency brakes per 1,000 control steps": round(1000 * n / steps, 3) if steps else np.nan}


def paired(frame: pd.DataFrame, metric: str, mask: pd.Series | None = None) -> pd.DataFrame:
    """B-MPC and baseline values of ``metric`` side by side, one row per (episode index, pedestrian)."""
    f = frame if mask is None else frame[mask]
    keys = ["index", "ped"] if "ped" in f else ["index"]
    wide = f.pivot_table(index=keys, columns="controller", values=metric, aggfunc="first")
    return wide.reindex(columns=list(CONTROLLERS)).dropna()


def episodes_of(pairs: pd.DataFrame) -> np.ndarray:
    """The episode of each row of ``paired`` (the bootstrap resamples whole episodes)."""
    return pairs.index.get_level_values("index").to_numpy()


def table4(frame: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    groups = {"no intent": ~frame["intent"], "overall": pd.Series(True, index=frame.index)}
    for group, mask in groups.items():
        for m in METRICS:
            row = {"group": group, "metric": m, "unit": UNITS[m]}
            for c in CONTROLLERS:
                sel = frame[mask & (frame["controller"] == c)]
                row[f"{c}_mean"], row[f"{c}_lo"], row[f"{c}_hi"] = bootstrap_ci(sel[m].to_numpy(), rng, groups=sel["index"].to_numpy())
            pairs = paired(frame, m, mask)
            diff = (pairs["bmpc"] - pairs["baseline"]).to_numpy()
            row["diff_mean"], row["diff_lo"], row["diff_hi"] = bootstrap_ci(diff, rng, groups=episodes_of(pairs))
            row["pairs"] = len(pairs)
            row["paper_bmpc"], row["paper_baseline"] = PAPER_IV[group][m]
            rows.append(row)
    return pd.DataFrame(rows)


def slowing_before(frame: pd.DataFrame, rng: np.random.Generator) -> dict:
    """The slow-lead statistics of the B-MPC crossings (rule: ``definitions.RULES``)."""
    cross = frame[(frame["controller"] == "bmpc") & frame["crossed"]]
    lead = cross["slow_lead"].to_numpy(dtype=float)
    before = (np.isfinite(lead) & (lead < 0)).astype(float)
    share, lo, hi = bootstrap_ci(before, rng, groups=cross["index"].to_numpy())
    defined = lead[np.isfinite(lead)]
    median = float(np.median(defined)) if len(defined) else np.nan
    return {"n": len(lead), "share": share, "lo": lo, "hi": hi, "median": median, "n_slowing": len(defined)}


def claims(frame: pd.DataFrame, t4: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """The claims of Section V, each judged by the rule fixed in advance (``definitions.RULES``).

    Columns: claim, ours (text), verdict, and the numbers behind it (estimate, lo, hi)."""
    rng = np.random.default_rng(seed + 1)
    overall = t4[t4["group"] == "overall"].set_index("metric")
    rows = []
    bm = frame[frame["controller"] == "bmpc"]
    n_col = int(bm["collisions"].sum())
    rows.append(
        (
            "no_collisions",
            "B-MPC has no collisions",
            f"{n_col} in {bm['index'].nunique()} episodes ({len(bm)} pedestrians)",
            no_collision_verdict(n_col),
            n_col,
            np.nan,
            np.nan,
        )
    )
    for metric, sign, text in (
        ("d_ped", +1, "B-MPC keeps a larger minimum distance d_ped (crossings)"),
        ("t_des", -1, "B-MPC reaches the destination sooner (lower t_des, shared origin)"),
        ("v_m", +1, "B-MPC drives faster during the interaction (higher v_m)"),
        ("j_m", -1, "B-MPC is smoother (lower j_m)"),
        ("t_int", +1, "B-MPC interacts longer (higher t_int)"),
    ):
        r = overall.loc[metric]
        rows.append(
            (
                metric,
                text,
                f"paired diff {r['diff_mean']:+.3g} [{r['diff_lo']:+.3g}, {r['diff_hi']:+.3g}] {UNITS[metric]}",
                comparison_verdict(sign, r["diff_lo"], r["diff_hi"]),
                r["diff_mean"],
                r["diff_lo"],
                r["diff_hi"],
            )
        )
    abs_a = frame.assign(abs_a=frame["a_m"].abs())
    pairs = paired(abs_a, "abs_a")
    m, lo, hi = bootstrap_ci((pairs["bmpc"] - pairs["baseline"]).to_numpy(), rng, groups=episodes_of(pairs))
    rows.append(
        (
            "abs_a_m",
            "B-MPC needs less acceleration effort (smaller |a_m|)",
            f"paired diff of |a_m| {m:+.3g} [{lo:+.3g}, {hi:+.3g}] m/s^2",
            comparison_verdict(-1, lo, hi),
            m,
            lo,
            hi,
        )
    )
    base = frame[frame["controller"] == "baseline"]
    gaps = frame.loc[frame["crossed"], "accepted_gap"]
    median = float(gaps.median()) if len(gaps) else np.nan
    hits = base[base["collisions"] > 0]
    verdict = short_gap_collision_verdict(hits["accepted_gap"].to_numpy(), median)
    if len(hits) == 0:
        text = f"0 baseline collisions (median accepted gap {median:.2f} s)"
    else:
        text = f"{len(hits)} episodes with collisions, gaps {sorted(np.round(hits['accepted_gap'], 2).tolist())} vs median {median:.2f} s"
    rows.append(("baseline_short_gap_collisions", "Baseline collides at short gaps", text, verdict, float(len(hits)), np.nan, np.nan))
    sb = slowing_before(frame, rng)
    rows.append(
        (
            "slows_before_walk",
            "B-MPC slows before the pedestrian walks",
            f"{100 * sb['share']:.0f} % [{100 * sb['lo']:.0f}, {100 * sb['hi']:.0f}] of {sb['n']} crossings slow before the walk; "
            f"median lead {sb['median']:+.2f} s over the {sb['n_slowing']} that slow",
            slows_before_verdict(sb["lo"], sb["hi"], sb["median"]),
            sb["share"],
            sb["lo"],
            sb["hi"],
        )
    )
    return pd.DataFrame(rows, columns=["key", "claim", "ours", "verdict", "estimate", "lo", "hi"])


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
            "metric": [f"{LABELS.get(m, m)} [{u}]" for m, u in zip(t4["metric"], t4["unit"], strict=True)],
            "B-MPC": [ci(*r) for r in t4[["bmpc_mean", "bmpc_lo", "bmpc_hi"]].to_numpy()],
            "baseline": [ci(*r) for r in t4[["baseline_mean", "baseline_lo", "baseline_hi"]].to_numpy()],
            "B-MPC - baseline (paired)": [ci(*r) for r in t4[["diff_mean", "diff_lo", "diff_hi"]].to_numpy()],
            "paper B-MPC": [_fmt(v) for v in t4["paper_bmpc"]],
            "paper baseline": [_fmt(v) for v in t4["paper_baseline"]],
        }
    )
    return out
