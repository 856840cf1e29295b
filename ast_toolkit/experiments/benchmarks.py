"""The mutation benchmark (``scenarios/benchmarks/``) and the search benchmarks flown on it.

**The benchmark.** ``scenarios/benchmarks/mutants.toml`` (the *manifest*) lists scenario files, each
an entry with a role:

* ``default``: the default scenario (the toolkit's own, lanes identical, MON sampling up to 5 ms
  late);
* ``control``: no MON delay (``fcc.max_delay_s = 0``) and identical lanes: both lanes compute the
  same function of the same samples, d is exactly 0 and the monitor must never trip (a false alarm);
* ``mutant``: the control with ONE planted MON difference (one key of ``[fcc.mon]``), named by its
  attribution key ``param:<LaneParams field>``.

Each entry records whether it can trip at all (``trippable``) and the evidence: for one that can,
a crafted attack (a policy spec, :func:`~ast_toolkit.policies.base.policy_from_spec`) and the
episode seed that trips it (and the trip's time); for one that cannot, the searches that did not
trip it (attacker, budget, seeds, the best sustained d reached) and the argument in ``note``. A
monitor with a 4 deg threshold and 5 confirmation frames rightly tolerates small dissimilarities.
:func:`load_manifest` reads the manifest (tomllib, then pydantic in strict mode: an unknown key, a
wrong type or a bad value is a :class:`BenchmarkError` of one line naming the file and the key);
:func:`check_manifest` also loads every scenario and checks that each mutant differs from the
control by exactly its planted key.

**The commands** (``ast-toolkit bench mutants`` and ``bench mechanisms``) fly one campaign
(:class:`~ast_toolkit.campaign.Campaign`) per (scenario, attacker, seed), in its own run folder
``RUNS/<entry>/<attacker>/seed-<s>/``, generation by generation, and stop it early: at its first
monitor trip (:func:`run_mutants`), or once the three named mechanisms have all tripped
(:func:`run_mechanisms`), else at the budget. A run folder that exists is resumed where it stopped,
so the commands can be interrupted and run again and they continue. The budget is in episodes;
the RL attackers (those built on :class:`~ast_toolkit.agents.sac.SAC`: sac, ramp_kl, ramp_w,
leads), whose episodes are steps of training, get the same simulated time instead: the budget
times the duration of the scenario's nominal episode (:func:`nominal_duration_s`), as a
``campaign.sim_seconds`` budget. The tables are built from the run folders alone
(:func:`mutant_results`, :func:`mechanism_results`) and written as Markdown and CSV, atomically.
"""

from __future__ import annotations

import csv
import io
import math
import re
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from statistics import median
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ast_toolkit import runfolder as rf
from ast_toolkit.campaign import Campaign, CampaignError
from ast_toolkit.evaluation.base import Evaluator
from ast_toolkit.evaluation.local import make_evaluator
from ast_toolkit.fileio import atomic_write_text
from ast_toolkit.measures.mechanism import BOUNCE, HIGH_FREQUENCY, INTEGRATOR, MissingFacts, classify_row
from ast_toolkit.policies.base import Policy, PolicySpecError, policy_from_spec
from ast_toolkit.scenario import LaneParams, Scenario, ScenarioError, load_scenario

#: The benchmark's manifest in the repository.
MANIFEST_PATH = Path(__file__).resolve().parents[2] / "scenarios" / "benchmarks" / "mutants.toml"

#: The three named mechanisms ``bench mechanisms`` looks for, in table order.
NAMED_MECHANISMS = (HIGH_FREQUENCY, INTEGRATOR, BOUNCE)

#: Attribution key of an entry with no planted difference (the control, the default).
NO_FACTOR = "none"

_NAME = r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}$"

#: One benchmark campaign's result (:class:`MutantRun`, :class:`MechanismRun`).
_R = TypeVar("_R")


class BenchmarkError(ValueError):
    """A bad manifest, scenario or benchmark argument: one line naming the file and the key (exit 2)."""


