"""The scenario table (``bmpc scenarios``): one row per run and controller, read from the recordings.

Definitions (every AV and every pedestrian of the run; the worst over them is reported):

- *collision*, *impact speed*: the AV's speed at the first contact of footprints (``collision`` event);
- *min distance*: the least footprint-to-body distance [m] (0 on contact);
- *min TTC*: over the steps where the pedestrian's body is within the AV's lateral band
  (|y - lane centre| <= W/2 + half the body) and ahead of the AV's front, the gap along x over the
  AV's speed [s];
- *PET* (post-encroachment time): at the pedestrian's conflict x (their mean x while in the AV's
  band), the time from one leaving the conflict to the other reaching it — the pedestrian leaving the
  band to the AV's front reaching their x, or the AV's rear leaving their x to the pedestrian
  entering the band — whichever order happened [s] (0 when they overlapped);
- *peak deceleration*, *peak jerk*: the largest -a and |jerk| of any AV;
- *time lost*: per AV, its arrival at the destination minus the arrival of the same AV driving the
  free road at the test speed; the largest [s];
- *close passes*: ``bmpc.analysis.definitions.close_pass_steps`` (within 1 m, above 3 m/s, on the road);
- *observable from* (defined once, here): the first time a pedestrian is both visible to an AV
  (``observed_t``, the first observation) and off the sidewalk path (more than
  ``predictor.cross_offset`` from it, in their frame) or in the decision zone;
- *crossing seen*: the first time the predictor estimates the pedestrian is crossing (state Cross:
  from then on their present course, ``Mode.on_course``, leads across the road), and whether ideal
  braking from then stops short (*stops short from seen*);
- *ideal braking*: the AV's state at that moment, braking at the hard jerk bound down to the hard
  deceleration bound (the B-MPC's fallback) until it stops, against the pedestrian's true track. It
  *stops short* when it halts with its front before the pedestrian's conflict x (less half their
  body); otherwise its *impact speed* is its speed at the first contact (0 if none).

- *moving from*: the first time, once observable, that the pedestrian moves toward the road
  (their true lateral speed toward it above ``MOVING_VY``) or is on it;
- *emergencies*: interventions of the emergency layer (``safety.emergency_brake``).

Three verdicts per run:

- *strict* (``pass``; ``criterion = "ideal-braking"``): for every AV and pedestrian, no collision
  where ideal braking from the moment they are observable stops short, and elsewhere any impact at
  most ``impact_margin_mps`` above ideal braking's impact speed;
- *from moving* (``pass_moving``): the same with ideal braking from the moment the pedestrian
  starts moving toward the road (a driver is not asked to stop for someone standing still);
- *Euro NCAP-style* (``pass_ncap``): the scoring of the AEB pedestrian tests, avoidance required
  up to 40 km/h, above it an impact speed below 40 km/h (the protocol rewards the reduction; its
  own geometry is that of the ``ncap-*`` rows, the ``-strict`` rows keep the harder one).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from bmpc.analysis.definitions import close_pass_steps
from bmpc.analysis.tables import to_markdown
from bmpc.config import Config, from_dict
from bmpc.errors import InputError
from bmpc.frame import Frame
from bmpc.pedestrian.states import State
from bmpc.record import Recording, read, recording_path
from bmpc.scenario.spec import INDEX_FILE, LIBRARY_COPY, Run, load_library, runs
from bmpc.vehicle import AV, footprints_overlap, stepwise_distance


def load_index(out_dir: Path) -> dict:
    path = Path(out_dir) / INDEX_FILE
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{out_dir}: not a scenario folder (no {INDEX_FILE}; run `bmpc scenarios --out {out_dir}`)") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None


def run_index(out_dir: Path, name: str) -> int:
    """The recording index of run ``name`` (NAME@SPEED, or NAME when it has a single speed)."""
    rows = load_index(out_dir)["runs"]
    hits = [r for r in rows if r["name"] == name] or [r for r in rows if r["scenario"] == name]
    if len(hits) == 1:
        return int(hits[0]["index"])
    if hits:
        raise InputError(f"--scenario {name!r} has several speeds; choose one of {', '.join(r['name'] for r in hits)}")
    known = ", ".join(dict.fromkeys(r["scenario"] for r in rows))
    raise InputError(f"--scenario {name!r}: not in {out_dir} (scenarios there: {known})")


def scenario_runs(out_dir: Path) -> tuple[Config, list[Run], dict]:
    """The runs a scenario folder holds (from its copy of the library)."""
    index = load_index(out_dir)
    cfg = from_dict(index["config"])
    every = {r.index: r for r in runs(load_library(cfg, Path(out_dir) / LIBRARY_COPY))}
    return cfg, [every[r["index"]] for r in index["runs"]], index


def observable_from(cfg: Config, rec: Recording, ped: int) -> float:
    info = rec.peds.set_index("ped").loc[ped]
    seen = float(info.get("observed_t", info["arrival_t"]))
    if not np.isfinite(seen):
        return np.nan
    fr = Frame.of(cfg, str(info["side"]), int(info["direction"]))
    track = rec.pedestrian[rec.pedestrian["ped"] == ped]
    lx, ly = fr.x(track["x"].to_numpy()), fr.y(track["y"].to_numpy())
    road = cfg.road
    off_path = np.abs(ly - road.sidewalk_y) > cfg.predictor.cross_offset
    in_zone = (lx >= road.decision_zone_start) & (lx <= road.decision_zone_end)
    t = track["t"].to_numpy()
    hit = t[(off_path | in_zone) & (t >= seen - 1e-9)]
    return float(hit[0]) if len(hit) else np.nan


MOVING_VY = 0.3  # [m/s] toward the road: the pedestrian is moving to cross
NCAP_AVOID_KMH = 40.0  # Euro NCAP: avoidance required up to this test speed, an impact below it above


def moving_from(cfg: Config, rec: Recording, ped: int) -> float:
    """The first time, once observable, that pedestrian ``ped`` moves toward the road (true lateral
    speed in their frame above ``MOVING_VY``) or is on it (NaN: never)."""
    seen = observable_from(cfg, rec, ped)
    if not np.isfinite(seen):
        return np.nan
    info = rec.peds.set_index("ped").loc[ped]
    fr = Frame.of(cfg, str(info["side"]), int(info["direction"]))
    track = rec.pedestrian[rec.pedestrian["ped"] == ped]
    t, ly = track["t"].to_numpy(), fr.y(track["y"].to_numpy())
    vy = np.gradient(ly, t) if len(t) > 1 else np.zeros_like(ly)
    hit = t[((vy > MOVING_VY) | (ly > cfg.road.near_curb_y)) & (t >= seen - 1e-9)]
    return float(hit[0]) if len(hit) else np.nan


def in_band(cfg: Config, y: np.ndarray) -> np.ndarray:
    return np.abs(np.asarray(y) - cfg.road.lane_center_y) <= cfg.vehicle.width / 2 + cfg.pedestrian.body_size / 2


def ideal_braking(cfg: Config, x0: float, v0: float, a0: float, t0: float, track: pd.DataFrame) -> tuple[float, float]:
    """(stop x of the centre, impact speed or 0) of hard braking from (x0, v0, a0) at t0 against
    the pedestrian's ``track`` (t, x, y)."""
    veh, dt = cfg.vehicle, cfg.dt
    av, accel = AV(0, x0, v0, a0), a0
    by_t = track.set_index(np.round(track["t"].to_numpy(), 6))
    t = t0
    while av.v > 1e-9:
        accel = max(veh.a_min_hard, accel + veh.j_min_hard * dt, -av.v / dt)
        av.step(dt, accel)
        t = round(t + dt, 6)
        if t in by_t.index:
            px, py = by_t.loc[t, ["x", "y"]]
            if footprints_overlap(cfg, av.x, px, py):
                return av.x, av.v
    return av.x, 0.0


