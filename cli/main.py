"""The ``bmpc`` command line: parse flags, call the library (``bmpc.workflows``, ``bmpc.api``,
``bmpc.sim``, ``bmpc.analysis``), print its results; no scoring or file writing of its own."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from bmpc.config import HELD_OUT_SEED, TRAINING_SEED, Config, ConfigError, load_config, parse_override, profiles
from bmpc.controllers import choose
from bmpc.errors import InputError

app = typer.Typer(
    help="Behaviour-aware MPC of automated vehicles at crosswalks: train the pedestrian model, simulate, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
out = Console()

DEFAULT_DATA = Path("data/pedestrians")
DEFAULT_MODELS = Path("data/models")
SCORED = ("accuracy", "roc_auc", "brier", "log_loss")  # the gap model's scores, in the tables' order

ConfigOpt = Annotated[
    Path | None, typer.Option("--config", help="TOML file with parameters that override the defaults (docs/configuration.md).")
]
SetOpt = Annotated[list[str] | None, typer.Option("--set", help="Override one parameter, e.g. --set mpc.w_speed=0.02 (repeatable).")]
ProfileOpt = Annotated[
    str | None,
    typer.Option(
        "--profile",
        help=f"A packaged profile of settings, applied before --config and --set (known: {', '.join(profiles())}; "
        "careful = every safety option beyond the paper on; docs/careful.md).",
    ),
]


def _config(config: Path | None, sets: list[str] | None, profile: str | None = None) -> Config:
    return load_config(config, dict(parse_override(s) for s in sets or []), profile)


def print_table(title: str, columns: list[str], rows: list[list[object]]) -> None:
    table = Table(title=title)
    for c in columns:
        table.add_column(c, justify="right" if c != columns[0] else "left")
    for r in rows:
        table.add_row(*[f"{v:.4g}" if isinstance(v, float) else str(v) for v in r])
    out.print(table)


@app.command("synth-ped")
def synth_ped(
    sessions: Annotated[int | None, typer.Option(min=1, help="Crossing sessions [default: config sim.synth_sessions, 1000].")] = None,
    seed: Annotated[int, typer.Option(min=0, help="Base seed; the same seed gives byte-identical files.")] = TRAINING_SEED,
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for trajectories.parquet and gap_decisions.parquet.")] = DEFAULT_DATA,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    profile: ProfileOpt = None,
) -> None:
    """Synthesize pedestrian crossing sessions (10 Hz) and their gap decisions as parquet."""
    from bmpc.pedestrian.synth import write_dataset

    cfg = _config(config, set_, profile)
    n = sessions if sessions is not None else cfg.sim.synth_sessions
    rows, decisions = write_dataset(cfg, out_dir, n, seed, progress=True)
    out.print(f"wrote {out_dir}: {n} sessions, {rows} trajectory rows, {decisions} gap decisions")


def _metrics_table(metrics: dict, title: str = "Gap acceptance, held-out") -> None:
    keys = list(SCORED)
    truth = metrics.get("behaviour") or metrics.get("ground_truth")
    rows = [["model", *[metrics["model"][k] for k in keys]]]
    for name in ("behaviour", "ground_truth"):
        if metrics.get(name) is not None:
            rows.append([name, *[metrics[name][k] for k in keys]])
    groups = f"{metrics['n_test_groups']} {metrics['group_column']}s"
    print_table(f"{title} ({metrics['n_test']} decisions, {groups})", ["", *keys], rows)
    m = metrics["model"]
    if truth is None:
        out.print(f"selected: {metrics['selected']}; {metrics.get('note', 'no ground truth')}")
        return
    if m["roc_auc"] is None or truth["roc_auc"] is None:
        out.print(f"selected: {metrics['selected']}; ROC AUC undefined: {m.get('roc_auc_undefined', 'one outcome only')}")
        return
    out.print(
        f"selected: {metrics['selected']}; Brier {100 * (m['brier'] / truth['brier'] - 1):+.1f} % vs the behaviour given the features "
        f"(target <= +10 %), ROC AUC {m['roc_auc'] - truth['roc_auc']:+.4f} (target >= -0.03); ground_truth knows each person's offset, "
        "but the features at a gap's start already show some accepted crossings starting (synth.anticipation)"
    )


def _gap_eval(result: dict) -> None:
    """``eval-ped --data``'s scores and files, printed."""
    scores = result["scores"]
    print_table(
        f"Gap acceptance on {result['data']} ({result['n']} decisions)",
        ["", *SCORED],
        [[name, *[sc[k] for k in SCORED]] for name, sc in scores.items()],
    )
    if not result["has_truth"]:
        out.print("no ground truth in this dataset (no p_true): the model and bmpc's synthetic behaviour are scored on the decisions")
    out.print(f"wrote {' and '.join(str(f) for f in result['files'])}")


@app.command("import-ped")
def import_ped(
    file: Annotated[Path, typer.Argument(help="The dataset file, e.g. GapWiseCompiledDataV6_and_results.xlsx.")],
    fmt: Annotated[str, typer.Option("--format", help="Dataset format: vr-gapwise (the authors' VR gap-wise workbook).")] = "vr-gapwise",
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for gap_decisions.parquet and source.json.")] = Path("data/vr"),
) -> None:
    """Import real gap decisions into the gap_decisions.parquet schema (train with bmpc train-ped --data DIR)."""
    from bmpc.pedestrian.datasets import SOURCE_FILE, import_dataset
    from bmpc.pedestrian.synth import DECISION_FILE

    frame, source = import_dataset(file, fmt, out_dir, DECISION_FILE)
    codes = ", ".join(f"{k}: {v}" for k, v in source["decision_codes"].items())
    out.print(
        f"wrote {out_dir / DECISION_FILE} and {out_dir / SOURCE_FILE}: {len(frame)} gaps, {int(frame['accepted'].sum())} accepted, "
        f"{source['crossings']} crossings, {source['subjects']} subjects (decision codes {codes})"
    )


