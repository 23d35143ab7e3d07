import pytest

from bmpc.config import Config, ConfigError, config_hash, differences, from_dict, load_config, to_dict
from bmpc.pedestrian.gap_model import save_model
from tests.conftest import assert_user_error, run_cli


def test_defaults_are_table_ii(cfg):
    assert cfg.dt == 0.1 and cfg.horizon_steps == 50
    assert cfg.road.lane_center_y == -1.75 and cfg.road.destination_x == -120.0
    assert (cfg.vehicle.a_min_comf, cfg.vehicle.a_max_comf) == (-5.0, 2.0)
    assert (cfg.mpc.w_target, cfg.mpc.w_jerk, cfg.mpc.w_acc, cfg.mpc.w_speed) == (0.004, 8.0, 0.02, 0.01)
    assert (cfg.road.decision_zone_start, cfg.road.decision_zone_end) == (-3.0, 1.0)


def test_toml_and_overrides(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("horizon_steps = 40\n[mpc]\nw_speed = 0.5\n")
    cfg = load_config(f, {"mpc.w_jerk": 2})
    assert cfg.horizon_steps == 40 and cfg.mpc.w_speed == 0.5 and cfg.mpc.w_jerk == 2.0
    assert from_dict(to_dict(cfg)) == cfg


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"mpc.nope": 1}, "unknown config key 'mpc.nope'"),
        ({"dt": 0}, "'dt'"),
        ({"horizon_steps": 2.5}, "whole number"),
        ({"vehicle.a_min_comf": -20, "vehicle.a_min_hard": -10}, "a_min_hard <= vehicle.a_min_comf"),
        ({"mpc": 3}, "expected a table"),
    ],
)
def test_bad_config_is_a_clear_error(overrides, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_config(None, overrides)


def test_missing_or_broken_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("x = = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_hash_is_stable_and_sensitive():
    assert config_hash(Config()) == config_hash(load_config())
    assert config_hash(Config()) != config_hash(load_config(overrides={"mpc.w_speed": 0.02}))
    assert len(config_hash(Config())) == 16


def test_named_choices_and_switches(tmp_path):
    from bmpc.config import parse_override

    assert parse_override("predictor.mode_rule=threshold") == ("predictor.mode_rule", "threshold")
    assert parse_override('predictor.mode_rule="threshold"') == ("predictor.mode_rule", "threshold")
    assert parse_override("traffic.preroll=false") == ("traffic.preroll", False)
    cfg = load_config(None, dict([parse_override("mpc.terminal_target=fixed"), parse_override("traffic.preroll=false")]))
    assert cfg.mpc.terminal_target == "fixed" and cfg.traffic.preroll is False
    f = tmp_path / "c.toml"
    f.write_text('[predictor]\nmode_rule = "threshold"\nrectangle_growth = "isotropic"\n[traffic]\nt_min_role = "spawn-clamp"\n')
    cfg = load_config(f)
    assert (cfg.predictor.mode_rule, cfg.predictor.rectangle_growth, cfg.traffic.t_min_role) == ("threshold", "isotropic", "spawn-clamp")
    assert from_dict(to_dict(cfg)) == cfg and config_hash(cfg) != config_hash(Config())


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"predictor.mode_rule": "bogus"}, "expected one of 'risk-budget', 'threshold', got 'bogus'"),
        ({"predictor.mode_rule": 1}, "'predictor.mode_rule': expected one of"),
        ({"traffic.preroll": 1}, "'traffic.preroll': expected true or false"),
        ({"traffic.preroll": "yes"}, "expected true or false"),
        ({"mpc.w_speed": True}, "expected a number"),
        ({"mpc.w_speed": "fast"}, "expected a number"),
    ],
)
def test_bad_choice_or_switch(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(None, overrides)


def test_defaults_are_the_papers_reading(cfg):
    """Every mode is an obstacle (risk budget 0); t_min is the headway between AVs, not a spawn clamp."""
    assert (cfg.predictor.mode_rule, cfg.predictor.risk_budget) == ("risk-budget", 0.0)
    assert (cfg.traffic.t_min_role, cfg.traffic.min_time_gap) == ("headway", 2.0)
    assert not hasattr(cfg.vehicle, "headway_s")


def test_differences_name_changed_and_new_keys():
    old = to_dict(load_config(None, {"mpc.w_speed": 0.02}))
    del old["mpc"]["crosswalk_clearance"]  # as a configuration written before the key existed
    new = to_dict(load_config(None, {"view.x_min": -30.0}))
    assert differences(old, new) == ["mpc.w_speed=0.01", "mpc.crosswalk_clearance=1.0 (new)"]
    assert differences(new, new) == []


def test_a_zero_comfortable_deceleration_is_refused_not_divided_by(tmp_path):
    # issue 24, case 2: the headway check brakes with a_min_comf; 0 used to raise ZeroDivisionError
    proc = run_cli("simulate", "--n", "1", "--out", str(tmp_path / "z"), "--set", "vehicle.a_min_comf=0")
    assert_user_error(proc, "vehicle.a_min_comf")
    assert not (tmp_path / "z").exists()


def test_eval_ped_refuses_a_horizon_shorter_than_it_judges(tmp_path, model):
    # issue 24, case 2: horizon_steps = 5 used to raise IndexError
    save_model(model, tmp_path / "m.skops")
    proc = run_cli(
        "eval-ped", "--sessions", "3", "--model", str(tmp_path / "m.skops"), "--out", str(tmp_path / "e.json"), "--set", "horizon_steps=5"
    )
    assert_user_error(proc, "horizon_steps")
    assert not (tmp_path / "e.json").exists()