# -- the manifest --------------------------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class AttackSpec(_Strict):
    """A crafted attack: a policy spec (``kind`` of :data:`~ast_toolkit.policies.base.POLICIES`,
    its constructor's ``params``; a scripted attack's ``frame_s`` is the scenario's, added when
    the policy is built)."""

    kind: str = Field(min_length=1, max_length=50)
    params: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _builds(self) -> AttackSpec:
        try:
            policy_from_spec({"kind": self.kind, "params": self.params})
        except PolicySpecError as err:
            raise ValueError(str(err)) from None
        return self

    def policy(self, frame_s: float) -> Policy:
        """The policy, for a scenario whose lane frame is ``frame_s`` s (when the kind takes one)."""
        params = dict(self.params)
        probe = policy_from_spec({"kind": self.kind, "params": params})
        if "frame_s" in probe.spec()["params"] and "frame_s" not in params:
            params["frame_s"] = frame_s
        return policy_from_spec({"kind": self.kind, "params": params})


class Search(_Strict):
    """A search that did not trip an entry: evidence that it cannot trip.

    Attributes:
        attacker: an attacker name (``ast-toolkit agents``), or ``scripted`` for attacks of
            :data:`~ast_toolkit.policies.attacks.ATTACKS` with parameters drawn at random.
        budget_episodes: episodes per seed.
        seeds: the campaign (or drawing) seeds.
        best_sustained_d_deg: the largest d held for ``monitor.confirm_frames`` frames in any of
            its episodes, deg (the monitor trips exactly when it exceeds the threshold).
        command: how to run it again.
    """

    attacker: str = Field(pattern=_NAME)
    budget_episodes: int = Field(ge=1)
    seeds: list[int] = Field(min_length=1)
    best_sustained_d_deg: float = Field(ge=0.0)
    command: str = Field(default="", max_length=500)


class Entry(_Strict):
    """One scenario of the benchmark (see the module docstring for the roles and the evidence)."""

    name: str = Field(pattern=_NAME)
    role: Literal["default", "control", "mutant"]
    scenario: str = Field(min_length=1, max_length=300)
    planted: str = Field(min_length=1, max_length=100)
    trippable: bool
    attack: AttackSpec | None = None
    seed: int | None = Field(default=None, ge=0, le=2**63 - 1)
    trip_time_s: float | None = Field(default=None, ge=0.0)
    searches: list[Search] = Field(default_factory=list)
    note: str = Field(default="", max_length=2000)

    @field_validator("planted")
    @classmethod
    def _factor(cls, value: str) -> str:
        if value == NO_FACTOR:
            return value
        name = value.removeprefix("param:")
        if not value.startswith("param:") or name not in LaneParams.model_fields:
            raise ValueError(f"must be {NO_FACTOR!r} or 'param:<field>', the field one of "
                             f"{', '.join(LaneParams.model_fields)}")
        return value

    @model_validator(mode="after")
    def _evidence(self) -> Entry:
        if self.role == "mutant" and self.planted == NO_FACTOR:
            raise ValueError("planted: a mutant names its planted difference, 'param:<field>'")
        if self.role != "mutant" and self.planted != NO_FACTOR:
            raise ValueError(f"planted: the {self.role} has no planted difference; it must be {NO_FACTOR!r}")
        if self.role == "control" and self.trippable:
            raise ValueError("trippable: the control must never trip; it must be false")
        if self.trippable and (self.attack is None or self.seed is None):
            raise ValueError("attack, seed: a trippable entry gives the crafted attack and the episode seed that trip it")
        if not self.trippable and self.role == "mutant" and not self.searches:
            raise ValueError("searches: a mutant that cannot trip lists the searches that did not trip it")
        return self

    @property
    def factor(self) -> str | None:
        """The planted LaneParams field, None for the control and the default."""
        return None if self.planted == NO_FACTOR else self.planted.removeprefix("param:")


class Manifest(_Strict):
    """The manifest's content: a description and the entries (TOML ``[[entry]]`` tables)."""

    description: str = Field(default="", max_length=4000)
    entry: list[Entry] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique(self) -> Manifest:
        names = [e.name for e in self.entry]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"entry names must be unique; repeated: {', '.join(dup)}")
        if [e.role for e in self.entry].count("control") != 1:
            raise ValueError("the manifest holds exactly one entry of role 'control'")
        return self