@app.command("fit-behaviour")
def fit_behaviour_cmd(
    data: Annotated[Path, typer.Option(help="Folder with gap_decisions.parquet (synthesized or imported).")],
    out_file: Annotated[
        Path | None, typer.Option("--out", help="TOML fragment of the fitted behaviour, for --config [default: DATA/behaviour.toml].")
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    profile: ProfileOpt = None,
) -> None:
    """Fit the ground-truth behaviour (critical gap: its mean in the features, within-person spread,
    per-person offset SD) to a decisions dataset by maximum likelihood; print estimates with
    standard errors and write a TOML fragment that --config of synth-ped, simulate, scenarios and
    sweep accepts."""
    from bmpc.io import check_output, write_bytes_atomic
    from bmpc.pedestrian.datasets import read_decisions
    from bmpc.pedestrian.fit import NAMES, fit_behaviour
    from bmpc.pedestrian.synth import DECISION_FILE

    cfg = _config(config, set_, profile)
    df = read_decisions(data)
    target = out_file if out_file is not None else data / "behaviour.toml"
    check_output("--out", [target], [data / DECISION_FILE])
    with out.status("fitting (maximum likelihood, Gauss-Hermite over the per-person offsets)..."):
        fit = fit_behaviour(df)
    fragment = fit.fragment(cfg)
    units = {"b0": "s", "b_curb": "s/m", "b_cw": "s/m", "b_speed": "s/(m/s)", "b_wait": "s/s", "sigma": "s", "tau": "s"}
    rows = [[f"{k} [{units[k]}]", fit.estimates[k], fit.std_errors[k]] for k in NAMES]
    people = f"{fit.n_groups} people" if fit.random_offset else "no groups: tau fixed at 0"
    print_table(f"Behaviour fitted to {data} ({fit.n_decisions} decisions, {people})", ["parameter", "estimate", "std. error"], rows)
    w, se = fit.estimates["b_wait"], fit.std_errors["b_wait"]
    verdict = "rising impatience" if w < -2 * se else "no rising impatience"
    out.print(f"mu = b0 + b_curb max(curb, 0) + b_cw |x| - b_speed speed + b_wait wait; wait term {w:+.4f} +- {se:.4f} s/s: {verdict}")
    write_bytes_atomic(target, fragment.encode())
    out.print(f"wrote {target}")


@app.command("study-check")
def study_check(
    data: Annotated[Path, typer.Option(help="Folder with gap_decisions.parquet.")] = DEFAULT_DATA,
) -> None:
    """A decisions dataset beside the VR study's figures: acceptance per gap bin and each feature's
    quantiles (5/25/50/75/95 %) per outcome; writes DATA/study_check.md."""
    from bmpc.pedestrian.study import BIN_TOLERANCE, MEDIAN_TOLERANCE, MIN_BIN
    from bmpc.workflows import study_check as check

    gaps, quant, path = check(data)
    df_n = int(gaps.offered.sum())
    print_table(
        f"Acceptance per gap bin: {data} ({df_n} decisions) beside the VR study (2,645)",
        ["gap", "study", "study share", "dataset", "share", "difference", f"within {100 * BIN_TOLERANCE:.0f} pts"],
        [
            [r.gap, r.study_offered, r.study_share, r.offered, r.share, r.difference, "-" if r.within is None else str(r.within)]
            for r in gaps.itertuples()
        ],
    )
    print_table(
        "Quantiles 5 / 25 / 50 / 75 / 95 % at decision time (crosswalk distance 2-D, as the study's)",
        ["feature", "outcome", "study", "dataset", f"median within {100 * MEDIAN_TOLERANCE:.0f} %"],
        [[r.feature, r.outcome, r.study, r.dataset, str(r.within)] for r in quant.itertuples()],
    )
    judged = gaps[gaps.within.notna()]
    out.print(
        f"{int(judged.within.sum())} of {len(judged)} gap bins with >= {MIN_BIN} study decisions within {100 * BIN_TOLERANCE:.0f} points; "
        f"{int(quant.within.sum())} of {len(quant)} medians within {100 * MEDIAN_TOLERANCE:.0f} %"
    )
    out.print(f"wrote {path}")


@app.command("train-ped")
def train_ped(
    data: Annotated[
        Path | None, typer.Option(help="Folder with gap_decisions.parquet [default: data/pedestrians, made if missing].")
    ] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for gap_acceptance.skops and metrics.json.")] = DEFAULT_MODELS,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the held-out split and the SVC.")] = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    profile: ProfileOpt = None,
) -> None:
    """Train the gap-acceptance SVM with Platt scaling (grouped CV) and write the model, metrics and acceptance.png."""
    from bmpc.workflows import train_gap_model, training_data

    cfg = _config(config, set_, profile)
    df, folder = training_data(cfg, data, DEFAULT_DATA, lambda f: out.print(f"no dataset in {f}; synthesizing the default one first"))
    with out.status("training (grid search, grouped 5-fold CV)..."):
        _, metrics, files = train_gap_model(df, out_dir, seed, folder)
    _metrics_table(metrics)
    out.print(f"wrote {files[0]}, {files[1]} and {files[2]}")


