"""bmpc fit-behaviour: the behaviour's parameters recovered from decisions made with known ones."""

import dataclasses
import tomllib

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bmpc.config import Config, load_config
from bmpc.pedestrian.behaviour import critical_gap_mean
from bmpc.pedestrian.features import FEATURES
from bmpc.pedestrian.fit import fit_behaviour
from tests.conftest import assert_user_error, run_cli

TRUTH = {"walk_speed_nominal": 1.25, "startup_time": 0.6, "rolling_gain": 0.4, "crosswalk_penalty": 0.3, "wait_gain": 0.02}
SIGMA, TAU = 1.5, 0.7


def _known(people=40, per_person=90, seed=3):
    """Decisions of ``people`` people with critical gap mu(f) + u + sigma e, u ~ N(0, TAU)."""
    cfg = Config()
    cfg = dataclasses.replace(
        cfg, pedestrian=dataclasses.replace(cfg.pedestrian, **TRUTH, impatience=0.0, critical_gap_sd=SIGMA, person_sd=TAU)
    )
    rng = np.random.default_rng(seed)
    n = people * per_person
    f = np.column_stack(
        [
            rng.uniform(1, 9, n),  # gap
            rng.exponential(15, n),  # wait
            rng.uniform(-0.3, 2.5, n),  # curb
            rng.uniform(0, 8, n),  # along the road
            rng.uniform(0, 1.5, n),  # speed
        ]
    )
    group = np.repeat(np.arange(people), per_person)
    u = TAU * rng.standard_normal(people)[group]
    accepted = f[:, 0] > critical_gap_mean(cfg, f) + u + SIGMA * rng.standard_normal(n)
    df = pd.DataFrame(f, columns=list(FEATURES))
    df.insert(0, "group", group)
    df.insert(0, "session", np.arange(n))
    df["accepted"] = accepted
    return cfg, df


def test_recovers_known_parameters_within_two_standard_errors():
    # one fixed draw; over draws the errors (estimate - truth) / se are about N(0, 1) for every parameter
    cfg, df = _known(seed=5)
    assert len(df) >= 3000 and df["group"].nunique() >= 30
    fit = fit_behaviour(df)
    b_curb = 1 / TRUTH["walk_speed_nominal"]
    truth = {
        "b0": (cfg.road.lane_width + cfg.pedestrian.clear_margin) * b_curb + TRUTH["startup_time"],
        "b_curb": b_curb,
        "b_cw": TRUTH["crosswalk_penalty"],
        "b_speed": TRUTH["rolling_gain"],
        "b_wait": TRUTH["wait_gain"],
        "sigma": SIGMA,
        "tau": TAU,
    }
    for name, value in truth.items():
        est, se = fit.estimates[name], fit.std_errors[name]
        assert 0 < se < 0.5, (name, se)
        assert abs(est - value) <= 2 * se, (name, est, value, se)


def test_fragment_is_a_config_that_reproduces_the_fit(tmp_path):
    _, df = _known(people=30, per_person=60, seed=4)
    fit = fit_behaviour(df)
    path = tmp_path / "behaviour.toml"
    path.write_text(fit.fragment(Config()))
    assert set(tomllib.loads(path.read_text())) == {"pedestrian"}
    fitted = load_config(path)
    f = df[list(FEATURES)].to_numpy()[:20]
    e = fit.estimates
    expected = e["b0"] + e["b_curb"] * np.maximum(f[:, 2], 0) + e["b_cw"] * f[:, 3] - e["b_speed"] * f[:, 4] + e["b_wait"] * f[:, 1]
    np.testing.assert_allclose(critical_gap_mean(fitted, f), expected, atol=1e-4)
    assert abs(fitted.pedestrian.critical_gap_sd - e["sigma"]) < 1e-4 and abs(fitted.pedestrian.person_sd - e["tau"]) < 1e-4


def test_command_prints_estimates_and_writes_the_fragment(tmp_path):
    _, df = _known(people=12, per_person=40, seed=5)
    folder = tmp_path / "d"
    folder.mkdir()
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), folder / "gap_decisions.parquet")
    proc = run_cli("fit-behaviour", "--data", str(folder), "--out", str(tmp_path / "b.toml"))
    assert proc.returncode == 0, proc.stderr
    assert "sigma" in proc.stdout and "12 people" in proc.stdout and "impatience" in proc.stdout
    assert load_config(tmp_path / "b.toml").pedestrian.impatience == 0.0
    proc = run_cli("synth-ped", "--sessions", "3", "--config", str(tmp_path / "b.toml"), "--out", str(tmp_path / "s"))
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("case", ["missing", "one-outcome", "column"])
def test_bad_input(tmp_path, case):
    folder = tmp_path / "d"
    _, df = _known(people=10, per_person=20, seed=6)
    if case != "missing":
        folder.mkdir()
        if case == "one-outcome":
            df["accepted"] = True
        else:
            df = df.drop(columns="speed_mps")
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False), folder / "gap_decisions.parquet")
    words = {"missing": ["gap_decisions.parquet"], "one-outcome": ["accepted"], "column": ["speed_mps"]}[case]
    assert_user_error(run_cli("fit-behaviour", "--data", str(folder), "--out", str(tmp_path / "b.toml")), *words)
    assert not (tmp_path / "b.toml").exists()