@dataclass(frozen=True)
class Benchmark:
    """A loaded manifest: its path (scenario files are relative to its folder) and its entries."""

    path: Path
    manifest: Manifest

    @property
    def entries(self) -> list[Entry]:
        return list(self.manifest.entry)

    def entry(self, name: str) -> Entry:
        for e in self.manifest.entry:
            if e.name == name:
                return e
        raise BenchmarkError(f"{self.path}: no entry named {name!r}; entries: "
                             f"{', '.join(e.name for e in self.manifest.entry)}")

    @property
    def control(self) -> Entry:
        return next(e for e in self.manifest.entry if e.role == "control")

    def scenario_path(self, entry: Entry) -> Path:
        return (self.path.parent / entry.scenario).resolve()

    def scenario(self, entry: Entry) -> Scenario:
        """The entry's scenario; a scenario error is a BenchmarkError (its first line)."""
        try:
            return load_scenario(self.scenario_path(entry))
        except ScenarioError as err:
            raise BenchmarkError(f"{self.path}: entry {entry.name!r}: {str(err).splitlines()[0]}") from None


def _where(loc: tuple[Any, ...], data: Any) -> str:
    """``entry[3].planted`` (with the entry's name when it has one) for a pydantic location."""
    parts, node = [], data
    for item in loc:
        if isinstance(item, int):
            name = node[item].get("name") if isinstance(node, list) and item < len(node) and isinstance(
                node[item], dict) else None
            parts[-1] += f"[{item}]" + (f" ({name})" if isinstance(name, str) else "")
        else:
            parts.append(str(item))
        try:
            node = node[item]
        except (KeyError, IndexError, TypeError):
            node = None
    return ".".join(parts)


def load_manifest(path: str | Path = MANIFEST_PATH) -> Benchmark:
    """Read and validate a benchmark manifest (its scenario files are not read: :func:`check_manifest`).

    Raises:
        BenchmarkError: missing or unreadable file, not TOML, or a bad key or value (one line: the
            file, the key, the value and what is allowed; the first problem, and how many more).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise BenchmarkError(f"{path}: benchmark manifest not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise BenchmarkError(f"{path}: cannot read the manifest ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise BenchmarkError(f"{path}: not valid TOML: {err}") from None
    try:
        return Benchmark(path, Manifest.model_validate(data))
    except ValidationError as err:
        errors = err.errors()
        e = errors[0]
        key = _where(tuple(e["loc"]), data)
        shown = "" if e["type"] == "missing" or isinstance(e.get("input"), dict | list) else f" = {e['input']!r}"
        more = f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})" if len(errors) > 1 else ""
        msg = e["msg"].removeprefix("Value error, ")
        raise BenchmarkError(f"{path}: {key or '(top level)'}{shown}: {msg}{more}") from None


def scenario_differences(a: Scenario, b: Scenario) -> dict[str, tuple[Any, Any]]:
    """The dotted keys whose values differ between two scenarios (name, description and the
    campaign section left out): ``{key: (value in a, value in b)}``."""
    def flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
        out = {}
        for k, v in d.items():
            if isinstance(v, dict) and k != "params":
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = v
        return out

    fa, fb = flat(a.to_dict()), flat(b.to_dict())
    skip = ("name", "description")
    return {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb))
            if k not in skip and not k.startswith("campaign.") and fa.get(k) != fb.get(k)}


def check_manifest(bench: Benchmark) -> dict[str, Scenario]:
    """Load every entry's scenario and check it against the control; return them by entry name.

    The control must have ``fcc.max_delay_s = 0`` and identical lanes (no override); a mutant must
    differ from the control in exactly ``fcc.mon.<its planted field>``.

    Raises:
        BenchmarkError: a scenario that does not load or breaks these rules (one line).
    """
    scenarios = {e.name: bench.scenario(e) for e in bench.entries}
    control = bench.control
    sc = scenarios[control.name]
    where = f"{bench.path}: entry {control.name!r} ({control.scenario})"
    if sc.fcc.max_delay_s != 0.0:
        raise BenchmarkError(f"{where}: the control has fcc.max_delay_s = {sc.fcc.max_delay_s:g}; it must be 0")
    if sc.fcc.lane_params("com") != sc.fcc.lane_params("mon"):
        raise BenchmarkError(f"{where}: the control's lanes differ; it must have no [fcc.com] or [fcc.mon] override")
    for e in bench.entries:
        if e.role != "mutant":
            continue
        diff = scenario_differences(sc, scenarios[e.name])
        want = f"fcc.mon.{e.factor}"
        if list(diff) != [want]:
            got = ", ".join(f"{k} ({a!r} -> {b!r})" for k, (a, b) in diff.items()) or "nothing"
            raise BenchmarkError(f"{bench.path}: entry {e.name!r} ({e.scenario}): must differ from the control in "
                                 f"{want} only (its planted {e.planted}); it differs in {got}")
    return scenarios


# -- campaigns that stop early ------------------------------------------------------------------


def is_rl(agent: str) -> bool:
    """Whether ``agent`` is one of the RL attackers (built on SAC: sac, ramp_kl, ramp_w, leads)."""
    from ast_toolkit.agents import AGENTS
    from ast_toolkit.agents.sac import SAC

    return agent in AGENTS and issubclass(AGENTS[agent], SAC)


def check_agents(names: Sequence[str]) -> None:
    """Raise BenchmarkError unless every name is an attacker (``--agents`` in the message)."""
    from ast_toolkit.agents import AGENTS

    unknown = [a for a in names if a not in AGENTS]
    if not names or unknown:
        raise BenchmarkError(f"--agents {','.join(names)!r}: unknown attacker(s) {', '.join(unknown) or '(none given)'}; "
                             f"allowed: {', '.join(sorted(AGENTS))}")


def nominal_duration_s(scenario: Scenario) -> float:
    """Simulated duration of the scenario's nominal episode (seed 0, no attack), s."""
    from ast_toolkit.policies import NOMINAL
    from ast_toolkit.sim.core import rollout

    return rollout(NOMINAL, scenario, 0).duration_s