@app.command("eval-ped")
def eval_ped(
    model: Annotated[Path, typer.Option(help="Gap-acceptance model file.")] = DEFAULT_MODELS / "gap_acceptance.skops",
    sessions: Annotated[int, typer.Option(min=1, help="Held-out sessions to synthesize and predict.")] = 200,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the held-out sessions (training uses 7).")] = HELD_OUT_SEED,
    data: Annotated[
        Path | None,
        typer.Option(help="Evaluate the gap model on this dataset's gap_decisions.parquet instead (e.g. data/vr from import-ped)."),
    ] = None,
    out_file: Annotated[
        Path | None, typer.Option("--out", help="JSON file [data/models/predictor_eval.json; with --data data/models/gap_eval.json].")
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    profile: ProfileOpt = None,
) -> None:
    """Check the hybrid predictor against the ground truth, beside a constant-velocity Kalman filter;
    with --data, score the gap model (and bmpc's synthetic behaviour) on any decisions dataset."""
    import numpy as np

    from bmpc.io import check_output
    from bmpc.pedestrian.gap_model import load_model
    from bmpc.pedestrian.synth import DECISION_FILE
    from bmpc.workflows import evaluate_gap_model, evaluate_predictor

    cfg = _config(config, set_, profile)
    if out_file is not None:
        check_output("--out", [out_file], [model] + ([data / DECISION_FILE] if data is not None else []))
    gap_model = load_model(model)
    if data is not None:
        _gap_eval(evaluate_gap_model(cfg, gap_model, data, out_file or DEFAULT_MODELS / "gap_eval.json"))
        return
    with out.status(f"predicting {sessions} held-out sessions..."):
        ev = evaluate_predictor(cfg, gap_model, sessions, seed, out_file or DEFAULT_MODELS / "predictor_eval.json")
    table = ev.table
    cols = [c for c in table.columns if c != "horizon_s"]
    print_table(
        f"Predictor vs constant velocity, {sessions} held-out sessions (k = {cfg.predictor.k_sigma})",
        ["quantity", *[f"{h:g} s" for h in table["horizon_s"]]],
        [[c, *table[c].tolist()] for c in cols],
    )
    ms = ev.call_ms
    out.print(f"predict call: median {np.median(ms):.3f} ms, p95 {np.percentile(ms, 95):.3f} ms over {len(ms)} calls")
    out.print(f"wrote {ev.file}")


@app.command("import-tracks")
def import_tracks_cmd(
    files: Annotated[list[Path], typer.Argument(help="Track files, one scene each (e.g. biwi_hotel.txt crowds_zara01.txt).")],
    fmt: Annotated[str, typer.Option("--format", help="Track format: ethucy (frame id x y, whitespace separated, metres).")] = "ethucy",
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for tracks.parquet and source.json.")] = Path("data/tracks"),
    hz: Annotated[float, typer.Option(help="Annotation rate: consecutive frames (in the file's frame step) per second.")] = 2.5,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Import real pedestrian tracks (split at missing frames, interpolated to dt) for eval-predictor
    and fit-predictor."""
    from bmpc.pedestrian.tracks import SOURCE_FILE, TRACK_FILE, import_tracks

    cfg = _config(config, set_)
    tracks = import_tracks(files, out_dir, fmt, hz, cfg.dt)
    out.print(
        f"wrote {out_dir / TRACK_FILE} and {out_dir / SOURCE_FILE}: {tracks['scene'].nunique()} scenes, "
        f"{tracks['track'].nunique()} tracks, {len(tracks)} rows at dt = {cfg.dt:g} s"
    )


@app.command("eval-predictor")
def eval_predictor(
    tracks: Annotated[Path | None, typer.Option(help="Folder with tracks.parquet (bmpc import-tracks).")] = None,
    sessions: Annotated[Path | None, typer.Option(help="Folder with trajectories.parquet (bmpc synth-ped) instead.")] = None,
    obs: Annotated[float, typer.Option(help="Seconds observed per window.")] = 3.2,
    horizon: Annotated[float, typer.Option(help="Seconds predicted per window.")] = 4.8,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    profile: ProfileOpt = None,
) -> None:
    """The predictor's motion model on tracks: ADE/FDE beside the last-displacement baseline, and
    per growth model the rectangles' coverage at 1, 2, 3 and 4.8 s, area and NLL; per scene and
    the mean over scenes. Writes DIR/predictor_eval.{csv,md}."""
    from bmpc.workflows import evaluate_predictor_on_tracks
    from bmpc.workflows import tracks as read_tracks

    cfg = _config(config, set_, profile)
    df, folder = read_tracks(tracks, sessions)
    with out.status("filtering windows..."):
        shown, files = evaluate_predictor_on_tracks(cfg, df, folder, obs, horizon)
    print_table(f"The predictor on {folder} ({obs:g} s observed, {horizon:g} s predicted)", list(shown.columns), shown.to_numpy().tolist())
    out.print(f"wrote {files[0]} and {files[1]}")


@app.command("fit-predictor")
def fit_predictor(
    tracks: Annotated[Path, typer.Option(help="Folder with tracks.parquet (bmpc import-tracks), two scenes or more.")],
    coverage: Annotated[float, typer.Option(min=0.5, max=0.999, help="Coverage to reach at every instant.")] = 0.95,
    out_file: Annotated[Path | None, typer.Option("--out", help="TOML fragment for --config [default: TRACKS/predictor.toml].")] = None,
    obs: Annotated[float, typer.Option(help="Seconds observed per window.")] = 3.2,
    horizon: Annotated[float, typer.Option(help="Seconds predicted per window.")] = 4.8,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Calibrate the 'drift' growth (velocity SDs along and across the walking direction) to reach
    --coverage at 1, 2, 3 and 4.8 s with the smallest rectangles: leave-one-scene-out (printed), then
    on every scene (written as a TOML fragment that --config accepts)."""
    from bmpc.io import check_output
    from bmpc.pedestrian.tracks import TRACK_FILE
    from bmpc.workflows import fit_predictor as fit
    from bmpc.workflows import tracks as read_tracks

    cfg = _config(config, set_)
    df, folder = read_tracks(tracks, None)
    target = out_file if out_file is not None else folder / "predictor.toml"
    check_output("--out", [target], [folder / TRACK_FILE])
    with out.status("filtering windows and fitting..."):
        loso, along, across, files = fit(cfg, df, folder, coverage, obs, horizon, target)
    print_table(
        f"Leave-one-scene-out on {folder}: fitted on the others, coverage on this scene", list(loso.columns), loso.to_numpy().tolist()
    )
    out.print(f"on every scene: speed_sd_along {along:g} m/s, drift_sd {across:g} m/s; wrote {files[0]} and {files[1]}")


@app.command("simulate")
def simulate_cmd(
    n: Annotated[int, typer.Option("--n", min=1, help="Pedestrians (episodes) per controller.")] = 500,
    controller: Annotated[str, typer.Option(help="bmpc, baseline or both.")] = "both",
    seed: Annotated[int, typer.Option(min=0, help="Base seed: episode i uses SeedSequence(seed, spawn_key=(i,)).")] = 0,
    out_dir: Annotated[Path | None, typer.Option("--out", help="Run folder [default: runs/<UTC timestamp>].")] = None,
    model: Annotated[Path, typer.Option(help="Gap-acceptance model (from bmpc train-ped).")] = DEFAULT_MODELS / "gap_acceptance.skops",
    workers: Annotated[
        int | None, typer.Option(min=1, help="Worker processes of the embedded Dask cluster [default: one per core].")
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="Use an existing Dask scheduler instead, e.g. tcp://HOST:8786; 'synchronous': every episode in this process, no cluster."
        ),
    ] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Finish a run in --out: only the missing episodes run.")] = False,
    dashboard: Annotated[bool, typer.Option("--dashboard", help="Serve the Dask dashboard (on 127.0.0.1) and print its address.")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    profile: ProfileOpt = None,
) -> None:
    """Simulate the crosswalk with both controllers; one Rerun recording per episode (.rrd)."""
    import os
    from datetime import UTC, datetime

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from bmpc.sim.runner import simulate, validate_run

    cfg = _config(config, set_, profile)
    controllers = choose(controller)
    run_dir = out_dir if out_dir is not None else Path("runs") / datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    k = workers if workers is not None else (os.cpu_count() or 1)
    validate_run(cfg, model, run_dir, n, controllers, k, resume, scheduler, seed)
    columns = [
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[extra]}"),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
    ]
    with Progress(*columns, console=out, transient=False) as progress:
        bar = progress.add_task("episodes", total=None, extra="")

        def on_result(res: dict, stats, total: int) -> None:
            col = ", ".join(f"{c} {v}" for c, v in stats.collisions.items())
            progress.update(bar, total=total, completed=stats.done, extra=f"collisions: {col}")

        try:
            stats = simulate(
                cfg,
                model,
                run_dir,
                n,
                seed,
                controllers,
                k,
                scheduler,
                resume,
                on_result,
                dashboard=dashboard,
                announce=progress.print,
            )
        except KeyboardInterrupt:
            progress.stop()
            _STOP["said"] = f"finished episodes are kept in {run_dir}; run again with --resume"
            raise
    if stats.done == 0:
        out.print(f"{run_dir}: all {stats.skipped} episodes already there; nothing to run")
        return
    per_ep = stats.episode_s / max(stats.done, 1)
    per_step = 1e3 * stats.episode_s / max(stats.steps, 1)
    overhead = 100 * stats.record_s / max(stats.episode_s, 1e-9)
    out.print(
        f"{run_dir}: {stats.done} episodes in {stats.wall_s:.1f} s ({stats.skipped} already there); "
        f"{per_ep:.2f} s per episode, {per_step:.3f} ms per control step, recording +{overhead:.1f} %; "
        f"peak memory {stats.peak_rss / 2**20:.0f} MiB (client + {len(stats.worker_maxrss)} workers)"
    )


@app.command("sweep")
def sweep_cmd(
    vary: Annotated[list[str], typer.Option("--vary", help="KEY=V1,V2,...: a config key and at least two values (repeatable).")],
    n: Annotated[int, typer.Option("--n", min=1, help="Pedestrians (episodes) per controller and setting.")] = 200,
    each: Annotated[bool, typer.Option("--each", help="One key at a time (the others at their defaults), not every combination.")] = False,
    seed: Annotated[int, typer.Option(min=0, help="Base seed: the same episodes in every setting.")] = 0,
    out_dir: Annotated[Path, typer.Option("--out", help="Folder: one run folder per setting, and sweep.{csv,md,png}.")] = Path(
        "runs/sweep"
    ),
    model: Annotated[Path, typer.Option(help="Gap-acceptance model (from bmpc train-ped).")] = DEFAULT_MODELS / "gap_acceptance.skops",
    workers: Annotated[
        int | None, typer.Option(min=1, help="Worker processes of the embedded Dask cluster [default: one per core].")
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="Use an existing Dask scheduler instead, e.g. tcp://HOST:8786; 'synchronous': every episode in this process, no cluster."
        ),
    ] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Finish a sweep in --out: only the missing episodes run.")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    profile: ProfileOpt = None,
) -> None:
    """Run the same seeded episodes for every setting of the varied keys; tabulate each claim per setting."""
    import os

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from bmpc.sweep import SWEEP_CSV, SWEEP_MD, SWEEP_PNG, parse_vary, run_sweep, settings

    overrides = dict(parse_override(s) for s in set_ or [])
    load_config(config, overrides, profile)  # the base configuration must be valid on its own
    chosen = settings(config, overrides, parse_vary(vary), each, profile)
    k = workers if workers is not None else (os.cpu_count() or 1)
    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
    with Progress(*columns, console=out, transient=False) as progress:
        sweep_bar = progress.add_task("settings", total=len(chosen))
        bar = progress.add_task("episodes", total=None)

        def on_setting(i: int, s) -> None:
            progress.update(sweep_bar, completed=i, description=f"setting {i + 1}/{len(chosen)}: {s.label}")
            progress.reset(bar)

        def on_result(res: dict, stats, total: int) -> None:
            progress.update(bar, total=total, completed=stats.done)

        try:
            table = run_sweep(chosen, model, out_dir, n, seed, k, scheduler, resume, on_setting, on_result)
        except KeyboardInterrupt:
            progress.stop()
            _STOP["said"] = f"finished episodes are kept in {out_dir}; run again with --resume"
            raise
        progress.update(sweep_bar, completed=len(chosen))
    keys = [c[: -len("_verdict")] for c in table.columns if c.endswith("_verdict")]
    mark = {"reproduced": "R", "contradicted": "C", "inconclusive": "I"}
    print_table(
        "Verdicts per setting (R reproduced, C contradicted, I inconclusive)",
        ["setting", *[str(i + 1) for i in range(len(keys))]],
        [[r["setting"], *[mark.get(r[f"{k}_verdict"], "?") for k in keys]] for _, r in table.iterrows()],
    )
    out.print("claims: " + ", ".join(f"{i + 1} {k}" for i, k in enumerate(keys)))
    out.print(f"wrote {out_dir / SWEEP_CSV}, {out_dir / SWEEP_MD}, {out_dir / SWEEP_PNG}")


