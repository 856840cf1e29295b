"""The runner of the experiments: one campaign per (attacker, seed), flown or resumed.

``compare``, ``bench mutants`` and ``bench mechanisms`` all fly the same grid: for each attacker,
for each seed 0 .. K-1, one :class:`~ast_toolkit.campaign.Campaign` in its own run folder, named by
:func:`run_dir_for`. :func:`fly_each` walks that grid on one evaluator, and :func:`fly_or_resume`
decides for one folder:

* no run in the folder: the campaign is started, on the scenario with the attacker, the seed and
  the budget set (:meth:`Budget.updates`);
* a run in it: it is resumed, with the budget of this command, so an interrupted command run
  again continues where it stopped, and a larger budget extends a finished campaign. With
  ``keep_finished`` a campaign that finished at this very budget is not opened at all (its run
  folder alone answers); with ``same_search`` a folder holding a campaign of another scenario,
  attacker or search setting is refused rather than continued (:func:`same_campaign`).

A campaign then flies to its budget (:meth:`Campaign.run <ast_toolkit.campaign.Campaign.run>`), or,
given a stop rule, generation by generation until the rule holds on its episodes-table rows or the
budget is spent (:meth:`Campaign.step <ast_toolkit.campaign.Campaign.step>`: without the stop on
mostly invalid episodes and the ``failed`` mark on an exception that ``run`` adds); either way
run.json says ``finished`` after it.

**Budgets** (:class:`Budget`) are the same for every campaign of a command: episodes, or
environment steps (frames of ``fcc.frame_s``, a ``campaign.sim_seconds`` budget, fair between
attackers whose episodes end early and those whose episodes do not). The benchmarks give the RL
attackers (those built on :class:`~ast_toolkit.agents.sac.SAC`, whose episodes are steps of
training) the same simulated time as an episodes budget instead: the budget times the duration of
the scenario's nominal episode (:func:`nominal_duration_s`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ast_toolkit import runfolder as rf
from ast_toolkit.agents import AGENTS, AgentError
from ast_toolkit.agents.sac import SAC
from ast_toolkit.campaign import Campaign, CampaignError
from ast_toolkit.evaluation.base import Evaluator
from ast_toolkit.evaluation.local import make_evaluator
from ast_toolkit.policies import NOMINAL
from ast_toolkit.scenario import Scenario
from ast_toolkit.sim.core import rollout

#: A stop rule: called with a campaign's episodes-table rows after each generation (and before the
#: first), True stops it there.
Stop = Callable[[Sequence[rf.EpisodeRow]], bool]

#: Called with (attacker, seed, campaign).
OnCampaign = Callable[[str, int, Campaign], None]


def is_rl(agent: str) -> bool:
    """Whether ``agent`` is one of the RL attackers (built on SAC: sac, ramp_kl, ramp_w, leads)."""
    return agent in AGENTS and issubclass(AGENTS[agent], SAC)


def check_agents(names: Sequence[str], given: str | None = None) -> None:
    """Refuse an empty list or a name that is no attacker.

    Args:
        names: attacker names.
        given: the ``--agents`` text as the user typed it, for the message (default: the names
            joined by commas).

    Raises:
        AgentError: one line naming the unknown names and the allowed ones.
    """
    unknown = [a for a in names if a not in AGENTS]
    if not names or unknown:
        shown = ",".join(names) if given is None else given
        raise AgentError(f"--agents {shown!r}: unknown attacker(s) {', '.join(unknown) or '(none given)'}; "
                         f"allowed: {', '.join(sorted(AGENTS))}")


def nominal_duration_s(scenario: Scenario) -> float:
    """Simulated duration of the scenario's nominal episode (seed 0, no attack), s."""
    return rollout(NOMINAL, scenario, 0).duration_s


@dataclass(frozen=True)
class Budget:
    """The budget of every campaign of one command: ``episodes`` or ``steps`` (the other 0)."""

    episodes: int = 0
    """episodes per campaign"""
    steps: int = 0
    """environment steps (frames of ``fcc.frame_s``) per campaign instead, as ``campaign.sim_seconds``"""
    rl_episode_s: float = 0.0
    """with an episodes budget, > 0: the RL attackers (:func:`is_rl`) get ``episodes * rl_episode_s``
    simulated s instead (the nominal episode's duration, :func:`nominal_duration_s`), s"""

    def __post_init__(self) -> None:
        if (self.episodes > 0) == (self.steps > 0) or min(self.episodes, self.steps) < 0:
            raise ValueError(f"a budget is in episodes or in steps: episodes={self.episodes}, steps={self.steps}")
        if self.rl_episode_s < 0 or (self.rl_episode_s and self.steps):
            raise ValueError(f"rl_episode_s={self.rl_episode_s}: > 0 with an episodes budget only")

    def _rl(self, agent: str | None) -> bool:
        return bool(self.rl_episode_s) and agent is not None and is_rl(agent)

    def recorded(self, scenario: Scenario, agent: str | None = None) -> dict[str, Any]:
        """The budget of ``agent``'s campaign as its run.json records it (``episodes``, ``sim_seconds``);
        ``agent`` None: an attacker that is not RL."""
        if self._rl(agent):
            return {"episodes": 0, "sim_seconds": self.episodes * self.rl_episode_s}
        return {"episodes": self.episodes, "sim_seconds": self.steps * scenario.fcc.frame_s}

    def updates(self, scenario: Scenario, agent: str | None = None) -> dict[str, Any]:
        """The scenario keys that set this budget (``campaign.episodes``, ``campaign.sim_seconds``)."""
        return {f"campaign.{k}": v for k, v in self.recorded(scenario, agent).items()}

    def describe(self, scenario: Scenario, agent: str | None = None) -> str:
        """The budget in words, for a table."""
        if self._rl(agent):
            return f"{self.episodes * self.rl_episode_s:,.0f} simulated s"
        if self.steps:
            return f"{self.steps:,} environment steps ({self.steps * scenario.fcc.frame_s:g} simulated s)"
        return f"{self.episodes} episodes"


