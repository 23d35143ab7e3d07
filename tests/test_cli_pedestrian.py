"""The pedestrian commands as a user runs them: reproducible files, clear errors, no partial output."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bmpc.pedestrian.gap_model import save_model
from tests.conftest import assert_user_error, run_cli


def test_same_seed_gives_identical_files(tmp_path):
    for d in ("A", "B"):
        proc = run_cli("synth-ped", "--sessions", "30", "--seed", "7", "--out", str(tmp_path / d))
        assert proc.returncode == 0, proc.stderr
    for name in ("trajectories.parquet", "gap_decisions.parquet"):
        assert (tmp_path / "A" / name).read_bytes() == (tmp_path / "B" / name).read_bytes()
    other = run_cli("synth-ped", "--sessions", "30", "--seed", "8", "--out", str(tmp_path / "C"))
    assert other.returncode == 0
    assert (tmp_path / "C" / "trajectories.parquet").read_bytes() != (tmp_path / "A" / "trajectories.parquet").read_bytes()
    schema = pq.read_schema(tmp_path / "A" / "trajectories.parquet")
    assert {"session", "t", "x", "y", "vx", "vy", "state", "av_x", "av_v"} <= set(schema.names)


def test_bad_session_count(tmp_path):
    assert_user_error(run_cli("synth-ped", "--sessions", "0", "--out", str(tmp_path)), "--sessions")
    assert not any(tmp_path.iterdir())


@pytest.fixture()
def decisions(tmp_path, dataset):
    folder = tmp_path / "data"
    folder.mkdir()
    return folder, dataset[1]


def _models_untouched(out):
    return not out.exists() or not any(out.iterdir())


def test_missing_and_corrupt_parquet(tmp_path, decisions):
    folder, _ = decisions
    out = tmp_path / "models"
    assert_user_error(run_cli("train-ped", "--data", str(folder), "--out", str(out)), "gap_decisions.parquet", "not found")
    (folder / "gap_decisions.parquet").write_bytes(b"PAR1 garbage")
    assert_user_error(run_cli("train-ped", "--data", str(folder), "--out", str(out)), "gap_decisions.parquet")
    assert _models_untouched(out)


def test_missing_column_and_nan_feature(tmp_path, decisions):
    folder, table = decisions
    out = tmp_path / "models"
    pq.write_table(table.drop_columns(["wait_time_s"]), folder / "gap_decisions.parquet")
    assert_user_error(run_cli("train-ped", "--data", str(folder), "--out", str(out)), "wait_time_s")
    gap = table.column("gap_s").to_numpy().copy()
    gap[3] = np.nan
    bad = table.set_column(table.schema.get_field_index("gap_s"), "gap_s", pa.array(gap))
    pq.write_table(bad, folder / "gap_decisions.parquet")
    assert_user_error(run_cli("train-ped", "--data", str(folder), "--out", str(out)), "gap_s", "NaN")
    assert _models_untouched(out)


def test_model_that_is_not_skops(tmp_path, model):
    bad = tmp_path / "model.skops"
    bad.write_text("hello")
    assert_user_error(run_cli("eval-ped", "--model", str(bad), "--sessions", "2", "--out", str(tmp_path / "e.json")), "model.skops")
    assert not (tmp_path / "e.json").exists()
    good = tmp_path / "good.skops"
    save_model(model, good)
    proc = run_cli("eval-ped", "--model", str(good), "--sessions", "3", "--out", str(tmp_path / "e.json"))
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "e.json").exists()


def test_unknown_config_key_and_bad_override(tmp_path):
    assert_user_error(run_cli("synth-ped", "--set", "mpc.nope=1", "--out", str(tmp_path)), "mpc.nope")
    assert_user_error(run_cli("synth-ped", "--set", "dt=abc", "--out", str(tmp_path)), "dt")
    assert_user_error(run_cli("synth-ped", "--config", str(tmp_path / "none.toml"), "--out", str(tmp_path)), "none.toml")