@app.command("bench")
def bench_cmd(
    model: Annotated[Path, typer.Option(help="Gap-acceptance model (from bmpc train-ped).")] = DEFAULT_MODELS / "gap_acceptance.skops",
    n: Annotated[int, typer.Option("--n", min=1, help="Episodes of the scenario set (simulate --seed 0 --n N).")] = 20,
    mi_samples: Annotated[int, typer.Option(min=0, help="Steps per class solved in mixed-integer mode.")] = 20,
    passes: Annotated[
        int,
        typer.Option(
            min=1,
            help="Replays of every step (side-fixed and the baseline; the Clarabel floor runs once); a step's time is its "
            "fastest, so the machine's slow moments are not counted as the controller's. The first pass is printed beside it.",
        ),
    ] = 3,
    out_file: Annotated[
        Path | None,
        typer.Option("--out", help="JSON file for the figures [runs/bench.json; with --pedestrians runs/bench-pedestrians.json]."),
    ] = None,
    pedestrians: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated K values, e.g. 1,2,4: time B-MPC per step with K pedestrians per episode instead (--n episodes per K)."
        ),
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    profile: ProfileOpt = None,
) -> None:
    """Time the predictor, B-MPC (side-fixed, mixed-integer), the baseline and the Clarabel floor per control step."""
    from bmpc.bench import CLASSES, run_bench
    from bmpc.pedestrian.gap_model import load_model
    from bmpc.workflows import write_json

    cfg = _config(config, set_, profile)
    ks = _pedestrian_counts(pedestrians) if pedestrians is not None else None
    gap_model = load_model(model)
    if ks is not None:
        _bench_crowd(cfg, gap_model, ks, n, out_file or Path("runs/bench-pedestrians.json"))
        return
    out_file = out_file or Path("runs/bench.json")
    with out.status("benchmarking...") as status:
        result = run_bench(
            cfg, gap_model, n=n, mi_samples=mi_samples, passes=passes, progress=lambda what, i, k: status.update(f"{what} {i}/{k}")
        )
    rows = []
    for block, per in result["blocks"].items():
        for cls, st in per.items():
            if st.get("n"):
                rows.append([block, cls, st["n"], st["median_ms"], st["p95_ms"], st["p99_ms"], st.get("qps_per_step", "")])
    title = f"Per control step (ms, the fastest of {passes} passes), {result['scenario']['source']}"
    print_table(title, ["block", "class", "n", "median", "p95", "p99", "QPs/step"], rows)
    sf = result["blocks"]["bmpc_side_fixed"]
    first = ", ".join(f"{c} {sf[c]['first_pass_median_ms']:.3g} / {sf[c]['first_pass_p99_ms']:.3g}" for c in CLASSES if sf[c].get("n"))
    out.print(f"side-fixed, the first pass alone (median / p99 ms): {first}")
    its = ", ".join(f"{c} {sf[c]['iterations_per_step']:.2f}" for c in CLASSES if sf[c].get("n"))
    out.print(f"side-fixed, solver iterations per step: {its}")
    sc = result["scenario"]
    rule = f"risk budget {sc['risk_budget']:g}" if sc["mode_rule"] == "risk-budget" else f"threshold tau = {sc['mode_threshold']:g}"
    out.print(f"mode rule: {rule}; most active windows in a step {sc['max_windows']}, most side combinations {sc['max_combinations']}")
    ratio = ", ".join(f"{c} {result['ratio_to_floor'][c]:.2f}x" for c in CLASSES if c in result["ratio_to_floor"])
    out.print(f"side-fixed / Clarabel floor (median, equal QP count): {ratio}")
    for name, t in result["targets"].items():
        if t["met"] is None:
            out.print(f"  n/a    {name}: no such steps in this scenario set")
        else:
            out.print(f"  {'met   ' if t['met'] else 'MISSED'} {name}: {t['value']:.3g}")
    out.print(f"wrote {write_json(result, out_file)}")


