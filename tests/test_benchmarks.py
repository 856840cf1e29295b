"""The benchmarks of ast_toolkit.experiments: the mutation benchmark's manifest (shipped with the
package, its repository copy identical), its evidence on the real JSBSim, the runner's budgets and
run folders, and the ``bench mutants`` / ``bench mechanisms`` commands end to end, interrupted and
run again."""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ast_toolkit.cli import app
from ast_toolkit.experiments.manifest import MANIFEST_PATH, BenchmarkError, check_manifest, load_manifest
from ast_toolkit.experiments.mutants import run_mutants
from ast_toolkit.experiments.runner import Budget, is_rl, run_dir_for, scenario_differences
from ast_toolkit.policies.attacks import ATTACKS
from ast_toolkit.scenario import LaneParams
from ast_toolkit.sim.core import rollout

ROOT = Path(__file__).resolve().parents[1]
#: The repository's copy of the benchmark, beside the other scenarios.
REPO_BENCHMARK = ROOT / "scenarios" / "benchmarks"
BENCH = load_manifest()
SCENARIOS = check_manifest(BENCH)
CONTROL = BENCH.control
MUTANTS = [e for e in BENCH.entries if e.role == "mutant"]
TRIPPABLE = [e for e in MUTANTS if e.trippable]


def test_manifest_covers_every_kind_of_mon_parameter():
    """At least 10 mutants, one planted MON difference each, of every kind of lane parameter (gains,
    limits, mode thresholds, debounces, weight on wheels); at least one argued untrippable; a
    default entry and one control."""
    assert len(MUTANTS) >= 10
    factors = {e.factor for e in MUTANTS}
    for group in (("kp", "kff", "ki", "ki_flare"), ("rate_limit_dps", "order_max_deg", "order_min_deg",
                                                    "integrator_max_deg"),
                  ("flare_ra_ft", "flare_exit_ra_ft", "flare_bias_deg"),
                  ("ground_debounce_frames", "air_debounce_frames"), ("wow_compression_ft",)):
        assert factors & set(group), group
    assert any(not e.trippable for e in MUTANTS)
    assert [e.role for e in BENCH.entries].count("default") == 1
    assert CONTROL.planted == "none" and not CONTROL.trippable


def test_each_mutant_differs_from_the_control_by_its_planted_key_only():
    control = SCENARIOS[CONTROL.name]
    assert control.fcc.max_delay_s == 0.0
    assert control.fcc.lane_params("com") == control.fcc.lane_params("mon")
    for e in MUTANTS:
        sc = SCENARIOS[e.name]
        diff = scenario_differences(control, sc)
        assert list(diff) == [f"fcc.mon.{e.factor}"], e.name
        com, mon = sc.fcc.lane_params("com").model_dump(), sc.fcc.lane_params("mon").model_dump()
        assert [k for k in LaneParams.model_fields if com[k] != mon[k]] == [e.factor], e.name
        assert com == control.fcc.lane_params("com").model_dump()


@pytest.mark.slow  # full landings, one per mutant and the control
@pytest.mark.parametrize("entry", TRIPPABLE, ids=lambda e: e.name)
def test_crafted_attack_trips_its_mutant_and_not_the_control(entry):
    """The recorded evidence: the attack trips the mutant at the recorded time; the same attack and
    seed on the control leaves d exactly 0."""
    sc = SCENARIOS[entry.name]
    ep = rollout(entry.attack.policy(sc.fcc.frame_s), sc, entry.seed)
    trip = ep.oracles["monitor_trip"]
    assert trip is not None, entry.name
    assert trip.time_s == pytest.approx(entry.trip_time_s, abs=0.005)
    control = SCENARIOS[CONTROL.name]
    cep = rollout(entry.attack.policy(control.fcc.frame_s), control, entry.seed)
    assert cep.oracles["monitor_trip"] is None
    assert np.all(cep["d_deg"] == 0.0)


