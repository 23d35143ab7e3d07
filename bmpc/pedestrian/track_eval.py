"""The predictor's motion model judged on tracks: real ones (``tracks``) or bmpc's synthesized sessions.

Windows. Along every track (at ``dt``), a window starts every ``STRIDE_S`` = 0.4 s: ``obs`` seconds
observed, then ``horizon`` seconds predicted: ADE, FDE and NLL at the 2.5 Hz instants (every 0.4 s
after the last observation; 12 of them for 4.8 s), as the trajectory-prediction literature does,
coverage at ``COVERAGE_AT_S`` (the steps at 1, 2, 3 and 4.8 s). Each window
is turned so that its observed displacement points along +x (bmpc's predictor, too, works in a
frame where the pedestrian walks toward +x) and filtered by the predictor's constant-velocity
``Tracker`` (filterpy), which gives the mean path (position + velocity t) and the covariances.

Errors: ADE (mean over the instants) and FDE (the last) of the filter's mean path, beside the
field's last-displacement baseline (the last 0.4 s displacement continued) computed on the same
windows.

Growth models (``GROWTH``), each the covariance C(t) of the position t after the last observation:

- ``filter``: the Kalman filter's own propagation (white acceleration, ``process_accel_sd``);
- ``isotropic``: P_pos + t^2 ``speed_sd_along``^2 I (``predictor.rectangle_growth = "isotropic"``);
- ``along``: P_pos + t^2 U diag(``speed_sd_along``^2, ``speed_sd_cross``^2) U^T, U the walking
  direction (the filter's velocity; standing, slower than ``wait_speed``: ``speed_sd_wait`` both
  ways): the hybrid predictor's modes (``"along"``, the default);
- ``drift``: as ``along`` with ``drift_sd`` across the walking direction
  (``predictor.rectangle_growth = "drift"``; on bmpc's sidewalk the predictor also clips it at the
  curb outside crossing modes, which real tracks have no map for).

Coverage at t: the true position inside the rectangle mean +- k sqrt(diag C) in the walking
direction's frame (k = ``k_sigma``; the body's half size, which bmpc adds for the controller, is
left out: this judges the uncertainty, not the body). Also the rectangles' mean area [m^2] and the
Gaussian negative log-likelihood of the true position (mean over the instants).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from bmpc.config import Config
from bmpc.errors import InputError
from bmpc.pedestrian.predictor import Tracker
from bmpc.pedestrian.states import State

STRIDE_S = 0.4  # [s] windows start, and are judged, at 2.5 Hz
COVERAGE_AT_S = (1.0, 2.0, 3.0, 4.8)
GROWTH = ("filter", "isotropic", "along", "drift")


@dataclass
class Windows:
    """Every window's errors and covariances, in the window's turned frame."""

    scene: np.ndarray  # (W,) str
    ts: np.ndarray  # (H,) [s] every step after the last observation, up to the horizon
    err: np.ndarray  # (W, H, 2) true - filter mean
    err_base: np.ndarray  # (W, H, 2) true - last-displacement baseline
    p_pos: np.ndarray  # (W, 2, 2) the filter's position covariance at the last observation
    p_filter: np.ndarray  # (W, H, 2, 2) the filter's own propagated covariance
    vel: np.ndarray  # (W, 2) the filter's velocity at the last observation

    @property
    def instants(self) -> np.ndarray:
        """Indices of the 2.5 Hz instants (every ``STRIDE_S``), where ADE, FDE and NLL are judged."""
        return np.nonzero(np.isclose(np.round(self.ts / STRIDE_S) * STRIDE_S, self.ts, atol=1e-6))[0]

    def select(self, mask: np.ndarray) -> Windows:
        return Windows(
            self.scene[mask], self.ts, self.err[mask], self.err_base[mask], self.p_pos[mask], self.p_filter[mask], self.vel[mask]
        )


def windows(cfg: Config, tracks: pd.DataFrame, obs_s: float = 3.2, horizon_s: float = 4.8) -> Windows:
    """Cut ``tracks`` (``scene, track, t, x, y`` at ``cfg.dt``) into windows and filter each."""
    dt = cfg.dt
    n_obs, stride = round(obs_s / dt), round(STRIDE_S / dt)
    n_ahead = round(horizon_s / dt)
    if n_obs < 2 or n_ahead < stride:
        raise InputError(f"--obs {obs_s} and --horizon {horizon_s}: need at least 2 observed steps and one 0.4 s instant")
    if horizon_s > cfg.horizon_s + 1e-9:
        raise InputError(f"--horizon {horizon_s} is beyond the predictor's horizon ({cfg.horizon_s:g} s)")
    ahead = np.arange(1, n_ahead + 1)  # steps after the last observation
    rows = ahead - 1  # Tracker.horizon_cov row k is t + (k+1) dt
    out: dict[str, list] = {k: [] for k in ("scene", "err", "err_base", "p_pos", "p_filter", "vel")}
    for (scene, _), g in tracks.groupby(["scene", "track"], sort=True):
        xy = g[["x", "y"]].to_numpy(float)
        for i in range(0, len(xy) - n_obs - ahead[-1] + 1, stride):
            obs, fut = xy[i : i + n_obs], xy[i + n_obs - 1 + ahead]
            d = obs[-1] - obs[0]
            angle = np.arctan2(d[1], d[0]) if np.hypot(*d) > 0.1 else 0.0
            c, s = np.cos(angle), np.sin(angle)
            rot = np.array([[c, s], [-s, c]])  # world -> turned frame
            o, f = (obs - obs[0]) @ rot.T, (fut - obs[0]) @ rot.T
            tracker = Tracker(cfg)
            for z in o:
                pos, vel = tracker.update(z)
            t = ahead * dt
            out["scene"].append(scene)
            out["err"].append(f - (pos + vel * t[:, None]))
            base_v = (o[-1] - o[-1 - stride]) / STRIDE_S if n_obs > stride else vel
            out["err_base"].append(f - (o[-1] + base_v * t[:, None]))
            out["p_pos"].append(tracker.P[:2, :2].copy())
            out["p_filter"].append(tracker.horizon_cov()[rows])
            out["vel"].append(vel)
    if not out["scene"]:
        raise InputError(f"no track is long enough for one window of {obs_s:g} s observed and {horizon_s:g} s predicted")
    return Windows(
        np.array(out["scene"]),
        ahead * dt,
        np.stack(out["err"]),
        np.stack(out["err_base"]),
        np.stack(out["p_pos"]),
        np.stack(out["p_filter"]),
        np.stack(out["vel"]),
    )


def _walking_frame(w: Windows, wait_speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(W, 2, 2) rotation into the walking direction (rows: along, across), and whether each window
    is walking (faster than ``wait_speed``); also the errors in that frame (W, H, 2)."""
    speed = np.hypot(w.vel[:, 0], w.vel[:, 1])
    walking = speed > wait_speed
    u = np.where(walking[:, None], w.vel / np.maximum(speed, 1e-9)[:, None], np.array([1.0, 0.0]))
    rot = np.stack([u, np.stack([-u[:, 1], u[:, 0]], axis=1)], axis=1)
    return rot, walking, np.einsum("wij,whj->whi", rot, w.err)


