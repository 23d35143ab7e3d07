"""The Python face of bmpc, for notebooks and scripts (exported from ``bmpc``).

>>> import bmpc
>>> run = bmpc.simulate(20, "runs/notebook", scheduler="synchronous")  # in this process, no cluster
>>> run.interactions.groupby("controller")[["t_des", "v_m", "d_ped"]].mean()
>>> run = bmpc.load_run("runs/default")                                # any run folder, read once
>>> log = bmpc.run_episode(bmpc.Config(), bmpc.load_model("data/models/gap_acceptance.skops"), "bmpc", 0, 3)
>>> log.to_frames().avs                                                # one episode, no recording
>>> table = bmpc.scenarios("runs/scenarios", only=["ncap-near-25@30"])  # the scenario table

``simulate`` writes the same run folder as ``bmpc simulate`` (recordings, manifest) and returns it
read back; ``load_run`` is the reader ``bmpc report`` uses.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import pandas as pd

from bmpc.analysis.frames import Run
from bmpc.analysis.frames import load_run as _load_run
from bmpc.config import Config
from bmpc.controllers import CONTROLLERS
from bmpc.errors import InputError
from bmpc.pedestrian.gap_model import MODEL_FILE
from bmpc.sim.runner import simulate as _simulate

DEFAULT_MODEL = Path("data/models") / MODEL_FILE


def load_run(run_dir: str | Path, config_hash: str | None = None) -> Run:
    """Read a run folder (or any folder of recordings) into pandas.

    Parameters
    ----------
    run_dir : str or Path
        A folder written by ``bmpc simulate`` (or ``bmpc.simulate``), ``bmpc scenarios`` or ``bmpc sweep``.
    config_hash : str, optional
        Which configuration to read when the folder mixes several (as ``bmpc report --config-hash``).

    Returns
    -------
    Run
        Frames ``interactions``, ``episodes``, ``avs``, ``pedestrians``, ``events``, ``decisions``,
        ``predictions()`` (on demand), with ``config`` and ``manifest``.

    Raises
    ------
    bmpc.errors.InputError
        No such folder, no readable recording, or recordings of several configurations, seeds or models.
    """
    return _load_run(Path(run_dir), config_hash)


def simulate(
    n: int,
    out: str | Path,
    *,
    seed: int = 0,
    controllers: tuple[str, ...] = CONTROLLERS,
    config: Config | None = None,
    model: str | Path = DEFAULT_MODEL,
    workers: int = 2,
    scheduler: str | None = None,
    resume: bool = False,
) -> Run:
    """Simulate ``n`` pedestrians per controller into the run folder ``out`` and read it back.

    Parameters
    ----------
    n : int
        Episodes per controller.
    out : str or Path
        The run folder (new, or with ``resume`` one of the same seed, configuration and model).
    seed : int
        The run's seed: episode i of a seed is the same episode for every controller.
    controllers : tuple of str
        ``("bmpc", "baseline")`` by default.
    config : Config, optional
        The configuration (default: ``Config()``, the paper's reproduction).
    model : str or Path
        The gap-acceptance model (``bmpc train-ped``).
    workers : int
        Dask worker processes of the embedded cluster.
    scheduler : str, optional
        None: an embedded Dask cluster of ``workers`` processes; ``"synchronous"``: every episode in
        this process, one after the other (no cluster: a notebook, a debugger); else the address of
        a running Dask scheduler. The recordings are the same either way.
    resume : bool
        Keep the finished episodes of ``out`` and run the rest.

    Returns
    -------
    Run
        ``load_run(out)``.
    """
    _simulate(config if config is not None else Config(), Path(model), Path(out), n, seed, tuple(controllers), workers, scheduler, resume)
    return load_run(out)


def scenarios(
    out: str | Path,
    *,
    only: Sequence[str] | None = None,
    config: Config | None = None,
    model: str | Path = DEFAULT_MODEL,
    controllers: tuple[str, ...] = CONTROLLERS,
    seed: int = 0,
    library: str | Path | None = None,
    commonroad: str | Path | None = None,
    on_run: Callable | None = None,
) -> pd.DataFrame:
    """Run the scenario library (as ``bmpc scenarios``) into ``out`` and return its table.

    Parameters
    ----------
    out : str or Path
        The scenario folder (new, or an earlier scenario folder, which is replaced once the runs finish).
    only : sequence of str, optional
        Scenario names, or NAME@SPEED for one test speed (default: every run of the library).
    config : Config, optional
        The configuration (default: ``Config()``).
    model : str or Path
        The gap-acceptance model.
    controllers : tuple of str
        ``("bmpc", "baseline")`` by default.
    seed : int
        The measurement noise's seed.
    library : str or Path, optional
        A scenario library TOML (default: the packaged one).
    commonroad : str or Path, optional
        Run this CommonRoad scenario instead (pedestrians crossing a straight road; needs the
        ``commonroad`` extra): ``bmpc.commonroad.to_library`` makes it a one-entry library.
    on_run : callable, optional
        Called with (run, controller, log) after each run (a progress bar).

    Returns
    -------
    DataFrame
        One row per (run, controller): the verdicts and metrics of ``DIR/scenarios.csv``.
    """
    from bmpc.analysis.scenarios import write_tables
    from bmpc.pedestrian.gap_model import load_model
    from bmpc.scenario.spec import runs
    from bmpc.sim.scenarios import check_out_dir, run_library

    cfg = config if config is not None else Config()
    entries, text = library_entries(cfg, library, commonroad)
    todo = runs(entries, list(only) if only is not None else None)
    check_out_dir(Path(out))
    run_library(cfg, load_model(Path(model)), todo, tuple(controllers), Path(out), text, seed, on_run)
    return write_tables(Path(out))


def library_entries(cfg: Config, library: str | Path | None = None, commonroad: str | Path | None = None) -> tuple[list, str]:
    """The scenarios of a library TOML (default: the packaged one) or of a CommonRoad file, and the
    library's text (which the scenario folder keeps)."""
    from bmpc.scenario.spec import LIBRARY, load_library, parse_library

    if commonroad is None:
        path = Path(library) if library is not None else LIBRARY
        return load_library(cfg, path), path.read_text()
    if library is not None:
        raise InputError("give one of --library and --commonroad")
    from bmpc.commonroad import to_library

    text = to_library(cfg, Path(commonroad))
    return parse_library(cfg, text, Path(commonroad)), text
