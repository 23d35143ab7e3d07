"""Without the ``commonroad`` extra, the CommonRoad commands say what to install (one line, exit 2)."""

import os
import subprocess
import sys

from tests.conftest import assert_user_error


def test_without_the_extra_the_commands_say_what_to_install(tmp_path):
    fake = tmp_path / "fake"
    (fake / "commonroad").mkdir(parents=True)
    (fake / "commonroad" / "__init__.py").write_text("raise ImportError('not installed')\n")
    env = {**os.environ, "PYTHONPATH": f"{fake}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    for args in (
        ["export", "commonroad", str(tmp_path), "--episode", "0", "--out", str(tmp_path / "x.xml")],
        ["scenarios", "--commonroad", "x.xml"],
    ):
        proc = subprocess.run([sys.executable, "-m", "bmpc.cli", *args], capture_output=True, text=True, env=env, timeout=300)
        assert_user_error(proc, "pip install 'bmpc[commonroad]'")
