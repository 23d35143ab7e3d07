"""Every definition of the report on small hand-built recordings, with the answers worked out by hand.

Frame: AVs drive toward -x on the lane y in [-3.5, 0] (centre -1.75); footprint 4.5 x 1.8 m, body
0.5 m, so an AV has passed a pedestrian at x_p when x + 2.25 < x_p, and the footprint distance is
hypot(max(|x - x_p| - 2.5, 0), max(|y_p + 1.75| - 1.15, 0)). The decision zone is x in [-3, 1].
Time steps of 1 s keep the arithmetic small (the definitions do not assume dt).
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bmpc.analysis.definitions import (
    close_pass_steps,
    comparison_verdict,
    interaction,
    no_collision_verdict,
    short_gap_collision_verdict,
    slows_before_verdict,
)
from bmpc.analysis.tables import claims, table3, table4
from bmpc.config import Config
from bmpc.record import Recording

T = np.arange(11.0)


def _avs(rows: dict[int, dict]) -> pd.DataFrame:
    parts = []
    for av, cols in rows.items():
        n = len(cols["x"])
        t = cols.get("t", T[:n])
        parts.append(
            pd.DataFrame(
                {
                    "av": av,
                    "t": t,
                    "x": cols["x"],
                    "v": cols.get("v", np.full(n, 10.0)),
                    "a": cols.get("a", np.zeros(n)),
                    "jerk": cols.get("jerk", np.zeros(n)),
                    "solve_time_s": np.full(n, 1e-3),
                    "windows": np.zeros(n, dtype=int),
                    "combinations": np.zeros(n, dtype=int),
                    "arrival_t": np.full(n, cols["arrival"]),
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


PED_KEYS = ("intent", "accepted_gap", "walk_start", "exit_t")


def _rec(controller: str, meta: dict, ped_x, ped_y, avs: pd.DataFrame, events: list[tuple]) -> Recording:
    """A one-pedestrian recording; ``meta`` holds the episode's and pedestrian 0's facts."""
    ped = pd.DataFrame({"ped": 0, "t": T, "x": np.asarray(ped_x, float), "y": np.asarray(ped_y, float)})
    columns = ["kind", "t", "av", "value"]
    ev = pd.DataFrame(events, columns=columns) if events else pd.DataFrame(columns=columns)
    ev["ped"] = 0
    info = {"ped": 0, "side": "near", "direction": 1, "arrival_t": 0.0, "accepted_gap": np.nan, "walk_start": np.nan}
    info |= {k: v for k, v in meta.items() if k in PED_KEYS}
    episode = {"controller": controller, "index": 0, "time_capped": False} | {k: v for k, v in meta.items() if k not in PED_KEYS}
    return Recording(Path("hand-built.rrd"), episode, ped, avs, ev, pd.DataFrame([info]))


def mirrored(rec: Recording, side: str, direction: int) -> Recording:
    """The pedestrian's track mirrored to another origin (``bmpc.frame``); the AVs unchanged."""
    from bmpc.config import Config
    from bmpc.frame import Frame

    fr = Frame.of(Config(), side, direction)
    ped = rec.pedestrian.assign(x=fr.x(rec.pedestrian["x"].to_numpy()), y=fr.y(rec.pedestrian["y"].to_numpy()))
    return Recording(rec.path, rec.meta, ped, rec.avs, rec.events, rec.peds.assign(side=side, direction=direction))


