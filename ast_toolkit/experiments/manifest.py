"""The mutation benchmark's manifest: its models, its loader and the check of its scenarios.

**The benchmark.** The manifest (``mutants.toml``) lists scenario files, each an entry with a role:

* ``default``: the default scenario (the toolkit's own, lanes identical, MON sampling up to 5 ms
  late);
* ``control``: no MON delay (``fcc.max_delay_s = 0``) and identical lanes: both lanes compute the
  same function of the same samples, d is exactly 0 and the monitor must never trip (a false alarm);
* ``mutant``: the control with ONE planted difference in one lane (``lane``, MON unless it says
  COM), named by the attribution keys of what differs (``planted``): ``param:<LaneParams field>``,
  or two such keys joined by ``+`` (two parameters off together), or, for a lane flying another law
  (a plug-in or an FMU, ``[fcc.<lane>] law`` or ``fmu``), the factor the attribution of that law
  names for it (``modes``, ``sample:u``, ``sample:q``, ``sample:wow``, ``state:lane``), a defect no
  lane parameter expresses.

A manifest is one *half* of the benchmark (``half``): ``tuning``, the entries the default attacker
is chosen on (``mutants.toml``), or ``held-out``, entries written before any tuning and left alone
since (``scenarios/benchmarks/held_out.toml``, in the repository only: one of its entries flies the
example C law, built from ``examples/fmu_pitch_law/``). The tables say which half they score.

Each entry records whether it can trip at all (``trippable``) and the evidence: for one that can,
a crafted attack (a policy spec, :func:`~ast_toolkit.policies.base.policy_from_spec`) and the
episode seed that trips it (and the trip's time); for one that cannot, the searches that did not
trip it (attacker, budget, seeds, the best sustained d reached) and the argument in ``note``. A
monitor with a 4 deg threshold and 5 confirmation frames rightly tolerates small dissimilarities.

**Where it lives.** The manifest and its scenario files are package data,
``ast_toolkit/data/benchmarks/`` (:data:`MANIFEST_PATH`), so ``ast-toolkit bench mutants`` runs
from an installed wheel in any folder; the default entry's ``../a320_landing.toml`` is the
package's default scenario there. The repository keeps the same files, byte for byte, in
``scenarios/benchmarks/`` beside the other scenarios, for reading and for ``--manifest``; a test
holds the two copies identical.

**Reading it.** :func:`load_manifest` reads the manifest (tomllib, then pydantic in strict mode: an
unknown key, a wrong type or a bad value is a :class:`BenchmarkError` of one line naming the file
and the key); :func:`check_manifest` also loads every scenario and checks that each mutant differs
from the control by exactly its planted key.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ast_toolkit.experiments.runner import scenario_differences
from ast_toolkit.policies.base import Policy, PolicySpecError, policy_from_spec
from ast_toolkit.scenario import LAW_KEYS, LaneParams, Scenario, ScenarioError, load_scenario

#: The benchmark's manifest, installed with the package.
MANIFEST_PATH = Path(__file__).resolve().parents[1] / "data" / "benchmarks" / "mutants.toml"

#: Attribution key of an entry with no planted difference (the control, the default).
NO_FACTOR = "none"
#: Factors a lane flying another law can be planted as (the attribution of
#: :mod:`ast_toolkit.measures.law_attribution` names them).
LAW_FACTORS = ("modes", "sample:u", "sample:q", "sample:wow", "state:lane")

_NAME = r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}$"


class BenchmarkError(ValueError):
    """A bad manifest, scenario or benchmark argument: one line naming the file and the key (exit 2)."""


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
    lane: Literal["mon", "com"] = "mon"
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
        parts = value.split("+")
        params = [p for p in parts if p.startswith("param:") and p.removeprefix("param:") in LaneParams.model_fields]
        law = [p for p in parts if p in LAW_FACTORS]
        if len(params) + len(law) != len(parts) or len(parts) > 2 or (law and len(parts) > 1) or len(set(parts)) < len(parts):
            raise ValueError(f"must be {NO_FACTOR!r}, 'param:<field>', two of them joined by '+', or one of "
                             f"{', '.join(LAW_FACTORS)} (a lane flying another law); the field one of "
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
    def factors(self) -> tuple[str, ...]:
        """The planted attribution keys (empty for the control and the default)."""
        return () if self.planted == NO_FACTOR else tuple(self.planted.split("+"))

    @property
    def factor(self) -> str | None:
        """The planted LaneParams field of a one-parameter mutant; None otherwise."""
        f = self.factors
        return f[0].removeprefix("param:") if len(f) == 1 and f[0].startswith("param:") else None

    def expected_keys(self) -> set[str] | None:
        """The scenario keys a mutant differs from the control in; None: any of its lane's law keys."""
        if any(f in LAW_FACTORS for f in self.factors):
            return None
        return {f"fcc.{self.lane}.{f.removeprefix('param:')}" for f in self.factors}


class Manifest(_Strict):
    """The manifest's content: a description and the entries (TOML ``[[entry]]`` tables)."""

    description: str = Field(default="", max_length=4000)
    half: Literal["tuning", "held-out"] = "tuning"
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


def check_manifest(bench: Benchmark) -> dict[str, Scenario]:
    """Load every entry's scenario and check it against the control; return them by entry name.

    The control must have ``fcc.max_delay_s = 0`` and identical lanes (no override); a mutant must
    differ from the control in exactly ``fcc.<lane>.<its planted fields>``, or, planted as a law
    factor, in its lane's law keys only (``law``, ``fmu``, ...).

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
        want = e.expected_keys()
        law_keys = {f"fcc.{e.lane}.{k}" for k in LAW_KEYS}
        ok = set(diff) == want if want is not None else bool(diff) and set(diff) <= law_keys
        if not ok:
            got = ", ".join(f"{k} ({a!r} -> {b!r})" for k, (a, b) in diff.items()) or "nothing"
            wanted = ", ".join(sorted(want)) if want is not None else f"the law keys of [fcc.{e.lane}]"
            raise BenchmarkError(f"{bench.path}: entry {e.name!r} ({e.scenario}): must differ from the control in "
                                 f"{wanted} only (its planted {e.planted}); it differs in {got}")
    return scenarios
