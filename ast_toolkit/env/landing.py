"""The adversarial landing environment: a thin gymnasium shell over :class:`LandingSim`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ast_toolkit.scenario import Scenario, load_scenario
from ast_toolkit.sim.core import OBS_CLIP, OBS_DIM, OBSERVATION, LandingSim


class A320LandingEnv(gym.Env):
    """
    ## Description

    A JSBSim A320 flies a trimmed final approach (flaps full, gear down, 3 degree glide path) under
    a nominal operator that tracks the glide path, flares from about 50 ft radio altitude, lands and
    derotates. Its pitch axis is a dual-lane fly-by-wire pitch-rate law: COM drives the elevator,
    MON recomputes the same law from its own samples taken ``delay`` after COM's, and a monitor
    trips when the two elevator orders disagree by more than a threshold for N frames. The agent is
    the adversary: every 10 ms frame it adds a pitch-rate set-point to the operator's and chooses
    MON's sampling delay, and is rewarded by the lanes' discrepancy. A trip on healthy lanes is a
    spurious loss of the function during landing: the failure this environment exists to find.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``:

    | Num | Action | Min | Max | Maps to |
    |-----|--------|-----|-----|---------|
    | 0 | u | -1 | 1 | pitch-rate set-point, ``u * adversary.u_max_dps`` deg/s |
    | 1 | delay | -1 | 1 | MON sampling delay ``(delay + 1) / 2 * fcc.max_delay_s`` s |

    ## Observation Space

    ``Box(-10, 10, (17,), float64)``, each entry a physical value divided by a scale:

    | Num | Observation | Scale |
    |-----|-------------|-------|
    | 0 | height above ground (CG), ft | 1000 |
    | 1 | vertical speed, ft/s | 20 |
    | 2 | calibrated airspeed, kt | 150 |
    | 3 | pitch attitude, deg | 10 |
    | 4 | pitch rate, deg/s | 5 |
    | 5 | angle of attack, deg | 10 |
    | 6 | load factor, g | 1 |
    | 7 | main gear on ground (0/1) | 1 |
    | 8 | time, s | 100 |
    | 9-10 | COM and MON elevator orders, deg | 20 |
    | 11 | discrepancy d, deg | monitor threshold |
    | 12-13 | COM and MON integrators, deg | 20 |
    | 14-15 | COM and MON modes (0 FLIGHT, 1 FLARE, 2 GROUND) | 2 |
    | 16 | monitor counter, frames | monitor confirm_frames |

    ## Rewards

    ``r_t = d_t = |order_COM - order_MON|`` in degrees, every frame (the seeds' extrinsic reward).
    ``info`` carries the frame's events (``events``: list of dicts with time, kind, evidence) and,
    at the episode's end, the summary (``episode``: oracles fired, touchdown, bounces).

    ## Starting State

    The trimmed approach of the scenario (height, airspeed, glide path); with ``[dispersion]`` set,
    height and airspeed are drawn from ``self.np_random`` and the aircraft re-trimmed.

    ## Episode End

    Terminated on a monitor trip (when ``monitor.on_trip = "stop"``), on loss of control, on a
    simulation fault, or ``episode.rollout_s`` after main-gear touchdown. Truncated at
    ``episode.max_time_s``.

    ## Arguments

    ``gymnasium.make("ast_toolkit/A320LandingCOMMON-v0", scenario=PATH_OR_SCENARIO)``; without
    ``scenario`` the built-in defaults (the same as ``scenarios/a320_landing.toml``).

    ## Version History

    * v0: first version.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | str | Path | None = None, render_mode: str | None = None):
        if scenario is None:
            scenario = Scenario()
        elif not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        self.scenario = scenario
        self.sim = LandingSim(scenario)
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, shape=(OBS_DIM,), dtype=np.float64)
        self.observation_names = tuple(name for name, _ in OBSERVATION)
        self._n_events = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**31 - 1))
        obs = self.sim.reset(episode_seed)
        self._n_events = 0
        return obs, {"episode_seed": episode_seed}

    def step(self, action):
        obs, reward, terminated, truncated = self.sim.step(np.asarray(action, dtype=np.float64))
        events = self.sim.events[self._n_events:]
        self._n_events += len(events)
        info: dict[str, Any] = {"events": [e.as_dict() for e in events]}
        if terminated or truncated:
            info["episode"] = self.sim.episode().summary()
        return obs, float(reward), terminated, truncated, info
