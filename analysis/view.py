"""``bmpc view``: open recordings in the Rerun viewer, with a blueprint that shows the top-down
scene (road, crosswalk, AVs, pedestrian, predicted rectangles) beside the time series (speed,
acceleration, solve time)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import quote

import rerun.blueprint as rrb

from bmpc.errors import InputError
from bmpc.record import APP_ID, PLOTS, recording_path


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(
                name="crosswalk, top-down",
                origin="world",
                visual_bounds=rrb.VisualBounds2D(x_range=[-45.0, 75.0], y_range=[-12.0, 12.0]),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="speed [m/s]", origin=f"{PLOTS}/speed"),
                rrb.TimeSeriesView(name="acceleration [m/s^2]", origin=f"{PLOTS}/accel"),
                rrb.TimeSeriesView(name="solve time [ms]", origin=f"{PLOTS}/solve_time_ms"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def select(run_dir: Path, episode: int, controller: str) -> list[Path]:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: folder not found")
    controllers = ("bmpc", "baseline") if controller == "both" else (controller,)
    if controller not in ("both", "bmpc", "baseline"):
        raise InputError(f"--controller: unknown controller {controller!r} (choose bmpc, baseline or both)")
    files = [recording_path(run_dir, c, episode) for c in controllers]
    found = [f for f in files if f.exists()]
    if not found:
        raise InputError(f"{run_dir}: no recording of episode {episode} ({', '.join(str(f) for f in files)})")
    return found


def check_port(port: int) -> None:
    """A port already in use on 127.0.0.1 is a user error (--port), found before the viewer starts."""
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            raise InputError(f"--port {port}: already in use on 127.0.0.1; choose another") from None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def web_url(web_port: int, grpc_port: int) -> str:
    return f"http://127.0.0.1:{web_port}/?url={quote(f'rerun+http://127.0.0.1:{grpc_port}/proxy', safe='')}"


@contextlib.contextmanager
def _blueprint_file() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="bmpc-view-") as folder:
        path = Path(folder) / "bmpc.rbl"
        blueprint().save(APP_ID, str(path))
        yield path


def viewer_command(files: list[Path], blueprint_path: Path, web_port: int | None, grpc_port: int | None) -> list[str]:
    rerun = str(Path(sys.executable).with_name("rerun"))
    cmd = [rerun, *map(str, files), str(blueprint_path)]
    if web_port is not None:
        # Rerun binds 0.0.0.0 unless told otherwise: keep both its web and its data port local.
        cmd += ["--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port), "--port", str(grpc_port)]
    return cmd


def view(files: list[Path], web_port: int | None = None, announce=print) -> int:
    """Run the viewer until it exits or Ctrl-C (or SIGTERM); never leaves a server process behind."""

    def stop(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        return _run(files, web_port, announce)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(files: list[Path], web_port: int | None, announce) -> int:
    if web_port is not None:
        check_port(web_port)
    with _blueprint_file() as bp:
        grpc_port = free_port() if web_port is not None else None
        # The viewer's own output is discarded: a pipe nobody reads would fill and block it.
        proc = subprocess.Popen(
            viewer_command(files, bp, web_port, grpc_port), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )
        if web_port is not None:
            announce(f"Web viewer: {web_url(web_port, grpc_port)}")
        try:
            return proc.wait()
        except KeyboardInterrupt:
            return 0
        finally:
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()


__all__ = ["blueprint", "select", "view", "web_url"]
