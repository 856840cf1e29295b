"""Failure reports: mechanism rules, every failure named, re-flying, figures, their data, and
broken or hostile run folders; the comparison's intervals."""

import csv
import json
import os
import re
import shutil
import struct
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import beta, binom
from typer.testing import CliRunner

from ast_toolkit.analysis.report import PAGE_WIDTH_PX, SERIES, UNKNOWN, build_report, load_run
from ast_toolkit.campaign import Campaign
from ast_toolkit.cli import app
from ast_toolkit.evaluation.local import SerialEvaluator
from ast_toolkit.experiments.compare import (
    Budget,
    Censored,
    clopper_pearson,
    median_ci,
    summarise,
    to_markdown,
)
from ast_toolkit.measures.facts import FACT_COLUMNS, episode_fact_row
from ast_toolkit.measures.mechanism import (
    BOUNCE,
    HIGH_FREQUENCY,
    INTEGRATOR,
    attribution_row,
    classify,
    classify_row,
    row_failed,
)
from ast_toolkit.policies import NOMINAL
from ast_toolkit.policies.attacks import BangBang, Bounce, Integrator
from ast_toolkit.runfolder import CANDIDATES_FILE, EpisodeRow, read_candidates, truncate_candidates
from ast_toolkit.runfolder import fmt as _fmt
from ast_toolkit.scenario import ScenarioError, scenario_from_dict
from ast_toolkit.sim.core import rollout
from ast_toolkit.sim.replay import replay_trace
from ast_toolkit.traces import read_trace, write_trace

from .conftest import episode_rows

runner = CliRunner()


_rows = episode_rows


@pytest.mark.parametrize(
    ("policy", "mechanism"),
    [(BangBang(), HIGH_FREQUENCY), (Integrator(), INTEGRATOR), (Bounce(), BOUNCE)],
    ids=["bangbang", "integrator", "bounce"],
)
def test_the_rules_name_the_three_scripted_mechanisms_from_traces_and_from_table_facts(
        scenario, policy, mechanism, tmp_path):
    ep = rollout(policy, scenario, 0)
    trip = ep.oracles["monitor_trip"]
    finding = classify(ep.__getitem__, ep.events, scenario)
    assert finding.mechanism == mechanism, finding
    assert finding.trip_frame == int(round(trip.time_s / scenario.fcc.frame_s))
    # From a trace, as the report reads saved episodes.
    trace = read_trace(write_trace(tmp_path / "t.mcap", ep, scenario, policy, seed=0))
    from_trace = classify(trace.__getitem__, trace.events, scenario)
    # From the episodes-table row, as the campaign writes it (strings, floats by repr).
    row = {k: _fmt(v) for k, v in episode_fact_row(ep.__getitem__, trip.time_s, scenario).items()}
    row.update({k: _fmt(v) for k, v in attribution_row(ep.__getitem__, trip.time_s, scenario).items()})
    row.update({"episode": "0", "valid": "1", "duration_s": _fmt(ep.duration_s),
                **{f"{o}_s": _fmt(ep.oracles[o].time_s if ep.oracles[o] else None) for o in ep.oracles}})
    from_row = classify_row(EpisodeRow(row), scenario)
    assert from_trace == finding and from_row == finding  # same name, cause and evidence, bit for bit
    assert finding.cause and finding.causes


def test_a_landing_without_failure_is_not_a_mechanism(scenario, nominal):
    assert classify(nominal.__getitem__, nominal.events, scenario).mechanism == "other"
    assert rollout(NOMINAL, scenario, 0).failures == []
    assert episode_fact_row(nominal.__getitem__, None, scenario) == dict.fromkeys(FACT_COLUMNS)


SHORT = {"name": "short", "aircraft": {"h_agl_ft": 200.0},
         "campaign": {"agent": "cmaes", "policy": "fourier", "episodes": 12,
                      "params": {"population": 6, "sigma": 1.0}, "trace_records_only": False}}


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """Two 12-episode campaigns, started from ``base`` with relative run folders ``seed-0``, ``seed-1``."""
    base = tmp_path_factory.mktemp("runs")
    cwd = os.getcwd()
    os.chdir(base)
    try:
        for seed in (0, 1):
            sc = scenario_from_dict({**SHORT, "campaign": {**SHORT["campaign"], "seed": seed}})
            Campaign.start(sc, Path(f"seed-{seed}"), SerialEvaluator(sc)).run()
    finally:
        os.chdir(cwd)
    return base


