"""Shared fixtures: one default dataset and one trained model for the whole session."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from bmpc.config import Config
from bmpc.pedestrian.gap_model import GapModel, save_model, train
from bmpc.pedestrian.synth import synthesize


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    """The compiled constants a simulation keeps (``bmpc.sim.constants``) go to a folder of the
    session's, not the user's cache (the commands the tests run inherit it)."""
    before = os.environ.get("BMPC_CACHE_DIR")
    os.environ["BMPC_CACHE_DIR"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if before is None:
        os.environ.pop("BMPC_CACHE_DIR", None)
    else:
        os.environ["BMPC_CACHE_DIR"] = before


@pytest.fixture(scope="session")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="session")
def dataset(cfg):
    """The default training set (sim.synth_sessions = 1000 sessions, seed 7) as pyarrow tables."""
    return synthesize(cfg, cfg.sim.synth_sessions, 7)


@pytest.fixture(scope="session")
def trained(dataset) -> tuple[GapModel, dict]:
    return train(dataset[1].to_pandas(), seed=0)


@pytest.fixture(scope="session")
def model(trained) -> GapModel:
    return trained[0]


@pytest.fixture(scope="session")
def model_file(tmp_path_factory, model) -> Path:
    """The session's model saved as a file, for the commands and APIs that take a model path."""
    path = tmp_path_factory.mktemp("model") / "gap_acceptance.skops"
    save_model(model, path)
    return path


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bmpc.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def assert_user_error(proc: subprocess.CompletedProcess, *words: str) -> None:
    """Exit code 2, one line on stderr that names what is wrong, no traceback."""
    assert proc.returncode == 2, proc.stderr + proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w in lines[0], lines[0]
