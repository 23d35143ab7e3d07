"""examples/profile_blocks.py, the script behind docs/speed.md's profile table."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parents[1] / "examples" / "profile_blocks.py"


def _script():
    spec = importlib.util.spec_from_file_location("profile_blocks", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_blocks_add_up_to_the_episode_and_the_timers_come_off(model_file):
    from bmpc.control import BMPC
    from bmpc.sim import world

    plan, log_av = BMPC.plan, world._log_av
    qps: dict[str, float] = {}
    result = _script().profile(1, model_file, qps)
    assert qps["qps"] >= qps["daqp"] >= 0 and qps["qps"] > 0  # the B-MPC's QPs, those DAQP solved among them
    assert set(result) == {"bmpc", "baseline"}
    for controller, blocks in result.items():
        episode = blocks.pop("episode")
        assert episode > 0 and all(ms >= 0 for ms in blocks.values()), (controller, blocks)
        assert sum(blocks.values()) == pytest.approx(episode, rel=1e-9)
        assert blocks["predictor"] > 0 and blocks["recording"] > 0 and blocks["other controller code"] > 0
    assert result["bmpc"]["DAQP's own calls"] > 0 and result["bmpc"]["Python around DAQP"] > 0
    assert result["baseline"]["DAQP's own calls"] == 0 == result["baseline"]["Python around DAQP"]
    assert BMPC.plan is plan and world._log_av is log_av  # nothing stays wrapped


def test_the_reader_profile_times_each_stage_of_a_reports_worker(model, tmp_path):
    from bmpc import record
    from bmpc.config import load_config
    from bmpc.sim.episode import run_episode

    spec = importlib.util.spec_from_file_location("profile_reader", SCRIPT.with_name("profile_reader.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    cfg = load_config(None, {"sim.time_cap": 30.0})
    for index in range(3):
        path = record.recording_path(tmp_path, "bmpc", index)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(record.encode(cfg, run_episode(cfg, model, "bmpc", 0, index)))
    result = module.profile(tmp_path, every=2)
    assert result.pop("recordings") == 2  # recordings 0 and 2
    assert set(result) == {"Rerun: open, chunks, batches", "conversion", "interaction rows", "decisions"}
    assert all(ms >= 0 for ms in result.values()) and result["Rerun: open, chunks, batches"] > 0 and result["interaction rows"] > 0