def pair_metrics(cfg: Config, rec: Recording, av_id: int, ped: int) -> dict:
    half_l, half_b = cfg.vehicle.length / 2, cfg.pedestrian.body_size / 2
    track = rec.pedestrian[rec.pedestrian["ped"] == ped][["t", "x", "y"]]
    steps = rec.avs[rec.avs["av"] == av_id].merge(track, on="t", suffixes=("", "_p"))
    t, ax, v = steps["t"].to_numpy(), steps["x"].to_numpy(), steps["v"].to_numpy()
    px, py = steps["x_p"].to_numpy(), steps["y"].to_numpy()
    dist = stepwise_distance(cfg, np.full(len(t), av_id), t, ax, px, py)  # over each step, not at its end only
    band = in_band(cfg, py)
    ahead = (ax - half_l) - (px + half_b)
    ttc = np.where(band & (ahead > 0) & (v > 1e-3), ahead / np.maximum(v, 1e-3), np.inf)
    out = {
        "min_distance": float(dist.min()) if len(dist) else np.nan,
        "min_ttc": float(ttc.min()) if len(ttc) and np.isfinite(ttc.min()) else np.nan,
        "close_pass": bool(close_pass_steps(cfg, dist, v, py).any()),
        "pet": np.nan,
        "conflict_x": np.nan,
    }
    pb = in_band(cfg, track["y"].to_numpy())
    if pb.any():
        tp = track["t"].to_numpy()[pb]
        xc = float(track["x"].to_numpy()[pb].mean())
        out["conflict_x"] = xc
        reach = t[ax - half_l <= xc + half_b]
        leave = t[ax + half_l < xc - half_b]
        if len(reach):
            ped_first = tp[0] < reach[0]
            pet = reach[0] - tp[-1] if ped_first else tp[0] - (leave[0] if len(leave) else np.inf)
            out["pet"] = float(max(pet, 0.0))
    return out


