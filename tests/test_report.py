"""bmpc report from the recordings alone: the files it writes, its verdicts, its refusals."""

import shutil

import pandas as pd
import pytest

from bmpc.pedestrian.gap_model import save_model
from tests.conftest import assert_user_error, run_cli

N = 6


@pytest.fixture(scope="module")
def run(tmp_path_factory, model):
    root = tmp_path_factory.mktemp("report")
    save_model(model, root / "m.skops")
    proc = run_cli("simulate", "--n", str(N), "--out", str(root / "run"), "--model", str(root / "m.skops"), "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    return root


def test_report_writes_tables_figures_and_verdicts(run):
    proc = run_cli("report", str(run / "run"))
    assert proc.returncode == 0, proc.stderr
    out = run / "run" / "report"
    for name in ("table3.csv", "table3.md", "table4.csv", "table4.md", "fig8.png", "fig9.png", "report.md", "interactions.csv"):
        assert (out / name).stat().st_size > 0, name
    t3 = pd.read_csv(out / "table3.csv", index_col=0)
    assert t3.loc["pedestrians", "bmpc"] == N and t3.loc["pedestrians", "baseline"] == N
    assert t3.loc["crossings (accepted gaps)", "bmpc"] + t3.loc["without crossing intent", "bmpc"] <= N
    inter = pd.read_csv(out / "interactions.csv")
    assert len(inter) == 2 * N
    # common random numbers: the same pedestrians (intent) for both controllers
    both = inter.pivot(index="index", columns="controller", values="intent")
    assert (both["bmpc"] == both["baseline"]).all()
    assert (inter["t_int"] >= 0).all()
    assert (inter.loc[inter["crossed"], "d_ped"] >= 0).all() and inter.loc[~inter["crossed"], "d_ped"].isna().all()
    t4 = pd.read_csv(out / "table4.csv")
    assert set(t4["metric"]) == {"t_int", "t_des", "t_des_window", "d_ped", "v_m", "a_m", "j_m"}
    assert set(t4["group"]) == {"no intent", "overall"}
    overall = t4[t4["group"] == "overall"]
    assert ((overall["bmpc_lo"] <= overall["bmpc_mean"]) & (overall["bmpc_mean"] <= overall["bmpc_hi"])).all()
    text = (out / "report.md").read_text()
    assert "interacting AV" in text and "shared by both controllers" in text
    # the verdicts in report.md are those of the claims recomputed from interactions.csv
    from bmpc.analysis.tables import claims, table4

    again = claims(inter, table4(inter))
    for _, c in again.iterrows():
        assert f"| {c['claim']} | {c['ours']} | {c['verdict']} |" in text, c["claim"]
    assert "Table III" in proc.stdout and "Table IV" in proc.stdout


def test_bad_file_is_skipped_with_a_warning(run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run / "run", copy)
    bad = copy / "recordings" / "bmpc" / "ped-000001.rrd"
    bad.write_bytes(bad.read_bytes()[:1000])  # truncated
    proc = run_cli("report", str(copy))
    assert proc.returncode == 0, proc.stderr
    assert "ped-000001.rrd" in proc.stderr and "warning" in proc.stderr
    assert "1 skipped" in proc.stdout


@pytest.mark.slow
def test_mixed_configurations_are_not_mixed(run, tmp_path, model):
    other = tmp_path / "other"
    save_model(model, tmp_path / "m.skops")
    proc = run_cli(
        "simulate",
        "--n",
        "1",
        "--controller",
        "baseline",
        "--out",
        str(other),
        "--model",
        str(tmp_path / "m.skops"),
        "--set",
        "vehicle.v_ref=15",
    )
    assert proc.returncode == 0, proc.stderr
    mixed = tmp_path / "mixed"
    shutil.copytree(run / "run", mixed)
    # the other configuration's episode 0 in place of this run's (where it belongs by its metadata)
    shutil.copy(other / "recordings" / "baseline" / "ped-000000.rrd", mixed / "recordings" / "baseline" / "ped-000000.rrd")
    assert_user_error(run_cli("report", str(mixed)), "--config-hash")
    manifest = pd.read_json(run / "run" / "manifest.json", typ="series")
    proc = run_cli("report", str(mixed), "--config-hash", manifest["config_hash"])
    assert proc.returncode == 0, proc.stderr


def test_nothing_to_report(tmp_path):
    assert_user_error(run_cli("report", str(tmp_path / "missing")), "not found")
    (tmp_path / "empty").mkdir()
    assert_user_error(run_cli("report", str(tmp_path / "empty")), "no recordings")
    junk = tmp_path / "junk" / "recordings" / "bmpc"
    junk.mkdir(parents=True)
    (junk / "ped-000000.rrd").write_bytes(b"not a recording")
    proc = run_cli("report", str(tmp_path / "junk"))
    assert proc.returncode == 2 and "could be read" in proc.stderr


def test_an_interrupted_report_leaves_the_previous_one_whole(run, monkeypatch):
    """The report is written into a hidden folder and swapped in whole: stopped half-way (here in
    its second figure), the previous report stays as it was and nothing hidden is left."""
    from bmpc.analysis import report

    folder = run / "run" / "report"
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("table3.csv", "fig9.png"):
        (folder / name).write_text("the previous report")
    before = sorted(p.name for p in folder.iterdir())

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "fig9", stopped)
    with pytest.raises(KeyboardInterrupt):
        report.make_report(run / "run")
    assert sorted(p.name for p in folder.iterdir()) == before
    assert (folder / "table3.csv").read_text() == "the previous report"
    assert not [p for p in (run / "run").iterdir() if p.name.startswith(".report")]


