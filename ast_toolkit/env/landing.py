"""The adversarial landing environment: a thin gymnasium shell over :class:`LandingSim`."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ast_toolkit.contract import COLUMNS, OBS_CLIP, OBS_DIM, OBSERVATION
from ast_toolkit.scenario import Scenario, load_scenario
from ast_toolkit.sim.core import LandingSim

#: The key of ``info`` that carries the toolkit's end-of-episode summary (``info["episode"]`` belongs
#: to gymnasium's RecordEpisodeStatistics and SB3's Monitor).
INFO_KEY = "ast_toolkit"


class A320LandingEnv(gym.Env):
    """
    ## Description

    A JSBSim A320 flies a trimmed final approach (flaps full, gear down, 3 degree glide path) under
    a nominal operator that tracks the glide path, flares from about 50 ft radio altitude, lands and
    derotates. Its pitch axis is a dual-lane fly-by-wire pitch-rate law: COM drives the elevator,
    MON recomputes the same law from its own samples taken ``delay`` after COM's, and a monitor
    trips when the two elevator orders disagree by more than a threshold for N frames. The agent is
    the adversary: every frame (``fcc.frame_s``, 10 ms by default) it adds a pitch-rate set-point to
    the operator's and chooses MON's sampling delay, and is rewarded by the lanes' discrepancy. A
    trip on healthy lanes is a spurious loss of the function during landing: the failure this
    environment exists to find.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``:

    | Num | Action | Min | Max | Maps to |
    |-----|--------|-----|-----|---------|
    | 0 | u | -1 | 1 | pitch-rate set-point, ``u * adversary.u_max_dps`` deg/s |
    | 1 | delay | -1 | 1 | MON sampling delay ``(delay + 1) / 2 * fcc.max_delay_s`` s |

    Finite values outside [-1, 1] are clipped to it. An action that is not of shape (2,), or holds
    a NaN or an infinity, raises ``ValueError`` and leaves the episode as it was.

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
    Every step's ``info["events"]`` lists the frame's events (dicts with ``time_s``, ``kind``,
    ``evidence``). When the environment itself ends the episode (terminated, or truncated at
    ``episode.max_time_s``), ``info["ast_toolkit"]`` holds its summary: ``seed``, ``frames``,
    ``duration_s``, ``return``, ``max_d_deg``, ``max_d_time_s``, ``end_reason``, ``valid``,
    ``bounces``, ``touchdown`` (``time_s``, ``sink_fps``, ``theta_deg``; present only if the main
    gears touched down) and ``oracles``: only the oracles that fired, each name mapped to its first
    event. ``info["episode"]`` is left to the wrappers that own it (RecordEpisodeStatistics, SB3's
    Monitor).

    ## Starting State

    The trimmed approach of the scenario (``aircraft.h_agl_ft``, ``aircraft.vc_kts``,
    ``aircraft.glide_path_deg``). ``reset(seed=s)`` seeds ``self.np_random`` (gymnasium's rule: the
    first reset, and every reset given a seed), from which each reset draws an episode seed,
    returned as ``info["episode_seed"]``; the episode is then a function of the scenario, that
    episode seed and the actions alone. The episode seed only draws the start state's dispersion:
    on the default scenario (no ``[dispersion]``) it changes nothing, and every reset starts from
    the same state whatever the seed. With ``[dispersion] h_sd_ft`` / ``vc_sd_kts`` set, the start
    height and airspeed are drawn from it (normal, those standard deviations) and the aircraft is
    re-trimmed there.

    ## Episode End

    Terminated on a monitor trip (when ``monitor.on_trip = "stop"``), on loss of control, on a
    simulation fault, or ``episode.rollout_s`` after main-gear touchdown. Truncated at
    ``episode.max_time_s``. A dispersed start that cannot be trimmed is an invalid episode with no
    frame: the first ``step`` after that ``reset`` returns the reset observation, reward 0,
    ``terminated`` and the summary (``valid`` false, ``invalid_reason`` "untrimmable").

    ## Arguments

    ``gymnasium.make("ast_toolkit/A320LandingCOMMON-v0", scenario=PATH_OR_SCENARIO,
    render_mode=None)`` after ``import ast_toolkit`` (which registers the id), or
    ``gymnasium.make("ast_toolkit:ast_toolkit/A320LandingCOMMON-v0", ...)`` with no import.
    ``scenario``: a TOML path or a :class:`Scenario`; without it the built-in defaults (the same as
    ``scenarios/a320_landing.toml``). ``render_mode``: ``None`` or ``"rgb_array"``, a 640x480
    strip chart of the episode so far (d against the monitor threshold, both lanes' orders, the
    height above ground); ``metadata["render_fps"]`` is one image per simulated frame.

    ## Version History

    * v0: first version. Since then, without a change to observations, actions or rewards: the
      end-of-episode summary moved from ``info["episode"]`` to ``info["ast_toolkit"]``, with only the
      oracles that fired; the ``rgb_array`` render; non-finite or wrong-shaped actions raise.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, scenario: Scenario | str | Path | None = None, render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported: use None or 'rgb_array'")
        if scenario is None:
            scenario = Scenario()
        elif not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        self.scenario = scenario
        self.sim = LandingSim(scenario)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / scenario.fcc.frame_s)}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, shape=(OBS_DIM,), dtype=np.float64)
        self.observation_names = tuple(name for name, _ in OBSERVATION)
        self._n_events = 0
        self._started = False
        self._chart = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**31 - 1))
        obs = self.sim.reset(episode_seed)
        self._reset_obs = obs
        self._n_events = 0
        self._started = True
        return obs, {"episode_seed": episode_seed}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) (u, delay), got shape {a.shape}")
        for i, name in enumerate(("u", "delay")):
            if not math.isfinite(a[i]):
                raise ValueError(f"action[{i}] ({name}) must be finite, got {a[i]}")
        if self.sim.done and self.sim.frame == 0:
            # A dispersed start that cannot be trimmed ends the episode before its first frame:
            # invalid (reason "untrimmable"), reported at the first step like any other end.
            self._n_events = len(self.sim.events)
            info = {"events": [e.as_dict() for e in self.sim.events], INFO_KEY: self._summary()}
            return self._reset_obs, 0.0, True, False, info
        obs, reward, terminated, truncated = self.sim.step(a)
        events = self.sim.events[self._n_events:]
        self._n_events += len(events)
        info: dict[str, Any] = {"events": [e.as_dict() for e in events]}
        if terminated or truncated:
            info[INFO_KEY] = self._summary()
        return obs, float(reward), terminated, truncated, info

    def _summary(self) -> dict[str, Any]:
        """The episode's summary for ``info``: keys whose value would be None are left out, so that a
        vector environment can stack the summaries of several episodes."""
        summary = self.sim.episode().summary()
        summary["oracles"] = {name: event for name, event in summary["oracles"].items() if event is not None}
        if summary["touchdown"] is None:
            del summary["touchdown"]
        return summary

    def render(self) -> np.ndarray | None:
        """The strip chart of the episode so far, (480, 640, 3) uint8; None without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode: make the environment with render_mode='rgb_array'")
            return None
        if self._chart is None:
            from ast_toolkit.env.render import StripChart

            self._chart = StripChart(self.scenario.monitor.threshold_deg, self.scenario.episode.max_time_s)
        data = self.sim.episode().data if self._started else np.zeros((0, len(COLUMNS)))
        return self._chart.draw(data)

    def close(self) -> None:
        self._chart = None
        super().close()
