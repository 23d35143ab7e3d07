"""The hybrid-automaton pedestrian predictor with a Kalman filter (Section III-B, Fig. 2).

Input each step: the observed pedestrian position (position only: the paper's minimal information)
and the AVs (id, centre x, speed). The predictor

1. tracks position and velocity with a constant-velocity filterpy ``KalmanFilter``;
2. estimates the discrete state with guards: on the road, or in the decision zone (Assumption 2:
   crossings start at the crosswalk) stepped ``cross_offset`` off the sidewalk path while moving
   laterally faster than ``cross_vy`` -> Cross (held while on the road or still stepping out;
   with ``cross_guard = "heading"`` the motion must also point toward the road at least
   ``cross_heading`` steeply, and only moving toward it holds: real walkers weave);
   beyond the far curb, or past the decision zone on the near sidewalk -> Walk away (absorbing:
   the AVs assume intent until the pedestrian has walked out of the zone); slower than
   ``wait_speed``, or slowing below ``stopping_fraction`` of the walking speed -> Wait; otherwise
   Approach;
3. at the start of a gap (an AV passes the pedestrian) inside the decision zone, evaluates the
   learned gap-acceptance model once and holds that probability for the gap (Assumption 3). A
   pedestrian who accepted starts walking at once, so one still standing ``commit_time`` into the
   gap has rejected it: the "cross now" branch is then dropped for the rest of the gap;
4. propagates the automaton over the horizon (row k is time t + (k+1) dt): a *keep* mode (keeps
   approaching to the waiting spot ``wait_x`` and waits, or keeps waiting/crossing/walking), and
   one *cross* mode per gap that starts within the horizon while the pedestrian would still be
   deciding in the zone (the predicted AVs, at constant speed, pass the keep-mode position), plus
   "cross now" while the current gap is open. A cross mode at gap i has probability
   prod_{j<i}(1 - p_j) p_i, where p_j comes from the gap model on the predicted features (when
   the AV that would end gap i is not yet in sight, the earliest it could come is used: one
   appearing at ``x_spawn`` now, at v_ref);
5. attaches to every step a covariance, the Kalman filter's position covariance propagated at
   constant velocity with the *mode's* velocity covariance: the automaton fixes the direction of
   motion (along the sidewalk when approaching, waiting or walking away, across the road when
   crossing), so the uncertainty grows along it (``speed_sd_along``) and barely across it
   (``speed_sd_cross``; ``speed_sd_wait`` when standing): cov_k = P_pos + t_k^2 Sigma_v(state_k).
   A plain CV filter's isotropic growth would put a pedestrian walking on the sidewalk into the
   lane within a few seconds. The rectangle is mean +- k sigma + half the body size
   (k = ``predictor.k_sigma``).

Frames: the automaton above is the paper's pedestrian's (near sidewalk, walking toward +x). The
predictor infers each pedestrian's frame from their first observation (``bmpc.frame.Frame.infer``:
the side of the road they are on, walking toward the crosswalk), runs the filter and the automaton
in that frame, measures gaps in the world, and returns positions, velocities and modes in the
world.

Which modes become obstacles (``Prediction.retained``, by ``predictor.mode_rule``):

- ``"risk-budget"`` (default): the most probable modes are kept until the probability of the modes
  left out is at most epsilon (``risk_budget``). With epsilon = 0 every mode is kept: the paper's
  "AVs assume that all pedestrians approaching the crosswalk have the intention of crossing the
  street until they walk past the crosswalk and out of the decision zone".
- ``"threshold"``: the modes whose probability is at least tau (``mode_threshold``); when none
  reaches tau, the most probable mode. Not in the paper; kept for comparison.

Either way at least one mode is kept.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy import dot

from bmpc.config import Config
from bmpc.config import Predictor as PredictorConfig
from bmpc.frame import Frame
from bmpc.jit import kernel
from bmpc.pedestrian.features import SpeedWindow, feature_vector
from bmpc.pedestrian.gap_probability import Acceptance
from bmpc.pedestrian.gaps import GapTracker, gap_duration
from bmpc.pedestrian.states import State

WAIT_X_PREDICTED = -0.25  # [m] where the automaton expects an undecided pedestrian to stop


class _Gains:
    """What a constant-velocity Kalman filter computes that does not depend on the data, shared by
    every pedestrian of one configuration: the filterpy ``KalmanFilter`` run on zeros gives the
    covariance P_j and the gain K_j after the j-th observation (the same for every track, since P
    never sees a measurement), and F^(k+1) with the accumulated process noise for the horizon.

    P_j follows from P_(j-1) alone, so once one repeats to the bit every later one is the same:
    the table is run to that fixed point (86 observations with the defaults) and ``gain`` and
    ``covariance`` give its last entry beyond it. A table that reaches it travels as plain arrays
    (``to_arrays``, ``install_gains``): a simulation's workers get it from the client and never
    import filterpy (with scipy.stats, about half a second of a worker's start)."""

    def __init__(self, dt: float, n: int, measurement_sd: float, process_accel_sd: float) -> None:
        from filterpy.kalman import KalmanFilter  # only where a table is computed

        self.key = (dt, n, measurement_sd, process_accel_sd)
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
        kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], dtype=float)
        kf.R = np.eye(2) * measurement_sd**2
        g = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])
        kf.Q = g @ g.T * process_accel_sd**2
        kf.P = np.diag([measurement_sd**2, measurement_sd**2, 0.25, 0.25])
        kf.x = np.zeros(4)
        self._kf = kf
        self.F, self.H = kf.F, kf.H
        self.P: list[np.ndarray] = [_frozen(kf.P)]  # after the first observation: the prior
        self.K: list[np.ndarray | None] = [None]
        self.fixed = False  # the last entry is the fixed point
        # F^(k+1) and the accumulated process noise, for the covariance at row k.
        self.Fk = np.stack([np.linalg.matrix_power(kf.F, k + 1) for k in range(n)])
        q_acc, qs = np.zeros((4, 4)), []
        for _ in range(n):
            q_acc = kf.F @ q_acc @ kf.F.T + kf.Q
            qs.append(q_acc.copy())
        self.Qk = np.stack(qs)
        self._finish(dt, n)
        while not self.fixed and len(self.K) <= FIXED_POINT_SEARCH:
            self._extend()

    def _finish(self, dt: float, n: int) -> None:
        self.steps = np.arange(1, n + 1) * dt  # time of row k: t + (k+1) dt
        self.FkT = self.Fk.transpose(0, 2, 1)

    def _extend(self) -> None:
        """One more observation: filterpy's predict and update."""
        self._kf.predict()
        self._kf.update(np.zeros(2))
        P, K = _frozen(self._kf.P), _frozen(self._kf.K)
        self.fixed = len(self.K) > 1 and np.array_equal(P, self.P[-1]) and np.array_equal(K, self.K[-1])
        if not self.fixed:
            self.P.append(P)
            self.K.append(K)

    def gain(self, j: int) -> np.ndarray:
        """K_j (j >= 1), extending the table with filterpy as tracks grow longer (short of the fixed point)."""
        while not self.fixed and len(self.K) <= j:
            self._extend()
        return self.K[min(j, len(self.K) - 1)]  # type: ignore[return-value]

    def covariance(self, j: int) -> np.ndarray:
        """P_j, the state covariance after observation j (j >= 0; as ``gain``, the table grows)."""
        if j >= 1:
            self.gain(j)
        return self.P[min(j, len(self.P) - 1)]

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The table as plain arrays, for ``install_gains`` (only a table at its fixed point travels)."""
        if not self.fixed:
            raise ValueError("a Kalman gain table short of its fixed point cannot travel (it would need filterpy)")
        return {
            "key": np.array(self.key, dtype=float),
            "F": self.F,
            "H": self.H,
            "P": np.stack(self.P),
            "K": np.stack(self.K[1:]),
            "Fk": self.Fk,
            "Qk": self.Qk,
        }

    @classmethod
    def from_arrays(cls, data: dict[str, np.ndarray]) -> _Gains:
        """The inverse of ``to_arrays`` (no filterpy); a ValueError for arrays of the wrong shapes."""
        key = tuple(float(v) for v in np.asarray(data["key"], dtype=float))
        dt, n = key[0], int(key[1])
        P, K = np.asarray(data["P"], dtype=float), np.asarray(data["K"], dtype=float)
        shapes = {"F": (4, 4), "H": (2, 4), "P": (len(P), 4, 4), "K": (len(P) - 1, 4, 2), "Fk": (n, 4, 4), "Qk": (n, 4, 4)}
        if len(key) != 4 or len(P) < 2 or any(np.shape(data[k]) != shape for k, shape in shapes.items()):
            raise ValueError("Kalman gain table arrays of the wrong shapes")
        out = cls.__new__(cls)
        out.key = (dt, n, key[2], key[3])
        out.F, out.H = _frozen(data["F"]), _frozen(data["H"])
        out.P = [_frozen(p) for p in P]
        out.K = [None, *(_frozen(k) for k in K)]
        out.fixed = True
        out.Fk, out.Qk = _frozen(data["Fk"]), _frozen(data["Qk"])
        out._finish(dt, n)
        return out


FIXED_POINT_SEARCH = 2000  # observations the table is run for, at most, in search of its fixed point


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only copy (the table is shared by every track)."""
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