@pytest.mark.slow
def test_compare_puts_runs_side_by_side(run):
    """bmpc compare: the reference against a run with another setting, paired by episode and pedestrian."""
    assert run_cli("report", str(run / "run")).returncode == 0
    other = run / "vmax"
    proc = run_cli(
        "simulate", "--n", str(N), "--controller", "bmpc", "--set", "vehicle.v_max=17", "--out", str(other), "--model", str(run / "m.skops")
    )
    assert proc.returncode == 0, proc.stderr
    proc = run_cli("compare", str(run / "run"), str(other), "--out", str(run / "cmp.md"))
    assert_user_error(proc, str(other), "bmpc report")  # no report yet
    assert run_cli("report", str(other)).returncode == 0
    proc = run_cli("compare", str(run / "run"), str(other), "--out", str(run / "cmp.md"))
    assert proc.returncode == 0, proc.stderr
    table = pd.read_csv(run / "cmp.csv")
    assert list(table["run"]) == ["run", "vmax"] and list(table["pedestrians"]) == [N, N]
    assert table.loc[0, "settings"] == "(reference)" and table.loc[1, "settings"] == "vehicle.v_max=17.0"
    assert table.loc[0, "Δt_des"] == "+0.00 [+0.00, +0.00]"
    inter = pd.read_csv(run / "run" / "report" / "interactions.csv")
    assert table.loc[0, "close passes"] == inter.loc[inter["controller"] == "bmpc", "close_passes"].sum()
    assert "| run | settings |" in (run / "cmp.md").read_text()
    assert list(table["paired with"]) == ["(reference)", "the same pedestrians"]
    assert_user_error(run_cli("compare", str(run / "run")), "at least two")
    # Outputs never land on inputs: the report the command reads, or a run's recordings.
    target = run / "run" / "report" / "interactions.csv"
    before = target.read_bytes()
    assert_user_error(run_cli("compare", str(run / "run"), str(other), "--out", str(target)), "--out", "report")
    assert target.read_bytes() == before
    rec = run / "run" / "recordings" / "bmpc" / "ped-000000.rrd"
    before = rec.read_bytes()
    assert_user_error(run_cli("figure", str(run / "run"), "--out", str(rec)), "--out", "recordings")
    assert rec.read_bytes() == before


@pytest.mark.slow
def test_compare_refuses_runs_of_another_seed_unless_allowed(run):
    """Paired differences between different pedestrians mean nothing: refused, or allowed and said."""
    assert run_cli("report", str(run / "run")).returncode == 0
    other = run / "seed5"
    args = ("--n", str(N), "--controller", "bmpc", "--seed", "5", "--out", str(other), "--model", str(run / "m.skops"))
    assert run_cli("simulate", *args).returncode == 0
    assert run_cli("report", str(other)).returncode == 0
    out_md = run / "mixed.md"
    assert_user_error(run_cli("compare", str(run / "run"), str(other), "--out", str(out_md)), "seed 5", "--allow-mixed")
    assert not out_md.exists()
    proc = run_cli("compare", str(run / "run"), str(other), "--out", str(out_md), "--allow-mixed")
    assert proc.returncode == 0, proc.stderr
    assert list(pd.read_csv(run / "mixed.csv")["paired with"]) == ["(reference)", "other pedestrians"]


def test_report_trusts_what_recordings_say_not_their_names(run, tmp_path):
    """A recording copied over another episode, one in the other controller's folder and a nested
    old run are named and left out (counted as skipped), never counted twice."""
    copy = tmp_path / "run"
    shutil.copytree(run / "run", copy, ignore=shutil.ignore_patterns("report", ".bmpc.lock"))
    rec = copy / "recordings"
    shutil.copy(rec / "bmpc" / "ped-000000.rrd", rec / "bmpc" / "ped-000001.rrd")  # a copy over episode 1
    shutil.copy(rec / "bmpc" / "ped-000002.rrd", rec / "baseline" / "ped-000002.rrd")  # bmpc's, in baseline/
    (rec / "old" / "bmpc").mkdir(parents=True)
    shutil.copy(rec / "bmpc" / "ped-000003.rrd", rec / "old" / "bmpc" / "ped-000003.rrd")  # a nested old run
    proc = run_cli("report", str(copy))
    assert proc.returncode == 0, proc.stderr
    for words in ("bmpc/ped-000001.rrd: it records bmpc episode 0", "baseline/ped-000002.rrd: it records bmpc episode 2", "nested below"):
        assert words in proc.stderr
    assert "3 skipped" in proc.stdout
    inter = pd.read_csv(copy / "report" / "interactions.csv")
    counts = inter.groupby("controller")["index"].apply(sorted).to_dict()
    assert counts == {"bmpc": [0, 2, 3, 4, 5], "baseline": [0, 1, 3, 4, 5]}
