"""Atomic file output and validated parquet input."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from bmpc.errors import InputError


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise InputError(f"{path}: cannot write here ({exc.strerror or exc})") from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the final file the usual mode
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        tmp_path.unlink(missing_ok=True)


@contextlib.contextmanager
def staged_folder(path: Path) -> Iterator[Path]:
    """Yield a fresh hidden folder beside ``path``; only if the block succeeds does it replace
    ``path`` whole (the old folder removed). An error, Ctrl-C or SIGTERM (``bmpc.cli`` turns it into
    an exception) leaves ``path`` as it was and removes the staged folder."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{path.name}-", dir=path.parent))
    except OSError as exc:
        raise InputError(f"{path}: cannot write here ({exc.strerror or exc})") from None
    try:
        yield work
        old = path.with_name(f"{work.name}-old")
        if path.exists():
            path.rename(old)
        work.rename(path)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)


LOCK_FILE = ".bmpc.lock"


@contextlib.contextmanager
def folder_lock(folder: Path, what: str = "--out") -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (``folder/.bmpc.lock``, which names the holder's pid)
    while a command writes it; a second writer is refused with one line naming that pid. The lock
    is the kernel's (``flock``): it goes with the process, so a killed writer leaves none behind."""
    import fcntl

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
            raise InputError(
                f"{what} {folder}: another bmpc (pid {holder}) is writing this folder; wait for it or choose another"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        yield
    finally:
        os.close(fd)


def json_bytes(obj: object) -> bytes:
    """Valid JSON (indented): NaN and infinite floats, which JSON has no word for, become null."""

    def clean(v: object) -> object:
        if isinstance(v, float | np.floating):
            return float(v) if np.isfinite(v) else None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(obj), indent=2, allow_nan=False).encode()


RUN_MANAGED = ("recordings", "report", "manifest.json")  # what a run folder's own commands write and read


def check_output(flag: str, outputs: Sequence[Path], inputs: Sequence[Path]) -> None:
    """Refuse an output that would overwrite what the command reads: an input file itself, or
    anything inside an input run folder's ``recordings/``, ``report/`` or its manifest."""
    for out in outputs:
        o = Path(out).resolve()
        for given in inputs:
            i = Path(given).resolve()
            if o == i:
                raise InputError(f"{flag} {out}: is an input of this command; choose another file")
            if i.is_dir():
                for part in RUN_MANAGED:
                    managed = i / part
                    if o == managed or managed in o.parents:
                        raise InputError(f"{flag} {out}: inside {given}'s {part}, which bmpc reads and rewrites; choose a file outside it")


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all; an OS refusal (a full disk, say) names ``path``."""
    with atomic_path(path) as tmp:
        try:
            tmp.write_bytes(data)
        except OSError as exc:
            raise InputError(f"{path}: could not be written ({exc.strerror or exc}); the previous file, if any, is unchanged") from None


def read_parquet(path: Path, columns: Sequence[str], finite: Sequence[str] = ()) -> pd.DataFrame:
    """Read ``columns`` of a parquet file; missing file/columns or non-finite values are InputErrors."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        schema = pq.read_schema(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"{path}: not a readable parquet file ({exc})") from None
    missing = [c for c in columns if c not in schema.names]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    try:
        df = pq.read_table(path, columns=list(columns)).to_pandas()
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"{path}: not a readable parquet file ({exc})") from None
    for c in finite:
        values = pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float)
        if not np.isfinite(values).all():
            raise InputError(f"{path}: column {c} has NaN, infinite or non-numeric values")
    return df
