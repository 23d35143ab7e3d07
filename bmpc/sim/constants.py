"""What a simulation's workers get from the client, made once per configuration, and kept on disk.

``worker_constants(cfg)`` is the B-MPC's QP compiled in its four variants (``"qp"``:
``bmpc.control.model.compile_variants``, with cvxpy) and the predictor's Kalman gain table
(``"kalman"``: ``bmpc.pedestrian.predictor.gain_table``, with filterpy). The workers take both as
they are and import neither library. Making them costs the client about 2 s of CPU (the two
imports and the compile) while the cluster starts on the same two cores; a run's start was 1.6 s
shorter with them at hand. So they are kept as plain arrays (an ``.npz``, no pickle) in the cache
folder (``cache_dir``), under a key of everything they are made from: the configuration's hash,
the versions of cvxpy, numpy, scipy, filterpy and clarabel, and the source of the modules that
make them. A file that does not read back whole (cut short, foreign, another format) is made
again and replaced; one that cannot be written leaves the run as it was (made, not kept). The
``KEEP`` files used last are kept.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np

from bmpc.config import Config, config_hash

FORMAT = 1  # of the cache file; a new one makes every file a miss
LIBRARIES = ("cvxpy", "numpy", "scipy", "filterpy", "clarabel")
SOURCES = ("control/model.py", "control/qp.py", "pedestrian/predictor.py", "config.py", "sim/constants.py")  # under bmpc/


def cache_dir() -> Path:
    """``$BMPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/bmpc``, else ``~/.cache/bmpc`` (with no home to
    be found, a folder of the system's temporary directory)."""
    given = os.environ.get("BMPC_CACHE_DIR")
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        try:
            base = Path.home() / ".cache"
        except RuntimeError:  # no HOME and no passwd entry
            base = Path(tempfile.gettempdir())
    return Path(base) / "bmpc"


def cache_key(cfg: Config) -> str:
    """The sha256 of what the constants of ``cfg`` are made from (module docstring)."""
    root = Path(__file__).resolve().parents[1]
    parts = {
        "format": FORMAT,
        "config": config_hash(cfg),
        "versions": {name: _version(name) for name in LIBRARIES},
        "sources": {name: _digest(root / name) for name in SOURCES},
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def _digest(path: Path) -> str:
    """The sha256 of a source file (an install without its sources: the package's version instead)."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return f"bmpc {_version('bmpc')}"


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "-"


def cache_path(cfg: Config) -> Path:
    return cache_dir() / "constants" / f"{cache_key(cfg)}.npz"


def worker_constants(cfg: Config) -> dict:
    """``{"qp": compile_variants(cfg), "kalman": gain_table(cfg)}``, from the cache when it holds them."""
    path = cache_path(cfg)
    kept = _read(path, cfg)
    if kept is not None:
        return kept
    from bmpc.control.model import compile_variants
    from bmpc.pedestrian.predictor import gain_table

    made = {"qp": compile_variants(cfg), "kalman": gain_table(cfg)}
    _write(path, made)
    return made


# -- the file: every array under "<part>/<name>", the rest in one JSON string ("meta") ---------------

QP_ARRAYS = ("q0", "b0", "Q", "D", "B")


def _variant_name(variant: tuple[bool, bool]) -> str:
    return f"qp{int(variant[0])}{int(variant[1])}"


def to_arrays(constants: dict) -> dict[str, np.ndarray]:
    """The constants as named plain arrays (``from_arrays`` is the inverse)."""
    out: dict[str, np.ndarray] = {}
    meta: dict = {"qp": {}}
    for variant, data in constants["qp"].items():
        name = _variant_name(variant)
        for m in ("P", "A"):
            mat = getattr(data, m)
            out |= {f"{name}/{m}.data": mat.data, f"{name}/{m}.indices": mat.indices, f"{name}/{m}.indptr": mat.indptr}
            meta["qp"].setdefault(name, {})[f"{m}.shape"] = list(mat.shape)
        out |= {f"{name}/{a}": getattr(data, a) for a in QP_ARRAYS}
        out |= {f"{name}/theta_base.{int(hard)}": v for hard, v in data.theta_base.items()}
        out[f"{name}/d0"] = np.array([data.d0], dtype=float)
        out[f"{name}/weights"] = np.array(data.weights, dtype=float)
        meta["qp"][name] |= {
            "config": data.config,
            "variant": list(data.variant),
            "ix": list(data.ix),
            "n_eq": data.n_eq,
            "n_ineq": data.n_ineq,
            "at": {k: [s.start, s.stop] for k, s in data.at.items()},
        }
    if constants["kalman"] is not None:
        out |= {f"kalman/{k}": v for k, v in constants["kalman"].items()}
    out["meta"] = np.asarray(json.dumps(meta, sort_keys=True))
    return out


def from_arrays(arrays: dict[str, np.ndarray]) -> dict:
    """The inverse of ``to_arrays``; a KeyError or ValueError for arrays that are not such a file."""
    import scipy.sparse as sp

    from bmpc.control.qp import QPData

    meta = json.loads(str(arrays["meta"]))
    qp = {}
    for name, m in meta["qp"].items():
        variant = (bool(m["variant"][0]), bool(m["variant"][1]))
        if name != _variant_name(variant):
            raise ValueError(f"cache entry {name} holds variant {variant}")
        mats = {
            k: sp.csc_array(
                (arrays[f"{name}/{k}.data"], arrays[f"{name}/{k}.indices"], arrays[f"{name}/{k}.indptr"]), shape=tuple(m[f"{k}.shape"])
            )
            for k in ("P", "A")
        }
        (d0,) = arrays[f"{name}/d0"].tolist()
        qp[variant] = QPData(
            config=str(m["config"]),
            variant=variant,
            **mats,
            **{a: arrays[f"{name}/{a}"] for a in QP_ARRAYS},
            d0=d0,
            ix=tuple(int(i) for i in m["ix"]),
            n_eq=int(m["n_eq"]),
            n_ineq=int(m["n_ineq"]),
            at={k: slice(int(a), int(b)) for k, (a, b) in m["at"].items()},
            theta_base={hard: arrays[f"{name}/theta_base.{int(hard)}"] for hard in (False, True)},
            weights=tuple(arrays[f"{name}/weights"].tolist()),
        )
    kalman = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("kalman/")} or None
    return {"qp": qp, "kalman": kalman}


def _read(path: Path, cfg: Config) -> dict | None:
    """The constants kept at ``path`` for ``cfg``, checked; None when there are none to use."""
    from bmpc.control.bmpc import check_compiled
    from bmpc.pedestrian.predictor import _Gains

    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            constants = from_arrays({k: npz[k] for k in npz.files})
        check_compiled(cfg, constants["qp"])
        if constants["kalman"] is not None:
            _Gains.from_arrays(constants["kalman"])  # its shapes checked
    except (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile, json.JSONDecodeError):
        return None  # cut short, foreign, of another format: made again
    with contextlib.suppress(OSError):
        os.utime(path)  # used: the newest files are the ones kept
    return constants


def _write(path: Path, constants: dict) -> None:
    from bmpc.errors import InputError
    from bmpc.io import write_bytes_atomic

    buffer = io.BytesIO()
    np.savez(buffer, **to_arrays(constants))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(path, buffer.getvalue())
        kept = sorted(path.parent.glob("*.npz"), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in kept[KEEP:]:  # each configuration, code or library version makes a file (about 2 MB)
            old.unlink(missing_ok=True)
    except (OSError, InputError):  # a read-only or full disk: the run goes on without keeping them
        pass


KEEP = 16  # files kept in the cache folder, the newest