@dataclass(frozen=True)
class BenchBudget:
    """A benchmark's budget: ``episodes`` per campaign, or for an RL attacker the same simulated
    time, ``episodes * nominal_s`` seconds."""

    episodes: int
    nominal_s: float

    def updates(self, agent: str) -> dict[str, Any]:
        """The campaign keys that set this budget for ``agent``."""
        if is_rl(agent):
            return {"campaign.episodes": 0, "campaign.sim_seconds": self.episodes * self.nominal_s}
        return {"campaign.episodes": self.episodes, "campaign.sim_seconds": 0.0}

    def describe(self, agent: str) -> str:
        if is_rl(agent):
            return f"{self.episodes * self.nominal_s:,.0f} simulated s"
        return f"{self.episodes} episodes"


def run_dir_for(runs: Path, entry: str, agent: str, seed: int) -> Path:
    """The run folder of one benchmark campaign."""
    return Path(runs) / entry / agent / f"seed-{seed}"


def _search(scenario: Scenario) -> dict[str, Any]:
    """The campaign keys that make the search what it is (not its budget, nor where it flies)."""
    keys = scenario.campaign.model_dump()
    for k in ("episodes", "sim_seconds", "workers", "backend", "address"):
        keys.pop(k, None)
    return keys


def fly_campaign(scenario: Scenario, run_dir: Path, updates: dict[str, Any], evaluator: Evaluator,
                 stop: Callable[[list[dict[str, str]]], bool]) -> Campaign:
    """Start the campaign of ``scenario`` with ``updates`` in ``run_dir``, or resume it when the folder
    holds it, and fly generations until ``stop(episodes-table rows)`` or the budget.

    Raises:
        BenchmarkError: the folder holds a campaign of another scenario, attacker, seed or search
            setting, or cannot be resumed.
    """
    wanted = scenario.with_updates(updates)
    try:
        if rf.holds_run(run_dir):
            budget = {k: v for k, v in updates.items() if k in ("campaign.episodes", "campaign.sim_seconds")}
            camp = Campaign.resume(run_dir, budget, evaluator)
            if scenario_differences(camp.scenario, wanted) or _search(camp.scenario) != _search(wanted):
                raise BenchmarkError(f"{run_dir}: holds a campaign of another scenario, attacker or search setting; "
                                     "remove it or choose another --runs")
        else:
            camp = Campaign.start(wanted, run_dir, evaluator)
    except CampaignError as err:
        raise BenchmarkError(str(err)) from None
    while camp.budget_left and not stop(camp.rows):
        camp.step(evaluator)
    camp.finish()  # stopped early or at the budget: run.json says it is done
    return camp