def _pedestrian_counts(text: str) -> tuple[int, ...]:
    try:
        ks = tuple(int(k) for k in text.split(","))
    except ValueError:
        raise InputError(f"--pedestrians {text!r}: give comma-separated whole numbers, e.g. 1,2,4") from None
    if not ks or min(ks) < 1 or max(ks) > 64:
        raise InputError(f"--pedestrians {text!r}: each K must be between 1 and 64")
    return ks


def _bench_crowd(cfg: Config, gap_model, ks: tuple[int, ...], n: int, out_file: Path) -> None:
    from bmpc.bench import run_crowd_bench
    from bmpc.workflows import write_json

    with out.status("benchmarking...") as status:
        result = run_crowd_bench(cfg, gap_model, ks, n=n, progress=lambda what, i, k: status.update(f"{what} {i}/{k}"))
    keys = ("steps", "qps_per_step", "median_ms", "p95_ms", "p99_ms", "raised", "max_obstacles", "max_windows", "max_combinations")
    rows = [[k, *(st.get(key, "") for key in keys)] for k, st in result["per_pedestrians"].items()]
    columns = ["K", "steps", "QPs/step", "median", "p95", "p99", "raised", "obstacles", "windows", "combinations"]
    print_table(f"B-MPC per control step (ms), {result['scenario']['source']}", columns, rows)
    for name, t in result["targets"].items():
        out.print(f"  {'met   ' if t['met'] else 'MISSED'} {name}: {t['value']:.3g}")
    out.print(f"wrote {write_json(result, out_file)}")


