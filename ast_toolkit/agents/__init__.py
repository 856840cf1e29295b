"""Attackers: search methods over adversary policies (see :mod:`ast_toolkit.agents.base`).

This package is the one list of attackers: it imports every attacker module, each of which
registers its class in :data:`~ast_toolkit.agents.base.AGENTS` with
:func:`~ast_toolkit.agents.base.register`. Who needs the registry imports it from here
(``from ast_toolkit.agents import AGENTS, make_agent``); a new attacker is a new module and one
name below. Attackers import neither the simulator nor JSBSim: they see parameter vectors and
fitness only (:mod:`ast_toolkit.policies` turns a vector into a policy).
"""

from ast_toolkit.agents import (  # noqa: F401  (each registers itself in AGENTS)
    ars,
    cem,
    cma_me,
    cmaes,
    curiosity_es,
    es,
    fd,
    go_explore,
    grid,
    leads,
    map_elites,
    ns_es,
    portfolio,
    ramp,
    random_search,
    sac,
)
from ast_toolkit.agents.base import AGENTS, AgentError, make_agent

__all__ = ["AGENTS", "AgentError", "make_agent"]
