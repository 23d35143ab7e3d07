"""The recording's columns, made directly as Arrow arrays (``bmpc.record._components``), are the
columns Rerun's own archetype API makes of the same values: the same descriptors, types and values."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from bmpc import record


def _described(columns: dict) -> list[tuple]:
    """Each column's descriptor (by its fields) and array (its type and values; NaN as its repr)."""
    return [((d.component, d.archetype, d.component_type), str(a.type), repr(a.to_pylist())) for d, a in columns.items()]


def _rerun(columns) -> list[tuple]:
    return _described(record._args(columns))


RNG = np.random.default_rng(7)
N = 6
SIZES = np.array([2, 0, 3, 1, 0, 4])  # rows of several instances, some empty (a pedestrian not yet seen)
M = int(SIZES.sum())
POINTS = RNG.normal(size=(M, 2)) * 40.0
HALF = np.abs(RNG.normal(size=(M, 2)))
RGBA = RNG.integers(0, 256, size=(M, 4)).astype(np.uint8)
RADII = np.full(M, 0.05)


@pytest.mark.parametrize(
    ("ours", "theirs"),
    [
        (
            lambda: record._components("AnyValues", x=RNG.normal(size=N), k=np.arange(N), ok=np.arange(N) % 2 == 0),
            lambda: rr.AnyValues.columns(x=pa.array(RNG.normal(size=N)), k=pa.array(np.arange(N)), ok=pa.array(np.arange(N) % 2 == 0)),
        ),
        (
            lambda: record._components("AnyValues", status=pa.array(["optimal", "fallback"] * 3, pa.string())),
            lambda: rr.AnyValues.columns(status=["optimal", "fallback"] * 3),
        ),
        (lambda: record._components("Scalars", scalars=np.linspace(-3, 3, N)), lambda: rr.Scalars.columns(scalars=np.linspace(-3, 3, N))),
        (
            lambda: record._components("TextLog", text=pa.array([f"event {i}" for i in range(N)], pa.string())),
            lambda: rr.TextLog.columns(text=[f"event {i}" for i in range(N)]),
        ),
        (lambda: record._components("Boxes2D", centers=POINTS[:N]), lambda: rr.Boxes2D.columns(centers=POINTS[:N])),
        (lambda: record._components("Points2D", positions=POINTS[:N]), lambda: rr.Points2D.columns(positions=POINTS[:N])),
        (
            lambda: record._components("Points2D", positions=(POINTS, record._offsets(SIZES))),
            lambda: rr.Points2D.columns(positions=POINTS).partition(SIZES),
        ),
        (
            lambda: record._components(
                "Boxes2D",
                half_sizes=(HALF, record._offsets(SIZES)),
                centers=(POINTS, record._offsets(SIZES)),
                colors=(record._packed(RGBA), record._offsets(SIZES)),
                radii=(RADII.astype(np.float32), record._offsets(SIZES)),
            ),
            lambda: rr.Boxes2D.columns(centers=POINTS, half_sizes=HALF, colors=RGBA, radii=RADII).partition(SIZES),
        ),
    ],
    ids=["anyvalues-numbers", "anyvalues-text", "scalars", "textlog", "boxes", "points", "points-partitioned", "boxes-partitioned"],
)
def test_components_are_rerun_s_own_columns(ours, theirs):
    state = RNG.bit_generator.state
    mine = _described(ours())
    RNG.bit_generator.state = state  # the same draws for Rerun's side
    want = _rerun(theirs())
    assert sorted(mine) == sorted(want)


def test_one_row_of_python_values_as_rerun_types_them():
    """The episode's and a pedestrian's static values: what the simulator, the runner's provenance
    and a scenario put there (ints, floats, NaN, bools, text, None)."""
    values = {
        "seed": 0,
        "index": 12,
        "controller": "bmpc",
        "pedestrians": 1,
        "time_capped": False,
        "duration_s": 31.4,
        "walk_start": float("nan"),
        "speed": np.float64(1.31),
        "git_dirty": True,
        "model_sha256": "a39bd1c3a256",
        "occluder": "[]",
        "missing": None,
    }
    assert _described(record._one_row(values)) == _rerun(rr.AnyValues.columns(**{k: [v] for k, v in values.items()}))


def test_a_static_row_is_a_fresh_chunk_each_time():
    """Cached rows are shared between recordings; their chunks are not (chunk ids never repeat)."""
    row = record._av_rows(3)[0]
    a, b = record._chunk(row), record._chunk(row)
    assert a.id != b.id
    assert a.to_record_batch().column("Boxes2D:colors").equals(b.to_record_batch().column("Boxes2D:colors"))
