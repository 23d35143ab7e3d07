"""The work behind the pedestrian-side commands and ``bmpc bench``: compute, write the files, return
what the command line prints.

``cli/main.py`` parses flags, calls one of these and prints; a notebook can call them directly.
Each writes its files atomically (``bmpc.io``), and reads its inputs with the same one-line errors.

===================  ========================================  =====================================
command              function                                  writes
===================  ========================================  =====================================
``train-ped``        :func:`train_gap_model`                   model (.skops), metrics.json, acceptance.png
``eval-ped``         :func:`evaluate_predictor`                predictor_eval.json
``eval-ped --data``  :func:`evaluate_gap_model`                gap_eval.json and its .png
``study-check``      :func:`study_check`                       study_check.md
``eval-predictor``   :func:`evaluate_predictor_on_tracks`      predictor_eval.{csv,md}
``fit-predictor``    :func:`fit_predictor`                     predictor.toml, fit_predictor.md
``bench``            :func:`write_json`                        bench.json
===================  ========================================  =====================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from bmpc.config import TRAINING_SEED, Config
from bmpc.errors import InputError
from bmpc.io import json_bytes, read_parquet, write_bytes_atomic
from bmpc.pedestrian.datasets import read_decisions
from bmpc.pedestrian.gap_model import GapModel
from bmpc.pedestrian.synth import DECISION_FILE, TRAJECTORY_FILE


def write_json(obj: object, path: Path) -> Path:
    """``obj`` as valid JSON (NaN and infinities as null) at ``path``, atomically."""
    write_bytes_atomic(Path(path), json_bytes(obj))
    return Path(path)


def training_data(cfg: Config, data: Path | None, default: Path, on_synthesize=None) -> tuple[pd.DataFrame, Path]:
    """The decisions ``train-ped`` trains on: ``data``'s, or the default folder's, synthesized first
    (seed ``TRAINING_SEED``, ``cfg.sim.synth_sessions`` sessions) if it holds none."""
    from bmpc.pedestrian.synth import write_dataset

    folder = data if data is not None else default
    if data is None and not (folder / DECISION_FILE).exists():
        if on_synthesize is not None:
            on_synthesize(folder)
        write_dataset(cfg, folder, cfg.sim.synth_sessions, TRAINING_SEED, progress=True)
    return read_decisions(folder), folder


def train_gap_model(df: pd.DataFrame, out_dir: Path, seed: int, source: Path) -> tuple[GapModel, dict, list[Path]]:
    """Train the gap-acceptance SVM with Platt scaling on ``df`` (grouped CV); write the model, its
    held-out metrics and the acceptance figure into ``out_dir``. Returns the model, the metrics and
    the files."""
    from bmpc.analysis.figures import fig_acceptance
    from bmpc.pedestrian.gap_model import ACCEPTANCE_FILE, METRICS_FILE, MODEL_FILE, save_model, train

    model, metrics = train(df, seed=seed)
    files = [out_dir / MODEL_FILE, out_dir / METRICS_FILE, out_dir / ACCEPTANCE_FILE]
    save_model(model, files[0])
    write_json(metrics, files[1])
    fig_acceptance(metrics["acceptance"], files[2], f"Acceptance vs gap, held-out decisions of {source}")
    return model, metrics, files


def evaluate_gap_model(cfg: Config, gap_model: GapModel, folder: Path, out_file: Path) -> dict:
    """``eval-ped --data``: the model, bmpc's synthetic ground-truth behaviour (``p_accept_true`` on
    the same features) and the dataset's own ``p_features`` / ``p_true`` (if any), each scored on
    every decision of ``folder``; writes ``out_file`` (JSON) and the acceptance figure beside it.
    Returns ``{"data", "n", "scores", "acceptance", "has_truth", "files"}``."""
    from bmpc.analysis.figures import fig_acceptance
    from bmpc.pedestrian.behaviour import p_accept_true
    from bmpc.pedestrian.features import FEATURES
    from bmpc.pedestrian.gap_model import acceptance_bins, score

    df = read_decisions(folder)
    X, y = df[list(FEATURES)].to_numpy(dtype=float), df["accepted"].to_numpy(dtype=bool)
    if len(set(y.tolist())) < 2:
        raise InputError(f"{folder}: 'accepted' must contain both accepted and rejected gaps")
    p_model, p_synth = gap_model.p_accept(X), p_accept_true(cfg, X)
    scores = {"model": score(y, p_model), "synthetic_behaviour": score(y, p_synth)}
    for name in ("p_features", "p_true"):
        if name in df.columns:
            scores[name] = score(y, df[name].to_numpy(dtype=float))
    bins = acceptance_bins(df, p_model, others={"synthetic": p_synth})
    figure = out_file.with_suffix(".png")
    fig_acceptance(bins, figure, f"Acceptance vs gap, all decisions of {folder}")
    result = {"data": str(folder), "n": len(df), "scores": scores, "acceptance": bins}
    write_json(result, out_file)
    return {**result, "has_truth": "p_true" in df.columns, "files": [out_file, figure]}


@dataclass(frozen=True)
class PredictorEval:
    """``eval-ped``'s result: per horizon the predictor beside constant velocity, and the time of
    each predict call [ms]."""

    table: pd.DataFrame
    call_ms: np.ndarray
    file: Path


def evaluate_predictor(cfg: Config, gap_model: GapModel, sessions: int, seed: int, out_file: Path) -> PredictorEval:
    """``eval-ped``: synthesize ``sessions`` held-out sessions (Table II traffic, where the predictor
    is used) with ``seed``, predict every one, score against the ground truth; writes ``out_file``."""
    from bmpc.pedestrian.evaluate import evaluate_sessions, summarize
    from bmpc.pedestrian.synth import synthesize

    traj, _ = synthesize(cfg, sessions, seed, conditions="table2")
    per, times = evaluate_sessions(cfg, gap_model, traj.to_pandas(), np.random.default_rng(seed))
    table = summarize(per)
    write_json({"horizons": table.to_dict(orient="records")}, out_file)
    return PredictorEval(table, np.asarray(times) * 1e3, out_file)


def study_check(folder: Path) -> tuple[pd.DataFrame, pd.DataFrame, Path]:
    """``study-check``: acceptance per gap bin and each feature's quantiles per outcome of ``folder``'s
    decisions beside the VR study's figures; writes ``folder/study_check.md``."""
    from bmpc.analysis.tables import to_markdown
    from bmpc.pedestrian.study import gap_table, quantile_table

    df = read_decisions(folder)
    gaps, quant = gap_table(df), quantile_table(df)
    md = "\n\n".join([f"# {folder} beside the VR study", to_markdown(gaps, index=False), to_markdown(quant, index=False)])
    path = folder / "study_check.md"
    write_bytes_atomic(path, (md + "\n").encode())
    return gaps, quant, path