def crossing(controller: str) -> Recording:
    """Approach to x = -1, wait, walk at t = 6 (1 m/s across), off the lane (y - 0.25 > 0) at t = 10.

    AV 0 (x = 30 - 10 t) passes the pedestrian at t = 4 (-7.75 < -1); AV 1 (x = 100 - 10 t) is the
    nearest not yet passed at the walk start: the interacting AV; it never passes by t = 10. AV 2
    was past the pedestrian from its first step. The B-MPC AV 1 predicted the walk at t = 4."""
    px = [-5, -4, -3, -2, -1, -1, -1, -1, -1, -1, -1]
    py = [-4, -4, -4, -4, -4, -4, -4, -3, -2, -1, 0.5]
    avs = _avs(
        {
            0: {"x": 30 - 10 * T, "arrival": 15.0},
            1: {
                "x": 100 - 10 * T,
                "v": [10, 10, 10, 10, 10, 9, 8, 8, 9, 10, 10],
                "a": [0, 0, 0, 0, -1, -1, -0.6, 0, 0, 0, 0],
                "jerk": [0, 0, 0, 0, -10, 0, 4, 6, 0, 0, 0],
                "arrival": 22.0,
            },
            2: {"x": -50 - 10 * T, "arrival": 7.0},
        }
    )
    events = [("walk_predicted", 4.0, 1, 0.6), ("walk_predicted", 1.0, 0, 0.5), ("collision", 10.0, 1, 10.0)]
    meta = {"intent": True, "walk_start": 6.0, "accepted_gap": 3.5, "n_avs": 3, "exit_t": 10.0}
    return _rec(controller, meta, px, py, avs, events if controller == "bmpc" else events[2:])


def no_intent(controller: str) -> Recording:
    """Walks x = -5 + t on the sidewalk (y = -4): in the zone t = 2..6, out of it at t = 7.
    AV 0 (x = 60 - 6 t) comes nearest at t = 6; the B-MPC AV predicted a walk at t = 1."""
    avs = _avs({0: {"x": 60 - 6 * T, "v": np.full(11, 6.0), "arrival": 30.0}})
    events = [("walk_predicted", 1.0, 0, 0.4)] if controller == "bmpc" else []
    meta = {"intent": False, "n_avs": 1, "exit_t": 10.0}
    return _rec(controller, meta, -5 + T, np.full(11, -4.0), avs, events)


def test_crossing_bmpc(cfg):
    row = interaction(cfg, crossing("bmpc"))
    assert row["av"] == 1  # AV 0 had passed at the walk start
    assert row["origin"] == 6.0 and row["t_start"] == 4.0 and row["t_end"] == 10.0  # predicted at 4, off the lane at 10
    assert row["t_int"] == pytest.approx(6.0)
    assert row["t_des"] == pytest.approx(22.0 - 6.0)  # from the shared origin, the walk start
    assert row["t_des_window"] == pytest.approx(22.0 - 4.0)
    assert row["v_m"] == pytest.approx((10 + 9 + 8 + 8 + 9 + 10 + 10) / 7)  # t = 4..10
    assert row["a_m"] == pytest.approx((-1 - 1 - 0.6) / 7)
    assert row["j_m"] == pytest.approx((10 + 0 + 4 + 6) / 7)
    # t = 10: AV at 0, pedestrian at (-1, 0.5): dx = 1 - 2.5 < 0, dy = 2.25 - 1.15 = 1.1
    assert row["d_ped"] == pytest.approx(1.1)
    assert row["slow_lead"] == pytest.approx(4.0 - 6.0)  # first a < -0.5 within [1, 7]
    assert row["avs_passing"] == 1 and row["n_avs"] == 3  # AV 0 only: AV 2 was past from the start
    assert row["collisions"] == 1


def test_crossing_baseline_starts_at_the_walk(cfg):
    row = interaction(cfg, crossing("baseline"))
    assert row["av"] == 1 and row["t_start"] == 6.0 and row["t_int"] == pytest.approx(4.0)
    assert row["t_des"] == pytest.approx(16.0) and row["t_des_window"] == pytest.approx(16.0)
    assert row["a_m"] == pytest.approx(-0.6 / 5)  # t = 6..10