def crossing_seen(rec: Recording, ped: int) -> float:
    """The first time the predictor estimates that pedestrian ``ped`` is crossing (NaN: never)."""
    track = rec.pedestrian[rec.pedestrian["ped"] == ped]
    hit = track.loc[track["est_state"] == int(State.CROSS), "t"]
    return float(hit.iloc[0]) if len(hit) else np.nan


def ideal_from(cfg: Config, rec: Recording, av_id: int, ped: int, t0: float) -> tuple[bool, float]:
    """Ideal braking of AV ``av_id`` from time ``t0``: (stops short of the pedestrian's conflict x,
    impact speed or 0). A pedestrian never in the AV's band: (True, 0); an AV not on the road at
    ``t0`` (or ``t0`` NaN): (False, NaN), nothing could be done."""
    mine = rec.avs[rec.avs["av"] == av_id]
    track = rec.pedestrian[rec.pedestrian["ped"] == ped][["t", "x", "y"]]
    pb = in_band(cfg, track["y"].to_numpy())
    if not pb.any():
        return True, 0.0
    at = mine[mine["t"] <= t0 + 1e-9] if np.isfinite(t0) else mine.iloc[:0]
    if at.empty or not np.isclose(at["t"].iloc[-1], t0):
        return False, np.nan
    row = at.iloc[-1]
    a_prev = float(at["a"].iloc[-2]) if len(at) > 1 else 0.0
    xc = float(track["x"].to_numpy()[pb].mean())
    x_stop, v_ideal = ideal_braking(cfg, float(row["x"]), float(row["v"]), a_prev, float(row["t"]), track)
    return bool(x_stop - cfg.vehicle.length / 2 > xc + cfg.pedestrian.body_size / 2 and v_ideal == 0.0), v_ideal


