"""The scenario library: declarative entries, validated into typed specs.

The library is a TOML file (default: ``library.toml`` beside this module; ``bmpc scenarios
--library FILE`` reads another). An optional ``[defaults]`` table gives scenario keys every entry
inherits; each ``[[scenario]]`` is one entry:

| key | meaning |
|---|---|
| ``name`` | unique, letters, digits and ``-`` |
| ``about`` | one line: what it tests |
| ``speeds_kmh`` | the AV test speeds: one run per speed (the AV's initial speed and ``vehicle.v_ref``) |
| ``av_start_s`` | the AV under test starts this many seconds (at the test speed) before the crosswalk |
| ``lead_gaps_s`` | AVs ahead of the AV under test, each this many seconds ahead of the one behind (default none) |
| ``time_cap_s`` | the run ends here at the latest [s] |
| ``occluder`` | ``[x_min, x_max, y_min, y_max]`` (world): a parked vehicle that hides pedestrians with ``hidden = true`` |
| ``set`` | configuration overrides for this entry (``{"pedestrian.body_size" = 0.4}``) |
| ``criterion`` | pass/fail rule; ``"ideal-braking"`` (the only one, ``bmpc.analysis.scenarios``) |
| ``impact_margin_mps`` | the rule's allowance over ideal braking's impact speed [m/s] |
| ``pedestrian`` | one or more tables: ``side`` (near/far), ``direction`` (+1/-1), ``start`` ``[x, y]``, |
| | ``speed_kmh``, ``arrival_s``, ``hidden`` (true: behind the occluder), ``script`` (below) |

A pedestrian's ``start`` and every ``walk`` target are in their own frame (``bmpc.frame``: the
paper's pedestrian's coordinates, mirrored for other origins). ``script`` is a list of legs, one key
each (plus ``speed_kmh`` on a walk): ``{walk = [x, y]}`` walk straight there; ``{wait = s}`` stand
for s seconds; ``{until = t}`` stand until time t; ``{gap = true}`` stand until the next gap starts
(an AV passes them); ``{impact = f}`` stand until walking on (the walk legs that follow) would
bring them to fraction f of the AV's width (from their side) just as its front gets there, had the
AV under test kept its initial speed (Euro NCAP's impact point). The script's end is the pedestrian's exit.

Errors name the file, the entry and the key (``ScenarioError``, an ``InputError``: exit 2).
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bmpc.config import Config, ConfigError, load_config, to_dict
from bmpc.errors import InputError
from bmpc.frame import Frame

LIBRARY = Path(__file__).with_name("library.toml")
# A scenario folder (``bmpc scenarios --out DIR``): DIR/INDEX_FILE names the runs, DIR/LIBRARY_COPY is the library as run.
INDEX_FILE = "scenarios.json"
LIBRARY_COPY = "library.toml"
CRITERIA = ("ideal-braking",)
LEG_KINDS = ("walk", "wait", "until", "gap", "impact")
SCENE_X, SCENE_Y = 100.0, 20.0  # [m] where a pedestrian may be, |x| and |y|
SCENARIO_KEYS = {
    "name",
    "about",
    "speeds_kmh",
    "av_start_s",
    "lead_gaps_s",
    "time_cap_s",
    "occluder",
    "set",
    "criterion",
    "impact_margin_mps",
    "pedestrian",
}
PEDESTRIAN_KEYS = {"side", "direction", "start", "speed_kmh", "arrival_s", "hidden", "script"}


class ScenarioError(InputError):
    """A scenario entry is invalid (unknown key, wrong type, impossible geometry)."""


@dataclass(frozen=True)
class Leg:
    kind: str  # one of LEG_KINDS
    value: Any  # walk: (x, y); wait/until: seconds; gap: True; impact: fraction
    speed: float | None = None  # walk only: [m/s], None = the pedestrian's speed


@dataclass(frozen=True)
class PedestrianSpec:
    side: str
    direction: int
    start: tuple[float, float]
    speed: float  # [m/s]
    script: tuple[Leg, ...]
    arrival_s: float = 0.0
    hidden: bool = False


@dataclass(frozen=True)
class Scenario:
    name: str
    about: str
    speeds_kmh: tuple[float, ...]
    pedestrians: tuple[PedestrianSpec, ...]
    av_start_s: float = 6.0
    lead_gaps_s: tuple[float, ...] = ()
    time_cap_s: float = 60.0
    occluder: tuple[float, float, float, float] | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    criterion: str = "ideal-braking"
    impact_margin_mps: float = 1.0

    def config(self, base: Config, speed_kmh: float) -> Config:
        """The configuration of one run: ``base``, this entry's ``set``, the test speed as v_ref."""
        data = to_dict(base)
        data.pop("view")
        flat = _flatten(data)
        flat.update(self.overrides)
        flat["vehicle.v_ref"] = speed_kmh / 3.6
        flat["sim.time_cap"] = self.time_cap_s
        return load_config(None, flat)


