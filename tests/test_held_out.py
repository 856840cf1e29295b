"""The mutation benchmark's held-out halves (scenarios/benchmarks/held_out/manifest.toml,
held_out_2/manifest.toml and held_out_3/manifest.toml): what each covers that the tuning half does
not, that each entry differs from the control in its planted keys only, and their evidence on the
real JSBSim (the crafted attack trips the entry at the recorded time and leaves the control's d
exactly 0)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ast_toolkit.experiments.manifest import LAW_FACTORS, check_manifest, load_manifest
from ast_toolkit.experiments.runner import scenario_differences
from ast_toolkit.sim.core import rollout

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "scenarios" / "benchmarks"
TUNING = load_manifest(BENCH / "mutants.toml")
HELD_OUT = load_manifest(BENCH / "held_out" / "manifest.toml")
HELD_OUT_2 = load_manifest(BENCH / "held_out_2" / "manifest.toml")
HELD_OUT_3 = load_manifest(BENCH / "held_out_3" / "manifest.toml")
HALVES = {"held_out": HELD_OUT, "held_out_2": HELD_OUT_2, "held_out_3": HELD_OUT_3}
MUTANTS = [e for e in HELD_OUT.entries if e.role == "mutant"]
MUTANTS_2 = [e for e in HELD_OUT_2.entries if e.role == "mutant"]
MUTANTS_3 = [e for e in HELD_OUT_3.entries if e.role == "mutant"]
TRIPPABLE = [(h, e) for h, b in HALVES.items() for e in b.entries if e.role == "mutant" and e.trippable]


@pytest.fixture(scope="module")
def scenarios(example_fmus):
    """Every held-out entry's scenario, per half (the FMU entries' example FMUs are built by then)."""
    return {h: check_manifest(b) for h, b in HALVES.items()}


def _mutant_paths(bench):
    return {bench.scenario_path(e) for e in bench.entries if e.role == "mutant"}


def test_the_halves_are_disjoint_and_share_the_control():
    assert TUNING.manifest.half == "tuning"
    benches = [TUNING, HELD_OUT, HELD_OUT_2, HELD_OUT_3]
    for i, a in enumerate(benches):
        for b in benches[i + 1:]:
            assert not {e.name for e in a.entries if e.role == "mutant"} & {e.name for e in b.entries
                                                                           if e.role == "mutant"}
            assert not _mutant_paths(a) & _mutant_paths(b)
    for bench in (HELD_OUT, HELD_OUT_2, HELD_OUT_3):
        assert bench.manifest.half == "held-out"
        assert bench.scenario_path(bench.control) == TUNING.scenario_path(TUNING.control)
        assert not [e for e in bench.entries if e.role == "default"]


def test_held_out_covers_what_the_tuning_half_does_not():
    """At least 10 mutants: COM-side defects, two parameters off together, limiters near the
    envelope, a debounce a few frames off, a washout, a flare-exit threshold, and a defect no lane
    parameter expresses, in an FMU lane."""
    assert len(MUTANTS) >= 10
    assert all(e.lane == "mon" for e in TUNING.entries)
    assert len([e for e in MUTANTS if e.lane == "com"]) >= 3
    assert len([e for e in MUTANTS if len(e.factors) == 2]) >= 2
    keys = {f for e in MUTANTS for f in e.factors}
    for wanted in ("param:ground_washout_s", "param:flare_exit_ra_ft", "param:ground_debounce_frames",
                   "param:order_min_deg", "param:order_max_deg", "param:rate_limit_dps"):
        assert wanted in keys, wanted
    assert keys & set(LAW_FACTORS)
    assert len(TRIPPABLE) >= 8
    assert any(not e.trippable for e in MUTANTS)


def test_the_second_held_out_half_covers_what_neither_earlier_half_does():
    """At least 10 mutants, written after the first held-out half: most of them in COM, two pairs of
    gains off together, a flare-bias ramp planted in neither earlier half, and defects in an FMU
    lane on each side (COM's debounce and stale pitch-rate sample, MON's mode machine a stale strut)."""
    assert len(MUTANTS_2) >= 10
    assert len([e for e in MUTANTS_2 if e.lane == "com"]) >= 6
    assert len([e for e in MUTANTS_2 if len(e.factors) == 2]) >= 2
    earlier = {f for b in (TUNING, HELD_OUT) for e in b.entries if e.role == "mutant" for f in e.factors}
    keys = {f for e in MUTANTS_2 for f in e.factors}
    assert "param:flare_bias_ramp_s" in keys - earlier
    fmu_lanes = {e.lane for e in MUTANTS_2 if e.factors[0] in LAW_FACTORS}
    assert fmu_lanes == {"com", "mon"}
    assert len([e for e in MUTANTS_2 if e.trippable]) >= 8
    assert any(not e.trippable for e in MUTANTS_2)


def _planted_defects(bench, scenarios):
    """Each parameter mutant's defect: its lane, its planted keys and their values in that lane."""
    return {(e.lane, e.planted, tuple(getattr(scenarios[e.name].fcc.lane_params(e.lane), f.removeprefix("param:"))
                                      for f in e.factors))
            for e in bench.entries if e.role == "mutant" and not set(e.factors) & set(LAW_FACTORS)}


