"""bmpc sweep: settings, refusals (nothing written), and the sweep table from the run folders."""

import pandas as pd
import pytest

from bmpc.errors import InputError
from bmpc.pedestrian.gap_model import save_model
from bmpc.sweep import parse_vary, settings
from tests.conftest import assert_user_error, run_cli


def test_settings_each_and_product():
    varies = parse_vary(["predictor.risk_budget=0,0.1,0.5", "predictor.mode_rule=risk-budget,threshold"])
    each = [s.label for s in settings(None, {}, varies, each=True)]
    # the defaults once (risk_budget=0 and mode_rule=risk-budget are the defaults), then one key at a time
    assert each == ["default", "predictor.risk_budget=0.1", "predictor.risk_budget=0.5", "predictor.mode_rule=threshold"]
    product = settings(None, {}, varies, each=False)
    assert len(product) == 6 and len({s.config for s in product}) == 6
    assert product[0].config.predictor.risk_budget == 0.0 and product[-1].config.predictor.mode_rule == "threshold"


@pytest.mark.parametrize(
    ("vary", "words"),
    [
        (["predictor.nope=1,2"], "unknown config key 'predictor.nope'"),
        (["predictor.risk_budget=0,2"], "out of range"),
        (["predictor.risk_budget=0.1"], "at least two values"),
        (["predictor.mode_rule=threshold,bogus"], "expected one of"),
        (["predictor.risk_budget"], "KEY=V1,V2"),
    ],
)
def test_bad_vary(vary, words):
    with pytest.raises(InputError, match=words):
        settings(None, {}, parse_vary(vary), each=True)


def test_bad_vary_from_the_command_line_writes_nothing(tmp_path):
    out = tmp_path / "sweep"
    assert_user_error(run_cli("sweep", "--vary", "predictor.risk_budget=0,7", "--out", str(out)), "--vary", "risk_budget")
    assert_user_error(run_cli("sweep", "--vary", "mpc.nope=1,2", "--out", str(out)), "mpc.nope")
    assert_user_error(run_cli("sweep", "--vary", "mpc.w_speed=1", "--out", str(out)), "two values")
    assert not out.exists()


@pytest.mark.slow
def test_sweep_runs_every_setting_and_tabulates_the_claims(tmp_path, model):
    save_model(model, tmp_path / "m.skops")
    out = tmp_path / "sweep"
    args = ["sweep", "--n", "2", "--each", "--vary", "predictor.mode_rule=risk-budget,threshold", "--out", str(out)]
    proc = run_cli(*args, "--model", str(tmp_path / "m.skops"), "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    table = pd.read_csv(out / "sweep.csv")
    assert list(table["setting"]) == ["default", "predictor.mode_rule=threshold"]
    assert table["config_hash"].nunique() == 2
    for key in ("no_collisions", "d_ped", "t_des", "v_m", "j_m", "t_int", "abs_a_m", "baseline_short_gap_collisions", "slows_before_walk"):
        assert set(table[f"{key}_verdict"]) <= {"reproduced", "contradicted", "inconclusive"}, key
    for folder in ("00-default", "01-predictor.mode_rule=threshold"):
        assert len(list((out / folder / "recordings").rglob("*.rrd"))) == 4
        assert (out / folder / "report" / "table4.csv").exists()
    assert (out / "sweep.md").read_text().count("| predictor.mode_rule=threshold |") == 1 and (out / "sweep.png").stat().st_size > 0
    # the same episodes: the per-setting reports agree with the sweep row
    t3 = pd.read_csv(out / "01-predictor.mode_rule=threshold" / "report" / "table3.csv", index_col=0)
    assert table.loc[1, "collisions_bmpc"] == t3.loc["collisions", "bmpc"]
    # resuming a finished sweep runs nothing new and gives the same table
    again = run_cli(*args, "--model", str(tmp_path / "m.skops"), "--workers", "2", "--resume")
    assert again.returncode == 0, again.stderr
    pd.testing.assert_frame_equal(pd.read_csv(out / "sweep.csv"), table)