def covariances(cfg: Config, w: Windows, growth: str, sd_along: float | None = None, sd_across: float | None = None) -> np.ndarray:
    """(W, H, 2, 2) covariance of each growth model in the walking direction's frame; ``sd_along``
    and ``sd_across`` override the configuration's (``speed_sd_along`` and, for ``along``,
    ``speed_sd_cross``, for ``drift``, ``drift_sd``)."""
    p = cfg.predictor
    rot, walking, _ = _walking_frame(w, p.wait_speed)
    if growth == "filter":
        return np.einsum("wij,whjk,wlk->whil", rot, w.p_filter, rot)
    p_pos = np.einsum("wij,wjk,wlk->wil", rot, w.p_pos, rot)
    a = p.speed_sd_along if sd_along is None else sd_along
    if growth == "isotropic":
        c = a
    elif growth == "along":
        c = p.speed_sd_cross if sd_across is None else sd_across
    elif growth == "drift":
        c = p.drift_sd if sd_across is None else sd_across
    else:
        raise ValueError(growth)
    sa = np.where(walking, a, p.speed_sd_wait)
    sc = np.where(walking, c, p.speed_sd_wait)
    t2 = w.ts**2
    cov = np.repeat(p_pos[:, None], len(w.ts), axis=1)
    cov[..., 0, 0] += t2[None, :] * sa[:, None] ** 2
    cov[..., 1, 1] += t2[None, :] * sc[:, None] ** 2
    return cov