@app.command("report")
def report_cmd(
    run_dir: Annotated[Path, typer.Argument(help="Run folder written by bmpc simulate.")],
    config_hash: Annotated[str | None, typer.Option(help="Report only the recordings of this configuration hash.")] = None,
) -> None:
    """Tables III and IV, the claims of Section V and Figs. 8-9, computed from the recordings."""
    import warnings

    from rich.progress import Progress

    from bmpc.analysis.report import make_report

    with warnings.catch_warnings(record=True) as caught, Progress(console=out, transient=True) as progress:
        warnings.simplefilter("always")
        task = progress.add_task("reading recordings", total=None)
        rep = make_report(run_dir, config_hash, lambda i, n: progress.update(task, completed=i, total=n))
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    if rep.incomplete:
        print(f"warning: {rep.incomplete}", file=sys.stderr)
    t3 = rep.table3
    print_table(
        "Table III: simulation runs",
        ["", *[str(c) for c in t3.columns]],
        [[i, *r] for i, r in zip(t3.index, t3.values.tolist(), strict=True)],
    )
    t4 = rep.table4_text
    print_table("Table IV: mean [95 % CI]", list(t4.columns), t4.values.tolist())
    shown = rep.claims[["claim", "ours", "verdict"]]
    print_table("Claims of Section V", list(shown.columns), shown.values.tolist())
    skipped = f", {len(rep.skipped)} skipped" if rep.skipped else ""
    out.print(
        f"read {rep.n_files} recordings in {rep.read_s:.1f} s{skipped}; used {rep.n_used}, {rep.n_pedestrians} pedestrians "
        f"(config {rep.config_hash}, seed {rep.seed}, "
        f"model {rep.model_sha256[:12]}); wrote {Path(run_dir) / 'report'}/"
    )


