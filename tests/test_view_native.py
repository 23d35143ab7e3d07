"""bmpc view (the native viewer) opens with the time cursor at the walk start, on a virtual display.

The native Rerun viewer needs a display and a GPU: the test runs it on Xvfb with Mesa's software
Vulkan driver (lavapipe; Mesa's OpenGL lacks a texture format the viewer needs). Under CI
(CI=true) a missing Xvfb fails the test (``.ci/run`` installs ``xvfb`` and ``mesa-vulkan-drivers``);
on a developer's machine it is skipped with the reason.
"""

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bmpc import record
from bmpc.analysis.view import focus
from bmpc.config import Config
from bmpc.record import recording_path
from bmpc.sim.episode import run_episode
from tests.test_view_browser import _look

XVFB = Path("/usr/bin/Xvfb")


@pytest.fixture()
def display():
    if not XVFB.exists() or not list(Path("/usr/share/vulkan/icd.d").glob("lvp_icd*.json")):
        if os.environ.get("CI"):
            pytest.fail("Xvfb or Mesa's Vulkan driver is missing under CI: .ci/run installs xvfb and mesa-vulkan-drivers")
        pytest.skip("Xvfb and Mesa's Vulkan driver are not installed here (apt-get install xvfb mesa-vulkan-drivers)")
    number = 70 + os.getpid() % 200
    server = subprocess.Popen([str(XVFB), f":{number}", "-screen", "0", "1600x1000x24", "-nolisten", "tcp"], stderr=subprocess.DEVNULL)
    socket = Path(f"/tmp/.X11-unix/X{number}")
    deadline = time.time() + 20
    while not socket.exists() and time.time() < deadline:
        time.sleep(0.1)
    assert socket.exists(), "Xvfb did not start"
    yield f":{number}"
    server.terminate()
    server.wait(timeout=10)


def test_native_viewer_opens_at_the_walk_start(tmp_path, model, display):
    from rerun.experimental import ViewerClient

    cfg = Config()
    run = tmp_path / "run"
    log = run_episode(cfg, model, "bmpc", 7, 34)  # the anticipation test's crossing (README, Fig. 7)
    path = recording_path(run, "bmpc", 34)
    path.parent.mkdir(parents=True)
    path.write_bytes(record.encode(cfg, log))
    where = focus(record.read(path))
    assert np.isclose(where.at, log.peds[0].info["walk_start"])  # the cursor goes to the walk start
    env = {**os.environ, "DISPLAY": display, "WGPU_BACKEND": "vulkan"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "bmpc.cli", "view", str(run), "--episode", "34", "--controller", "bmpc"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    try:
        line = proc.stdout.readline().strip()
        match = re.match(r"Viewer at (rerun\+http://127\.0\.0\.1:(\d+)/proxy): time cursor at ([\d.]+) s, window", line)
        assert match, line + proc.stderr.read() if proc.poll() is not None else line
        assert float(match.group(3)) == pytest.approx(where.at, abs=0.05)
        client = ViewerClient.connect(match.group(1))
        (state,) = client.get_state().recordings
        assert state.current_timeline == record.TIMELINE
        assert state.current_time == round(where.at * 1e9)
        shot = tmp_path / "native.png"
        deadline, seen = time.time() + 60, {}
        while time.time() < deadline:  # the scene at the walk start: framed road, the pedestrian, an AV
            client.save_screenshot(str(shot))
            seen = _look(np.asarray(Image.open(shot).convert("RGB")))
            if seen["ground"] > 0.2 and seen["pedestrian"] > 5 and seen["av"] > 10:
                break
            time.sleep(2)
        assert seen["ground"] > 0.2 and seen["pedestrian"] > 5 and seen["av"] > 10, seen
        if os.environ.get("BMPC_ARTIFACTS"):  # keep the screenshot (the README's comes from here)
            time.sleep(15)  # once the viewer's start-up notices have faded
            client.save_screenshot(str(shot))
            artifacts = Path(os.environ["BMPC_ARTIFACTS"])
            artifacts.mkdir(parents=True, exist_ok=True)
            Image.open(shot).convert("RGB").save(artifacts / "viewer-native.png", optimize=True)
    finally:
        proc.terminate()  # SIGTERM: bmpc view stops the viewer
        proc.wait(timeout=30)
    time.sleep(1)
    assert subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True).returncode == 1, "the viewer is still running"
