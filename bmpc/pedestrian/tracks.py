"""Real pedestrian tracks from outside bmpc, for judging the predictor on real motion.

Format ``ethucy``: the standard text files of the ETH and UCY scenes (biwi_eth, biwi_hotel,
crowds_zara01, crowds_zara02, students003, ...; public copies are in, for example, the Trajectron++
repository, ``experiments/pedestrians/raw``): one annotation per line, whitespace separated,
``frame id x y`` with x and y in metres. Frames are numbered in steps of some constant (10 in
those files) and annotated at ``hz`` frames per second of that step (2.5 Hz: 0.4 s apart). One
file is one scene (its name without the extension). A person's annotations are split into tracks
at missing frames (a step larger than the file's frame step), and each track is interpolated
linearly to the simulation step ``dt``. The data carries no licence here: bmpc ships none of it.

``tracks.parquet``: one row per (track, step): ``scene`` (str), ``track`` (int, unique over the
dataset), ``person`` (int, the file's id), ``t`` [s] (from the scene's first frame), ``x``, ``y``
[m]. ``source.json`` names the files (with sha256), the rates and the counts.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from bmpc.errors import InputError
from bmpc.io import atomic_path, read_parquet

TRACK_FILE = "tracks.parquet"
SOURCE_FILE = "source.json"
FORMATS = ("ethucy",)
TRACK_COLUMNS = ("scene", "track", "person", "t", "x", "y")


def _parse(path: Path) -> np.ndarray:
    """(n, 4) float rows of frame, id, x, y; one-line errors naming the file and line."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not a track file") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if len(fields) != 4:
            raise InputError(f"{path}:{number}: expected 4 fields (frame id x y), got {len(fields)}")
        try:
            values = [float(v) for v in fields]
        except ValueError:
            raise InputError(f"{path}:{number}: not a number in {line.strip()!r}") from None
        if not np.all(np.isfinite(values)):
            raise InputError(f"{path}:{number}: non-finite value in {line.strip()!r}")
        if values[0] < 0 or values[0] != round(values[0]) or values[1] != round(values[1]):
            raise InputError(f"{path}:{number}: frame and id must be whole numbers, frame >= 0")
        rows.append(values)
    if not rows:
        raise InputError(f"{path}: no annotations")
    return np.array(rows)


def read_ethucy(path: Path, hz: float, dt: float, first_track: int = 0) -> pd.DataFrame:
    """One scene's tracks (``TRACK_COLUMNS``), split at missing frames, interpolated to ``dt``."""
    path = Path(path)
    data = _parse(path)
    frames = np.unique(data[:, 0])
    if len(frames) < 2:
        raise InputError(f"{path}: needs at least two frames")
    step = float(np.min(np.diff(frames)))
    key = data[:, 1] * (frames.max() + 1) + data[:, 0]
    if len(np.unique(key)) != len(key):
        raise InputError(f"{path}: a person is annotated twice in one frame")
    parts, track = [], first_track
    for person in np.unique(data[:, 1]):
        rows = data[data[:, 1] == person]
        rows = rows[np.argsort(rows[:, 0])]
        breaks = np.nonzero(np.diff(rows[:, 0]) > step * 1.0001)[0] + 1
        for piece in np.split(rows, breaks):
            if len(piece) < 2:
                continue
            t_ann = (piece[:, 0] - frames[0]) / step / hz
            n = int(np.floor((t_ann[-1] - t_ann[0]) / dt + 1e-9)) + 1
            t = t_ann[0] + dt * np.arange(n)
            parts.append(
                pd.DataFrame(
                    {
                        "scene": path.stem,
                        "track": track,
                        "person": int(person),
                        "t": np.round(t, 9),
                        "x": np.interp(t, t_ann, piece[:, 2]),
                        "y": np.interp(t, t_ann, piece[:, 3]),
                    }
                )
            )
            track += 1
    if not parts:
        raise InputError(f"{path}: no track has two consecutive frames")
    return pd.concat(parts, ignore_index=True)


def import_tracks(files: list[Path], out: Path, fmt: str, hz: float, dt: float) -> pd.DataFrame:
    """Read every file and write ``out/tracks.parquet`` and ``out/source.json`` (both or neither)."""
    if fmt not in FORMATS:
        raise InputError(f"--format {fmt!r}: unknown; one of {', '.join(FORMATS)}")
    if not files:
        raise InputError("no track files given")
    if not hz > 0:
        raise InputError(f"--hz must be positive, got {hz}")
    scenes = [Path(f).stem for f in files]
    if len(set(scenes)) != len(scenes):
        raise InputError(f"two files name the same scene: {sorted(s for s in scenes if scenes.count(s) > 1)[0]}")
    frames, first = [], 0
    for f in files:
        df = read_ethucy(Path(f), hz, dt, first)
        first = int(df["track"].max()) + 1
        frames.append(df)
    tracks = pd.concat(frames, ignore_index=True)
    schema = pa.schema(
        [
            ("scene", pa.string()),
            ("track", pa.int32()),
            ("person", pa.int64()),
            ("t", pa.float64()),
            ("x", pa.float64()),
            ("y", pa.float64()),
        ]
    )
    source = {
        "format": fmt,
        "hz": hz,
        "dt": dt,
        "files": [{"path": str(f), "scene": Path(f).stem, "sha256": hashlib.sha256(Path(f).read_bytes()).hexdigest()} for f in files],
        "tracks": int(tracks["track"].nunique()),
        "rows": len(tracks),
        "columns": list(TRACK_COLUMNS),
    }
    out = Path(out)
    try:
        with atomic_path(out / TRACK_FILE) as tmp_t, atomic_path(out / SOURCE_FILE) as tmp_s:
            pq.write_table(pa.Table.from_pandas(tracks, schema=schema, preserve_index=False), tmp_t, compression="zstd")
            tmp_s.write_text(json.dumps(source, indent=2) + "\n")
    except OSError as exc:
        raise InputError(f"--out {out}: cannot write ({exc.strerror})") from None
    return tracks


def load_tracks(folder: Path) -> pd.DataFrame:
    """``folder/tracks.parquet``, checked."""
    path = Path(folder) / TRACK_FILE
    df = read_parquet(path, TRACK_COLUMNS, finite=("t", "x", "y"))
    if df.empty:
        raise InputError(f"{path}: no rows")
    return df