def _fly_each(scenario: Scenario, label: str, agents: Sequence[str], seeds: int, runs: Path,
              budget: BenchBudget, workers: int, stop: Callable[[list[dict[str, str]]], bool],
              result: Callable[[str, int, Campaign], _R], results: list[_R], total: int,
              on_run: Callable[[_R, int, int], None] | None) -> None:
    """Fly (or resume) one campaign per (attacker, seed) on ``scenario``, attacker by attacker, in
    ``RUNS/<label>/<agent>/seed-<s>`` (:func:`fly_campaign` with ``stop``), on one evaluator of
    ``workers`` processes; append ``result(agent, seed, campaign)`` of each to ``results`` and call
    ``on_run(that result, len(results), total)``."""
    evaluator = _make_evaluator(scenario, workers)
    try:
        for agent in agents:
            for seed in range(seeds):
                updates = {**budget.updates(agent), "campaign.agent": agent, "campaign.seed": seed}
                camp = fly_campaign(scenario, run_dir_for(runs, label, agent, seed), updates, evaluator, stop)
                res = result(agent, seed, camp)
                results.append(res)
                if on_run is not None:
                    on_run(res, len(results), total)
    finally:
        evaluator.close()


def _first(rows: list[dict[str, str]], scenario: Scenario) -> dict[str, tuple[int, float, dict[str, str]]]:
    """Per mechanism, its first trip: (episodes flown up to it, simulated s up to it, its row)."""
    found: dict[str, tuple[int, float, dict[str, str]]] = {}
    sim_s = 0.0
    for n, row in enumerate(rows, 1):
        sim_s += float(row["duration_s"]) if row.get("duration_s") else 0.0
        if not row.get("monitor_trip_s"):
            continue
        try:
            finding = classify_row(row, scenario)
        except MissingFacts:
            continue
        if finding is not None and finding.mechanism not in found:
            found[finding.mechanism] = (n, sim_s, row)
    return found


def _first_trip(rows: list[dict[str, str]]) -> tuple[int, float, dict[str, str]] | None:
    sim_s = 0.0
    for n, row in enumerate(rows, 1):
        sim_s += float(row["duration_s"]) if row.get("duration_s") else 0.0
        if row.fired("monitor_trip"):
            return n, sim_s, row
    return None


def _best_sd(rows: list[dict[str, str]]) -> float:
    vals = [float(r["sustained_d_deg"]) for r in rows if r.valid and r.get("sustained_d_deg")]
    return max(vals, default=0.0)


def _make_evaluator(scenario: Scenario, workers: int) -> Evaluator:
    return make_evaluator(scenario, 1, "serial") if workers == 1 else make_evaluator(scenario, workers, "process")


# -- bench mutants -------------------------------------------------------------------------------


@dataclass
class MutantRun:
    """One campaign of ``bench mutants``: the first trip, what named it, against the planted factor."""

    entry: str
    planted: str
    agent: str
    seed: int
    budget: str
    episodes: int
    sim_seconds: float
    first_trip_episodes: int | None
    first_trip_sim_s: float | None
    mechanism: str
    cause: str
    best_sustained_d_deg: float

    @property
    def tripped(self) -> bool:
        return self.first_trip_episodes is not None

    @property
    def cause_matches(self) -> str:
        """``yes`` / ``no`` when the first trip's ``cause`` is known, ``-`` otherwise."""
        if not self.tripped or not self.cause:
            return "-"
        return "yes" if self.cause == self.planted else "no"


def mutant_entries(bench: Benchmark, only: Sequence[str] | None = None) -> list[Entry]:
    """The entries ``bench mutants`` flies: every trippable mutant, then the control (or those named)."""
    if only:
        chosen = [bench.entry(n) for n in only]
        bad = [e.name for e in chosen if e.role == "default" or (e.role == "mutant" and not e.trippable)]
        if bad:
            raise BenchmarkError(f"--only {','.join(only)}: {', '.join(bad)} not a trippable mutant or the control")
        return chosen
    return [e for e in bench.entries if e.role == "mutant" and e.trippable] + [bench.control]