def test_no_intent(cfg):
    bm, base = interaction(cfg, no_intent("bmpc")), interaction(cfg, no_intent("baseline"))
    assert bm["av"] == base["av"] == 0
    assert base["origin"] == 2.0 and base["t_start"] == 2.0 and base["t_end"] == 7.0 and base["t_int"] == 5.0
    assert bm["origin"] == 2.0 and bm["t_start"] == 1.0 and bm["t_int"] == 6.0  # its predicted walk came first
    assert bm["t_des"] == base["t_des"] == pytest.approx(28.0) and bm["t_des_window"] == pytest.approx(29.0)
    assert np.isnan(bm["d_ped"]) and np.isnan(bm["slow_lead"])  # no crossing: NA
    assert bm["v_m"] == pytest.approx(6.0)
    assert bm["avs_passing"] == 1  # AV 0 at 60 - 6 t passes the pedestrian (x = -5 + t) at t = 10: 0 + 2.25 < 5
    early = no_intent("bmpc")
    early.peds.loc[0, "exit_t"] = 9.0  # the pedestrian left the scene before the AV passed: not counted
    assert interaction(cfg, early)["avs_passing"] == 0


@pytest.mark.parametrize("side,direction", [("near", 1), ("near", -1), ("far", 1), ("far", -1)])
def test_the_decision_zone_is_mirrored_with_the_pedestrian(cfg, side, direction):
    """The no-intent walk from every origin: in the zone t = 2..6 of their own walk, out at t = 7."""
    row = interaction(cfg, mirrored(no_intent("baseline"), side, direction))
    assert row["side"] == side and row["direction"] == direction
    assert row["origin"] == 2.0 and row["t_end"] == 7.0 and row["t_int"] == 5.0


def test_a_far_side_crossing_is_measured_in_the_world(cfg):
    """From the far sidewalk (y mirrored: the walk ends at y = -0.5, inside the AV lane): the window
    runs to the end, and d_ped at t = 10 is dy = |-0.5 + 1.75| - 1.15 = 0.1 (near side: 1.1)."""
    row = interaction(cfg, mirrored(crossing("baseline"), "far", 1))
    assert row["av"] == 1 and row["t_start"] == 6.0 and row["t_end"] == 10.0
    assert row["d_ped"] == pytest.approx(0.1)


def test_verdict_rules():
    assert comparison_verdict(+1, 0.2, 0.5) == "reproduced"
    assert comparison_verdict(+1, -0.5, -0.2) == "contradicted"
    assert comparison_verdict(-1, -0.5, -0.2) == "reproduced"
    assert comparison_verdict(+1, -0.1, 0.3) == "inconclusive"
    assert no_collision_verdict(0) == "reproduced" and no_collision_verdict(2) == "contradicted"
    assert short_gap_collision_verdict(np.array([1.2, 1.5]), 4.0) == "reproduced"
    assert short_gap_collision_verdict(np.array([1.2, 5.0]), 4.0) == "contradicted"
    assert short_gap_collision_verdict(np.array([]), 4.0) == "contradicted"
    assert slows_before_verdict(0.6, 0.8, -1.5) == "reproduced"
    assert slows_before_verdict(0.1, 0.3, -2.0) == "contradicted"
    assert slows_before_verdict(0.4, 0.7, -1.0) == "inconclusive"
    assert slows_before_verdict(0.6, 0.8, 0.2) == "contradicted"


