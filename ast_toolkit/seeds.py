"""The seed streams: part of the reproducibility contract.

Every random number a campaign draws comes from one of the streams below, each seeded from the
campaign seed or an episode seed and a fixed salt, never from the time or a global generator. So an
episode is a function of (scenario, policy, episode seed) alone, in any worker, in any order, on
every backend, and a campaign is a function of (scenario, campaign seed). Changing a salt changes
every result that stream feeds: it is a change of the contract, and of the committed reference data.

========================  ===============================================  ==========================================
stream                    seeded from                                      what it draws
========================  ===============================================  ==========================================
episode seed              ``SeedSequence([campaign seed, i])``              the seed of the campaign's candidate i
                          (:func:`episode_seed`)                           (unless the candidate carries its own)
dispersion                ``default_rng(episode seed)``                    the episode's start: the scenario's
                                                                           dispersion (height, speed, ...)
policy                    ``default_rng([episode seed, POLICY])``          the policy's own noise during the episode
                                                                           (``Policy.reset``)
attacker                  ``SeedSequence([campaign seed, AGENT])``          the attacker's generator (``Agent.rng``):
                                                                           populations, perturbations, arms
portfolio arm i           ``SeedSequence([a draw of the attacker's, i])``   arm i's own generator
branch segment            ``default_rng([segment seed, SEGMENT])``          a Go-Explore segment's action noise,
                                                                           restarted with the segment
SAC replay sampling       ``SeedSequence([attacker seed, SAC_SAMPLING])``  minibatches of the replay buffer
RAMP                      ``SeedSequence([attacker seed, RAMP])``          3 states: the state samples, the
                                                                           explorer's and the imitation
                                                                           classifier's weights
LEADS                     ``SeedSequence([attacker seed, LEADS])``         3 states: the successor net's weights,
                                                                           its bootstrap actions, its minibatches
Curiosity-ES (torch)      ``SeedSequence([generator state, inc,             the curiosity model's torch generator,
                          CURIOSITY_TORCH])``                              without drawing from the ES's
portfolio arm i's         ``SeedSequence([arm i's seed, i, COVERAGE])``    the scrambling of the arm's Sobol' or
coverage                                                                   Halton sequence (its flat-fitness cover),
                                                                           or its novelty search's draws
========================  ===============================================  ==========================================

The attacker seed of SAC, RAMP and LEADS is the first draw of the attacker's generator
(``Agent.rng.integers(2**31 - 1)``). The salts are small integers or words in hex (``0xA6E``: "AgEnt",
``0x5E6``: "SEGment") chosen once; only their being distinct within a seed matters.
"""

from __future__ import annotations

import numpy as np

#: Salt of the attacker's generator, with the campaign seed.
AGENT = 0xA6E
#: Salt of the policy's generator in an episode, with the episode seed.
POLICY = 1
#: Salt of a branch segment's generator, with the segment's seed.
SEGMENT = 0x5E6
#: Salt of SAC's replay sampling, with the attacker seed.
SAC_SAMPLING = 1
#: Salt of RAMP's streams, with the attacker seed.
RAMP = 2
#: Salt of LEADS's streams, with the attacker seed.
LEADS = 3
#: Salt of Curiosity-ES's torch generator, with its generator's state.
CURIOSITY_TORCH = 7
#: Salt of a portfolio arm's low-discrepancy coverage, with the arm's seed and index.
COVERAGE = 0xC0E


def episode_seed(campaign_seed: int, index: int) -> int:
    """The episode seed of candidate ``index`` (counted from 0 over all generations) of a campaign
    seeded ``campaign_seed``."""
    return int(np.random.SeedSequence([campaign_seed, index]).generate_state(1)[0])
