"""The compiled constants a simulation's client gives its workers, kept on disk (``bmpc.sim.constants``)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

from bmpc.config import Config
from bmpc.control.model import compile_variants
from bmpc.pedestrian.predictor import gain_table
from bmpc.sim import constants


def _same(a, b) -> bool:
    """Equal to the bit, with the same types and dtypes (arrays, CSC arrays, dicts, tuples, scalars)."""
    if hasattr(a, "indptr"):
        return a.shape == b.shape and all(_same(getattr(a, k), getattr(b, k)) for k in ("data", "indices", "indptr"))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BMPC_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_the_constants_kept_on_disk_are_the_ones_made(cache, monkeypatch):
    """A first call makes them and keeps them; a second reads them back, the same to the bit as a
    fresh compile and a fresh gain table, without compiling."""
    cfg = Config()
    made = constants.worker_constants(cfg)
    path = constants.cache_path(cfg)
    assert path.is_file() and path.parent.parent == cache

    def no_compile(cfg):
        raise AssertionError("compiled although kept")

    monkeypatch.setattr("bmpc.control.model.compile_variants", no_compile)
    kept = constants.worker_constants(cfg)
    fresh = {"qp": compile_variants(cfg), "kalman": gain_table(cfg)}
    for got in (made, kept):
        assert got["qp"].keys() == fresh["qp"].keys()
        for variant, data in fresh["qp"].items():
            for f in dataclasses.fields(data):
                assert _same(getattr(data, f.name), getattr(got["qp"][variant], f.name)), (variant, f.name)
        assert _same(fresh["kalman"], got["kalman"])


def test_a_damaged_or_foreign_cache_file_is_made_again(cache):
    """A file cut short, not an npz at all, or of another configuration is not used: the constants
    are made again and the file replaced by a good one."""
    cfg, other = Config(), dataclasses.replace(Config(), mpc=dataclasses.replace(Config().mpc, w_speed=0.5))
    path = constants.cache_path(cfg)
    constants.worker_constants(other)
    good = constants.worker_constants(cfg)
    whole = path.read_bytes()
    for damaged in (whole[: len(whole) // 2], b"not a cache file", constants.cache_path(other).read_bytes()):
        path.write_bytes(damaged)
        assert constants._read(path, cfg) is None
        again = constants.worker_constants(cfg)
        assert _same(good["kalman"], again["kalman"]) and constants._read(path, cfg) is not None


def test_the_cache_keeps_its_newest_files(cache, monkeypatch):
    monkeypatch.setattr(constants, "KEEP", 2)
    base = Config()
    for dt in (0.1, 0.05, 0.2):
        constants.worker_constants(dataclasses.replace(base, dt=dt))
    kept = {p.name for p in (cache / "constants").glob("*.npz")}
    assert kept == {constants.cache_path(dataclasses.replace(base, dt=dt)).name for dt in (0.05, 0.2)}


def test_the_key_follows_the_configuration_the_libraries_and_the_code(monkeypatch):
    cfg = Config()
    key = constants.cache_key(cfg)
    assert constants.cache_key(Config()) == key
    assert constants.cache_key(dataclasses.replace(cfg, dt=0.05)) != key
    assert constants.cache_key(dataclasses.replace(cfg, view=dataclasses.replace(cfg.view, x_min=-70.0))) == key  # presentation only
    monkeypatch.setattr(constants, "_version", lambda name: "0.0" if name == "cvxpy" else "x")
    assert constants.cache_key(cfg) != key
    monkeypatch.undo()
    monkeypatch.setattr(constants, "SOURCES", (*constants.SOURCES, "frame.py"))
    assert constants.cache_key(cfg) != key


def test_where_the_cache_folder_is(tmp_path, monkeypatch):
    """``$BMPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/bmpc``, else ``~/.cache/bmpc``; with no home to
    be found, the system's temporary folder."""
    import tempfile
    from pathlib import Path

    monkeypatch.setenv("BMPC_CACHE_DIR", str(tmp_path / "mine"))
    assert constants.cache_dir() == tmp_path / "mine"
    monkeypatch.delenv("BMPC_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert constants.cache_dir() == tmp_path / "xdg" / "bmpc"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert constants.cache_dir() == tmp_path / "home" / ".cache" / "bmpc"

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.setattr(Path, "home", staticmethod(no_home))
    assert constants.cache_dir() == Path(tempfile.gettempdir()) / "bmpc"


def test_a_cache_that_cannot_be_written_leaves_the_run_as_it_was(tmp_path, monkeypatch):
    blocker = tmp_path / "a file"
    blocker.write_text("in the way")
    monkeypatch.setenv("BMPC_CACHE_DIR", str(blocker))
    got = constants.worker_constants(Config())
    assert set(got["qp"]) == {(False, False), (False, True), (True, False), (True, True)} and got["kalman"] is not None
    assert blocker.read_text() == "in the way"


def test_with_the_constants_kept_the_client_imports_neither_cvxpy_nor_filterpy(cache):
    constants.worker_constants(Config())
    code = (
        "import sys; import bmpc.sim.runner; from bmpc.config import Config; from bmpc.sim.constants import worker_constants; "
        "worker_constants(Config()); "
        "print(sorted(m for m in ('cvxpy', 'filterpy') if m in sys.modules))"
    )
    env = os.environ | {"BMPC_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "[]", out.stderr
