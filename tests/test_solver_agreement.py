"""The DAQP fast path and the Clarabel reference give the same simulation, metric for metric."""

import numpy as np
import pytest

from bmpc import record
from bmpc.analysis.definitions import interaction
from bmpc.config import load_config
from bmpc.control import BMPC
from bmpc.sim.episode import run_episode

METRICS = ("t_int", "t_des", "t_des_window", "d_ped", "v_m", "a_m", "j_m", "slow_lead", "accepted_gap", "avs_passing")


@pytest.mark.slow
def test_daqp_and_clarabel_give_the_same_episodes(model, tmp_path):
    rows = {}
    for solver in ("daqp", "clarabel"):
        cfg = load_config(None, {"mpc.solver": solver})
        ctrl = BMPC(cfg)
        rows[solver] = []
        for i in range(8):
            log = run_episode(cfg, model, "bmpc", 0, i, ctrl)
            path = tmp_path / f"{solver}-{i}.rrd"
            path.write_bytes(record.encode(cfg, log))
            rows[solver].append(interaction(cfg, record.read(path)))
    crossings = 0
    for a, b in zip(rows["daqp"], rows["clarabel"], strict=True):
        assert a["crossed"] == b["crossed"] and a["av"] == b["av"]
        crossings += a["crossed"]
        for m in METRICS:
            x, y = a.get(m, np.nan), b.get(m, np.nan)
            assert (np.isnan(x) and np.isnan(y)) or abs(x - y) <= max(1e-9, 1e-6 * abs(y)), (a["index"], m, x, y)
    assert crossings >= 3