def _frame(leads: list[float], base_collision_gap: float | None) -> pd.DataFrame:
    """Six paired crossings; B-MPC faster and smoother by construction; ``leads`` are B-MPC slow leads."""
    rows = []
    for i, lead in enumerate(leads):
        gap = 3.0 + i
        common = {"index": i, "intent": True, "crossed": True, "accepted_gap": gap, "walk_start": 5.0, "n_avs": 4, "avs_passing": 2}
        common |= {"time_capped": False, "fallbacks": 0, "av_overlaps": 0, "max_windows": 1, "max_combinations": 2}
        rows.append(
            common
            | {
                "controller": "bmpc",
                "collisions": 0,
                "close_passes": 0,
                "t_int": 6.0 + 0.1 * i,
                "t_des": 9.0 + 0.1 * i,
                "t_des_window": 11.0,
                "d_ped": 5.0,
            }
            | {"v_m": 14.0 + 0.1 * i, "a_m": -0.2, "j_m": 0.1, "slow_lead": lead}
        )
        hit = base_collision_gap is not None and gap == base_collision_gap
        rows.append(
            common
            | {
                "controller": "baseline",
                "collisions": int(hit),
                "close_passes": int(hit),
                "t_int": 4.0,
                "t_des": 11.0,
                "t_des_window": 11.0,
                "d_ped": 8.0 + 0.1 * i,
            }
            | {"v_m": 10.0, "a_m": -1.5 - 0.1 * i, "j_m": 0.3, "slow_lead": 0.4}
        )
    return pd.DataFrame(rows)


def test_claims_on_a_hand_built_frame():
    frame = _frame([-2.0, -1.5, -1.0, -2.5, -0.5, -1.2], base_collision_gap=3.0)
    verdicts = claims(frame, table4(frame)).set_index("key")["verdict"]
    assert verdicts["no_collisions"] == "reproduced"
    assert verdicts["d_ped"] == "contradicted"  # B-MPC 5 m against the baseline's 8+ m
    assert verdicts["t_des"] == "reproduced" and verdicts["v_m"] == "reproduced" and verdicts["j_m"] == "reproduced"
    assert verdicts["t_int"] == "reproduced" and verdicts["abs_a_m"] == "reproduced"
    assert verdicts["baseline_short_gap_collisions"] == "reproduced"  # 3.0 s < median 5.5 s
    assert verdicts["slows_before_walk"] == "reproduced"  # every crossing slows before the walk
    late = _frame([np.nan, 0.5, np.nan, 0.3, np.nan, 0.8], base_collision_gap=8.0)  # a collision at the longest gap
    verdicts = claims(late, table4(late)).set_index("key")["verdict"]
    assert verdicts["slows_before_walk"] == "contradicted" and verdicts["baseline_short_gap_collisions"] == "contradicted"


def test_table3_counts():
    frame = _frame([-1.0] * 6, base_collision_gap=4.0)
    decisions = pd.DataFrame({"controller": ["bmpc", "bmpc", "baseline"], "gap": [1.5, 6.0, 2.5], "accepted": [False, True, True]})
    t3 = table3(frame, decisions, t_min=2.0)
    assert t3.loc["AVs (passing the pedestrian)", "bmpc"] == 12 and t3.loc["AVs simulated", "bmpc"] == 24
    assert t3.loc["collisions", "baseline"] == 1 and t3.loc["collisions", "bmpc"] == 0
    assert (
        t3.loc["close passes (within 1 m, above 3 m/s)", "baseline"] == 1 and t3.loc["close passes (within 1 m, above 3 m/s)", "bmpc"] == 0
    )
    assert t3.loc["gaps offered shorter than t_min = 2 s", "bmpc"] == 1
    assert t3.loc["shortest gap accepted [s]", "bmpc"] == 6.0 and t3.loc["shortest gap offered [s]", "baseline"] == 2.5


def test_close_pass_steps():
    """Within 1 m (contact included) at more than 3 m/s, the pedestrian on the road: nothing else."""
    cfg = Config()
    road = cfg.road
    on_road, sidewalk = road.near_curb_y + 0.5, road.sidewalk_y
    dist = np.array([0.0, 1.0, 1.01, 0.5, 0.5, 0.5])
    v = np.array([5.0, 5.0, 5.0, 3.0, 5.0, 5.0])
    y = np.array([on_road, on_road, on_road, on_road, sidewalk, road.far_curb_y + 0.1])
    assert close_pass_steps(cfg, dist, v, y).tolist() == [True, True, False, False, False, False]