def judge(cfg: Config, rec: Recording, run: Run, av_id: int, ped: int, impact: float) -> dict:
    """Ideal braking from the moment the pedestrian is observable, and the verdict for this pair;
    also ideal braking from the moment the AVs see the crossing (``crossing_seen``)."""
    t_obs = observable_from(cfg, rec, ped)
    short, v_ideal = ideal_from(cfg, rec, av_id, ped, t_obs)
    t_seen = crossing_seen(rec, ped)
    short_seen = ideal_from(cfg, rec, av_id, ped, t_seen)[0] if np.isfinite(t_seen) else False
    t_move = moving_from(cfg, rec, ped)
    short_move, v_move = ideal_from(cfg, rec, av_id, ped, t_move) if np.isfinite(t_move) else (False, np.nan)
    # no collision, or not observable (not moving) while this AV drove: nothing to answer for
    margin = run.scenario.impact_margin_mps
    free = not np.isfinite(impact) or np.isnan(v_ideal)
    ok = free or ((not short) and impact <= v_ideal + margin)
    ok_move = not np.isfinite(impact) or np.isnan(v_move) or ((not short_move) and impact <= v_move + margin)
    return {
        "observable_t": t_obs,
        "ideal_stops_short": short,
        "ideal_impact": v_ideal,
        "crossing_seen_t": t_seen,
        "stops_short_from_seen": short_seen,
        "moving_t": t_move,
        "stops_short_from_moving": short_move,
        "ok": ok,
        "ok_moving": ok_move,
    }


def scenario_row(cfg: Config, rec: Recording, run: Run) -> dict:
    meta, avs, ev = rec.meta, rec.avs, rec.events
    collisions = ev[ev["kind"] == "collision"] if len(ev) else ev
    row = {
        "run": run.name,
        "scenario": run.scenario.name,
        "speed_kmh": run.speed_kmh,
        "controller": meta["controller"],
        "collision": bool(len(collisions)),
        "impact_speed": float(collisions["value"].max()) if len(collisions) else np.nan,
    }
    pairs, verdicts = [], []
    for av_id in avs["av"].unique():
        for ped in rec.peds["ped"]:
            hit = collisions[(collisions["av"] == av_id) & (collisions["ped"] == ped)] if len(collisions) else collisions
            impact = float(hit["value"].iloc[0]) if len(hit) else np.nan
            pairs.append(pair_metrics(cfg, rec, int(av_id), int(ped)))
            verdicts.append(judge(cfg, rec, run, int(av_id), int(ped), impact))
    p = pd.DataFrame(pairs)
    j = pd.DataFrame(verdicts)
    free = []
    for _, g in avs.groupby("av"):
        arrival = float(g["arrival_t"].iloc[0])
        x0 = float(g["x"].iloc[0])
        free.append(arrival - (x0 - cfg.vehicle.length / 2 - cfg.road.destination_x) / run.speed if np.isfinite(arrival) else np.nan)
    row.update(
        {
            "min_distance": float(p["min_distance"].min()),
            "min_ttc": float(p["min_ttc"].min()) if p["min_ttc"].notna().any() else np.nan,
            "pet": float(p["pet"].min()) if p["pet"].notna().any() else np.nan,
            "peak_decel": float(max(-avs["a"].min(), 0.0)),
            "peak_jerk": float(np.abs(avs["jerk"]).max()),
            "time_lost": float(np.nanmax(free)) if np.isfinite(free).any() else np.nan,
            "fallbacks": int((ev["kind"] == "fallback").sum()) if len(ev) else 0,
            "emergencies": int((ev["kind"] == "emergency").sum()) if len(ev) else 0,
            "close_passes": int(p["close_pass"].sum()),
            "observable_t": float(j["observable_t"].min()),
            "ideal_stops_short": bool(j["ideal_stops_short"].all()),
            "ideal_impact": float(j["ideal_impact"].max()) if j["ideal_impact"].notna().any() else np.nan,
            "crossing_seen_t": float(j["crossing_seen_t"].min()) if j["crossing_seen_t"].notna().any() else np.nan,
            "stops_short_from_seen": bool(j["stops_short_from_seen"].any()),
            "moving_t": float(j["moving_t"].min()) if j["moving_t"].notna().any() else np.nan,
            "stops_short_from_moving": bool(j["stops_short_from_moving"].any()),
            "pass": bool(j["ok"].all()),
            "pass_moving": bool(j["ok_moving"].all()),
            "pass_ncap": bool(not len(collisions) or (run.speed_kmh > NCAP_AVOID_KMH and row["impact_speed"] * 3.6 < NCAP_AVOID_KMH)),
            "time_capped": bool(meta["time_capped"]),
        }
    )
    return row


