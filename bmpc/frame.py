"""The pedestrian's frame: the paper's pedestrian, mirrored to wherever a pedestrian comes from.

The paper's pedestrian approaches on the near sidewalk (y < the AV lane) walking toward +x and
crosses toward +y. Every other pedestrian is that one mirrored: walking toward -x mirrors x about
the crosswalk centre (x = 0); starting on the far sidewalk mirrors y about the road's centre line
``c = (near_curb_y + far_curb_y) / 2``. The ground-truth behaviour, the features and the
predictor's automaton all work in *local* coordinates (those of the paper's pedestrian); the AVs,
the map and the recordings use *world* coordinates. Mirroring is its own inverse, so the same
``Frame`` maps both ways, and the identity frame returns its input unchanged (no arithmetic).

A far-side pedestrian crosses the other lanes first: the AV lane (the first, lowest y) is the
``n_lanes``-th lane they cross (``lanes_to_clear``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bmpc.config import Config

SIDES = ("near", "far")


@dataclass(frozen=True)
class Frame:
    side: str = "near"  # which sidewalk the pedestrian starts on
    direction: int = 1  # +1: walks toward +x (approaches from x < 0), -1: toward -x
    centre_y: float = 0.0  # the road's centre line (the mirror for the far side) [m]

    @staticmethod
    def of(cfg: Config, side: str = "near", direction: int = 1) -> Frame:
        if side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, got {side!r}")
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction!r}")
        road = cfg.road
        return Frame(side, direction, (road.near_curb_y + road.far_curb_y) / 2)

    @staticmethod
    def infer(cfg: Config, z: np.ndarray) -> Frame:
        """The frame of a pedestrian first seen at world position ``z``: the side of the road
        they are on, walking toward the crosswalk (x = 0)."""
        probe = Frame.of(cfg)
        return Frame.of(cfg, "near" if z[1] < probe.centre_y else "far", 1 if z[0] <= 0 else -1)

    @property
    def mirrored_x(self) -> bool:
        return self.direction < 0

    @property
    def mirrored_y(self) -> bool:
        return self.side == "far"

    @property
    def crossing_sign(self) -> int:
        """+1 when crossing means walking toward +y in the world, -1 otherwise."""
        return -1 if self.mirrored_y else 1

    def x(self, x):
        return -x if self.mirrored_x else x

    def y(self, y):
        return 2 * self.centre_y - y if self.mirrored_y else y

    def vx(self, vx):
        return -vx if self.mirrored_x else vx

    def vy(self, vy):
        return -vy if self.mirrored_y else vy

    def point(self, p: np.ndarray) -> np.ndarray:
        """A position (2,) or positions (n, 2), mapped to the other frame."""
        return self._pairs(p, self.x, self.y)

    def velocity(self, v: np.ndarray) -> np.ndarray:
        return self._pairs(v, self.vx, self.vy)

    def _pairs(self, p: np.ndarray, fx, fy) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        if not (self.mirrored_x or self.mirrored_y):
            return p
        out = p.copy()
        out[..., 0] = fx(p[..., 0])
        out[..., 1] = fy(p[..., 1])
        return out

    def rects(self, r: np.ndarray) -> np.ndarray:
        """Rectangles (n, 4) of x_min, x_max, y_min, y_max, mapped (a mirror swaps min and max)."""
        r = np.asarray(r, dtype=float)
        if not (self.mirrored_x or self.mirrored_y):
            return r
        out = r.copy()
        if self.mirrored_x:
            out[..., 0], out[..., 1] = -r[..., 1], -r[..., 0]
        if self.mirrored_y:
            out[..., 2], out[..., 3] = self.y(r[..., 3]), self.y(r[..., 2])
        return out

    def lane_y(self, cfg: Config) -> tuple[float, float]:
        """(y_min, y_max) of the AV lane in this frame's local coordinates [m]."""
        lo, hi = cfg.road.lane_y
        return (self.y(hi), self.y(lo)) if self.mirrored_y else (lo, hi)

    def lanes_to_clear(self, cfg: Config) -> int:
        """Lanes a crossing pedestrian has walked when they have cleared the AV lane."""
        return cfg.road.n_lanes if self.mirrored_y else 1


NEAR = Frame()  # the paper's pedestrian (identity); Frame.of(cfg) for a configured road
