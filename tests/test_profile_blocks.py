"""The scripts behind docs/speed.md's figures: examples/profile_blocks.py, profile_reader.py, client_cpu.py."""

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


def test_the_client_cpu_script_splits_a_runs_cpu_between_client_and_workers(model_file, tmp_path):
    import re
    import subprocess
    import sys

    script = SCRIPT.with_name("client_cpu.py")
    run = [sys.executable, str(script), str(tmp_path / "run"), "1", "--workers", "1", "--model", str(model_file)]
    proc = subprocess.run(run, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("2 episodes in ") and "on 1 worker(s)" in proc.stdout
    cpu = {name: float(s) for name, s in re.findall(r"^\s+(client|workers|both)\s+([\d.]+) s CPU", proc.stdout, re.M)}
    assert cpu["client"] > 0 and cpu["workers"] > 0 and cpu["both"] == pytest.approx(cpu["client"] + cpu["workers"], abs=0.11)
    assert len(list((tmp_path / "run" / "recordings").rglob("*.rrd"))) == 2
    again = subprocess.run(run, capture_output=True, text=True, timeout=60)  # an existing folder: refused, nothing touched
    assert again.returncode == 2 and "already exists" in again.stderr
