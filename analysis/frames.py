"""Recordings into pandas: one row per AV step, one row per interaction (``interactions``).

Everything is computed from the .rrd files alone, read with Rerun's own reader
(``bmpc.record.read``); nothing comes from side files of the simulator.

Definitions (applied identically to both controllers; also written into report.md):

- *interacting AV*: for a pedestrian who crossed, the AV whose gap they accepted, i.e. the
  nearest AV that had not yet passed them when they started walking; for a pedestrian who did not
  cross (no intent, or an episode that hit the time cap), the AV that came nearest to them while
  they were in the decision zone.
- *interaction* [t_start, t_end]: for a crossing, t_start is the walk start (for B-MPC: the first
  time the interacting AV predicted the walk, if earlier), and t_end the first time the pedestrian
  has left the AV's lane or the AV has passed them (its rear beyond their x); without a crossing,
  from the pedestrian's entry into the decision zone to their exit from it or the AV passing them.
  t_int = t_end - t_start.
- t_des: from t_start to the interacting AV's arrival at the destination.
- d_ped: the minimum footprint-to-footprint distance over the interaction (0 on contact).
- v_m, a_m, j_m: means over the interaction of the interacting AV's speed, acceleration and
  absolute jerk.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from bmpc.config import Config, from_dict
from bmpc.errors import InputError
from bmpc.record import Recording, read
from bmpc.sim.runner import RECORDINGS


@dataclass
class RunFrames:
    config: Config
    config_hash: str
    interactions: pd.DataFrame  # one row per (controller, index)
    av_steps: pd.DataFrame  # one row per AV step: controller, index, av, t, x, v, a, jerk, ...
    skipped: list[str]


def find_recordings(run_dir: Path) -> list[Path]:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: folder not found")
    files = sorted((run_dir / RECORDINGS).rglob("*.rrd")) if (run_dir / RECORDINGS).is_dir() else sorted(run_dir.rglob("*.rrd"))
    if not files:
        raise InputError(f"{run_dir}: no recordings (*.rrd) found; run `bmpc simulate --out {run_dir}` first")
    return files


def _footprint_distance(cfg: Config, av_x: np.ndarray, ped_x: np.ndarray, ped_y: np.ndarray) -> np.ndarray:
    veh, half_b = cfg.vehicle, cfg.pedestrian.body_size / 2
    dx = np.maximum(np.abs(av_x - ped_x) - (veh.length / 2 + half_b), 0.0)
    dy = np.maximum(np.abs(ped_y - cfg.road.lane_center_y) - (veh.width / 2 + half_b), 0.0)
    return np.hypot(dx, dy)


def interaction(cfg: Config, rec: Recording) -> dict:
    """The interaction row of one recording (see the module docstring)."""
    meta, ped, avs, ev = rec.meta, rec.pedestrian, rec.avs, rec.events
    road, half_l, half_b = cfg.road, cfg.vehicle.length / 2, cfg.pedestrian.body_size / 2
    t, px, py = ped["t"].to_numpy(), ped["x"].to_numpy(), ped["y"].to_numpy()
    walk_start = float(meta.get("walk_start", np.nan))
    crossed = bool(np.isfinite(walk_start))
    in_zone = (px >= road.decision_zone_start) & (px <= road.decision_zone_end) & (py < road.near_curb_y)
    row = {
        "controller": meta["controller"],
        "index": int(meta["index"]),
        "intent": bool(meta["intent"]),
        "crossed": crossed,
        "accepted_gap": float(meta.get("accepted_gap", np.nan)),
        "walk_start": walk_start,
        "n_avs": int(meta["n_avs"]),
        "time_capped": bool(meta["time_capped"]),
        "collisions": int((ev["kind"] == "collision").sum()) if len(ev) else 0,
        "fallbacks": int((ev["kind"] == "fallback").sum()) if len(ev) else 0,
    }
    if avs.empty:
        return row
    ped_at = pd.Series(np.arange(len(t)), index=np.round(t, 6))
    steps = avs.assign(k=ped_at.reindex(np.round(avs["t"].to_numpy(), 6)).to_numpy())
    steps = steps[np.isfinite(steps["k"])]
    k = steps["k"].to_numpy(dtype=int)
    steps = steps.assign(dist=_footprint_distance(cfg, steps["x"].to_numpy(), px[k], py[k]), passed=steps["x"].to_numpy() + half_l < px[k])
    if crossed:
        at_walk = steps[np.isclose(steps["t"], walk_start) & ~steps["passed"]]
        av = int(at_walk.loc[at_walk["x"].idxmin(), "av"]) if len(at_walk) else int(steps.loc[steps["dist"].idxmin(), "av"])
        t_start = walk_start
        if meta["controller"] == "bmpc" and len(ev):
            pred = ev[(ev["kind"] == "walk_predicted") & (ev["av"] == av)]
            if len(pred):
                t_start = min(t_start, float(pred["t"].min()))
        left = t[(t > walk_start) & (py - half_b > road.lane_y[1])]
        end_ped = float(left[0]) if len(left) else float(t[-1])
    else:
        zone_steps = steps[in_zone[steps["k"].to_numpy(dtype=int)]]
        pool = zone_steps if len(zone_steps) else steps
        av = int(pool.loc[pool["dist"].idxmin(), "av"])
        entered = t[in_zone]
        t_start = float(entered[0]) if len(entered) else float(t[0])
        exited = t[(t > t_start) & (px > road.decision_zone_end)]
        end_ped = float(exited[0]) if len(exited) else float(t[-1])
    mine = steps[steps["av"] == av]
    passed_at = mine.loc[mine["passed"].to_numpy() & (mine["t"].to_numpy() >= t_start), "t"]
    t_end = min(end_ped, float(passed_at.iloc[0]) if len(passed_at) else np.inf)
    t_end = max(t_end, t_start)
    window = mine[(mine["t"] >= t_start - 1e-9) & (mine["t"] <= t_end + 1e-9)]
    if window.empty:  # the AV was not on the road in that window: take its nearest step
        window = mine.iloc[[int(np.argmin(np.abs(mine["t"].to_numpy() - t_start)))]]
    arrival = float(mine["arrival_t"].iloc[0])
    a = mine["a"].to_numpy()
    slow = mine["t"].to_numpy()[a < -0.5]
    row.update(
        {
            "av": av,
            "t_start": t_start,
            "t_end": t_end,
            "t_int": t_end - t_start,
            "t_des": arrival - t_start if np.isfinite(arrival) else np.nan,
            "d_ped": float(window["dist"].min()),
            "v_m": float(window["v"].mean()),
            "a_m": float(window["a"].mean()),
            "j_m": float(np.abs(window["jerk"]).mean()),
            "first_slow": float(slow[0]) if len(slow) else np.nan,
            "solve_ms_mean": float(mine["solve_time_s"].mean() * 1e3),
        }
    )
    return row


def load_run(run_dir: Path, config_hash: str | None = None, progress: Callable[[int, int], None] | None = None) -> RunFrames:
    """Read every recording of a run; bad files are skipped with a warning naming them."""
    files = find_recordings(run_dir)
    recs, skipped = [], []
    for i, path in enumerate(files):
        try:
            recs.append(read(path))
        except InputError as exc:
            warnings.warn(f"skipping {exc}", stacklevel=2)
            skipped.append(str(path))
        if progress:
            progress(i + 1, len(files))
    if not recs:
        raise InputError(f"{run_dir}: none of the {len(files)} recordings could be read")
    hashes = pd.Series([r.meta["config_hash"] for r in recs]).value_counts()
    if config_hash is None and len(hashes) > 1:
        listing = ", ".join(f"{h} ({n} recordings)" for h, n in hashes.items())
        raise InputError(f"{run_dir}: recordings from different configurations are mixed: {listing}; choose one with --config-hash")
    chosen = config_hash if config_hash is not None else hashes.index[0]
    if chosen not in hashes.index:
        raise InputError(f"--config-hash {chosen}: no recording in {run_dir} has it (found {', '.join(hashes.index)})")
    recs = [r for r in recs if r.meta["config_hash"] == chosen]
    cfg = from_dict(json.loads(recs[0].meta["config"]))
    rows = [interaction(cfg, r) for r in recs]
    av_steps = pd.concat([r.avs.assign(controller=r.meta["controller"], index=int(r.meta["index"])) for r in recs], ignore_index=True)
    frame = pd.DataFrame(rows).sort_values(["controller", "index"], ignore_index=True)
    return RunFrames(cfg, chosen, frame, av_steps, skipped)