def scenario_table(out_dir: Path) -> pd.DataFrame:
    """Every row of a scenario folder, in library order, B-MPC first."""
    cfg_base, runs_, index = scenario_runs(out_dir)
    rows = []
    for run in runs_:
        for c in index["controllers"]:
            rec = read(recording_path(out_dir, c, run.index))
            rows.append(scenario_row(run.scenario.config(cfg_base, run.speed_kmh), rec, run))
    return pd.DataFrame(rows)


DISPLAY = {
    "run": "run",
    "controller": "controller",
    "verdict": "strict",
    "verdict_moving": "from moving",
    "verdict_ncap": "NCAP-style",
    "impact": "collision (impact m/s)",
    "min_distance": "min dist [m]",
    "min_ttc": "min TTC [s]",
    "pet": "PET [s]",
    "peak_decel": "peak decel [m/s²]",
    "peak_jerk": "peak |jerk| [m/s³]",
    "time_lost": "time lost [s]",
    "fallbacks": "fallbacks",
    "emergencies": "emergency brakes",
    "close_passes": "close passes",
    "ideal": "ideal braking",
}


def display(table: pd.DataFrame) -> pd.DataFrame:
    t = table.copy()
    for col, key in (("verdict", "pass"), ("verdict_moving", "pass_moving"), ("verdict_ncap", "pass_ncap")):
        t[col] = np.where(t[key], "pass", "FAIL")
    t["impact"] = [f"yes ({v:.1f})" if c else "no" for c, v in zip(t["collision"], t["impact_speed"], strict=True)]
    t["ideal"] = [
        "stops short" if s else f"hits at {v:.1f} m/s" if v > 0 else "misses"
        for s, v in zip(t["ideal_stops_short"], t["ideal_impact"], strict=True)
    ]
    for c in ("min_distance", "min_ttc", "pet", "peak_decel", "peak_jerk", "time_lost"):
        t[c] = t[c].round(2)
    return t[list(DISPLAY)].rename(columns=DISPLAY)


def summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per controller: runs, passes (each verdict), collisions, close passes, fallbacks, emergency brakes."""
    g = table.groupby("controller", sort=False)
    return pd.DataFrame(
        {
            "runs": g.size(),
            "pass": g["pass"].sum(),
            "pass from moving": g["pass_moving"].sum(),
            "pass NCAP-style": g["pass_ncap"].sum(),
            "collisions": g["collision"].sum(),
            "close passes": g["close_passes"].sum(),
            "fallbacks": g["fallbacks"].sum(),
            "emergency brakes": g["emergencies"].sum(),
            "mean time lost [s]": g["time_lost"].mean().round(2),
        }
    )


def write_tables(out_dir: Path) -> pd.DataFrame:
    from bmpc.io import write_bytes_atomic

    table = scenario_table(out_dir)
    write_bytes_atomic(Path(out_dir) / "scenarios.csv", table.to_csv(index=False).encode())
    definitions = __doc__.split("\n\n", 1)[1]
    text = f"# Scenarios\n\n{to_markdown(summary(table))}\n\n{to_markdown(display(table), index=False)}\n\n{definitions}"
    write_bytes_atomic(Path(out_dir) / "scenarios.md", text.encode())
    return table
