"""bmpc view --web in a real browser: Debian's chromium driven by Playwright, no browser download.

Under CI (CI=true) a missing chromium fails the test; on a developer's machine it is skipped with
the reason. The Rerun web viewer draws on a canvas (no DOM text), so the test checks the drawing:
the decision zone's colour in the scene panel and the AVs' curves in the time series panels.
"""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bmpc import record
from bmpc.analysis.view import focus
from bmpc.record import recording_path
from bmpc.sim.episode import run_episode

CHROMIUM = Path("/usr/bin/chromium")
# A software-rendered (swiftshader) frame of the Rerun viewer can take longer than playwright's 30 s
# default on a loaded two-core machine (one such timeout seen while the other test worker ran).
SHOT_TIMEOUT_MS = 120_000
ARGS = [
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]


@pytest.fixture()
def chromium():
    if not CHROMIUM.exists():
        if os.environ.get("CI"):
            pytest.fail("chromium is missing under CI: .ci/run installs Debian's chromium package")
        pytest.skip("Debian's chromium is not installed here (apt-get install chromium)")
    return str(CHROMIUM)


def _near(img: np.ndarray, rgb, tol: int = 30) -> int:
    return int((np.abs(img[..., :3].astype(int) - np.array(rgb)) <= tol).all(axis=-1).sum())


def _look(img: np.ndarray) -> dict:
    """What the screenshot shows: the scene panel is the top ~58 % (below the menu bar), the time
    series the bottom band above the time panel."""
    h = img.shape[0]
    scene, plots = img[45 : int(0.58 * h)], img[int(0.62 * h) : h - 40].astype(int)
    ground = _near(scene, (85, 85, 85), 12) + _near(scene, (200, 200, 190), 12)
    return {
        "zone": _near(scene, (60, 170, 60)),
        "ground": ground / (scene.shape[0] * scene.shape[1]),
        "pedestrian": _near(scene, record.PED_COLOR, 25),
        "av": sum(_near(scene, c, 25) for c in record.AV_COLORS[:3]),
        "curves": int(((plots.max(axis=-1) - plots.min(axis=-1)) > 80).sum()),  # coloured AV curves
    }


@pytest.mark.parametrize(
    ("artifact", "overrides"),
    [("viewer.png", {}), ("viewer-crowd.png", {"sim.pedestrians": 4, "sim.arrival_window": 3.0})],
    ids=["one-pedestrian", "crowded"],
)
def test_web_viewer_shows_the_recording(tmp_path, model, chromium, artifact, overrides):
    from playwright.sync_api import sync_playwright

    from bmpc.config import load_config

    cfg = load_config(None, overrides)
    run = tmp_path / "run"
    log = run_episode(cfg, model, "bmpc", 0, 0)
    assert len(log.peds) == cfg.sim.pedestrians
    path = recording_path(run, "bmpc", 0)
    path.parent.mkdir(parents=True)
    path.write_bytes(record.encode(cfg, log))
    port = 9300 + os.getpid() % 500
    proc = subprocess.Popen(
        [sys.executable, "-m", "bmpc.cli", "view", str(run), "--controller", "bmpc", "--web", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    shot = tmp_path / "viewer.png"
    try:
        line = proc.stdout.readline().strip()
        assert line.startswith("Web viewer: http://127.0.0.1:"), line
        url = line.split("Web viewer: ", 1)[1]
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 850})
            page.goto(url)
            deadline, seen = time.time() + 150, {}
            while time.time() < deadline:
                time.sleep(5)
                page.screenshot(path=str(shot), timeout=SHOT_TIMEOUT_MS)
                seen = _look(np.asarray(Image.open(shot).convert("RGB")))
                if seen["zone"] > 20 and seen["ground"] > 0.2 and seen["pedestrian"] > 5 and seen["av"] > 10 and seen["curves"] > 500:
                    break
            # Mid-interaction (the README's screenshots): type the focus time into the time panel's
            # field, since rerun 0.41 offers no way to open a served recording at a time.
            at = focus(record.read(path)).at + 0.3
            page.mouse.dblclick(1300, 836)
            page.keyboard.press("Control+A")
            page.keyboard.type(f"+{at:.3f}s")
            page.keyboard.press("Enter")
            time.sleep(5)
            page.screenshot(path=str(shot), timeout=SHOT_TIMEOUT_MS)
            middle = _look(np.asarray(Image.open(shot).convert("RGB")))
            browser.close()
        assert middle["pedestrian"] > 5 and middle["ground"] > 0.2, f"the scene at {at:.1f} s: {middle}"
        assert seen["zone"] > 20, "the scene (decision zone) did not appear"
        assert seen["ground"] > 0.2, f"the framed road and sidewalks cover only {seen['ground']:.0%} of the scene panel"
        assert seen["pedestrian"] > 5, "the pedestrian's colour does not appear in the scene"
        assert seen["av"] > 10, "no AV's colour appears in the scene"
        assert seen["curves"] > 500, "the time series did not appear"
        if os.environ.get("BMPC_ARTIFACTS"):  # keep the screenshot (the README's comes from here)
            artifacts = Path(os.environ["BMPC_ARTIFACTS"])
            artifacts.mkdir(parents=True, exist_ok=True)
            shutil.copy(shot, artifacts / artifact)
    finally:
        proc.terminate()  # SIGTERM: bmpc view stops its Rerun server
        proc.wait(timeout=30)
    time.sleep(1)
    ports = subprocess.run(["ss", "-ltn"], capture_output=True, text=True).stdout
    assert f"127.0.0.1:{port} " not in ports, "the web viewer is still listening"