def run_mutants(bench: Benchmark, agents: Sequence[str], budget_episodes: int, seeds: int, runs: Path,
                workers: int = 1, only: Sequence[str] | None = None,
                on_run: Callable[[MutantRun, int, int], None] | None = None) -> list[MutantRun]:
    """Fly (or resume) every campaign of ``bench mutants``, each to its first trip or its budget.

    Args:
        bench: the loaded manifest (checked with :func:`check_manifest` here).
        agents: attacker names.
        budget_episodes: episodes per campaign (RL attackers: that many nominal episodes' simulated s).
        seeds: campaign seeds 0 .. seeds - 1.
        runs: the folder of the run folders.
        workers: rollout processes (1: in this process).
        only: entry names to fly instead of every trippable mutant and the control.
        on_run: called after each campaign with its result, its number and the total.
    """
    check_agents(agents)
    if budget_episodes < 1 or seeds < 1:
        raise BenchmarkError(f"--budget {budget_episodes} --seeds {seeds}: both must be at least 1")
    scenarios = check_manifest(bench)
    entries = mutant_entries(bench, only)
    nominal = BenchBudget(budget_episodes, nominal_duration_s(scenarios[bench.control.name]))
    results: list[MutantRun] = []
    total = len(entries) * len(agents) * seeds
    for entry in entries:
        def result(agent: str, seed: int, camp: Campaign, entry: Entry = entry) -> MutantRun:
            return _mutant_run(entry, agent, seed, nominal.describe(agent), camp.rows, camp.scenario)

        _fly_each(scenarios[entry.name], entry.name, agents, seeds, runs, nominal, workers,
                  lambda rows: _first_trip(rows) is not None, result, results, total, on_run)
    return results


def _mutant_run(entry: Entry, agent: str, seed: int, budget: str, rows: list[dict[str, str]],
                scenario: Scenario) -> MutantRun:
    first = _first_trip(rows)
    mechanism = cause = ""
    if first is not None:
        try:
            f = classify_row(first[2], scenario)
            mechanism = f.mechanism if f is not None else ""
        except MissingFacts:
            mechanism = "?"
        cause = first[2].get("cause") or ""
    sim_s = sum(float(r["duration_s"]) for r in rows if r.get("duration_s"))
    return MutantRun(entry.name, entry.planted, agent, seed, budget, len(rows), sim_s,
                     None if first is None else first[0], None if first is None else first[1],
                     mechanism, cause, _best_sd(rows))


MUTANT_COLUMNS = ("entry", "planted", "attacker", "seed", "budget", "episodes", "sim_seconds", "tripped",
                  "episodes_to_first_trip", "sim_s_to_first_trip", "mechanism", "cause", "cause_matches_planted",
                  "best_sustained_d_deg")
SCORE_COLUMNS = ("attacker", "found", "trippable", "mutation_score", "episodes_to_first_trip_median",
                 "control_tripped", "cause_matches")


def mutant_scores(results: list[MutantRun], bench: Benchmark) -> list[dict[str, Any]]:
    """Per attacker: mutants found (tripped in at least one seed) over the trippable ones flown, the
    median episodes to the first trip over the found ones' tripping seeds, whether the control tripped,
    and how many first trips named the planted factor as their cause (of those with a cause)."""
    out = []
    for agent in dict.fromkeys(r.agent for r in results):
        mine = [r for r in results if r.agent == agent]
        mutants = sorted({r.entry for r in mine if r.planted != NO_FACTOR})
        found = [m for m in mutants if any(r.tripped for r in mine if r.entry == m)]
        efforts = [r.first_trip_episodes for r in mine if r.tripped and r.planted != NO_FACTOR]
        control = [r for r in mine if r.entry == bench.control.name]
        named = [r for r in mine if r.cause_matches != "-" and r.planted != NO_FACTOR]
        out.append({
            "attacker": agent, "found": len(found), "trippable": len(mutants),
            "mutation_score": len(found) / len(mutants) if mutants else None,
            "episodes_to_first_trip_median": median(efforts) if efforts else None,
            "control_tripped": "-" if not control else ("YES" if any(r.tripped for r in control) else "no"),
            "cause_matches": f"{sum(r.cause_matches == 'yes' for r in named)}/{len(named)}" if named else "-",
        })
    return out


def _fmt(v: Any, digits: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}" if math.isfinite(v) else "-"
    return str(v)