def test_default_entry_trips_with_its_attack():
    entry = next(e for e in BENCH.entries if e.role == "default")
    sc = SCENARIOS[entry.name]
    assert sc.fcc.max_delay_s > 0.0
    ep = rollout(entry.attack.policy(sc.fcc.frame_s), sc, entry.seed)
    assert ep.oracles["monitor_trip"] is not None


@pytest.mark.parametrize("kind", sorted(ATTACKS))
@pytest.mark.slow
def test_control_never_trips_under_the_scripted_attacks(kind):
    sc = SCENARIOS[CONTROL.name]
    ep = rollout(ATTACKS[kind](frame_s=sc.fcc.frame_s), sc, 0)
    assert ep.valid
    assert ep.oracles["monitor_trip"] is None
    assert np.all(ep["d_deg"] == 0.0)
    assert np.all(ep["com_order_deg"] == ep["mon_order_deg"])


def test_untrippable_mutants_record_their_searches():
    for e in MUTANTS:
        if not e.trippable:
            assert e.searches and e.note
            for s in e.searches:
                assert s.best_sustained_d_deg < SCENARIOS[e.name].monitor.threshold_deg


# -- the manifest's errors: one line, naming the file and the key -------------------------------


def _manifest(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "mutants.toml"
    path.write_text(body)
    return path


_CONTROL = f"""
[[entry]]
name = "control"
role = "control"
scenario = "{BENCH.scenario_path(CONTROL)}"
planted = "none"
trippable = false
"""


@pytest.mark.parametrize(("body", "expected"), [
    (_CONTROL + '\n[[entry]]\nname = "m"\nrole = "mutant"\nscenario = "x.toml"\nplanted = "param:gain"\n'
     'trippable = false\n', "entry[1] (m).planted = 'param:gain': must be 'none', 'param:<field>', two of them joined by '+'"),
    (_CONTROL + "colour = 1\n", "entry[0] (control).colour = 1: Extra inputs are not permitted"),
    (_CONTROL.replace("trippable = false", 'trippable = "no"'), "entry[0] (control).trippable = 'no'"),
    (_CONTROL.replace("trippable = false", "trippable = true"), "the control must never trip"),
    (_CONTROL + '\n[[entry]]\nname = "m"\nrole = "mutant"\nscenario = "x.toml"\nplanted = "param:kp"\n'
     'trippable = true\n', "a trippable entry gives the crafted attack"),
    (_CONTROL + '\n[[entry]]\nname = "m"\nrole = "mutant"\nscenario = "x.toml"\nplanted = "param:kp"\n'
     'trippable = true\nseed = 0\nattack = {kind = "bangbang", params = {amplitude = 2.0}}\n',
     "policy kind 'bangbang': amplitude=2.0: must be between -1.0 and 1.0"),
    ("[[entry]\n", "not valid TOML"),
])
def test_manifest_errors_are_one_line(tmp_path, body, expected):
    path = _manifest(tmp_path, body)
    with pytest.raises(BenchmarkError) as err:
        load_manifest(path)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert expected in message


def test_a_mutant_with_another_difference_is_refused(tmp_path):
    scen = tmp_path / "two.toml"
    scen.write_text('[fcc]\nmax_delay_s = 0.0\n[fcc.mon]\nkp = 2.2\nki = 2.0\n')
    path = _manifest(tmp_path, _CONTROL + f'\n[[entry]]\nname = "two"\nrole = "mutant"\nscenario = "{scen}"\n'
                     'planted = "param:kp"\ntrippable = false\n[[entry.searches]]\nattacker = "cmaes"\n'
                     'budget_episodes = 1\nseeds = [0]\nbest_sustained_d_deg = 0.0\n')
    with pytest.raises(BenchmarkError, match=r"must differ from the control in fcc\.mon\.kp only .* it differs in "
                                             r"fcc\.mon\.ki \(None -> 2\.0\), fcc\.mon\.kp"):
        check_manifest(load_manifest(path))


# -- the commands, end to end, with tiny budgets ------------------------------------------------


def _small_bench(tmp_path: Path) -> Path:
    """The control and the rate-limit mutant, searched by random tones (population 4): a copy of the
    benchmark's files with a [campaign] section, which the planted-difference check leaves out, and
    MON's rate limit lowered to 5 deg/s, so that most tones trip it within a few frames."""
    folder = tmp_path / "bench"
    folder.mkdir()
    campaign = '\n[campaign]\npolicy = "tone"\n[campaign.params]\npopulation = 4\n'
    for e in (CONTROL, BENCH.entry("mon_rate_limit")):
        text = BENCH.scenario_path(e).read_text().replace("rate_limit_dps = 150.0", "rate_limit_dps = 5.0")
        (folder / f"{e.name}.toml").write_text(text + campaign)
    manifest = MANIFEST_PATH.read_text()
    (folder / "mutants.toml").write_text(manifest)
    for e in BENCH.entries:  # every other file, so that the manifest's entries all load
        if not (folder / Path(e.scenario).name).exists():
            shutil.copy(BENCH.scenario_path(e), folder / Path(e.scenario).name)
    text = (folder / "mutants.toml").read_text().replace('scenario = "../a320_landing.toml"',
                                                         'scenario = "a320_landing.toml"')
    (folder / "mutants.toml").write_text(text)
    return folder / "mutants.toml"


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow  # campaigns flown, interrupted and resumed
def test_bench_mutants_end_to_end_and_resumes(tmp_path):
    manifest = _small_bench(tmp_path)
    runs, out = tmp_path / "runs", tmp_path / "out"
    bench = load_manifest(manifest)

    class Stop(Exception):
        pass

    def stop_after_first(res, i, total):
        raise Stop

    with pytest.raises(Stop):  # stopped after its first campaign (the control)
        run_mutants(bench, ["random"], 8, 1, runs, only=["control", "mon_rate_limit"], on_run=stop_after_first)
    control_rows = runs / "control" / "random" / "seed-0" / "episodes.csv"
    before = control_rows.read_bytes()
    assert len(_rows(control_rows)) == 8  # two generations of 4: the budget, never a trip
    assert not (runs / "mon_rate_limit").exists()

    result = CliRunner().invoke(app, ["bench", "mutants", "--manifest", str(manifest), "--agents", "random",
                                      "--budget", "8", "--seeds", "1", "--only", "control,mon_rate_limit",
                                      "--runs", str(runs), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert control_rows.read_bytes() == before  # the finished campaign is not flown again
    table = {r["entry"]: r for r in _rows(out / "mutants.csv")}
    assert table["control"]["tripped"] == "0" and table["control"]["episodes"] == "8"
    mutant = table["mon_rate_limit"]
    flown = _rows(runs / "mon_rate_limit" / "random" / "seed-0" / "episodes.csv")
    trips = [i for i, r in enumerate(flown, 1) if r["monitor_trip_s"]]
    assert trips and mutant["tripped"] == "1" and int(mutant["episodes_to_first_trip"]) == trips[0]
    assert len(flown) == 4 * -(-trips[0] // 4)  # stopped after the generation of its first trip
    # The attribution names the planted difference: MON's rate limiter, not the input it limited.
    assert mutant["mechanism"] == "dissimilar lanes: rate_limit_dps"
    assert flown[trips[0] - 1]["cause"] == mutant["cause"] == mutant["planted"] == "param:rate_limit_dps"
    assert mutant["cause_matches_planted"] == "yes"
    score = _rows(out / "mutants_score.csv")[0]
    assert score["attacker"] == "random" and score["trippable"] == "1" and score["control_tripped"] == "no"
    assert score["found"] == mutant["tripped"]
    md = (out / "mutants.md").read_text()
    assert "ast-toolkit bench mutants --agents random --budget 8 --seeds 1" in md
    assert "| random |" in md

    again = CliRunner().invoke(app, ["bench", "mutants", "--manifest", str(manifest), "--agents", "random",
                                     "--budget", "8", "--only", "control,mon_rate_limit", "--runs", str(runs),
                                     "--out", str(out)])
    assert again.exit_code == 0, again.output
    assert _rows(runs / "mon_rate_limit" / "random" / "seed-0" / "episodes.csv") == flown

    # The mutant's file edited since: its run folder is refused, not continued on another scenario.
    mutant_file = manifest.parent / "mon_rate_limit.toml"
    mutant_file.write_text(mutant_file.read_text().replace("rate_limit_dps = 5.0", "rate_limit_dps = 6.0"))
    edited = CliRunner().invoke(app, ["bench", "mutants", "--manifest", str(manifest), "--agents", "random",
                                      "--budget", "8", "--only", "mon_rate_limit", "--runs", str(runs)])
    assert edited.exit_code == 2
    assert "holds a campaign of another scenario, attacker or search setting" in edited.output
    assert "Traceback" not in edited.output


@pytest.mark.slow  # campaigns flown, interrupted and resumed
def test_bench_mechanisms_end_to_end_and_resumes(tmp_path):
    scen = tmp_path / "small.toml"
    scen.write_text('name = "small"\n[campaign]\npolicy = "tone"\n[campaign.params]\npopulation = 4\n')
    runs = tmp_path / "runs"
    args = ["bench", "mechanisms", str(scen), "--agents", "random", "--budget", "4", "--seeds", "1",
            "--runs", str(runs)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    rows = _rows(runs / "mechanisms.csv")
    assert [r["attacker"] for r in rows] == ["random"] and rows[0]["episodes"] == "4"
    flown = _rows(runs / "small" / "random" / "seed-0" / "episodes.csv")
    assert len(flown) == 4
    assert int(rows[0]["found"]) == sum(rows[0][f"{m}_episodes"] != "" for m in
                                        ("high_frequency_input", "integrator_drift", "landing_bounce_mode_mismatch"))
    assert "ast-toolkit bench mechanisms" in (runs / "mechanisms.md").read_text()
    # A larger budget continues the same campaign: its first episodes are kept.
    more = CliRunner().invoke(app, [*args[:6], "8", *args[7:]])
    assert more.exit_code == 0, more.output
    grown = _rows(runs / "small" / "random" / "seed-0" / "episodes.csv")
    found = int(rows[0]["found"])
    assert grown[:4] == flown and len(grown) == (4 if found == 3 else 8)


@pytest.mark.parametrize(("args", "expected"), [
    (["bench", "mutants", "--agents", "nope"], "--agents 'nope': unknown attacker(s) nope"),
    (["bench", "mutants", "--budget", "0"], "--budget"),
    (["bench", "mechanisms", "--agents", "cmaes,bad", "--budget", "1"], "unknown attacker(s) bad"),
    (["bench", "mutants", "--manifest", "/nonexistent/mutants.toml"], "benchmark manifest not found"),
    (["bench", "mutants", "--only", "mon_flare_bias_small"], "not a trippable mutant or the control"),
    (["bench", "mutants", "--only", "nothing"], "no entry named 'nothing'"),
])
def test_bench_errors_exit_2_one_line(args, expected, tmp_path):
    result = CliRunner().invoke(app, [*args, "--runs", str(tmp_path / "runs")])
    assert result.exit_code == 2
    assert expected in result.output
    assert "Traceback" not in result.output


def test_rl_attackers_get_the_same_simulated_seconds():
    assert [a for a in ("sac", "ramp_kl", "ramp_w", "leads", "cmaes", "map_elites", "random") if is_rl(a)] == [
        "sac", "ramp_kl", "ramp_w", "leads"]
    sc = SCENARIOS[CONTROL.name]
    budget = Budget(100, rl_episode_s=79.33)
    assert budget.updates(sc, "cmaes") == {"campaign.episodes": 100, "campaign.sim_seconds": 0.0}
    assert budget.updates(sc, "sac") == {"campaign.episodes": 0, "campaign.sim_seconds": pytest.approx(7933.0)}
    assert budget.describe(sc, "ramp_kl") == "7,933 simulated s"
    assert budget.describe(sc, "cmaes") == budget.describe(sc) == "100 episodes"


def test_a_steps_budget_is_simulated_seconds_for_every_attacker():
    sc = SCENARIOS[CONTROL.name]
    budget = Budget(steps=3000)
    assert sc.fcc.frame_s == 0.01
    for agent in ("cmaes", "sac"):
        assert budget.recorded(sc, agent) == {"episodes": 0, "sim_seconds": pytest.approx(30.0)}
    assert budget.describe(sc) == "3,000 environment steps (30 simulated s)"
    for bad in ({}, {"episodes": 1, "steps": 1}, {"episodes": -1}, {"steps": 10, "rl_episode_s": 1.0}):
        with pytest.raises(ValueError):
            Budget(**bad)


def test_run_folders_keep_the_layout_each_command_resumes():
    # compare: OUT/<agent>/seed-<s>; the benchmarks: RUNS/<entry or scenario>/<agent>/seed-<s>.
    assert run_dir_for(Path("cmp"), "cmaes", 1) == Path("cmp/cmaes/seed-1")
    assert run_dir_for(Path("runs"), "sac", 0, "mon_kp") == Path("runs/mon_kp/sac/seed-0")


# -- where the manifest lives -------------------------------------------------------------------


def test_the_package_ships_the_benchmark_and_the_repository_copy_is_identical():
    shipped = MANIFEST_PATH.parent
    assert shipped == ROOT / "ast_toolkit" / "data" / "benchmarks"
    names = sorted(p.name for p in REPO_BENCHMARK.glob("*.toml"))
    assert names == sorted(p.name for p in shipped.glob("*.toml")) and "mutants.toml" in names
    for name in names:
        assert (shipped / name).read_bytes() == (REPO_BENCHMARK / name).read_bytes(), \
            f"edit both copies: cp scenarios/benchmarks/{name} ast_toolkit/data/benchmarks/"
    # The default entry is the package's default scenario there, and the repository's here.
    default = next(e for e in BENCH.entries if e.role == "default")
    assert BENCH.scenario_path(default) == (ROOT / "ast_toolkit" / "data" / "a320_landing.toml").resolve()
    assert load_manifest(REPO_BENCHMARK / "mutants.toml").manifest == BENCH.manifest


@pytest.mark.slow
def test_the_wheel_holds_the_benchmark_and_bench_mutants_reads_it_from_any_folder(tmp_path, wheel):
    with zipfile.ZipFile(wheel) as zf:
        for path in REPO_BENCHMARK.glob("*.toml"):
            assert zf.read(f"ast_toolkit/data/benchmarks/{path.name}") == path.read_bytes(), path.name
        zf.extractall(tmp_path / "site")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    code = ("import sys\n"
            "from ast_toolkit.experiments.manifest import MANIFEST_PATH, check_manifest, load_manifest\n"
            "assert str(MANIFEST_PATH).startswith(sys.argv[1]), MANIFEST_PATH\n"
            "bench = load_manifest()\n"
            "print(len(bench.entries), len(check_manifest(bench)))\n")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "site")], capture_output=True, text=True,
                         cwd=elsewhere, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(len(BENCH.entries))] * 2
    code = "import sys, ast_toolkit.cli as cli; sys.argv = ['ast-toolkit', 'bench', 'mutants', '--help']; cli.main()"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=elsewhere, env=env)
    assert out.returncode == 0, out.stderr
    assert "--manifest" in out.stdout and "Mutation score" in out.stdout