@dataclass(frozen=True)
class Run:
    """One scenario at one test speed: ``index`` is its place in the library's order."""

    index: int
    scenario: Scenario
    speed_kmh: float

    @property
    def name(self) -> str:
        return f"{self.scenario.name}@{self.speed_kmh:g}"

    @property
    def speed(self) -> float:
        return self.speed_kmh / 3.6


def _flatten(data: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


class _Where:
    """Builds error messages that name the file, the entry and the key."""

    def __init__(self, path: Path, entry: str) -> None:
        self.path, self.entry = path, entry

    def error(self, key: str, text: str) -> ScenarioError:
        return ScenarioError(f"{self.path}: scenario {self.entry}: '{key}' {text}")

    def number(self, value: Any, key: str, lo: float | None = None, hi: float | None = None, open_lo: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number, got {value!r}")
        v = float(value)
        if lo is not None and (v < lo or (open_lo and v <= lo)):
            raise self.error(key, f"must be {'>' if open_lo else '>='} {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            raise self.error(key, f"must be <= {hi:g}, got {v:g}")
        return v

    def numbers(self, value: Any, key: str, n: int | None = None, **kw) -> tuple[float, ...]:
        if not isinstance(value, list) or (n is not None and len(value) != n) or (n is None and not value):
            raise self.error(key, f"must be a list of {n if n else 'one or more'} numbers, got {value!r}")
        return tuple(self.number(v, key, **kw) for v in value)


def _legs(where: _Where, raw: Any, key: str) -> tuple[Leg, ...]:
    if not isinstance(raw, list) or not raw:
        raise where.error(key, "must be a non-empty list of legs, e.g. [{walk = [0.0, 4.0]}]")
    legs = []
    for i, leg in enumerate(raw):
        k = f"{key}[{i}]"
        if not isinstance(leg, dict):
            raise where.error(k, f"must be a table such as {{wait = 1.0}}, got {leg!r}")
        kinds = [n for n in leg if n in LEG_KINDS]
        extra = set(leg) - set(LEG_KINDS) - {"speed_kmh"}
        if extra:
            raise where.error(k, f"has unknown key(s) {', '.join(sorted(extra))} (legs: {', '.join(LEG_KINDS)})")
        if len(kinds) != 1:
            raise where.error(k, f"must have exactly one of {', '.join(LEG_KINDS)}")
        kind = kinds[0]
        if "speed_kmh" in leg and kind != "walk":
            raise where.error(k, "'speed_kmh' belongs to a walk leg only")
        value = leg[kind]
        if kind == "walk":
            x, y = where.numbers(value, f"{k}.walk", 2)
            if abs(x) > SCENE_X or abs(y) > SCENE_Y:
                raise where.error(f"{k}.walk", f"target ({x:g}, {y:g}) is outside the scene (|x| <= {SCENE_X:g}, |y| <= {SCENE_Y:g} m)")
            speed = where.number(leg["speed_kmh"], f"{k}.speed_kmh", 0, 40, open_lo=True) / 3.6 if "speed_kmh" in leg else None
            legs.append(Leg("walk", (x, y), speed))
        elif kind in ("wait", "until"):
            legs.append(Leg(kind, where.number(value, f"{k}.{kind}", 0, 1e4)))
        elif kind == "gap":
            if value is not True:
                raise where.error(f"{k}.gap", f"must be true, got {value!r}")
            legs.append(Leg("gap", True))
        else:
            legs.append(Leg("impact", where.number(value, f"{k}.impact", 0, 1)))
    return tuple(legs)


def _pedestrian(cfg: Config, where: _Where, raw: Any, i: int) -> PedestrianSpec:
    key = f"pedestrian[{i}]"
    if not isinstance(raw, dict):
        raise where.error(key, "must be a table")
    extra = set(raw) - PEDESTRIAN_KEYS
    if extra:
        raise where.error(key, f"has unknown key(s) {', '.join(sorted(extra))} (known: {', '.join(sorted(PEDESTRIAN_KEYS))})")
    for required in ("start", "speed_kmh", "script"):
        if required not in raw:
            raise where.error(f"{key}.{required}", "is missing")
    side = raw.get("side", "near")
    if side not in ("near", "far"):
        raise where.error(f"{key}.side", f"must be 'near' or 'far', got {side!r}")
    direction = raw.get("direction", 1)
    if direction not in (1, -1) or isinstance(direction, bool):
        raise where.error(f"{key}.direction", f"must be 1 or -1, got {direction!r}")
    start = where.numbers(raw["start"], f"{key}.start", 2)
    road = cfg.road
    if start[1] >= road.near_curb_y:
        raise where.error(f"{key}.start", f"y = {start[1]:g} is on the road (their curb is at y = {road.near_curb_y:g} in their frame)")
    if abs(start[0]) > SCENE_X or abs(start[1]) > SCENE_Y:
        raise where.error(f"{key}.start", "is outside the scene")
    hidden = raw.get("hidden", False)
    if not isinstance(hidden, bool):
        raise where.error(f"{key}.hidden", f"must be true or false, got {hidden!r}")
    script = _legs(where, raw["script"], f"{key}.script")
    if not any(leg.kind == "walk" for leg in script):
        raise where.error(f"{key}.script", "has no walk leg: the pedestrian would never move")
    lane = Frame.of(cfg, side, direction).lane_y(cfg)
    for j, leg in enumerate(script):
        if leg.kind == "impact":
            ys = [next((lg.value for lg in reversed(script[:j]) if lg.kind == "walk"), start)[1]]
            for lg in script[j + 1 :]:
                if lg.kind != "walk":
                    break
                ys.append(lg.value[1])
            if not (min(ys) < lane[0] and max(ys) > lane[1]):
                raise where.error(f"{key}.script[{j}].impact", "must be followed by walk legs across the AV lane")
    return PedestrianSpec(
        side=side,
        direction=int(direction),
        start=start,
        speed=where.number(raw["speed_kmh"], f"{key}.speed_kmh", 0, 40, open_lo=True) / 3.6,
        script=script,
        arrival_s=where.number(raw.get("arrival_s", 0.0), f"{key}.arrival_s", 0, 1e4),
        hidden=hidden,
    )


def parse(cfg: Config, raw: dict, path: Path, defaults: dict | None = None) -> Scenario:
    """One validated entry (``defaults`` first, then the entry's own keys)."""
    entry = {**(defaults or {}), **raw}
    name = entry.get("name")
    where = _Where(path, repr(name) if isinstance(name, str) else "(unnamed)")
    extra = set(entry) - SCENARIO_KEYS
    if extra:
        raise where.error(sorted(extra)[0], f"is not a scenario key (known: {', '.join(sorted(SCENARIO_KEYS))})")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9-]*", name):
        raise where.error("name", f"must be a name of letters, digits and '-', got {name!r}")
    for required in ("speeds_kmh", "pedestrian"):
        if required not in entry:
            raise where.error(required, "is missing")
    about = entry.get("about", "")
    if not isinstance(about, str):
        raise where.error("about", "must be a string")
    speeds = where.numbers(entry["speeds_kmh"], "speeds_kmh", lo=0, hi=3.6 * cfg.vehicle.v_max, open_lo=True)
    twice = sorted({v for v in speeds if list(speeds).count(v) > 1})
    if twice:
        raise where.error("speeds_kmh", f"{twice[0]:g} km/h is listed twice (one run per speed, named {name}@{twice[0]:g})")
    leads = tuple(where.numbers(entry["lead_gaps_s"], "lead_gaps_s", lo=0, open_lo=True)) if entry.get("lead_gaps_s") else ()
    occluder = None
    if "occluder" in entry:
        x0, x1, y0, y1 = where.numbers(entry["occluder"], "occluder", 4)
        if x0 >= x1 or y0 >= y1:
            raise where.error("occluder", "must be [x_min, x_max, y_min, y_max] with x_min < x_max and y_min < y_max")
        lane = cfg.road.lane_y
        if y0 < lane[1] and y1 > lane[0]:
            raise where.error("occluder", f"overlaps the AV lane (y in [{lane[0]:g}, {lane[1]:g}]): the AV would drive through it")
        occluder = (x0, x1, y0, y1)
    overrides = entry.get("set", {})
    if not isinstance(overrides, dict):
        raise where.error("set", 'must be a table of config keys, e.g. {"pedestrian.body_size" = 0.4}')
    try:
        load_config(None, dict(overrides))
    except ConfigError as exc:
        raise where.error("set", f"is not a valid configuration: {exc}") from None
    criterion = entry.get("criterion", "ideal-braking")
    if criterion not in CRITERIA:
        raise where.error("criterion", f"must be one of {', '.join(CRITERIA)}, got {criterion!r}")
    peds = entry["pedestrian"]
    if not isinstance(peds, list) or not peds:
        raise where.error("pedestrian", "must be one or more [[scenario.pedestrian]] tables")
    specs = tuple(_pedestrian(cfg, where, p, i) for i, p in enumerate(peds))
    if any(p.hidden for p in specs) and occluder is None:
        raise where.error("occluder", "is missing: a pedestrian is hidden, but nothing hides them")
    for i, p in enumerate(specs):
        if occluder is not None:
            fr = Frame.of(cfg, p.side, p.direction)
            wx, wy = fr.x(p.start[0]), fr.y(p.start[1])
            if occluder[0] <= wx <= occluder[1] and occluder[2] <= wy <= occluder[3]:
                raise where.error(f"pedestrian[{i}].start", "is inside the occluder")
    scenario = Scenario(
        name=name,
        about=about,
        speeds_kmh=speeds,
        pedestrians=specs,
        av_start_s=where.number(entry.get("av_start_s", 6.0), "av_start_s", 0, 120, open_lo=True),
        lead_gaps_s=leads,
        time_cap_s=where.number(entry.get("time_cap_s", 60.0), "time_cap_s", 10, 10000),
        occluder=occluder,
        overrides=dict(overrides),
        criterion=criterion,
        impact_margin_mps=where.number(entry.get("impact_margin_mps", 1.0), "impact_margin_mps", 0, 50),
    )
    for i, p in enumerate(specs):
        if p.arrival_s >= scenario.time_cap_s:
            raise where.error(f"pedestrian[{i}].arrival_s", f"{p.arrival_s:g} s is not before time_cap_s ({scenario.time_cap_s:g} s)")
    for s in speeds:
        try:
            run_cfg = scenario.config(cfg, s)
        except ConfigError as exc:
            raise where.error("speeds_kmh", f"{s:g} km/h: {exc}") from None
        need = run_cfg.vehicle.length / (s / 3.6)  # [s] a gap shorter than this puts an AV onto the one ahead
        for i, g in enumerate(leads):
            if g < need:
                length = run_cfg.vehicle.length
                raise where.error(
                    f"lead_gaps_s[{i}]", f"{g:g} s at {s:g} km/h overlaps the AV ahead ({length:g} m long AVs need >= {need:.3g} s)"
                )
    return scenario


def load_library(cfg: Config, path: Path | str | None = None) -> list[Scenario]:
    """Every entry of the library at ``path`` (default ``LIBRARY``), validated, in file order."""
    path = Path(path) if path is not None else LIBRARY
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario library not found") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return parse_library(cfg, text, path)


def parse_library(cfg: Config, text: str, path: Path) -> list[Scenario]:
    """Every entry of a library's TOML ``text``, validated, in order; errors name ``path``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    extra = set(data) - {"defaults", "scenario"}
    if extra:
        raise ScenarioError(f"{path}: unknown top-level key(s) {', '.join(sorted(extra))} (expected [defaults] and [[scenario]])")
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict) or "name" in defaults or "pedestrian" in defaults:
        raise ScenarioError(f"{path}: [defaults] must be a table of scenario keys other than name and pedestrian")
    entries = data.get("scenario", [])
    if not isinstance(entries, list) or not entries:
        raise ScenarioError(f"{path}: no [[scenario]] entries")
    out = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise ScenarioError(f"{path}: scenario entry {i} is not a table")
        out.append(parse(cfg, e, path, defaults))
    names = [s.name for s in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ScenarioError(f"{path}: scenario name(s) used twice: {', '.join(dup)}")
    return out


def runs(library: list[Scenario], only: list[str] | None = None) -> list[Run]:
    """One run per scenario and test speed, numbered in library order; ``only`` keeps the named
    scenarios (``NAME`` every speed, ``NAME@SPEED`` one)."""
    every = []
    for s in library:
        for v in s.speeds_kmh:
            every.append(Run(len(every), s, v))
    if not only:
        return every
    known = {r.name for r in every} | {s.name for s in library}
    unknown = [o for o in only if o not in known]
    if unknown:
        raise ScenarioError(f"--only: unknown scenario {unknown[0]!r} (known: {', '.join(s.name for s in library)})")
    return [r for r in every if r.name in only or r.scenario.name in only]
