"""``bmpc view``: open recordings in the Rerun viewer, with a blueprint that shows the top-down
scene (road, crosswalk, AVs and their plans, pedestrians, predicted rectangles), framed on the
crosswalk (``view.*`` of the config), beside the time series (speed, acceleration, solve time).

It opens on the interaction: the time panel selects the interaction window of the first pedestrian
who crossed (``focus``); the native viewer gets its time cursor at their walk start (or, without a
crossing, at the entry into the decision zone), paused, through ``rerun.experimental.ViewerClient``
once it has loaded the recordings (``place_cursor``); ``--at`` moves it. The web viewer plays the
selected window in a loop (its data proxy does not take ``set_time`` in rerun-sdk 0.41). ``--compare``
merges both controllers' recordings of the episode into one (under ``bmpc/`` and ``baseline/``,
one timeline) and shows the two scenes with their speed and acceleration overlaid."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from urllib.parse import quote

import rerun.blueprint as rrb

from bmpc.analysis.definitions import interactions
from bmpc.config import Config
from bmpc.controllers import CONTROLLERS, REGISTRY, choose
from bmpc.controllers import label as label_of
from bmpc.errors import InputError
from bmpc.record import APP_ID, PLOTS, TIMELINE, Recording, av_color, read, recording_path


@dataclass(frozen=True)
class Focus:
    """Where the viewer opens: the time cursor and the selected interaction window [s]."""

    at: float
    window: tuple[float, float]
    end: float  # the episode's last logged time
    config: Config  # the recording's configuration (framing of the scene)


def focus(rec: Recording) -> Focus:
    """The walk start of the first pedestrian who crossed (or, without a crossing, pedestrian 0's
    entry into the decision zone) and that pedestrian's interaction window."""
    cfg = rec.config
    rows = interactions(cfg, rec)
    row = next((r for r in rows if r["crossed"]), rows[0])
    end = float(rec.pedestrian["t"].max())
    at = float(row.get("origin", 0.0))
    start, stop = float(row.get("t_start", at)), float(row.get("t_end", at))
    return Focus(at, (min(start, at), max(stop, at)), end, cfg)


def _scene_view(cfg: Config, origin: str, name: str) -> rrb.Spatial2DView:
    v = cfg.view
    return rrb.Spatial2DView(
        name=name, origin=origin, visual_bounds=rrb.VisualBounds2D(x_range=[v.x_min, v.x_max], y_range=[v.y_min, v.y_max])
    )


def blueprint(cfg: Config | None = None, window: tuple[float, float] | None = None, compare: bool = False) -> rrb.Blueprint:
    """The top-down scene (framed by ``view.*``) beside speed, acceleration and solve time; with
    ``compare`` the two controllers' scenes one above the other and their curves overlaid. The time
    panel selects ``window`` (the interaction)."""
    cfg = cfg if cfg is not None else Config()
    if compare:
        scenes = rrb.Vertical(*(_scene_view(cfg, f"{c}/world", label_of(c)) for c in CONTROLLERS))
        both = " and ".join(label_of(c) for c in CONTROLLERS)
        series = [
            rrb.TimeSeriesView(name=f"{label} ({both})", origin="/", contents=[f"{c}/{PLOTS}/{what}/**" for c in CONTROLLERS])
            for what, label in (("speed", "speed [m/s]"), ("accel", "acceleration [m/s^2]"))
        ]
    else:
        scenes = _scene_view(cfg, "world", "crosswalk, top-down")
        series = [
            rrb.TimeSeriesView(name="speed [m/s]", origin=f"{PLOTS}/speed"),
            rrb.TimeSeriesView(name="acceleration [m/s^2]", origin=f"{PLOTS}/accel"),
            rrb.TimeSeriesView(name="solve time [ms]", origin=f"{PLOTS}/solve_time_ms"),
        ]
    panel = {}
    if window is not None:  # play the selection in a loop: the cursor stays inside it
        lo, hi = (round(t * 1e9) for t in window)
        panel = {"time_selection": rrb.components.AbsoluteTimeRange(lo, hi), "loop_mode": "selection", "play_state": "playing"}
    layout = (
        rrb.Vertical(scenes, rrb.Horizontal(*series), row_shares=[3, 2]) if not compare else rrb.Horizontal(scenes, rrb.Vertical(*series))
    )
    return rrb.Blueprint(layout, rrb.TimePanel(timeline=TIMELINE, state="collapsed", **panel), collapse_panels=True)


COMPARE_SHADE = 0.55  # each controller after the first: its series' colours blended this much more toward white


def compare_recording(files: list[Path], out: Path) -> Path:
    """One recording holding both controllers' episode under ``bmpc/`` and ``baseline/``, on one timeline."""
    import rerun as rr
    from rerun.chunk import Chunk, ChunkStore, RrdReader

    chunks = []
    for path in files:
        controller = Path(path).parent.name  # the run-folder layout: recordings/<controller>/ped-<index>.rrd
        if controller not in REGISTRY:
            raise InputError(f"{path}: not in a recordings/<{'|'.join(CONTROLLERS)}>/ folder of a run")
        label, shade = label_of(controller), min(1.0, COMPARE_SHADE * CONTROLLERS.index(controller))
        for ch in RrdReader(path).store().stream().to_chunks():
            entity = ch.entity_path.lstrip("/")
            if ch.is_static and entity.startswith(f"{PLOTS}/"):  # a series' colour and name: tell the controllers apart
                av = int(entity.rsplit("/", 1)[1])
                color = tuple(int(c + shade * (255 - c)) for c in av_color(av))
                chunks.append(
                    Chunk.from_columns(f"{controller}/{entity}", [], rr.SeriesLines.columns(colors=[color], names=[f"{label} AV {av}"]))
                )
                continue
            chunks.append(ch.with_entity_path(f"{controller}/{entity}"))
    ChunkStore.from_chunks(chunks).write_rrd(out, application_id=APP_ID, recording_id="compare")
    return out