def tracks(tracks_dir: Path | None, sessions: Path | None) -> tuple[pd.DataFrame, Path]:
    """The tracks of ``--tracks`` (``bmpc import-tracks``) or ``--sessions`` (synthesized walking
    stretches), and the folder they came from; exactly one must be given."""
    from bmpc.pedestrian.track_eval import session_tracks
    from bmpc.pedestrian.tracks import load_tracks

    if (tracks_dir is None) == (sessions is None):
        raise InputError("give one of --tracks DIR (imported tracks) or --sessions DIR (synthesized sessions)")
    if tracks_dir is not None:
        return load_tracks(tracks_dir), tracks_dir
    assert sessions is not None
    frame = read_parquet(sessions / TRAJECTORY_FILE, ("session", "t", "x", "y", "state"), finite=("t", "x", "y"))
    return session_tracks(frame), sessions


def evaluate_predictor_on_tracks(
    cfg: Config, df: pd.DataFrame, folder: Path, obs: float, horizon: float
) -> tuple[pd.DataFrame, list[Path]]:
    """``eval-predictor``: ADE/FDE and per growth model coverage, area and NLL over the windows of
    ``df``; writes ``folder/predictor_eval.{csv,md}``. Returns the displayed table and the files."""
    from bmpc.analysis.tables import to_markdown
    from bmpc.pedestrian.track_eval import display, summarize, windows

    table = summarize(cfg, windows(cfg, df, obs, horizon))
    shown = display(table)
    files = [folder / "predictor_eval.csv", folder / "predictor_eval.md"]
    write_bytes_atomic(files[0], table.to_csv(index=False).encode())
    write_bytes_atomic(files[1], (to_markdown(shown, index=False) + "\n").encode())
    return shown, files


def fit_predictor(
    cfg: Config, df: pd.DataFrame, folder: Path, coverage: float, obs: float, horizon: float, target: Path
) -> tuple[pd.DataFrame, float, float, list[Path]]:
    """``fit-predictor``: the 'drift' growth's SDs leave-one-scene-out, then on every scene; writes
    the TOML fragment ``target`` and ``folder/fit_predictor.md``. Returns the leave-one-scene-out
    table, the fitted (along, across) SDs and the files."""
    from bmpc.analysis.tables import to_markdown
    from bmpc.pedestrian.track_eval import fit_growth, fragment, leave_one_scene_out, windows

    w = windows(cfg, df, obs, horizon)
    loso = leave_one_scene_out(cfg, w, coverage)
    along, across = fit_growth(cfg, w, coverage)
    files = [target, folder / "fit_predictor.md"]
    write_bytes_atomic(target, fragment(along, across, coverage).encode())
    write_bytes_atomic(files[1], (to_markdown(loso, index=False) + "\n").encode())
    return loso, along, across, files