def _inside(err_w: np.ndarray, cov: np.ndarray, k: float) -> np.ndarray:
    """(W, H) whether the true position is inside mean +- k sigma on both axes."""
    sd = np.sqrt(np.stack([cov[..., 0, 0], cov[..., 1, 1]], axis=-1))
    return np.all(np.abs(err_w) <= k * sd, axis=-1)


def _nll(err_w: np.ndarray, cov: np.ndarray) -> np.ndarray:
    inv = np.linalg.inv(cov)
    maha = np.einsum("whi,whij,whj->wh", err_w, inv, err_w)
    return 0.5 * (maha + np.log(np.linalg.det(cov)) + 2 * np.log(2 * np.pi))


def _horizon_index(ts: np.ndarray) -> list[int]:
    """Indices of ``COVERAGE_AT_S`` within the horizon."""
    return [int(np.argmin(np.abs(ts - h))) for h in COVERAGE_AT_S if h <= ts[-1] + 1e-9]


def summarize(cfg: Config, w: Windows, overrides: dict[str, tuple[float, float]] | None = None) -> pd.DataFrame:
    """One row per scene and one "mean over scenes": windows, ADE/FDE of the filter and the
    baseline, and per growth model the coverage at ``COVERAGE_AT_S``, the mean area at the last
    instant and the NLL. ``overrides``: growth -> (sd_along, sd_across) to use instead of the
    configuration's (e.g. the calibrated ones)."""
    k = cfg.predictor.k_sigma
    _, _, err_w = _walking_frame(w, cfg.predictor.wait_speed)
    idx = _horizon_index(w.ts)
    covs = {g: covariances(cfg, w, g, *(overrides or {}).get(g, (None, None))) for g in GROWTH}
    rows = []
    for scene in sorted(set(w.scene)):
        m = w.scene == scene
        j = w.instants
        dist, base = np.hypot(*np.moveaxis(w.err[m][:, j], -1, 0)), np.hypot(*np.moveaxis(w.err_base[m][:, j], -1, 0))
        row: dict[str, object] = {
            "scene": scene,
            "windows": int(m.sum()),
            "ade": float(dist.mean()),
            "fde": float(dist[:, -1].mean()),
            "ade_baseline": float(base.mean()),
            "fde_baseline": float(base[:, -1].mean()),
        }
        for g, cov in covs.items():
            inside = _inside(err_w[m], cov[m], k)
            for i in idx:
                row[f"{g}_cov_{w.ts[i]:g}s"] = float(inside[:, i].mean())
            sd = np.sqrt(np.stack([cov[m][:, -1, 0, 0], cov[m][:, -1, 1, 1]], axis=-1))
            row[f"{g}_area_m2"] = float(np.mean((2 * k * sd).prod(axis=-1)))
            row[f"{g}_nll"] = float(_nll(err_w[m][:, j], cov[m][:, j]).mean())
        rows.append(row)
    table = pd.DataFrame(rows)
    mean = {"scene": "mean over scenes", **table.drop(columns="scene").mean(numeric_only=True).to_dict()}
    mean["windows"] = int(table["windows"].sum())
    return pd.concat([table, pd.DataFrame([mean])], ignore_index=True)


def fit_growth(cfg: Config, w: Windows, target: float, grid: np.ndarray | None = None) -> tuple[float, float]:
    """The (along, across) velocity SDs of the ``drift`` growth with the smallest mean rectangle area
    whose coverage reaches ``target`` at every instant of ``COVERAGE_AT_S`` (the largest grid
    values if none does)."""
    grid = np.round(np.arange(0.0, 1.005, 0.01), 2) if grid is None else grid
    k = cfg.predictor.k_sigma
    _, walking, err_w = _walking_frame(w, cfg.predictor.wait_speed)
    idx = _horizon_index(w.ts)
    ew = err_w[walking][:, idx]  # standing windows keep speed_sd_wait: not fitted here
    base = covariances(cfg, w.select(walking), "drift", 0.0, 0.0)[:, idx]
    t2 = w.ts[idx] ** 2
    var_a, var_c = base[..., 0, 0], base[..., 1, 1]
    # per axis: the share of windows inside at each instant, for each grid value
    in_a = np.abs(ew[None, ..., 0]) <= k * np.sqrt(var_a[None] + t2[None, None] * grid[:, None, None] ** 2)
    in_c = np.abs(ew[None, ..., 1]) <= k * np.sqrt(var_c[None] + t2[None, None] * grid[:, None, None] ** 2)
    best, best_area = (float(grid[-1]), float(grid[-1])), np.inf
    for i, a in enumerate(grid):
        both = (in_a[i][None] & in_c).mean(axis=1)  # (grid, instants)
        ok = np.nonzero((both >= target).all(axis=1))[0]
        if not len(ok):
            continue
        j = ok[0]  # the smallest across SD for this along SD
        area = float(np.mean(np.sqrt(var_a[:, -1] + t2[-1] * a**2) * np.sqrt(var_c[:, -1] + t2[-1] * grid[j] ** 2)))
        if area < best_area:
            best, best_area = (float(a), float(grid[j])), area
    return best