def select(run_dir: Path, episode: int, controller: str, compare: bool = False) -> list[Path]:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: folder not found")
    controllers = CONTROLLERS if compare else choose(controller)
    files = [recording_path(run_dir, c, episode) for c in controllers]
    found = [f for f in files if f.exists()]
    if not found:
        raise InputError(f"{run_dir}: no recording of episode {episode} ({', '.join(str(f) for f in files)})")
    if compare and len(found) < 2:
        missing = next(f for f in files if not f.exists())
        raise InputError(f"--compare: episode {episode} has no recording of the other controller ({missing})")
    return found


def opening(files: list[Path], at: float | None) -> Focus:
    """Where to open ``files`` (the first one's focus); ``at`` overrides the cursor and must lie in the episode."""
    f = focus(read(files[0]))
    if at is None:
        return f
    if not 0.0 <= at <= f.end:
        raise InputError(f"--at {at:g}: outside the episode (0 to {f.end:g} s)")
    return replace(f, at=at)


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


def web_url(web_port: int, grpc_port: int, at: float | None = None) -> str:
    """The web viewer's address; ``at`` puts the time cursor there (a ``#when=`` fragment)."""
    when = f"#when={TIMELINE}@{at:.3f}s" if at is not None else ""
    return f"http://127.0.0.1:{web_port}/?url={quote(f'rerun+http://127.0.0.1:{grpc_port}/proxy{when}', safe='')}"


@contextlib.contextmanager
def _viewer_files(files: list[Path], where: Focus, compare: bool) -> Iterator[tuple[list[Path], Path]]:
    """The recordings to open (with ``compare``, the merged one) and the blueprint file."""
    with tempfile.TemporaryDirectory(prefix="bmpc-view-") as folder:
        path = Path(folder) / "bmpc.rbl"
        blueprint(where.config, where.window, compare).save(APP_ID, str(path))
        if compare:
            files = [compare_recording(files, Path(folder) / "compare.rrd")]
        yield files, path


def viewer_command(files: list[Path], blueprint_path: Path, web_port: int | None, grpc_port: int) -> list[str]:
    rerun = str(Path(sys.executable).with_name("rerun"))
    # Rerun binds 0.0.0.0 unless told otherwise: keep its data port (and the web port) local.
    cmd = [rerun, *map(str, files), str(blueprint_path), "--bind", "127.0.0.1", "--port", str(grpc_port)]
    if web_port is not None:
        cmd += ["--web-viewer", "--web-viewer-port", str(web_port)]
    return cmd


def viewer_url(grpc_port: int) -> str:
    """The address ``rerun.experimental.ViewerClient`` connects to."""
    return f"rerun+http://127.0.0.1:{grpc_port}/proxy"


def place_cursor(grpc_port: int, at: float, proc: subprocess.Popen, recordings: int, timeout: float = 30.0) -> str | None:
    """Once the native viewer has loaded ``recordings`` recordings, put each one's time cursor at
    ``at`` [s], paused. Returns None, or why it could not (the viewer is left as it is)."""
    import time

    from rerun.experimental import ViewerClient

    deadline, why = time.monotonic() + timeout, "the viewer did not answer"
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return f"the viewer exited (code {proc.returncode})"
        try:
            client = ViewerClient.connect(viewer_url(grpc_port))
            loaded = [r for r in client.get_state().recordings if any(t.name == TIMELINE for t in r.timelines)]
            if len(loaded) >= recordings:
                for r in loaded:
                    client.set_time(TIMELINE, duration=at, play_state="paused", recording=r.store_id)
                return None
            why = f"{len(loaded)} of {recordings} recordings loaded"
        except Exception as exc:  # not up yet (transport error), or refused: retry until the deadline
            why = f"{type(exc).__name__}: {exc}"
        time.sleep(0.25)
    return why


def view(files: list[Path], web_port: int | None = None, announce=print, at: float | None = None, compare: bool = False) -> int:
    """Run the viewer until it exits or Ctrl-C (or SIGTERM); never leaves a server process behind.

    It opens on the interaction (``focus``; ``at`` moves the cursor); ``compare`` shows both controllers."""
    where = opening(files, at)
    if web_port is not None:
        check_port(web_port)

    def stop(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        return _run(files, web_port, announce, where, compare)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(files: list[Path], web_port: int | None, announce, where: Focus, compare: bool) -> int:
    with _viewer_files(files, where, compare) as (shown, bp):
        grpc_port = free_port()
        # The viewer's own output is discarded: a pipe nobody reads would fill and block it.
        proc = subprocess.Popen(
            viewer_command(shown, bp, web_port, grpc_port), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )
        try:
            if web_port is not None:
                announce(f"Web viewer: {web_url(web_port, grpc_port, where.at)}")
            else:
                why = place_cursor(grpc_port, where.at, proc, len(shown))
                state = f"time cursor at {where.at:.1f} s" if why is None else f"could not place the time cursor ({why})"
                announce(f"Viewer at {viewer_url(grpc_port)}: {state}, window {where.window[0]:.1f}-{where.window[1]:.1f} s selected")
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


__all__ = ["blueprint", "focus", "opening", "select", "view", "web_url"]
