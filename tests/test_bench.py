"""``bmpc bench``: the replayed steps, their classes, and each step's fastest pass."""

from __future__ import annotations

import numpy as np
import pytest

from bmpc import bench


def test_the_bench_replays_every_step_and_keeps_each_one_s_fastest_pass(cfg, model, monkeypatch):
    passes = []  # the side-fixed times of each pass, as the bench takes them
    real = bench._fastest

    def spy(times):
        passes.append(np.asarray(times))
        return real(times)

    monkeypatch.setattr(bench, "_fastest", spy)
    result = bench.run_bench(cfg, model, n=2, mi_samples=1, passes=2)
    per_class = result["scenario"]["per_class"]
    assert result["passes"] == 2 and sum(per_class.values()) == result["scenario"]["steps"] > 100
    sf = result["blocks"]["bmpc_side_fixed"]
    for i, c in enumerate(bench.CLASSES):
        if not per_class[c]:
            assert sf[c] == {"n": 0}
            continue
        times = passes[2 * i] * 1e3  # side-fixed, then the baseline, per class
        assert times.shape == (2, per_class[c]) and sf[c]["n"] == per_class[c]
        fastest = times.min(axis=0)
        assert sf[c]["median_ms"] == pytest.approx(np.median(fastest)) and sf[c]["p99_ms"] == pytest.approx(np.percentile(fastest, 99))
        assert sf[c]["first_pass_median_ms"] == pytest.approx(np.median(times[0]))
        assert sf[c]["iterations_per_step"] >= sf[c]["qps_per_step"] >= 1  # the unconstrained optimum counts one
        assert sf[c]["median_ms"] <= sf[c]["first_pass_median_ms"] and sf[c]["p99_ms"] <= sf[c]["first_pass_p99_ms"]
        assert result["blocks"]["clarabel_floor"][c]["n"] == result["blocks"]["baseline"][c]["n"] == per_class[c]
    assert per_class["free"] and per_class["active"]
    assert set(result["targets"]) >= {"side-fixed active p99 <= 0.5 ms", "side-fixed free median <= 0.10 ms"}
    with pytest.raises(ValueError, match="passes"):
        bench.run_bench(cfg, model, n=1, passes=0)


def test_bench_passes_flag_is_checked(tmp_path):
    from tests.conftest import assert_user_error, run_cli

    assert_user_error(run_cli("bench", "--passes", "0", "--out", str(tmp_path / "b.json")), "--passes")
    assert not (tmp_path / "b.json").exists()