_TABLES: dict[tuple[float, int, float, float], _Gains] = {}  # by (dt, N, measurement sd, process accel sd)


def _gains(dt: float, n: int, measurement_sd: float, process_accel_sd: float) -> _Gains:
    key = (dt, n, measurement_sd, process_accel_sd)
    table = _TABLES.get(key)
    return table if table is not None else _stored(_Gains(*key))


def _stored(table: _Gains) -> _Gains:
    """``table`` in ``_TABLES`` under its key (a few dozen configurations at most: cleared past 16)."""
    if len(_TABLES) >= 16:
        _TABLES.clear()
    _TABLES[table.key] = table
    return table


def gain_table(cfg: Config) -> dict[str, np.ndarray] | None:
    """The Kalman gain table of ``cfg``'s predictor as plain arrays (``install_gains``), or None when
    it has no fixed point within ``FIXED_POINT_SEARCH`` observations (each process then runs its own)."""
    p = cfg.predictor
    table = _gains(cfg.dt, cfg.horizon_steps, p.measurement_sd, p.process_accel_sd)
    return table.to_arrays() if table.fixed else None


def install_gains(data: dict[str, np.ndarray]) -> None:
    """Use ``gain_table``'s arrays (made in another process) for their configuration in this one."""
    _stored(_Gains.from_arrays(data))