def run_dir_for(runs: Path, agent: str, seed: int, label: str | None = None) -> Path:
    """The run folder of one campaign: ``RUNS/<agent>/seed-<s>``, or with a ``label`` (the benchmarks'
    entry or scenario) ``RUNS/<label>/<agent>/seed-<s>``."""
    base = Path(runs) if label is None else Path(runs) / label
    return base / agent / f"seed-{seed}"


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


def _search(scenario: Scenario) -> dict[str, Any]:
    """The campaign keys that make the search what it is (not its budget, nor where it flies)."""
    keys = scenario.campaign.model_dump()
    for k in ("episodes", "sim_seconds", "workers", "backend", "address"):
        keys.pop(k, None)
    return keys


def same_campaign(a: Scenario, b: Scenario) -> bool:
    """Whether two scenarios fly the same campaign: the same aircraft, lanes, oracles and search
    (attacker, seed, parameterisation, hyper-parameters), whatever their name, budget or backend."""
    return not scenario_differences(a, b) and _search(a) == _search(b)


def sim_seconds(rows: Sequence[rf.EpisodeRow]) -> float:
    """The simulated time of these episodes, s (rows without a duration left out)."""
    return sum(d for r in rows if (d := r.number("duration_s")) is not None)


def fly_or_resume(scenario: Scenario, run_dir: Path, agent: str, seed: int, budget: Budget, evaluator: Evaluator,
                  *, keep_finished: bool = False, same_search: bool = False, stop: Stop | None = None,
                  on_start: OnCampaign | None = None) -> Campaign | None:
    """Start ``agent``'s campaign of ``seed`` on ``scenario`` in ``run_dir``, or resume the one there,
    and fly it (the rules: the module docstring).

    Args:
        scenario: what the campaigns fly (its ``[campaign]`` section the search, but for the
            attacker, the seed and the budget).
        run_dir: the campaign's run folder (:func:`run_dir_for`).
        agent: attacker name.
        seed: campaign seed.
        budget: the command's budget.
        evaluator: where the rollouts fly (left open).
        keep_finished: leave a campaign that finished at this budget unopened (and return None).
        same_search: refuse a folder holding a campaign of another scenario, attacker or search setting.
        stop: fly generation by generation until ``stop(rows)`` instead of to the budget.
        on_start: called with (agent, seed, campaign) before it flies.

    Returns:
        The campaign, flown; None when ``keep_finished`` left it alone.

    Raises:
        CampaignError: a run folder that cannot be started or resumed, or (``same_search``) holds another
            campaign; one line naming the folder.
        CampaignStopped: (without ``stop``) most of its episodes invalid.
    """
    keys = budget.updates(scenario, agent)
    wanted = scenario.with_updates({"campaign.agent": agent, "campaign.seed": seed, **keys})
    if rf.holds_run(run_dir):
        if keep_finished and (run_dir / rf.RUN_FILE).is_file():
            try:
                status = rf.read_run_json(run_dir)
            except rf.RunFolderError as err:  # torn, or of a newer version
                raise CampaignError(str(err)) from None
            if status["status"] == "finished" and status["budget"] == budget.recorded(scenario, agent):
                return None
        camp = Campaign.resume(run_dir, keys, evaluator)
        if same_search and not same_campaign(camp.scenario, wanted):
            camp.release()
            raise CampaignError(f"{run_dir}: holds a campaign of another scenario, attacker or search setting; "
                                "remove it or choose another --runs")
    else:
        camp = Campaign.start(wanted, run_dir, evaluator)
    if on_start is not None:
        on_start(agent, seed, camp)
    if stop is None:
        camp.run()
        return camp
    try:
        while camp.budget_left and not stop(camp.rows):
            camp.step(evaluator)
    except BaseException:
        camp.release()
        raise
    camp.finish()  # stopped early or at the budget: run.json says it is done
    return camp


def local_evaluator(scenario: Scenario, workers: int) -> Evaluator:
    """The benchmarks' evaluator: one worker flies in this process, more in worker processes."""
    return make_evaluator(scenario, 1, "serial") if workers == 1 else make_evaluator(scenario, workers, "process")


def fly_each(scenario: Scenario, agents: Sequence[str], seeds: int, budget: Budget, runs: Path,
             evaluator: Callable[[], Evaluator], *, label: str | None = None, keep_finished: bool = False,
             same_search: bool = False, stop: Stop | None = None, on_start: OnCampaign | None = None,
             on_done: OnCampaign | None = None) -> None:
    """Fly (or resume) one campaign per (attacker, seed), attacker by attacker, seeds 0 .. ``seeds`` - 1,
    in :func:`run_dir_for` (``runs``, ``label``), with :func:`fly_or_resume`.

    Args:
        evaluator: makes the evaluator every campaign flies on; closed at the end.
        on_done: called with (agent, seed, campaign) after each campaign flown (not after one that
            ``keep_finished`` left alone).
        scenario, agents, seeds, budget, runs, label, keep_finished, same_search, stop, on_start: as for
            :func:`fly_or_resume` and :func:`run_dir_for`.
    """
    ev = evaluator()
    try:
        for agent in agents:
            for seed in range(seeds):
                camp = fly_or_resume(scenario, run_dir_for(runs, agent, seed, label), agent, seed, budget, ev,
                                     keep_finished=keep_finished, same_search=same_search, stop=stop, on_start=on_start)
                if camp is not None and on_done is not None:
                    on_done(agent, seed, camp)
    finally:
        ev.close()