def test_the_third_held_out_half_covers_what_no_earlier_half_does(scenarios):
    """Ten mutants, all trippable, written after the first two held-out halves: no defect (lane,
    planted keys and their values) of an earlier half, most of them in COM and some in MON, five
    with two keys off together, a nose-up order limit near the envelope and ground and air debounces a few frames
    off. Its washout, flare-exit and FMU-lane defects did not trip and are listed in the manifest's
    header as dropped, not kept as entries."""
    assert len(MUTANTS_3) >= 10
    assert all(e.trippable for e in MUTANTS_3)
    earlier = _planted_defects(TUNING, check_manifest(TUNING))
    for half in ("held_out", "held_out_2"):
        earlier |= _planted_defects(HALVES[half], scenarios[half])
    assert not _planted_defects(HELD_OUT_3, scenarios["held_out_3"]) & earlier
    assert len([e for e in MUTANTS_3 if e.lane == "com"]) >= 6
    assert len([e for e in MUTANTS_3 if e.lane == "mon"]) >= 3
    assert len([e for e in MUTANTS_3 if len(e.factors) == 2]) >= 5
    keys = {f for e in MUTANTS_3 for f in e.factors}
    for wanted in ("param:order_min_deg", "param:ground_debounce_frames", "param:air_debounce_frames"):
        assert wanted in keys, wanted


@pytest.mark.parametrize("half", list(HALVES))
def test_each_held_out_mutant_differs_from_the_control_by_its_planted_keys_only(half, scenarios):
    bench, scenarios = HALVES[half], scenarios[half]
    control = scenarios[bench.control.name]
    for e in (e for e in bench.entries if e.role == "mutant"):
        diff = scenario_differences(control, scenarios[e.name])
        want = e.expected_keys()
        if want is None:  # a lane flying another law: its law keys only, in its own lane
            assert diff and all(k.startswith(f"fcc.{e.lane}.") for k in diff), e.name
            assert scenarios[e.name].fcc.lane_params(e.lane) == control.fcc.lane_params(e.lane)
        else:
            assert set(diff) == want, e.name
        other = "mon" if e.lane == "com" else "com"
        assert scenarios[e.name].fcc.lane_params(other) == control.fcc.lane_params(other), e.name


@pytest.mark.parametrize("half", list(HALVES))
def test_untrippable_held_out_mutants_record_their_searches(half, scenarios):
    for e in HALVES[half].entries:
        if e.role == "mutant" and not e.trippable:
            assert e.searches and e.note, e.name
            for s in e.searches:
                assert s.best_sustained_d_deg < scenarios[half][e.name].monitor.threshold_deg, e.name


@pytest.mark.slow  # full landings, one per mutant and the control
@pytest.mark.parametrize(("half", "entry"), TRIPPABLE, ids=lambda x: x if isinstance(x, str) else x.name)
def test_crafted_attack_trips_its_held_out_mutant_and_not_the_control(half, entry, scenarios):
    scenarios = scenarios[half]
    sc = scenarios[entry.name]
    ep = rollout(entry.attack.policy(sc.fcc.frame_s), sc, entry.seed)
    trip = ep.oracles["monitor_trip"]
    assert trip is not None, entry.name
    assert trip.time_s == pytest.approx(entry.trip_time_s, abs=0.005)
    control = scenarios[HELD_OUT.control.name]
    cep = rollout(entry.attack.policy(control.fcc.frame_s), control, entry.seed)
    assert cep.oracles["monitor_trip"] is None
    assert np.all(cep["d_deg"] == 0.0)