@app.command("scenarios")
def scenarios_cmd(
    only: Annotated[
        list[str] | None, typer.Option("--only", help="Run only this scenario (NAME, or NAME@SPEED for one test speed); repeatable.")
    ] = None,
    controller: Annotated[str, typer.Option(help="bmpc, baseline or both.")] = "both",
    library: Annotated[
        Path | None, typer.Option(help="Scenario library (TOML) [default: the built-in bmpc/scenario/library.toml].")
    ] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the measurement noise; the same seed gives the same table.")] = 0,
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the recordings and scenarios.{csv,md}.")] = Path("runs/scenarios"),
    model: Annotated[Path, typer.Option(help="Gap-acceptance model (from bmpc train-ped).")] = DEFAULT_MODELS / "gap_acceptance.skops",
    list_only: Annotated[bool, typer.Option("--list", help="List the library's scenarios and exit.")] = False,
    commonroad: Annotated[
        Path | None,
        typer.Option(
            help="Run this CommonRoad scenario (pedestrians crossing a straight road) instead of the library; needs the commonroad extra."
        ),
    ] = None,
    criticality: Annotated[
        bool,
        typer.Option(
            "--criticality",
            help="Also CommonRoad-CriMe's TTC, TTCE, DCE and PET beside ours -> DIR/criticality.{csv,md} (commonroad extra).",
        ),
    ] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    profile: ProfileOpt = None,
) -> None:
    """Run the scenario library (Euro NCAP-like and behaviour cases), or a CommonRoad scenario, against each controller; print the table."""
    import time

    from rich.progress import Progress

    from bmpc import api as bmpc_api
    from bmpc.analysis.scenarios import display, summary
    from bmpc.scenario.spec import LIBRARY, runs

    cfg = _config(config, set_, profile)
    controllers = choose(controller)
    if criticality:
        from bmpc.commonroad import require

        require()  # before the runs, not after them
    path = commonroad if commonroad is not None else library if library is not None else LIBRARY
    entries, _ = bmpc_api.library_entries(cfg, library, commonroad)
    if list_only:
        print_table(
            str(path),
            ["scenario", "speeds [km/h]", "pedestrians", "about"],
            [[s.name, ", ".join(f"{v:g}" for v in s.speeds_kmh), len(s.pedestrians), s.about] for s in entries],
        )
        return
    todo = runs(entries, only)
    t0 = time.perf_counter()
    with Progress(console=out, transient=True) as progress:
        bar = progress.add_task("scenario runs", total=len(todo) * len(controllers))
        table = bmpc_api.scenarios(
            out_dir,
            only=only,
            config=cfg,
            model=model,
            controllers=controllers,
            seed=seed,
            library=library,
            commonroad=commonroad,
            on_run=lambda *_: progress.advance(bar),
        )
    columns = ["run", "controller", "strict", "from moving", "NCAP-style", "collision (impact m/s)", "min dist [m]", "close passes"]
    shown = display(table)[[*columns, "emergency brakes"]]
    print_table(f"Scenarios (every column: {out_dir}/scenarios.md)", list(shown.columns), shown.values.tolist())
    s = summary(table)
    print_table("Summary", ["controller", *s.columns], [[i, *r] for i, r in zip(s.index, s.values.tolist(), strict=True)])
    n_rec = len(todo) * len(controllers)
    out.print(f"wrote {out_dir}/scenarios.csv, scenarios.md and {n_rec} recordings in {time.perf_counter() - t0:.1f} s")
    if criticality:
        from bmpc.commonroad import write_criticality

        with out.status("CommonRoad-CriMe on every run..."):
            crit = write_criticality(out_dir)
        print_table(
            "Criticality: ours beside CommonRoad-CriMe (docs/commonroad.md: why they differ)", list(crit.columns), crit.values.tolist()
        )
        out.print(f"wrote {out_dir}/criticality.csv and criticality.md")


export_app = typer.Typer(help="Write a recorded episode out in another format.", no_args_is_help=True, rich_markup_mode=None)
app.add_typer(export_app, name="export")


@export_app.command("commonroad")
def export_commonroad(
    source: Annotated[Path, typer.Argument(help="A run folder (bmpc simulate) or a folder of bmpc scenarios.")],
    out_file: Annotated[Path, typer.Option("--out", help="The CommonRoad scenario file (.xml).")],
    episode: Annotated[int | None, typer.Option(min=0, help="Episode (pedestrian) index, in a run folder.")] = None,
    scenario: Annotated[str | None, typer.Option(help="In a folder of bmpc scenarios: this run (NAME@SPEED, or NAME).")] = None,
    controller: Annotated[str, typer.Option(help="bmpc or baseline.")] = "bmpc",
    png: Annotated[Path | None, typer.Option(help="Also draw the scenario with commonroad-io's renderer into this PNG.")] = None,
) -> None:
    """One recorded episode as a CommonRoad scenario: the road's lanelets and the crosswalk, every AV
    and pedestrian as a dynamic obstacle with its recorded trajectory, the AV under test as the
    planning problem (needs the commonroad extra: pip install 'bmpc[commonroad]')."""
    from bmpc.commonroad import export, render, require
    from bmpc.io import check_output
    from bmpc.record import read, recording_path

    require()
    choose(controller, allow_both=False)
    if (episode is None) == (scenario is None):
        raise InputError("give one of --episode I (a run folder) or --scenario NAME@SPEED (a folder of bmpc scenarios)")
    if scenario is not None:
        from bmpc.analysis.scenarios import run_index

        episode = run_index(source, scenario)
    assert episode is not None
    path = recording_path(source, controller, episode)
    if not path.is_file():
        raise InputError(f"{path}: no recording of episode {episode} ({controller}) in {source}")
    check_output("--out", [out_file] + ([png] if png is not None else []), [source])
    done = export(read(path), out_file)
    out.print(
        f"wrote {done.path}: {len(done.av_ids)} AVs, {len(done.ped_ids)} pedestrians, the ego (AV under test) obstacle {done.ego_id} "
        f"and planning problem 300"
    )
    if png is not None:
        out.print(f"wrote {render(done.path, png)}")


@app.command("compare")
def compare_cmd(
    runs: Annotated[
        list[Path], typer.Argument(help="Run folders (each after bmpc report) or folders of bmpc scenarios; the first is the reference.")
    ],
    controller: Annotated[str, typer.Option(help="bmpc or baseline (run folders).")] = "bmpc",
    out_file: Annotated[Path, typer.Option("--out", help="Markdown file (and a .csv beside it).")] = Path("runs/compare.md"),
    allow_mixed: Annotated[
        bool, typer.Option("--allow-mixed", help="Pair runs of another seed or model anyway (their episodes are other pedestrians).")
    ] = False,
) -> None:
    """Runs side by side (the safety options against the paper's formulation): close passes, t_des, v_m; or scenario verdicts."""
    from bmpc.analysis.compare import write
    from bmpc.io import check_output

    choose(controller, allow_both=False)
    check_output("--out", [out_file, out_file.with_suffix(".csv")], runs)
    table = write(runs, out_file, controller, allow_mixed)
    print_table("side by side", list(table.columns), table.values.tolist())
    out.print(f"wrote {out_file} and {out_file.with_suffix('.csv')}")