class Tracker:
    """Constant-velocity Kalman filter on positions, with its covariance over the horizon. The
    covariances and gains are filterpy's, computed once per configuration (``_Gains``); per step
    only the state is filtered, with filterpy's own formulas (x = F x; x += K (z - H x))."""

    def __init__(self, cfg: Config) -> None:
        p = cfg.predictor
        self._g = _gains(cfg.dt, cfg.horizon_steps, p.measurement_sd, p.process_accel_sd)
        self._prior_speed = p.default_speed
        self.steps = self._g.steps
        self.x = np.zeros(4)
        self._j = -1  # observations filtered so far, minus one

    @property
    def P(self) -> np.ndarray:
        """The state covariance after the latest observation (4 x 4; do not modify)."""
        return self._g.covariance(max(self._j, 0))

    def update(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filter one position; returns the estimated position and velocity.

        The first observation sets the position; the velocity starts from the prior: walking at
        ``default_speed`` along the sidewalk toward the crosswalk (+x), as pedestrians enter."""
        g = self._g
        if self._j < 0:
            self.x = np.array([z[0], z[1], self._prior_speed, 0.0])
            self._j = 0
        else:
            self._j += 1
            k = g.gain(self._j)
            x = dot(g.F, self.x)
            self.x = x + dot(k, z - dot(g.H, x))
        return self.x[:2].copy(), self.x[2:].copy()

    def horizon_cov(self) -> np.ndarray:
        """(N, 2, 2) position covariance at each row of the horizon."""
        return (self._g.Fk @ self.P @ self._g.FkT + self._g.Qk)[:, :2, :2]


def curb_bounded(cfg: Config, rects: np.ndarray, mean: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Own-frame rectangles whose road-side edge, in rows that are not crossing and whose mean is on
    a sidewalk (the near one, or the far one a crossing walks away on), stops at that curb (plus half
    the body: someone at the curb's edge); a crossing mode, or a pedestrian on the road, keeps the
    full growth."""
    out = np.array(rects, dtype=float)
    _curb_rows(out, np.asarray(mean, dtype=float), np.asarray(states, dtype=np.int64), *_curbs(cfg))
    return out


def rectangles(cfg: Config, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Over-approximated rectangles (N, 4): mean +- k sigma + half the body size, per axis (``var``:
    (N, 2), the variances of x and y: the diagonal of each row's covariance)."""
    out = np.empty((len(mean), 4))
    _box_rows(out, np.asarray(mean, dtype=float), np.asarray(var, dtype=float), cfg.predictor.k_sigma, cfg.pedestrian.body_size / 2)
    return out


def _curbs(cfg: Config) -> tuple[float, float, float]:
    """(near curb y, far curb y, half the body) for ``_curb_rows``."""
    return cfg.road.near_curb_y, cfg.road.far_curb_y, cfg.pedestrian.body_size / 2


# -- the compiled rows of a mode (bmpc.jit): the same operations, in the same order, as numpy's ------

_APPROACH, _WAIT, _CROSS, _WALK_AWAY = (int(s) for s in (State.APPROACH, State.WAIT, State.CROSS, State.WALK_AWAY))


@kernel
def _box_rows(out: np.ndarray, mean: np.ndarray, var: np.ndarray, k_sigma: float, half: float) -> None:
    """``rectangles``: out[k] = (x - pad_x, x + pad_x, y - pad_y, y + pad_y), pad = k sqrt(var) + half."""
    for k in range(len(mean)):
        px = k_sigma * np.sqrt(var[k, 0]) + half
        py = k_sigma * np.sqrt(var[k, 1]) + half
        out[k, 0], out[k, 1] = mean[k, 0] - px, mean[k, 0] + px
        out[k, 2], out[k, 3] = mean[k, 1] - py, mean[k, 1] + py


@kernel
def _curb_rows(out: np.ndarray, mean: np.ndarray, states: np.ndarray, near: float, far: float, half: float) -> None:
    """``curb_bounded`` in place: in rows not crossing, the road-side edge of a mean on a sidewalk stops at its curb."""
    for k in range(len(mean)):
        if states[k] == _CROSS:
            continue
        y = mean[k, 1]
        if y <= near:
            out[k, 3] = min(out[k, 3], max(near + half, y + half))
        if y >= far:
            out[k, 2] = max(out[k, 2], min(far - half, y - half))


@kernel
def _mode_box(mean, states, g, t2, P, velocity_growth, k_sigma, near, far, half, drift, var, rects) -> None:
    """A mode's variances ``var`` (N, 2) and rectangles ``rects`` (N, 4) (``Predictor._mode_box``): P_pos + t_k^2
    sigma_v^2 per axis from its growth ``g`` (``_growth``), with ``velocity_growth`` sigma_v^2 plus the
    filter's velocity variance along the motion; then ``rectangles``, and with ``drift`` ``curb_bounded``."""
    for k in range(len(mean)):
        if velocity_growth:  # np.sqrt(sx^2 + (P_vv or 0)), then squared: numpy's order
            sx = np.sqrt(g[0, k] ** 2 + (P[2, 2] if g[4, k] != 0.0 else 0.0))
            sy = np.sqrt(g[1, k] ** 2 + (P[3, 3] if g[5, k] != 0.0 else 0.0))
            var[k, 0] = P[0, 0] + t2[k] * sx**2
            var[k, 1] = P[1, 1] + t2[k] * sy**2
        else:
            var[k, 0] = P[0, 0] + g[2, k]
            var[k, 1] = P[1, 1] + g[3, k]
    _box_rows(rects, mean, var, k_sigma, half)
    if drift:
        _curb_rows(rects, mean, states, near, far, half)


@kernel
def _cross_rows(out: np.ndarray, states: np.ndarray, x0: float, y0: float, speed: float, ts: np.ndarray, far: float) -> None:
    """A crossing from (x0, y0): +y at ``speed`` (the walking speed; with ``road_watch`` at least the
    speed seen across the road) to the far sidewalk ``far``, then +x; fills ``out`` and ``states``."""
    t_turn = max(far - y0, 0.0) / speed
    for k in range(len(ts)):
        if ts[k] <= t_turn:
            out[k, 0], out[k, 1] = x0 + 0.0, y0 + speed * ts[k]
            states[k] = _CROSS
        else:
            out[k, 0], out[k, 1] = x0 + speed * (ts[k] - t_turn), max(far, y0)
            states[k] = _WALK_AWAY


@kernel
def _keep_path(state: int, x0: float, y0: float, speed: float, cross_speed: float, ts: np.ndarray, road: np.ndarray, mean, states) -> None:
    """``Predictor._keep`` into ``mean`` (N, 2) and ``states`` (N,); ``road``: (where an approach
    stops, the far curb's y, the far sidewalk's y)."""
    n = len(ts)
    states[:] = state
    wait_x, far_curb, far_sidewalk = road[0], road[1], road[2]
    if state == _APPROACH:
        for k in range(n):
            x = x0 + speed * ts[k]
            if x0 < wait_x:
                if x >= wait_x:
                    states[k] = _WAIT
                x = min(x, wait_x)
            mean[k, 0], mean[k, 1] = x, y0
    elif state == _WAIT:
        for k in range(n):
            mean[k, 0], mean[k, 1] = x0, y0
    elif state == _CROSS or far_curb < y0 < far_sidewalk:
        _cross_rows(mean, states, x0, y0, cross_speed, ts, far_sidewalk)
    else:
        for k in range(n):
            mean[k, 0], mean[k, 1] = x0 + speed * ts[k], y0


def _growth(p: PredictorConfig, t2: np.ndarray, states: np.ndarray) -> np.ndarray:
    """What a mode's covariance growth takes from its states alone (``_mode_box``), (6, N): the
    velocity uncertainty along x and along y [m/s], t_k^2 times their squares, walking along the
    sidewalk (approach, walk away: 1.0, else 0.0) and crossing (1.0, else 0.0)."""
    along_x = (states == _APPROACH) | (states == _WALK_AWAY)
    crossing = states == _CROSS
    if p.rectangle_growth == "isotropic":  # as a plain CV filter: the walking speed's uncertainty both ways
        sx = sy = np.where(along_x | crossing, p.speed_sd_along, p.speed_sd_wait)
    else:
        # the drift is a sidewalk walker's (real tracks); a crossing keeps to the crosswalk
        across = p.drift_sd if p.rectangle_growth == "drift" else p.speed_sd_cross
        sx = np.where(along_x, p.speed_sd_along, np.where(crossing, p.speed_sd_cross, p.speed_sd_wait))
        sy = np.where(crossing, p.speed_sd_along, np.where(along_x, across, p.speed_sd_wait))
    return np.stack([sx, sy, t2 * sx**2, t2 * sy**2, along_x.astype(float), crossing.astype(float)])


@functools.lru_cache(maxsize=16)
def _growth_table(p: PredictorConfig, n: int, dt: float) -> dict[bytes, np.ndarray]:
    """The ``_growth`` of every states pattern seen so far, shared by every predictor of one
    configuration (filled as patterns appear; a pattern is a few hundred bytes, and there are few)."""
    return {}


def covariance(var: np.ndarray, cov_xy: float) -> np.ndarray:
    """(N, 2, 2) covariances from the variances of x and y (N, 2) and their covariance."""
    out = np.empty((len(var), 2, 2))
    out[:, 0, 0], out[:, 1, 1] = var[:, 0], var[:, 1]
    out[:, 0, 1] = out[:, 1, 0] = cov_xy
    return out


@dataclass(frozen=True)
class Mode:
    """One branch of the automaton over the horizon; arrays have one row per step k = 0..N-1."""

    name: str  # "keep", "cross-now", "may-go" (predictor.standing_may_go) or "cross-gap-<i>"
    probability: float
    states: np.ndarray  # (N,) int, State values
    mean: np.ndarray  # (N, 2) [m]
    var: np.ndarray  # (N, 2) the variances of x and y [m^2]
    cov_xy: float  # their covariance, the same at every row (the filter's: the growth is along the axes) [m^2]
    rects: np.ndarray  # (N, 4) x_min, x_max, y_min, y_max [m]

    @property
    def cov(self) -> np.ndarray:
        """(N, 2, 2) the position covariance at each row [m^2]."""
        return covariance(self.var, self.cov_xy)

    @property
    def on_course(self) -> bool:
        """The pedestrian's present course (keep, or crossing into the gap open now), not a crossing
        at a gap some AV has yet to open by passing them, nor the step out a waiting pedestrian may
        take at any moment (``mpc.crosswalk_right_of_way`` protects these; the AV must keep a way to
        stop for, or to pass ahead of, the others)."""
        return not self.name.startswith("cross-gap") and self.name != "may-go"


@dataclass(frozen=True)
class Prediction:
    t: float
    state: State
    position: np.ndarray  # (2,) filtered [m]
    velocity: np.ndarray  # (2,) filtered [m/s]
    p_cross: float  # probability of starting to cross within the horizon
    gap_p: float  # probability evaluated at the start of the current gap (nan if none)
    gap_started: bool  # a gap started in the decision zone at this step
    modes: tuple[Mode, ...]
    variances: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # the filter's var x, y, vx, vy (any frame)

    def retained(self, rule: PredictorConfig) -> tuple[Mode, ...]:
        """The modes that become obstacles under ``rule`` (see the module docstring), in mode order."""
        if rule.mode_rule == "threshold":
            kept = tuple(m for m in self.modes if m.probability >= rule.mode_threshold)
            return kept or (max(self.modes, key=lambda m: m.probability),)
        if len(self.modes) == 1:  # the one mode is kept (most steps)
            return self.modes
        order = sorted(range(len(self.modes)), key=lambda i: -self.modes[i].probability)  # stable: ties in mode order
        chosen, left_out = set(), 1.0
        for i in order:
            if chosen and left_out <= rule.risk_budget + 1e-12:
                break
            chosen.add(i)
            left_out -= self.modes[i].probability
        return tuple(m for i, m in enumerate(self.modes) if i in chosen)

    def most_probable(self) -> Mode:
        return max(self.modes, key=lambda m: m.probability)


class Predictor:
    """One pedestrian's predictor. ``update`` once per step with the new observation (world frame).

    ``frame``: the pedestrian's frame; None (default) infers it from the first observation."""

    def __init__(self, cfg: Config, model: Acceptance | None, frame: Frame | None = None) -> None:
        self.cfg = cfg
        self.model = model
        self.frame = frame
        self._tracker = Tracker(cfg)
        self._steps = self._tracker.steps
        self._t2 = self._steps**2
        self._growths = _growth_table(cfg.predictor, cfg.horizon_steps, cfg.dt)
        p = cfg.predictor
        self._box_args = (p.velocity_growth, p.k_sigma, *_curbs(cfg), p.rectangle_growth == "drift")  # _mode_box's settings
        self._road = np.array([WAIT_X_PREDICTED, cfg.road.far_curb_y, cfg.road.far_sidewalk_y])  # _keep_path's
        self.state = State.APPROACH
        self._wait_start: float | None = None
        self._walk_speed = cfg.predictor.default_speed
        self._path_y = cfg.road.sidewalk_y  # running estimate of the sidewalk path's y
        self._slowing = False
        self._gaps = GapTracker(cfg)
        self._speed = SpeedWindow(cfg)
        self._gap_p = float("nan")
        self._gap_t: float | None = None
        self._cross_speed = self._walk_speed
        self._may_go = False
        self._steep = float(np.tan(np.radians(cfg.predictor.cross_heading)))

    # -- estimation ---------------------------------------------------------------------------
    def _estimate_state(self, pos: np.ndarray, vel: np.ndarray) -> State:
        cfg, p = self.cfg, self.cfg.predictor
        road = cfg.road
        steep = p.cross_guard == "offset" or vel[1] > abs(vel[0]) * self._steep  # turned toward the road
        if p.road_watch and pos[1] < road.far_curb_y:  # what is on the road, whatever the automaton says
            off_sidewalk = pos[1] > road.near_curb_y + 2 * p.measurement_sd
            if off_sidewalk or (vel[1] > p.watch_vy and steep):
                return State.CROSS
        if self.state == State.WALK_AWAY:
            return State.WALK_AWAY
        if pos[1] > road.far_curb_y or (self.state != State.CROSS and pos[0] > road.decision_zone_end):
            return State.WALK_AWAY
        near_crosswalk = road.decision_zone_start <= pos[0] <= road.decision_zone_end  # Assumption 2
        offset = pos[1] - self._path_y
        # with cross_guard = "heading" weaving is not stepping out: the motion must turn toward the road
        stepped_out = near_crosswalk and offset > p.cross_offset and vel[1] > p.cross_vy and steep
        # A crossing holds while on the road or still stepping out; a false start on the sidewalk ends.
        held = vel[1] > p.cross_vy / 2 or (p.cross_guard == "offset" and offset > p.cross_offset)
        still_crossing = self.state == State.CROSS and held
        if pos[1] > road.near_curb_y or stepped_out or still_crossing:
            return State.CROSS
        speed = np.hypot(*vel)
        if speed < p.wait_speed or (self.state == State.WAIT and speed < p.stopping_fraction * self._walk_speed):
            return State.WAIT
        if self.state == State.APPROACH and speed < p.stopping_fraction * self._walk_speed and self._slowing:
            return State.WAIT  # slowing down well below the walking speed: stopping to wait
        return State.APPROACH

    def update(self, t: float, z: np.ndarray, av_ids: np.ndarray, av_x: np.ndarray, av_v: np.ndarray) -> Prediction:
        cfg = self.cfg
        z = np.asarray(z, dtype=float)
        if self.frame is None:
            self.frame = Frame.infer(cfg, z)
        fr = self.frame
        z = fr.point(z)  # local from here on; gaps are measured at the world x
        pos, vel = self._tracker.update(z)
        self._speed.push(z[0], z[1])
        prev = self.state
        self.state = self._estimate_state(pos, vel)
        if self.state == State.WAIT and prev != State.WAIT:
            self._wait_start = t
        elif self.state != State.WAIT:
            self._wait_start = None
        if self.state in (State.APPROACH, State.WAIT):
            self._path_y += 0.1 * (pos[1] - self._path_y)
        speed = self._speed.speed()
        ped = cfg.pedestrian
        if self.state == State.APPROACH and speed >= 0.8 * ped.speed_min:
            self._walk_speed = float(min(max(speed, ped.speed_min), cfg.predictor.speed_bound))  # np.clip's order, on floats
            self._slowing = True  # has walked: from now on a drop in speed means stopping
        wait = 0.0 if self._wait_start is None else t - self._wait_start
        self._cross_speed = self._walk_speed
        if cfg.predictor.road_watch and self.state == State.CROSS:  # a runner crosses at the speed seen
            self._cross_speed = float(min(max(self._walk_speed, vel[1], ped.speed_min), cfg.predictor.speed_bound))

        gap_started = self._gaps.update(av_ids, av_x, fr.x(pos[0])) and self._deciding(self.state, pos[0])
        if gap_started:
            gap = gap_duration(cfg, av_x, av_v, fr.x(pos[0]))
            f = feature_vector(cfg, gap, wait, pos[0], pos[1], self._speed.speed())
            self._gap_p = float(self._p_accept(f[None, :])[0])
            self._gap_t = t
        if self.state not in (State.APPROACH, State.WAIT):
            self._gap_t = None
        p_now = 0.0
        if self._gap_t is not None and t - self._gap_t <= cfg.predictor.commit_time + 1e-9:
            p_now = self._gap_p
        self._may_go = cfg.predictor.standing_may_go and self.state == State.WAIT and self._deciding(self.state, pos[0])
        modes = self._propagate(pos, vel, wait, p_now, av_x, av_v)
        p_cross = float(sum(m.probability for m in modes if m.name != "keep"))
        if fr.mirrored_x or fr.mirrored_y:
            pos, vel = fr.point(pos), fr.velocity(vel)
            sign = -1.0 if fr.mirrored_x != fr.mirrored_y else 1.0  # one mirror flips the sign of the cross term
            modes = tuple(Mode(m.name, m.probability, m.states, fr.point(m.mean), m.var, sign * m.cov_xy, fr.rects(m.rects)) for m in modes)
        gap_p = self._gap_p if self._gap_t is not None else float("nan")
        var = tuple(self._tracker.P.diagonal().tolist())
        return Prediction(t, self.state, pos, vel, p_cross, gap_p, gap_started, modes, var)

    def _deciding(self, state: State, x: float) -> bool:
        road = self.cfg.road
        return state in (State.APPROACH, State.WAIT) and road.decision_zone_start <= x <= road.decision_zone_end

    def _p_accept(self, features: np.ndarray) -> np.ndarray:
        if self.model is None:
            return np.full(len(features), 0.5)
        return self.model.p_accept(features)

    # -- propagation --------------------------------------------------------------------------
    def _keep(self, pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean positions (N, 2) and states (N,) if no gap is accepted within the horizon: approaching
        to ``WAIT_X_PREDICTED`` and waiting there, waiting, crossing (or between the far curb and the
        far sidewalk) on ``_cross_rows``, walking on (``_keep_path``, compiled)."""
        mean, states = np.empty((len(self._steps), 2)), np.empty(len(self._steps), dtype=np.int64)
        _keep_path(
            int(self.state), float(pos[0]), float(pos[1]), self._walk_speed, self._cross_speed, self._steps, self._road, mean, states
        )
        return mean, states

    def _mode_cov(self, states: np.ndarray) -> np.ndarray:
        """(N, 2, 2): P_pos + t_k^2 Sigma_v for the direction of motion of the state at row k."""
        return covariance(self._mode_var(states), float(self._tracker.P[0, 1]))

    def _mode_var(self, states: np.ndarray) -> np.ndarray:
        """(N, 2): the diagonal of ``_mode_cov`` (what the rectangles take), without the rest."""
        return self._mode_box(np.zeros((len(states), 2)), states)[0]

    def _mode_box(self, mean: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A mode's variances (N, 2) and rectangles (N, 4) (``_mode_box``, compiled)."""
        key = states.tobytes()
        g = self._growths.get(key)
        if g is None:
            if len(self._growths) >= 4096:  # a bound, never reached by the automaton's patterns
                self._growths.clear()
            g = self._growths[key] = _growth(self.cfg.predictor, self._t2, states)
        var, rects = np.empty((len(mean), 2)), np.empty((len(mean), 4))
        _mode_box(mean, states, g, self._t2, self._tracker.P, *self._box_args, var, rects)
        return var, rects

    def _propagate(self, pos, vel, wait: float, p_now: float, av_x, av_v) -> tuple[Mode, ...]:
        cfg = self.cfg
        n, dt, half_l = cfg.horizon_steps, cfg.dt, cfg.vehicle.length / 2
        keep_mean, keep_states = self._keep(pos, vel)
        branches: list[tuple[str, int, float]] = []  # (name, first step of crossing, p)
        if p_now > 0.0:
            branches.append(("cross-now", 0, p_now))
        elif self._may_go:  # waiting at the crosswalk mid-gap: they may step out at any moment
            branches.append(("may-go", 0, cfg.predictor.go_probability))
        if self.state in (State.APPROACH, State.WAIT) and len(av_x):
            order = np.argsort(av_x)
            ax, av = np.asarray(av_x)[order], np.asarray(av_v)[order]
            traj = ax[:, None] - av[:, None] * self._steps[None, :]  # (n_av, N) predicted centres
            fr = self.frame
            passed = traj + half_l < fr.x(keep_mean[None, :, 0])  # the AVs drive toward -x in the world
            feats, starts = [], []
            for j in range(len(ax)):
                if ax[j] + half_l < fr.x(pos[0]) or not passed[j].any():
                    continue
                k = int(np.argmax(passed[j]))
                xk = keep_mean[k]
                if not self._deciding(State(keep_states[k]), xk[0]):
                    continue
                if j + 1 < len(ax):
                    nxt_x, nxt_v = traj[j + 1, k], av[j + 1]
                else:  # the next AV is not in sight: at the earliest it appears at x_spawn now
                    nxt_v = cfg.vehicle.v_ref
                    nxt_x = cfg.traffic.x_spawn - nxt_v * self._steps[k]
                gap = (
                    min(max(nxt_x - half_l - fr.x(xk[0]), 0.0) / nxt_v, cfg.pedestrian.max_gap) if nxt_v > 1e-3 else cfg.pedestrian.max_gap
                )
                waiting = keep_states[k] == int(State.WAIT)
                if waiting:
                    not_waiting = np.nonzero(keep_states[: k + 1] != int(State.WAIT))[0]
                    waited = wait + (k + 1) * dt if len(not_waiting) == 0 else (k - not_waiting[-1]) * dt
                else:
                    waited = 0.0
                speed = 0.0 if waiting else self._walk_speed
                feats.append(feature_vector(cfg, gap, waited, xk[0], xk[1], speed))
                starts.append(k)
            if feats:
                ps = self._p_accept(np.stack(feats))
                branches += [(f"cross-gap-{i}", k + 1, float(p)) for i, (k, p) in enumerate(zip(starts, ps, strict=True))]
        modes, remaining = [], 1.0
        cov_xy = float(self._tracker.P[0, 1])
        far = cfg.road.far_sidewalk_y

        def mode(name: str, prob: float, mean: np.ndarray, states: np.ndarray) -> Mode:
            var, rects = self._mode_box(mean, states)  # with rectangle_growth = "drift" the drift toward the road stops at the curb
            return Mode(name, prob, states, mean, var, cov_xy, rects)

        for name, k0, p in branches:
            prob = remaining * p
            remaining *= 1.0 - p
            mean, states = keep_mean.copy(), keep_states.copy()
            start = pos if k0 == 0 else keep_mean[k0 - 1]
            _cross_rows(mean[k0:], states[k0:], float(start[0]), float(start[1]), self._cross_speed, self._steps[: n - k0], far)
            modes.append(mode(name, prob, mean, states))
        modes.insert(0, mode("keep", remaining, keep_mean, keep_states))
        return tuple(modes)


class ConstantVelocityPredictor:
    """The plain constant-velocity Kalman filter the hybrid predictor is compared against."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self._tracker = Tracker(cfg)

    def update(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean positions (N, 2) and rectangles (N, 4) over the horizon."""
        pos, vel = self._tracker.update(np.asarray(z, dtype=float))
        mean = pos[None, :] + vel[None, :] * self._tracker.steps[:, None]
        cov = self._tracker.horizon_cov()
        return mean, rectangles(self.cfg, mean, np.stack([cov[:, 0, 0], cov[:, 1, 1]], axis=1))
