"""bmpc.io: writes are whole or absent, OS refusals name the path, outputs never land on inputs."""

import errno
from pathlib import Path

import pytest

from bmpc.errors import InputError
from bmpc.io import check_output, write_bytes_atomic


def test_a_full_disk_names_the_file_and_keeps_the_old_one(tmp_path, monkeypatch):
    target = tmp_path / "report" / "table3.csv"
    write_bytes_atomic(target, b"old")

    def full(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(InputError) as err:
        write_bytes_atomic(target, b"new")
    assert str(target) in str(err.value) and "No space left on device" in str(err.value)
    monkeypatch.undo()
    assert target.read_bytes() == b"old" and [p.name for p in target.parent.iterdir()] == ["table3.csv"]


def test_a_folder_that_cannot_be_made_is_named(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match=r"file/out\.json: cannot write here"):
        write_bytes_atomic(blocker / "out.json", b"{}")


def test_outputs_onto_inputs_are_refused(tmp_path):
    run = tmp_path / "run"
    (run / "recordings" / "bmpc").mkdir(parents=True)
    data = tmp_path / "data.parquet"
    data.write_bytes(b"")
    check_output("--out", [tmp_path / "cmp.md"], [run, data])  # beside the inputs: fine
    check_output("--out", [run / "figures" / "f.png"], [run])  # a run's own figures folder: fine
    for bad, where in (
        (data, "is an input"),
        (run / "recordings" / "bmpc" / "ped-000000.rrd", "recordings"),
        (run / "report" / "interactions.csv", "report"),
        (run / "manifest.json", "manifest.json"),
    ):
        with pytest.raises(InputError, match=where):
            check_output("--out", [bad], [run, data])
