"""bmpc view's choices before the viewer starts (focus, --at, --compare) and bmpc figure (Fig. 7)."""

import numpy as np
import pytest

from bmpc import record
from bmpc.analysis import fig7
from bmpc.analysis.view import blueprint, compare_recording, focus
from bmpc.record import recording_path
from bmpc.sim.episode import run_episode
from tests.conftest import assert_user_error, run_cli

EPISODE = (7, 34)  # the anticipation test's crossing (tests/test_sim.py)


@pytest.fixture(scope="module")
def run(tmp_path_factory, cfg, model):
    folder = tmp_path_factory.mktemp("view") / "run"
    for c in ("bmpc", "baseline"):
        path = recording_path(folder, c, EPISODE[1])
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(record.encode(cfg, run_episode(cfg, model, c, *EPISODE)))
    return folder


def test_the_viewer_opens_on_the_interaction(run, cfg, tmp_path):
    rec = record.read(recording_path(run, "bmpc", EPISODE[1]))
    f = focus(rec)
    walk = float(rec.peds.loc[0, "walk_start"])
    assert f.at == walk and f.window[0] <= walk <= f.window[1] < f.end
    assert f.config.view == cfg.view
    for compare in (False, True):  # both layouts serialize as blueprint files the viewer loads
        out = tmp_path / f"bp-{compare}.rbl"
        blueprint(f.config, f.window, compare).save("bmpc", str(out))
        assert out.stat().st_size > 500


def test_compare_merges_both_controllers(run, tmp_path):
    files = [recording_path(run, c, EPISODE[1]) for c in ("bmpc", "baseline")]
    merged = compare_recording(files, tmp_path / "both.rrd")
    from rerun.chunk import RrdReader

    heads = {ch.entity_path.lstrip("/").split("/")[0] for ch in RrdReader(merged).store().stream().to_chunks()}
    assert heads == {"bmpc", "baseline"}


def test_view_refuses_before_starting(run, tmp_path):
    single = tmp_path / "single"
    src = recording_path(run, "bmpc", EPISODE[1])
    dst = recording_path(single, "bmpc", EPISODE[1])
    dst.parent.mkdir(parents=True)
    dst.write_bytes(src.read_bytes())
    assert_user_error(run_cli("view", str(single), "--episode", str(EPISODE[1]), "--compare"), "--compare", "other controller")
    assert_user_error(run_cli("view", str(run), "--episode", str(EPISODE[1]), "--at", "9999"), "--at 9999", "outside the episode")


def test_fig7_draws_the_plan_and_the_predictions(run, cfg, tmp_path):
    path = recording_path(run, "bmpc", EPISODE[1])
    result = fig7.draw(path)
    ax = result.figure.axes[0]
    assert ax.get_xlim() == (cfg.view.x_min, cfg.view.x_max) and ax.get_ylim() == (cfg.view.y_min, cfg.view.y_max)
    assert len(result.times) == 3 and result.times == sorted(result.times)  # slows, accelerates, passes
    drawn = [p for p in ax.patches if p.get_gid() == "prediction"]
    geo = record.read_geometry(path)
    ts, rects, _ = geo.rects[result.ped]
    expected = sum(len(rects[int(np.argmin(np.abs(ts - t)))]) for t in result.times)
    assert len(drawn) == result.rectangles == expected > 0
    out = tmp_path / "fig7.png"
    proc = run_cli("figure", str(run), "--episode", str(EPISODE[1]), "--times", "15,18", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 10_000
    assert_user_error(run_cli("figure", str(run), "--episode", str(EPISODE[1]), "--times", "500"), "--times 500")
