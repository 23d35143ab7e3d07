"""Ranges that mean what they say: every numeric configuration key, drawn across its documented
range one at a time (the ends included), either is refused as a configuration (one line) or runs
the pieces of simulate, synth-ped, eval-ped, scenarios and bench without an exception."""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bmpc.bench import run_bench
from bmpc.config import Config, ConfigError, load_config
from bmpc.pedestrian.evaluate import evaluate_sessions
from bmpc.pedestrian.synth import synthesize
from bmpc.scenario.spec import ScenarioError, load_library, runs
from bmpc.sim.episode import run_episode
from bmpc.sim.scenarios import run_one


def numeric_keys() -> list[tuple[str, float, float, bool]]:
    """(dotted key, lo, hi, whole numbers) of every numeric key with a documented range."""
    out = []
    cfg = Config()
    for section in dataclasses.fields(cfg):
        value = getattr(cfg, section.name)
        fields = (
            [(f"{section.name}.{f.name}", f, getattr(value, f.name)) for f in dataclasses.fields(value)]
            if dataclasses.is_dataclass(value)
            else [(section.name, section, value)]
        )
        for key, f, default in fields:
            lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
            if key.startswith("view.") or isinstance(default, bool | str) or lo is None or hi is None:
                continue
            out.append((key, float(lo), float(min(hi, 1e4)), isinstance(default, int)))
    return out


KEYS = numeric_keys()
CHEAP = {"sim.time_cap": 10.0, "synth.time_cap": 20.0}  # short runs; the key under test overrides these


@st.composite
def one_key(draw):
    key, lo, hi, whole = draw(st.sampled_from(KEYS))
    value = draw(st.sampled_from([lo, hi]) | (st.integers(int(lo), int(hi)) if whole else st.floats(lo, hi)))
    return key, int(value) if whole else float(value)


def test_the_keys_are_found():
    names = {k for k, *_ in KEYS}
    assert {"dt", "horizon_steps", "vehicle.a_min_comf", "pedestrian.critical_gap_sd", "synth.anticipation"} <= names


@pytest.mark.slow
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(kv=one_key())
def test_every_key_across_its_range_runs_or_is_refused(model, kv):
    key, value = kv
    try:
        cfg = load_config(None, {**CHEAP, key: value})
    except ConfigError as exc:
        assert "\n" not in str(exc)  # refused as a configuration: one line, the CLI's exit 2
        return
    for controller in ("bmpc", "baseline"):  # what simulate's workers run
        run_episode(cfg, model, controller, 0, 0)
    synthesize(cfg, 1, 0)  # synth-ped's study sessions and the simulation's own
    table2, _ = synthesize(cfg, 1, 0, conditions="table2")
    if cfg.horizon_s >= 5.0 - 1e-9:  # eval-ped refuses shorter horizons with one line (tested elsewhere)
        evaluate_sessions(cfg, model, table2.to_pandas(), np.random.default_rng(0))
    run_bench(cfg, model, n=1, mi_samples=1)
    try:
        library = load_library(cfg)  # the library's speeds and scripts are checked against cfg
    except ScenarioError as exc:
        assert "\n" not in str(exc)
        return
    (run,) = runs(library, ["ncap-near-25@30"])
    run_one(cfg, model, run, "bmpc")