def leave_one_scene_out(cfg: Config, w: Windows, target: float) -> pd.DataFrame:
    """Per scene: the growth fitted on the other scenes and its coverage on this one."""
    k = cfg.predictor.k_sigma
    _, _, err_w = _walking_frame(w, cfg.predictor.wait_speed)
    idx = _horizon_index(w.ts)
    rows = []
    scenes = sorted(set(w.scene))
    if len(scenes) < 2:
        raise InputError("leave-one-scene-out needs at least two scenes")
    for scene in scenes:
        held = w.scene == scene
        a, c = fit_growth(cfg, w.select(~held), target)
        inside = _inside(err_w[held], covariances(cfg, w.select(held), "drift", a, c), k)
        row: dict[str, object] = {"scene": scene, "sd_along": a, "sd_across": c}
        for i in idx:
            row[f"held_out_cov_{w.ts[i]:g}s"] = float(inside[:, i].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def session_tracks(traj: pd.DataFrame) -> pd.DataFrame:
    """Synthesized sessions (``trajectories.parquet``) as tracks of walking: the stretches in which a
    pedestrian walks along the sidewalk (Approach, Walk away), one track each, scene "synthesized"
    (standing, crossing and the turns between them are the automaton's job, and real tracks of
    free walking have none of them)."""
    walking = traj["state"].isin([int(State.APPROACH), int(State.WALK_AWAY)]).to_numpy()
    session = traj["session"].to_numpy()
    start = np.r_[True, (session[1:] != session[:-1]) | (walking[1:] != walking[:-1])]
    track = np.cumsum(start) - 1
    out = pd.DataFrame({"scene": "synthesized", "track": track, "t": traj["t"], "x": traj["x"], "y": traj["y"]})
    return out[walking].reset_index(drop=True)


def display(table: pd.DataFrame) -> pd.DataFrame:
    """``summarize``'s table compact: coverage per growth model as "1 s / 2 s / 3 s / 4.8 s" in %."""
    cols: dict[str, object] = {
        "scene": table["scene"],
        "windows": table["windows"].astype(int),
        "ADE / FDE [m]": [f"{a:.3f} / {f:.3f}" for a, f in zip(table["ade"], table["fde"], strict=True)],
        "last-displacement ADE / FDE [m]": [
            f"{a:.3f} / {f:.3f}" for a, f in zip(table["ade_baseline"], table["fde_baseline"], strict=True)
        ],
    }
    for g in GROWTH:
        cov = [c for c in table.columns if c.startswith(f"{g}_cov_")]
        cols[f"{g}: coverage at {' / '.join(c.split('_')[-1] for c in cov)} [%]"] = [
            " / ".join(f"{100 * v:.0f}" for v in row) for row in table[cov].to_numpy(float)
        ]
        cols[f"{g}: area [m²], NLL"] = [f"{a:.2f}, {n:.2f}" for a, n in zip(table[f"{g}_area_m2"], table[f"{g}_nll"], strict=True)]
    return pd.DataFrame(cols)


def fragment(sd_along: float, sd_across: float, target: float) -> str:
    """The TOML fragment of a fitted growth, for ``--config``."""
    return (
        f"# bmpc fit-predictor: the 'drift' growth reaching {100 * target:g} % coverage at every instant of "
        f"{', '.join(f'{h:g}' for h in COVERAGE_AT_S)} s\n"
        f'[predictor]\nrectangle_growth = "drift"\nspeed_sd_along = {sd_along:g}\ndrift_sd = {sd_across:g}\n'
    )