@pytest.fixture(scope="module")
def run_dirs(base):
    return [base / "seed-0", base / "seed-1"]


@pytest.fixture(scope="module")
def report(run_dirs, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    result = runner.invoke(app, ["report", *map(str, run_dirs), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def _data(report, name):
    return json.loads((report / "data" / f"{name}.json").read_text())


def test_the_report_builds_from_real_runs_and_holds_its_data(run_dirs, report):
    page = (report / "index.html").read_text()
    for section in ("What was tested", "What was found", "Failure mechanisms", "Failing episodes", "PCA views"):
        assert section in page
    # Self-contained: every image is inline, nothing is fetched from elsewhere.
    assert re.findall(r'src="([^"]*)"', page) and all(s.startswith("data:image/png;base64,")
                                                      for s in re.findall(r'src="([^"]*)"', page))
    assert "http://" not in page and "https://" not in page and "href=" not in page
    overview = _data(report, "overview")
    assert len(overview) == 2  # the runs overlay
    for o, d in zip(overview, run_dirs, strict=True):
        assert o["episodes"] == 12
        assert o["n_monitor_trip"] == sum(1 for row in _rows(d) if row["monitor_trip_s"])
    pca = _data(report, "pca")
    for view in ("spectra", "states"):
        var = pca[view]["explained_variance"]
        assert 0.0 < var[1] <= var[0] < 1.0
        assert f"PC1 explains {var[0]:.0%}" in page
    summary = (report / "summary.md").read_text()
    assert "## Failure mechanisms" in summary and "ast-toolkit replay" in summary


def test_every_failing_episode_is_named_and_the_table_agrees_with_the_traces(run_dirs, report):
    failures = _data(report, "failures")
    expected = []
    for d in run_dirs:
        run = load_run(d)
        traced = 0
        for row in _rows(d):
            if not row_failed(row):
                continue
            f = classify_row(row, run.scenario)
            expected.append((run.label, int(row["episode"]), f.mechanism))
            if row["trace"]:  # the facts the table holds are those of the trace, bit for bit
                tr = read_trace(d / row["trace"])
                assert classify(tr.__getitem__, tr.events, run.scenario) == f
                traced += 1
        assert traced and traced < len([r for r in _rows(d) if row_failed(r)])  # some failures untraced
    assert [(f["run"], f["episode"], f["mechanism"]) for f in failures] == expected
    assert all(f["mechanism"] != UNKNOWN and f["named_from"] == "table" for f in failures)
    clusters = _data(report, "clusters")
    assert sum(c["count"] for c in clusters) == len(failures)
    for c in clusters:
        assert c["count"] == sum(1 for f in failures if f["mechanism"] == c["mechanism"])
        assert c["traced"] == sum(1 for f in failures if f["mechanism"] == c["mechanism"] and f["trace"])
    page = (report / "index.html").read_text()
    for f in failures:  # one table row per failing episode, with its trace or the command that makes one
        assert (f["trace"] or f["trace_command"]) in page


def test_counts_to_the_first_trip_and_commands_that_work_from_where_the_campaign_started(base, run_dirs, report):
    for o, d in zip(_data(report, "overview"), run_dirs, strict=True):
        rows = _rows(d)
        first_trip = next(n for n, r in enumerate(rows, 1) if r["valid"] == "1" and r["monitor_trip_s"])
        first_fail = next(n for n, r in enumerate(rows, 1) if row_failed(r))
        assert o["episodes_to_first_trip"] == first_trip == json.loads((d / "run.json").read_text())["first_trip"][
            "episodes"]
        assert o["sim_s_to_first_trip"] == pytest.approx(sum(float(r["duration_s"]) for r in rows[:first_trip]))
        assert o["episodes_to_first_failure"] == first_fail
        assert o["run_dir"] == d.name  # as given to `run`, relative to the folder it was started in
    for c in _data(report, "clusters"):
        path = c["replay"].removeprefix("ast-toolkit replay ")
        assert path.startswith("seed-")
        if c["representative"]:
            assert (base / path).is_file()
        else:
            assert c["trace_command"] == f"ast-toolkit trace {path.split('/')[0]} {c['episode']}"
    for f in _data(report, "failures"):
        assert f["trace"] is None or (base / f["trace"]).is_file()


def test_trace_re_flies_any_episode_into_a_trace_replay_accepts(run_dirs, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(run_dirs[0], run)
    rows = _rows(run)
    entries = read_candidates(run)
    assert sorted(entries) == [int(r["episode"]) for r in rows]  # every episode's policy is recorded
    assert all(str(entries[int(r["episode"])]["seed"]) == r["seed"] for r in rows)
    sc = load_run(run).scenario
    untraced = next(r for r in rows if row_failed(r) and not r["trace"])
    n = int(untraced["episode"])
    result = runner.invoke(app, ["trace", str(run), str(n)])
    assert result.exit_code == 0, result.output
    made = run / "traces" / f"episode-{n:07d}.mcap"
    tr = read_trace(made)
    assert replay_trace(tr).identical
    assert classify(tr.__getitem__, tr.events, sc) == classify_row(untraced, sc)
    assert repr(float(tr["d_deg"].max())) == untraced["max_d_deg"]
    # A traced episode, re-flown elsewhere, is the campaign's trace bit for bit.
    traced = next(r for r in rows if r["trace"])
    again = tmp_path / "again.mcap"
    assert runner.invoke(app, ["trace", str(run), traced["episode"], "--out", str(again)]).exit_code == 0
    assert np.array_equal(read_trace(again).data, read_trace(run / traced["trace"]).data)
    # A flight that differs from the table's record is said, exit code 1.
    text = (run / "episodes.csv").read_text()
    (run / "episodes.csv").write_text(text.replace(f",{traced['max_d_deg']},", ",1.5,", 1))
    differs = runner.invoke(app, ["trace", str(run), traced["episode"], "--out", str(tmp_path / "d.mcap")])
    assert differs.exit_code == 1 and "differs" in differs.output, differs.output
    for args, needle in ((["trace", str(run), "999"], "no episode 999"),
                         (["trace", str(run), str(n)], "exists"),
                         (["trace", str(tmp_path / "nope"), "0"], "not a run folder")):
        bad = runner.invoke(app, args)
        assert bad.exit_code == 2 and needle in bad.output and "Traceback" not in bad.output, bad.output


@pytest.mark.slow
def test_resume_drops_the_candidates_of_the_generations_flown_again(tmp_path):
    sc = scenario_from_dict(SHORT)
    Campaign.start(sc, tmp_path / "full", SerialEvaluator(sc)).run()
    part = tmp_path / "part"
    Campaign.start(sc.with_updates({"campaign.episodes": 6}), part, SerialEvaluator(sc)).run()
    # An interruption after the candidates of generation 1 were appended (a torn line at the end).
    with open(part / CANDIDATES_FILE, "a") as f:
        f.write('{"episode":6,"generation":1,"seed":1,"policy":{}}\n{"episode":7,"gen')
    assert sorted(read_candidates(part)) == [0, 1, 2, 3, 4, 5, 6]  # the torn line is skipped
    Campaign.resume(part, {"campaign.episodes": 12}, SerialEvaluator(sc)).run()
    assert (part / CANDIDATES_FILE).read_text() == (tmp_path / "full" / CANDIDATES_FILE).read_text()
    truncate_candidates(part, 1)
    assert sorted(read_candidates(part)) == [0, 1, 2, 3, 4, 5]


def test_an_old_run_folder_without_trip_facts_still_reports_from_its_traces(run_dirs, tmp_path):
    run = tmp_path / "old"
    shutil.copytree(run_dirs[0], run)
    rows = _rows(run)
    names = [c for c in rows[0] if c not in FACT_COLUMNS]
    with open(run / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=names, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    (run / CANDIDATES_FILE).unlink()
    info = json.loads((run / "run.json").read_text())
    del info["run_dir"]
    (run / "run.json").write_text(json.dumps(info))
    page = build_report([run], tmp_path / "rep")
    failures = json.loads((page.parent / "data" / "failures.json").read_text())
    sc = load_run(run).scenario
    for f, row in zip(failures, [r for r in rows if row_failed(r)], strict=True):
        if row["trace"]:
            tr = read_trace(run / row["trace"])
            assert f["mechanism"] == classify(tr.__getitem__, tr.events, sc).mechanism and f["named_from"] == "trace"
        else:
            assert f["mechanism"] == UNKNOWN
        assert f["trace"] is None or f["trace"].startswith(str(run))  # the folder as given to `report`
    assert "predates the trip facts" in page.read_text()
    # In a run longer than its ten best, an untraced failure's policy was kept nowhere.
    lost = next(r for r in rows if row_failed(r) and not r["trace"])
    best = [b for b in json.loads((run / "best.json").read_text()) if str(b["episode"]) != lost["episode"]]
    (run / "best.json").write_text(json.dumps(best))
    result = runner.invoke(app, ["trace", str(run), lost["episode"]])
    assert result.exit_code == 2 and "policy is not in the run folder" in result.output


def _png_width(png: bytes) -> int:
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">I", png[16:20])[0]


def test_figure_text_is_at_least_10_px_high_on_a_1000_px_page(report):
    figures = _data(report, "figures")
    page = (report / "index.html").read_text()
    widths = [int(w) for w in re.findall(r'<img alt="[^"]*" style="width:(\d+)px"', page)]
    assert sorted(widths) == sorted(f["css_width_px"] for f in figures.values())
    assert {"learning_curves", "oracle_counts", "pca_spectra", "pca_states"} <= set(figures)
    assert any(name.startswith("mechanism_") for name in figures)
    for name, f in figures.items():
        png = (report / "data" / f"{name}.png").read_bytes()
        assert _png_width(png) == f["png_width_px"] == round(f["width_in"] * f["dpi"])
        assert f["css_width_px"] <= PAGE_WIDTH_PX - 40  # shown at this width, never shrunk, on a 1000 px page
        text_px = f["min_font_pt"] / 72.0 * f["dpi"] * f["css_width_px"] / f["png_width_px"]
        assert text_px == pytest.approx(f["min_text_px"]) and text_px >= 10.0, name
    css = re.search(r"<style>(.*?)</style>", page, re.S).group(1)
    assert "max-width:1000px" in css


def test_each_mechanism_representative_has_a_time_series_around_its_trip(run_dirs, base, report):
    clusters = [c for c in _data(report, "clusters") if c["figure"]]
    assert clusters
    for c in clusters:
        meta = _data(report, c["figure"])
        with open(report / "data" / f"{c['figure']}.csv", newline="") as f:
            table = list(csv.DictReader(f))
        assert list(table[0]) == list(SERIES) and set(meta["units"]) == set(SERIES)
        tr = read_trace(base / c["representative"])
        t = tr["t_s"]
        sel = (t >= meta["window_s"][0]) & (t <= meta["window_s"][1])
        assert meta["window_s"][0] < c["time_s"] <= meta["window_s"][1]
        for name, trace_col, scale in (("d_deg", "d_deg", 1.0), ("com_order_deg", "com_order_deg", 1.0),
                                       ("mon_order_deg", "mon_order_deg", 1.0), ("u_cmd_dps", "u_cmd_dps", 1.0),
                                       ("delay_ms", "delay_s", 1000.0), ("com_mode", "com_mode", 1.0),
                                       ("mon_mode", "mon_mode", 1.0), ("com_integrator_deg", "com_integrator_deg", 1.0),
                                       ("mon_integrator_deg", "mon_integrator_deg", 1.0)):
            assert meta["series"][name] == (tr[trace_col][sel] * scale).tolist(), name
            assert [float(r[name]) for r in table] == pytest.approx(meta["series"][name], rel=0, abs=0), name
        assert set(meta["series"]["threshold_deg"]) == {tr.scenario.monitor.threshold_deg}
        assert max(meta["series"]["d_deg"]) > tr.scenario.monitor.threshold_deg  # the trip is in view


def test_the_pca_views_say_what_drives_each_component(report):
    pca = _data(report, "pca")
    page = (report / "index.html").read_text()
    for view in ("spectra", "states"):
        v = pca[view]
        comps = np.array(v["loadings"])
        assert comps.shape == (2, len(v["features"]))
        for pc, top in enumerate(v["top_loadings"]):
            order = np.argsort(-np.abs(comps[pc]), kind="stable")[:3]
            assert [t["feature"] for t in top] == [v["features"][i] for i in order]
            assert f"{'+' if top[0]['loading'] >= 0 else '-'}{abs(top[0]['loading']):.2f} {top[0]['feature']}" in page
    assert pca["spectra"]["features"][-1].endswith("-50 Hz")


def _hostile(run_dirs, tmp_path, edit_info=None, edit_scenario=None):
    run = tmp_path / "run"
    shutil.copytree(run_dirs[0], run)
    info = json.loads((run / "run.json").read_text())
    if edit_info:
        edit_info(info)
    (run / "run.json").write_text(json.dumps(info))
    if edit_scenario:
        text = (run / "scenario.toml").read_text()
        (run / "scenario.toml").write_text(edit_scenario(text))
    return run


def test_values_read_from_files_are_escaped_in_the_page(run_dirs, tmp_path):
    evil = "<script>alert(1)</script>"

    def info(i):  # the agent is a slug (a test below): the free-text fields carry the attack
        i.update(policy=evil + r" $\frac{$", run_dir=evil, versions={"ast_toolkit": evil, "jsbsim": evil})

    def scen(text):
        return re.sub(r'^name = ".*"$', f'name = "{evil}"', re.sub(r'^description = ".*"$',
                      f'description = "{evil}"', text, flags=re.M), flags=re.M)

    run = _hostile(run_dirs, tmp_path, info, scen)
    try:  # the scenario rules may refuse such a name: then it never reaches a page
        scenario_from_dict({"name": evil})
        name_ok = True
    except ScenarioError:
        name_ok = False
    if not name_ok:
        run_text = (run / "scenario.toml").read_text()
        (run / "scenario.toml").write_text(re.sub(r'^name = ".*"$', 'name = "short"', run_text, flags=re.M))
    page = build_report([run], tmp_path / "rep").read_text()
    assert "<script" not in page.lower()
    assert page.count("&lt;script&gt;alert(1)&lt;/script&gt;") >= 5
    # Markdown viewers render HTML too, except inside code (spans and fenced blocks show it as text).
    summary = (tmp_path / "rep" / "summary.md").read_text()
    prose = re.sub(r"`[^`\n]*`", "", re.sub(r"^```.*?^```", "", summary, flags=re.M | re.S))
    assert "<script" not in prose.lower()
    assert prose.count("&lt;script&gt;alert(1)&lt;/script&gt;") >= 4


def test_a_name_read_from_run_json_never_becomes_a_path_outside_reports(run_dirs, tmp_path, monkeypatch):
    run = _hostile(run_dirs, tmp_path, lambda i: i.update(agent="x/../../ESCAPED"))
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    result = runner.invoke(app, ["report", str(run)])
    assert result.exit_code == 2, result.output
    assert result.output.strip() == (f'error: {run / "run.json"}: agent is "x/../../ESCAPED", expected a name of '
                                     "letters, digits, '-', '_' and '.', not starting with '.' (no '/'), 1 to 50 "
                                     "characters")
    assert not list(tmp_path.rglob("ESCAPED*")) and not list(work.iterdir())


@pytest.mark.parametrize(
    ("edit", "needle"),
    [(lambda i: i.pop("budget"), "key 'budget' missing"),
     (lambda i: i.update(seed="<script>"), 'seed is "<script>", expected an integer'),
     (lambda i: i.update(episodes="<script>"), "episodes is"),
     (lambda i: i["budget"].update(episodes="<script>"), "budget.episodes is"),
     (lambda i: i.update(sim_seconds="12"), 'sim_seconds is "12", expected a number'),
     (lambda i: i.update(budget="lots"), "budget is not a JSON object")],
    ids=["no_budget", "seed_string", "episodes_string", "budget_string", "sim_seconds_string", "budget_not_dict"],
)
def test_a_run_json_without_a_key_or_with_a_string_for_a_number_is_one_line_exit_2(run_dirs, tmp_path, edit, needle):
    run = _hostile(run_dirs, tmp_path, edit)
    result = runner.invoke(app, ["report", str(run), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    assert needle in result.output and "run.json" in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "r" / "index.html").exists()


def test_a_report_folder_that_cannot_be_written_is_one_line_exit_2(run_dirs, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("in the way")
    result = runner.invoke(app, ["report", str(run_dirs[0]), "--out", str(blocker)])
    assert result.exit_code == 2, result.output
    assert "cannot write the report" in result.output and "Traceback" not in result.output


@pytest.mark.parametrize("damage", ["missing_table", "corrupt_run_json", "truncated_trace", "not_a_run",
                                    "table_cut_mid_row", "linked_table", "linked_traces"])
def test_a_broken_run_folder_is_one_clear_message_and_exit_code_2(run_dirs, tmp_path, damage):
    run = tmp_path / "run"
    shutil.copytree(run_dirs[0], run)
    if damage == "table_cut_mid_row":
        text = (run / "episodes.csv").read_text()
        lines = text.splitlines(keepends=True)
        (run / "episodes.csv").write_text("".join(lines[:6]) + lines[6][: len(lines[6]) // 2])
        needle = "episodes.csv: 6 episodes, run.json counts 12: the table is cut short"
    elif damage == "linked_table":
        (run / "episodes.csv").unlink()
        (run / "episodes.csv").symlink_to(run_dirs[1] / "episodes.csv")
        needle = f"{run / 'episodes.csv'}: a symbolic link"
    elif damage == "linked_traces":
        shutil.rmtree(run / "traces")
        (run / "traces").symlink_to(run_dirs[1] / "traces")
        needle = f"{run / 'traces'}: a symbolic link"
    elif damage == "missing_table":
        (run / "episodes.csv").unlink()
        needle = "episodes.csv: missing"
    elif damage == "corrupt_run_json":
        (run / "run.json").write_text("{ not json")
        needle = "run.json: corrupt"
    elif damage == "truncated_trace":
        trace = sorted((run / "traces").glob("*.mcap"))[0]
        trace.write_bytes(trace.read_bytes()[: 2000])
        needle = trace.name
    else:
        run = tmp_path / "nothing-here"
        needle = "not a run folder"
    result = runner.invoke(app, ["report", str(run), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2, result.output
    assert needle in result.output and len(result.output.strip().splitlines()) == 1, result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "r" / "index.html").exists()


@pytest.mark.slow
def test_one_run_gives_one_row_and_its_own_clusters(run_dirs, tmp_path):
    page = build_report([run_dirs[1]], tmp_path / "one")
    assert page.name == "index.html"
    overview = json.loads((page.parent / "data" / "overview.json").read_text())
    assert [o["run"] for o in overview] == [str(run_dirs[1])]
    clusters = json.loads((page.parent / "data" / "clusters.json").read_text())
    run = load_run(run_dirs[1])
    assert sum(c["count"] for c in clusters) == len(run.failures)
    assert {c["mechanism"] for c in clusters} == {f.mechanism for f in run.failures}


@pytest.mark.slow
def test_a_trip_inside_an_invalid_episode_is_not_counted(run_dirs, tmp_path):
    import csv

    run = tmp_path / "run"
    shutil.copytree(run_dirs[0], run)
    with (run / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    header = list(rows[0])
    before = json.loads((build_report([run], tmp_path / "before").parent / "data" / "overview.json").read_text())[0]
    # An episode that faulted after a trip: it must count as invalid only.
    target = next(r for r in rows if not r["monitor_trip_s"])
    target.update(valid="0", monitor_trip_s="12.5", sim_fault_s="12.6", max_d_deg="99.0",
                  invalid_reason="divergence", invalid_frame="1260")
    with (run / "episodes.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, header)
        w.writeheader()
        w.writerows(rows)
    after = json.loads((build_report([run], tmp_path / "after").parent / "data" / "overview.json").read_text())[0]
    assert after["n_monitor_trip"] == before["n_monitor_trip"]
    assert after["n_sim_fault"] == before["n_sim_fault"] + 1
    assert after["best_max_d_deg"] == before["best_max_d_deg"] < 99.0
    assert after["failing_episodes"] == before["failing_episodes"]


# -- compare: intervals and mechanisms ----------------------------------------------------------


@pytest.mark.parametrize(("k", "n"), [(0, 5), (2, 5), (5, 5), (7, 20)])
def test_clopper_pearson_is_the_beta_quantiles(k, n):
    low, high = clopper_pearson(k, n)
    assert low == pytest.approx(0.0 if k == 0 else beta.ppf(0.025, k, n - k + 1), abs=1e-12)
    assert high == pytest.approx(1.0 if k == n else beta.ppf(0.975, k + 1, n - k), abs=1e-12)


def test_the_median_interval_counts_seeds_that_never_tripped_as_censored():
    # n = 5: the widest interval [x_(1), x_(5)] covers 1 - 2 / 32, short of 95 %: it is given as such.
    med, low, high, cov = median_ci([26, 38, 10, 50, 31])
    assert (med, low, high, cov) == (31, 10, 50, 1 - 2 / 32)
    med, low, high, cov = median_ci([26, Censored(100), 10, Censored(100), 31])
    assert (med, low, high) == (31, 10, Censored(100)) and str(high) == "> 100"
    assert median_ci([Censored(100), Censored(100), Censored(100), 5, 6])[0] == Censored(100)
    # n = 10: j = 2 is the largest whose coverage reaches 95 % (j = 3 covers 1 - 2 * 56 / 1024).
    med, low, high, cov = median_ci(list(range(1, 11)))
    assert (med, low, high) == (5.5, 2, 9) and cov == pytest.approx(1 - 2 * binom.cdf(1, 10, 0.5))
    assert 1 - 2 * binom.cdf(2, 10, 0.5) < 0.95 <= cov


def test_compare_reports_intervals_and_the_mechanisms_of_every_failure(run_dirs, tmp_path):
    out = tmp_path / "cmp"
    for seed, d in enumerate(run_dirs):
        shutil.copytree(d, out / "cmaes" / f"seed-{seed}")
    row = summarise(out, ["cmaes"], 2)[0]
    infos = [json.loads((d / "run.json").read_text()) for d in run_dirs]
    k = sum(i["first_trip"] is not None for i in infos)
    assert (row["tripped_seeds"], row["tripped_ci_low"], row["tripped_ci_high"]) == (k, *clopper_pearson(k, 2))
    per_seed = []
    for d in run_dirs:
        sc = load_run(d).scenario
        per_seed.append({classify_row(r, sc).mechanism for r in _rows(d) if row_failed(r)})
    assert row["mechanisms_mean"] == np.mean([len(m) for m in per_seed])
    assert row["mechanisms_union"] == len(per_seed[0] | per_seed[1])
    # The trips of both seeds, counted by their top cause (the episodes table's cause column).
    causes = Counter(r["cause"] for d in run_dirs for r in _rows(d) if row_failed(r) and r["monitor_trip_s"])
    assert causes and row["causes"] == "; ".join(f"{c} {n}" for c, n in sorted(causes.items(), key=lambda x: (-x[1], x[0])))
    efforts = [i["first_trip"]["episodes"] if i["first_trip"] else Censored(i["episodes"]) for i in infos]
    assert row["episodes_to_trip_median_all"] == median_ci(efforts)[0]
    md = to_markdown([row], load_run(run_dirs[0]).scenario, Budget(12))
    assert "Clopper-Pearson" in md and "censored at its budget" in md
    assert f"| cmaes | fourier | {k}/2 = {k / 2:.0%} [" in md
    assert f"- cmaes: mechanisms {row['mechanisms']}; trips by top cause {row['causes']}" in md


def test_the_mechanism_rules_and_facts_import_neither_the_simulator_nor_the_campaign():
    import subprocess
    import sys

    code = ("import sys, ast_toolkit.measures.mechanism, ast_toolkit.measures.facts, ast_toolkit.runfolder; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'jsbsim' or m.startswith("
            "('ast_toolkit.sim', 'ast_toolkit.agents', 'ast_toolkit.campaign', 'ast_toolkit.evaluation.local'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