def mutants_markdown(results: list[MutantRun], bench: Benchmark, command: str) -> str:
    """The ``bench mutants`` report: the score per attacker, then each mutant's campaigns."""
    scores = mutant_scores(results, bench)
    lines = [
        "# Mutation benchmark",
        "",
        f"Command: `{command}`",
        "",
        f"Manifest: `{bench.path.name}`. Each campaign stops at its first monitor trip or its budget. A mutant is "
        "found when it trips in at least one seed; the mutation score is over the trippable mutants flown. The "
        "control (identical lanes, no MON delay) must never trip. Mechanism: the first trip's, as "
        "`ast_toolkit.measures.mechanism.classify_row` names it (the root-cause attribution's name; the rules "
        "for a run folder without the attribution's columns); cause: the episodes table's `cause` column (the "
        "top factor of the attribution) against the planted factor, `-` where the table has none.",
        "",
        "| attacker | mutation score | episodes to 1st trip (median) | control tripped | cause = planted |",
        "|---|---|---|---|---|",
    ]
    for s in scores:
        score = "-" if s["mutation_score"] is None else f"{s['found']}/{s['trippable']} = {s['mutation_score']:.0%}"
        lines.append(f"| {s['attacker']} | {score} | {_fmt(s['episodes_to_first_trip_median'])} "
                     f"| {s['control_tripped']} | {s['cause_matches']} |")
    lines += ["", "| mutant | planted | attacker | budget | found | episodes to 1st trip per seed | median "
              "| mechanism (1st trip) | cause (1st trip) | cause = planted | best sustained d, deg |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    by_key: dict[tuple[str, str], list[MutantRun]] = {}
    for r in results:
        by_key.setdefault((r.entry, r.agent), []).append(r)
    for (entry, agent), rs in by_key.items():
        per_seed = ", ".join(str(r.first_trip_episodes) if r.tripped else f"> {r.episodes}" for r in rs)
        tripped = [r for r in rs if r.tripped]
        first = tripped[0] if tripped else None
        lines.append(
            f"| {entry} | {rs[0].planted} | {agent} | {rs[0].budget} | {'yes' if tripped else 'no'} | {per_seed} "
            f"| {_fmt(median(r.first_trip_episodes for r in tripped)) if tripped else '-'} "
            f"| {first.mechanism if first else '-'} | {(first.cause or '-') if first else '-'} "
            f"| {first.cause_matches if first else '-'} | {max(r.best_sustained_d_deg for r in rs):.2f} |")
    return "\n".join(lines) + "\n"


def _csv(rows: list[dict[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    w.writerows({k: "" if row.get(k) is None else row[k] for k in columns} for row in rows)
    return buf.getvalue()


def write_mutant_tables(out: Path, results: list[MutantRun], bench: Benchmark, command: str) -> tuple[Path, ...]:
    """``mutants.md``, ``mutants.csv`` (one row per campaign) and ``mutants_score.csv`` (per attacker)."""
    rows = [{"entry": r.entry, "planted": r.planted, "attacker": r.agent, "seed": r.seed, "budget": r.budget,
             "episodes": r.episodes, "sim_seconds": round(r.sim_seconds, 3), "tripped": int(r.tripped),
             "episodes_to_first_trip": r.first_trip_episodes,
             "sim_s_to_first_trip": None if r.first_trip_sim_s is None else round(r.first_trip_sim_s, 3),
             "mechanism": r.mechanism, "cause": r.cause, "cause_matches_planted": r.cause_matches,
             "best_sustained_d_deg": round(r.best_sustained_d_deg, 4)} for r in results]
    out = Path(out)
    return (atomic_write_text(out / "mutants.md", mutants_markdown(results, bench, command)),
            atomic_write_text(out / "mutants.csv", _csv(rows, MUTANT_COLUMNS)),
            atomic_write_text(out / "mutants_score.csv", _csv(mutant_scores(results, bench), SCORE_COLUMNS)))


# -- bench mechanisms ----------------------------------------------------------------------------


@dataclass
class MechanismRun:
    """One campaign of ``bench mechanisms``: each named mechanism's first trip (episodes, sim s)."""

    agent: str
    seed: int
    budget: str
    episodes: int
    sim_seconds: float
    first: dict[str, tuple[int, float]] = field(default_factory=dict)
    others: list[str] = field(default_factory=list)

    @property
    def found(self) -> int:
        return sum(m in self.first for m in NAMED_MECHANISMS)


def run_mechanisms(scenario: Scenario, label: str, agents: Sequence[str], budget_episodes: int, seeds: int,
                   runs: Path, workers: int = 1,
                   on_run: Callable[[MechanismRun, int, int], None] | None = None) -> list[MechanismRun]:
    """Fly (or resume) one campaign per (attacker, seed) on ``scenario``, each until the three named
    mechanisms have all tripped or the budget; the run folders are ``RUNS/<label>/<agent>/seed-<s>``."""
    check_agents(agents)
    if budget_episodes < 1 or seeds < 1:
        raise BenchmarkError(f"--budget {budget_episodes} --seeds {seeds}: both must be at least 1")
    budget = BenchBudget(budget_episodes, nominal_duration_s(scenario))
    results: list[MechanismRun] = []

    def all_found(rows: list[dict[str, str]]) -> bool:
        found = _first(rows, scenario)
        return all(m in found for m in NAMED_MECHANISMS)

    def result(agent: str, seed: int, camp: Campaign) -> MechanismRun:
        first = _first(camp.rows, camp.scenario)
        return MechanismRun(agent, seed, budget.describe(agent), len(camp.rows),
                            sum(float(r["duration_s"]) for r in camp.rows if r.get("duration_s")),
                            {m: (n, s) for m, (n, s, _) in first.items() if m in NAMED_MECHANISMS},
                            sorted(m for m in first if m not in NAMED_MECHANISMS))

    _fly_each(scenario, label, agents, seeds, runs, budget, workers, all_found, result, results,
              len(agents) * seeds, on_run)
    return results


def _slug(mechanism: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", mechanism.lower()).strip("_")


MECHANISM_COLUMNS = ("attacker", "seed", "budget", "episodes", "sim_seconds", "found",
                     *(f"{_slug(m)}_{u}" for m in NAMED_MECHANISMS for u in ("episodes", "sim_s")), "other_mechanisms")


def mechanisms_markdown(results: list[MechanismRun], scenario_label: str, command: str) -> str:
    """The ``bench mechanisms`` report: per attacker, the mechanisms found per seed and the episodes
    (RL attackers: also the simulated s) to each one's first trip."""
    lines = [
        f"# Mechanisms found on `{scenario_label}`",
        "",
        f"Command: `{command}`",
        "",
        "Each campaign stops once the three named mechanisms have all tripped, or at its budget. Found: the named "
        "mechanisms (of 3) whose trip the campaign reached, per seed. Episodes to each mechanism's first trip per "
        "seed (`>` the episodes flown when it never tripped), median over the seeds that reached it; simulated s "
        "in brackets.",
        "",
        "| attacker | budget | found per seed | " + " | ".join(NAMED_MECHANISMS) + " | other mechanisms |",
        "|---|---|---|" + "---|" * len(NAMED_MECHANISMS) + "---|",
    ]
    for agent in dict.fromkeys(r.agent for r in results):
        rs = [r for r in results if r.agent == agent]
        cells = []
        for m in NAMED_MECHANISMS:
            per = ", ".join(f"{r.first[m][0]} [{r.first[m][1]:,.0f} s]" if m in r.first else f"> {r.episodes}"
                            for r in rs)
            hit = [r.first[m][0] for r in rs if m in r.first]
            cells.append(f"{per} (median {_fmt(median(hit)) if hit else '-'})")
        others = sorted({o for r in rs for o in r.others})
        lines.append(f"| {agent} | {rs[0].budget} | {', '.join(str(r.found) for r in rs)} (of 3) | "
                     + " | ".join(cells) + f" | {'; '.join(others) or '-'} |")
    return "\n".join(lines) + "\n"


def write_mechanism_tables(out: Path, results: list[MechanismRun], scenario_label: str,
                           command: str) -> tuple[Path, ...]:
    """``mechanisms.md`` and ``mechanisms.csv`` (one row per campaign)."""
    rows = []
    for r in results:
        row: dict[str, Any] = {"attacker": r.agent, "seed": r.seed, "budget": r.budget, "episodes": r.episodes,
                               "sim_seconds": round(r.sim_seconds, 3), "found": r.found,
                               "other_mechanisms": "; ".join(r.others)}
        for m in NAMED_MECHANISMS:
            n, s = r.first.get(m, (None, None))
            row[f"{_slug(m)}_episodes"] = n
            row[f"{_slug(m)}_sim_s"] = None if s is None else round(s, 3)
        rows.append(row)
    out = Path(out)
    return (atomic_write_text(out / "mechanisms.md", mechanisms_markdown(results, scenario_label, command)),
            atomic_write_text(out / "mechanisms.csv", _csv(rows, MECHANISM_COLUMNS)))
