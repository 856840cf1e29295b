"""ast_toolkit: adaptive stress testing of a COM/MON fly-by-wire pitch law on a JSBSim A320 landing.

Packages named by their job, each importing only from the layers below it (``tests/test_layers.py``):

* the foundation: ``contract`` (observation, action, episode columns, oracle names), ``fileio``,
  ``seeds`` (the seed streams of the reproducibility contract), ``requirements``, ``scenario``
  (validated TOML), ``lanes`` (the pitch law), ``policies`` and ``runfolder`` (the run-folder format);
* ``measures`` (fitness, behaviour, trip facts, root cause, mechanism) and ``traces`` (MCAP);
* ``sim`` (aircraft, operator, lanes in the loop, oracles; ``sim.core.rollout`` is the fast path);
* ``evaluation`` (processes, Ray), ``env`` (the gymnasium shell) and ``agents`` (the attackers,
  which never load the simulator);
* ``campaign`` (the generation loop and its run folder), ``analysis`` (reports from run folders),
  ``experiments`` (compare, benchmarks, throughput) and ``cli``.

Importing the package registers the gymnasium environment :data:`ENV_ID` by its entry-point string
(neither the environment module nor JSBSim is imported until ``gymnasium.make``), so
``gymnasium.make("ast_toolkit/A320LandingCOMMON-v0")`` works after ``import ast_toolkit``, and
``gymnasium.make("ast_toolkit:ast_toolkit/A320LandingCOMMON-v0")`` works with no import at all.
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

#: The gymnasium id of the adversarial landing environment (:class:`ast_toolkit.env.landing.A320LandingEnv`).
ENV_ID = "ast_toolkit/A320LandingCOMMON-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="ast_toolkit.env.landing:A320LandingEnv")
