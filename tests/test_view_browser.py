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
from bmpc.record import recording_path
from bmpc.sim.episode import run_episode

CHROMIUM = Path("/usr/bin/chromium")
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


@pytest.mark.parametrize(
    ("artifact", "overrides"),
    [("viewer.png", {}), ("viewer-crowd.png", {"sim.pedestrians": 4, "sim.arrival_window": 8.0})],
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
            deadline, zone, curves = time.time() + 150, 0, 0
            while time.time() < deadline:
                time.sleep(5)
                page.screenshot(path=str(shot))
                img = np.asarray(Image.open(shot).convert("RGB"))
                w = img.shape[1]
                zone = _near(img[:, : int(0.6 * w)], (80, 160, 80))  # the decision zone, drawn in the scene
                right = img[60:, int(0.62 * w) :].astype(int)
                curves = int(((right.max(axis=-1) - right.min(axis=-1)) > 80).sum())  # coloured AV curves
                if zone > 20 and curves > 500:
                    break
            browser.close()
        assert zone > 20, "the scene (decision zone) did not appear"
        assert curves > 500, "the time series did not appear"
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
