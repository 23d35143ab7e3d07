"""``bmpc sweep``: the same seeded episodes, both controllers, for every setting of a few config keys.

A *setting* is a set of overrides (``key=value``) on top of the configuration given. ``--vary
KEY=V1,V2,...`` names a key and at least two values; the settings are every combination of the
values of every ``--vary``, or, with ``each``, the defaults plus one key at a time at each of its
values (the others at their defaults). Settings that give the same effective configuration (a value
equal to the default) are run once. Each setting is one run folder under DIR
(``DIR/<NN>-<label>``, the same layout as ``bmpc simulate``), all on one Dask cluster; then each is
reported (``DIR/<NN>-<label>/report/``) and ``DIR/sweep.{csv,md}`` and ``DIR/sweep.png`` gather every
claim's paired estimate, interval and verdict per setting, with the collisions, fallbacks and AV-AV
overlaps per controller.

``DIR/sweep.csv``: one row per setting: ``setting`` (label), ``overrides`` (JSON), ``config_hash``,
then per claim key K (``bmpc.analysis.tables.claims``) ``K_estimate``, ``K_lo``, ``K_hi``,
``K_verdict``, then ``collisions_<controller>``, ``fallbacks_<controller>``,
``av_overlaps_<controller>``, ``crossings``.
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from bmpc.config import Config, ConfigError, config_hash, load_config, parse_override
from bmpc.controllers import CONTROLLERS
from bmpc.errors import InputError

SWEEP_CSV, SWEEP_MD, SWEEP_PNG = "sweep.csv", "sweep.md", "sweep.png"


@dataclass(frozen=True)
class Setting:
    label: str
    overrides: dict[str, Any]
    config: Config

    def folder(self, root: Path, i: int) -> Path:
        safe = re.sub(r"[^A-Za-z0-9_.=,+-]", "_", self.label)
        return Path(root) / f"{i:02d}-{safe}"


def parse_vary(texts: list[str]) -> list[tuple[str, list[Any]]]:
    """``KEY=V1,V2,...`` per text; each value is read like a ``--set`` value."""
    out: list[tuple[str, list[Any]]] = []
    for text in texts:
        if "=" not in text:
            raise InputError(f"--vary {text!r}: expected KEY=V1,V2,...")
        key, raw = text.split("=", 1)
        key = key.strip()
        values = [v.strip() for v in raw.split(",")]
        if len(values) < 2 or any(not v for v in values):
            raise InputError(f"--vary {text!r}: give at least two values, separated by commas")
        if key in (k for k, _ in out):
            raise InputError(f"--vary {key}: named twice")
        try:
            out.append((key, [parse_override(f"{key}={v}")[1] for v in values]))
        except ConfigError as exc:
            raise InputError(f"--vary {text!r}: {exc}") from None
    if not out:
        raise InputError("--vary: give at least one KEY=V1,V2,...")
    return out


def _fmt(v: Any) -> str:
    return str(v).lower() if isinstance(v, bool) else str(v)


def settings(
    base_path: Path | None, base_overrides: dict[str, Any], varies: list[tuple[str, list[Any]]], each: bool, profile: str | None = None
) -> list[Setting]:
    """Every setting of the sweep, validated (a bad key or value is an InputError naming --vary)."""
    if each:
        combos: list[dict[str, Any]] = [{}] + [{k: v} for k, values in varies for v in values]
    else:
        keys = [k for k, _ in varies]
        combos = [dict(zip(keys, vs, strict=True)) for vs in itertools.product(*[v for _, v in varies])]
    out: list[Setting] = []
    seen: set[str] = set()
    for combo in combos:
        try:
            cfg = load_config(base_path, {**base_overrides, **combo}, profile)
        except ConfigError as exc:
            pairs = ",".join(f"{k}={_fmt(v)}" for k, v in combo.items())
            raise InputError(f"--vary {pairs}: {exc}") from None
        h = config_hash(cfg)
        if h in seen:
            continue
        seen.add(h)
        label = ",".join(f"{k}={_fmt(v)}" for k, v in combo.items()) or "default"
        out.append(Setting(label, combo, cfg))
    if len(out) < 2:
        raise InputError("--vary: every value gives the same configuration; nothing to compare")
    return out


def run_sweep(
    settings_: list[Setting],
    model_path: Path,
    out_dir: Path,
    n: int,
    seed: int,
    workers: int,
    scheduler: str | None,
    resume: bool,
    on_setting: Callable[[int, Setting], None] | None = None,
    on_result: Callable | None = None,
) -> pd.DataFrame:
    """Simulate and report every setting; writes and returns the sweep table."""
    import contextlib

    from bmpc.analysis.report import make_report
    from bmpc.sim.runner import SYNCHRONOUS, dask_client, simulate, validate_run

    out_dir = Path(out_dir)
    folders = [s.folder(out_dir, i) for i, s in enumerate(settings_)]
    for s, folder in zip(settings_, folders, strict=True):  # every check before anything is written
        validate_run(s.config, model_path, folder, n, CONTROLLERS, workers, resume, seed=seed)
    rows = []
    with contextlib.nullcontext() if scheduler == SYNCHRONOUS else dask_client(workers, scheduler) as client:
        for i, (s, folder) in enumerate(zip(settings_, folders, strict=True)):
            if on_setting is not None:
                on_setting(i, s)
            simulate(
                s.config,
                model_path,
                folder,
                n,
                seed,
                workers=workers,
                scheduler=scheduler,
                resume=resume,
                on_result=on_result,
                client=client,
            )
    for s, folder in zip(settings_, folders, strict=True):
        rep = make_report(folder)
        row: dict[str, Any] = {"setting": s.label, "overrides": json.dumps(s.overrides, sort_keys=True), "config_hash": rep.config_hash}
        for _, c in rep.claims.iterrows():
            for field in ("estimate", "lo", "hi", "verdict"):
                row[f"{c['key']}_{field}"] = c[field]
        t3 = rep.table3
        for c in CONTROLLERS:
            row[f"collisions_{c}"] = int(t3.loc["collisions", c])
            row[f"fallbacks_{c}"] = int(t3.loc["fallbacks", c])
            row[f"av_overlaps_{c}"] = int(t3.loc["AV-AV overlaps", c])
        row["crossings"] = int(t3.loc["crossings (accepted gaps)", "bmpc"])
        rows.append(row)
    table = pd.DataFrame(rows)
    write_sweep(table, rep.claims[["key", "claim"]], out_dir)
    return table


def write_sweep(table: pd.DataFrame, claim_names: pd.DataFrame, out_dir: Path) -> None:
    from bmpc.analysis.figures import sweep_figure
    from bmpc.analysis.tables import to_markdown
    from bmpc.io import write_bytes_atomic

    write_bytes_atomic(Path(out_dir) / SWEEP_CSV, table.to_csv(index=False).encode())
    md = pd.DataFrame({"setting": table["setting"]})
    for key in claim_names["key"]:
        est, lo, hi, verdict = (table[f"{key}_{f}"] for f in ("estimate", "lo", "hi", "verdict"))
        md[key] = [_cell(*v) for v in zip(est, lo, hi, verdict, strict=True)]
    for what in ("collisions", "fallbacks"):
        md[what] = [f"{b} / {s}" for b, s in zip(table[f"{what}_bmpc"], table[f"{what}_baseline"], strict=True)]
    legend = "\n".join(f"- `{k}`: {c}" for k, c in zip(claim_names["key"], claim_names["claim"], strict=True))
    text = (
        "Each cell: the verdict (R reproduced, C contradicted, I inconclusive) and the paired estimate [95 % CI]; "
        "collisions and fallbacks as B-MPC / baseline.\n\n" + to_markdown(md, index=False) + "\n\n" + legend + "\n"
    )
    write_bytes_atomic(Path(out_dir) / SWEEP_MD, text.encode())
    sweep_figure(table, claim_names, Path(out_dir) / SWEEP_PNG)


def _cell(est: float, lo: float, hi: float, verdict: str) -> str:
    mark = {"reproduced": "R", "contradicted": "C", "inconclusive": "I"}.get(verdict, "?")
    if pd.isna(lo) or pd.isna(hi):
        return f"{mark} {est:.3g}"
    return f"{mark} {est:+.3g} [{lo:+.3g}, {hi:+.3g}]"
