"""Adversary policies: what the simulator flies and what the attackers search over.

One layer over :mod:`ast_toolkit.contract`, importing nothing else of the package:

* :mod:`~ast_toolkit.policies.base`: :class:`Policy`, its spec (:meth:`Policy.spec`,
  :func:`policy_from_spec`, the registry :data:`POLICIES`) and the frame's Nyquist helpers;
* :mod:`~ast_toolkit.policies.nominal`: :class:`ConstantPolicy` and :data:`NOMINAL`;
* :mod:`~ast_toolkit.policies.attacks`: the scripted attacks (:data:`ATTACKS`);
* :mod:`~ast_toolkit.policies.event`: event-timed phases (:class:`~ast_toolkit.policies.event.EventPolicy`);
* :mod:`~ast_toolkit.policies.branch`: the branching search's open-loop chains of sticky segments;
* :mod:`~ast_toolkit.policies.families`: the input families engineers test first (square waves and
  bang-bang, steps, pulses and doublets, the 3-2-1-1, sticky piecewise signals), each one
  :class:`~ast_toolkit.policies.families.WaveformPolicy`;
* :mod:`~ast_toolkit.policies.battery`: the scripted attacks engineers fly first, in order, and the
  one-number parameterisation that names them;
* :mod:`~ast_toolkit.policies.params`: the parameterisations, a flat vector theta to a policy.

Each module registers its classes in :data:`POLICIES` as they are defined; importing the package
imports all of them, so :func:`policy_from_spec` knows every kind.
"""

from ast_toolkit.policies import attacks, base, battery, branch, event, families, nominal, params
from ast_toolkit.policies.base import POLICIES, Policy, PolicySpecError, policy_from_spec
from ast_toolkit.policies.nominal import NOMINAL, ConstantPolicy

__all__ = [
    "NOMINAL",
    "POLICIES",
    "ConstantPolicy",
    "Policy",
    "PolicySpecError",
    "attacks",
    "base",
    "battery",
    "branch",
    "event",
    "families",
    "nominal",
    "params",
    "policy_from_spec",
]