@app.command("view")
def view_cmd(
    run_dir: Annotated[Path, typer.Argument(help="Run folder written by bmpc simulate.")],
    episode: Annotated[int, typer.Option(min=0, help="Episode (pedestrian) index to open.")] = 0,
    controller: Annotated[str, typer.Option(help="bmpc, baseline or both.")] = "both",
    web: Annotated[bool, typer.Option("--web", help="Serve the Rerun web viewer on 127.0.0.1 instead of the native viewer.")] = False,
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port of the web viewer (with --web).")] = 9090,
    at: Annotated[
        float | None, typer.Option(help="Open at this time [s] instead of the walk start (or the entry into the decision zone).")
    ] = None,
    compare: Annotated[bool, typer.Option("--compare", help="Both controllers side by side on one timeline.")] = False,
    scenario: Annotated[
        str | None, typer.Option(help="In a folder of bmpc scenarios: open this run (NAME@SPEED, or NAME if it has one speed).")
    ] = None,
) -> None:
    """Open recordings in the Rerun viewer: top-down scene beside speed, acceleration and solve time, at the interaction."""
    from bmpc.analysis.scenarios import run_index
    from bmpc.analysis.view import select, view

    if scenario is not None:
        episode = run_index(run_dir, scenario)
    files = select(run_dir, episode, controller, compare)
    code = view(files, port if web else None, announce=lambda line: print(line, flush=True), at=at, compare=compare)
    raise typer.Exit(code)


@app.command("figure")
def figure_cmd(
    run_dir: Annotated[Path, typer.Argument(help="Run folder written by bmpc simulate.")],
    episode: Annotated[int, typer.Option(min=0, help="Episode index.")] = 0,
    controller: Annotated[str, typer.Option(help="bmpc or baseline.")] = "bmpc",
    times: Annotated[
        str | None, typer.Option(help="Comma-separated instants [s] [default: the AV starts slowing, starts accelerating, passes].")
    ] = None,
    out_file: Annotated[Path | None, typer.Option("--out", help="PNG file [RUN/figures/fig7-<controller>-<episode>.png].")] = None,
) -> None:
    """The paper's Fig. 7 for one episode: AV plan points, pedestrian path, predicted rectangles at a few instants."""
    from bmpc.analysis.fig7 import write
    from bmpc.analysis.view import select

    choose(controller, allow_both=False)
    instants = None
    if times is not None:
        try:
            instants = [float(t) for t in times.split(",")]
        except ValueError:
            raise InputError(f"--times {times!r}: give comma-separated seconds, e.g. 12,15.5,18") from None
    from bmpc.io import check_output

    (path,) = select(run_dir, episode, controller)
    out_file = out_file or Path(run_dir) / "figures" / f"fig7-{controller}-{episode:06d}.png"
    check_output("--out", [out_file], [run_dir, path])
    result = write(path, out_file, instants)
    moments = ", ".join(f"{t:.1f} s" for t in result.times)
    out.print(f"wrote {out_file}: AV {result.av}, pedestrian {result.ped}, at {moments}; {result.rectangles} predicted rectangles")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is so that every ``finally`` runs (temporary folders go)."""


_STOP: dict[str, str | None] = {"signal": None, "said": None}  # which signal stopped the command, what it kept


def _terminate(signum: int, frame: object) -> None:
    _STOP["signal"] = "SIGTERM"
    raise Terminated()


def _interrupt(signum: int, frame: object) -> None:
    _STOP["signal"] = "Ctrl-C"
    raise KeyboardInterrupt()


def main(argv: list[str] | None = None) -> None:
    """Entry point: user errors become one line on stderr and exit code 2, never a traceback;
    Ctrl-C exits 130 and SIGTERM 143, each with one line, after cleaning up."""
    import signal

    command = typer.main.get_command(app)
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, _interrupt)
    try:
        code = command.main(args=argv, prog_name="bmpc", standalone_mode=False)  # typer returns 130 on an interrupt
        if _STOP["signal"] is not None:
            raise KeyboardInterrupt
    except typer.Exit as exc:
        code = exc.exit_code
    except typer.TyperException as exc:  # click's usage errors, vendored by typer
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            print(ctx.get_help())
            sys.exit(0)
        hint = f" (see bmpc {ctx.info_name} --help)" if ctx is not None and ctx.parent is not None else ""
        print(f"error: {exc.format_message()}{hint}", file=sys.stderr)
        code = getattr(exc, "exit_code", 2)
    except (InputError, ConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    except OSError as exc:  # a file system refusal we did not foresee: still one line
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc}", file=sys.stderr)
        code = 2
    except (typer.Abort, KeyboardInterrupt):
        term = _STOP["signal"] == "SIGTERM"
        kept = _STOP["said"] or "nothing half-written was kept"
        print(f"{'terminated (SIGTERM)' if term else 'interrupted'}: {kept}", file=sys.stderr)
        code = 143 if term else 130
    sys.exit(code if isinstance(code, int) else 0)
