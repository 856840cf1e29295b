"""The one simulation core: aircraft + operator + two lanes + monitor + oracles, frame by frame.

:class:`LandingSim` is stepped one 10 ms frame at a time with an adversary action; the gymnasium
environment is a thin shell over it, and :func:`rollout` is the fast path campaigns use, on one
simulator per scenario and process (:func:`get_sim`). No physics lives anywhere else; the lane laws
it runs are the scenario's (:func:`ast_toolkit.lanes.lane_law`: the built-in pitch law, a plug-in or an
FMU, each behind the contract of :mod:`ast_toolkit.lanelaw`, so the attribution can re-run a lane offline), the
oracles it runs on every frame's state are :mod:`ast_toolkit.sim.oracles`, and the checks the CLI
runs on a scenario before anything flies are :mod:`ast_toolkit.sim.preflight`.

Timing inside frame k (``t_k = k * frame_s``, ``dt`` = the MON delay chosen by the action):

1. The operator reads the true state at ``t_k`` and outputs its set-point. The pilot command is a
   continuous, piecewise-linear signal whose knots are the frames' decisions: it goes from the
   previous decision at ``t_k`` to this frame's decision at ``t_{k+1}``.
   The adversary's input ``u * adversary.u_max_dps`` joins the operator's set-point there; with
   ``adversary.input_bandwidth_hz`` f > 0 it first passes a first-order low-pass discretised at
   the frame T with the exact zero-order-hold pole a = exp(-2 pi f T): the input at the knot
   ``t_{k+1}`` is ``u_f(k) = a u_f(k-1) + (1 - a) u(k)``, ``u_f(-1) = 0`` each episode (the
   ``u_adv_dps`` column records u_f, ``action_u`` the policy's u).
2. COM samples the command and the sensors at ``t_k``, computes its order, which drives the elevator
   for the whole frame.
3. JSBSim integrates the frame in ``substeps`` steps; the sensors are read at the two integration
   steps around ``t_k + dt`` and linearly interpolated there, so a sub-frame delay has its physical
   effect. MON samples the command and those sensors at ``t_k + dt`` and computes its order.
4. d = |order_COM - order_MON| feeds the monitor; the oracles check the state at ``t_{k+1}``.

Every frame integrates exactly ``substeps`` JSBSim steps, whatever the delay in [0, max_delay_s].

Invalid episodes: an episode the simulation cannot stand for ends with a ``sim_fault`` event whose
evidence has ``reason`` and ``frame`` (the frame index): ``untrimmable`` (the dispersed start cannot
be trimmed; the episode has no frame, frame 0), ``nonfinite_action`` (the adversary's action at that
frame was NaN or infinite; the frame is not flown), ``lane_fault`` (a lane's law could not compute
the frame, :class:`~ast_toolkit.lanelaw.LaneFault`, or gave an order that is not finite on finite
samples; evidence ``lane`` and ``message``; the frame is not recorded), ``nonfinite_state`` (the state after the frame
is not finite) or ``divergence`` (height below -20 ft or pitch beyond 90 deg after the frame). Such an
episode is never a finding (:attr:`~ast_toolkit.contract.Episode.valid` is False). An action
that is not two numbers is a programming error: :meth:`LandingSim.step` raises ValueError.

Each :class:`LandingSim` owns its aircraft (its own JSBSim executive): simulators never share one.
"""

from __future__ import annotations

import math

import numpy as np

import ast_toolkit.seeds as seeds
from ast_toolkit.contract import (
    COLUMNS,
    OBS_CLIP,
    OBS_DIM,
    OBSERVATION,
    ORACLES,
    Episode,
    Event,
    Mode,
)
from ast_toolkit.lanelaw import LaneFault
from ast_toolkit.lanes import Monitor, lane_laws, mode_integrator, signal_reader
from ast_toolkit.policies import Policy
from ast_toolkit.scenario import Scenario
from ast_toolkit.sim import properties as P
from ast_toolkit.sim.aircraft import Aircraft, TrimError
from ast_toolkit.sim.operator import Operator
from ast_toolkit.sim.oracles import AircraftState, hard_landing, loss_of_control, state_fault, tail_strike

# The pre-flight checks, importable from here as well as from their own module.
from ast_toolkit.sim.preflight import approach_time_warning as approach_time_warning
from ast_toolkit.sim.preflight import check_nominal_trim as check_nominal_trim

RAD2DEG = 180.0 / math.pi
M2FT = 1.0 / 0.3048


class LandingSim:
    """The system under test, stepped frame by frame.

    Args:
        scenario: a validated scenario.
        aircraft: the JSBSim aircraft to fly (it must not fly for another simulator); by default a
            new one, this simulator's own.
    """

    def __init__(self, scenario: Scenario, aircraft: Aircraft | None = None):
        self.scenario = scenario
        self.aircraft = aircraft or Aircraft(scenario.aircraft)
        fcc = scenario.fcc
        self.frame_s = fcc.frame_s
        self.substeps = scenario.substeps
        self.dt_s = self.aircraft.dt_s
        self.laws = lane_laws(scenario)
        self.com = self.laws["com"].create()
        self.mon = self.laws["mon"].create()
        # Each lane's exposed signals, recorded every frame; the (mode, integrator) among them fill
        # the lane's columns.
        self._signal_names = {name: self.laws[name].signals for name in ("com", "mon")}
        self._read_com, self._com_keys = signal_reader(self.com, self._signal_names["com"])
        self._read_mon, self._mon_keys = signal_reader(self.mon, self._signal_names["mon"])
        self._unexposed = -1 in self._com_keys + self._mon_keys  # a lane without its mode or integrator

        self._com_order = self._mon_order = 0.0
        self._com_state = self._mon_state = (0.0, 0.0)
        self.monitor = Monitor(scenario.monitor)
        self.operator = Operator(scenario.operator, fcc.frame_s)
        self.max_frames = int(math.ceil(scenario.episode.max_time_s / fcc.frame_s))
        bandwidth_hz = scenario.adversary.input_bandwidth_hz
        # The exact zero-order-hold discretisation of du_f/dt = 2 pi f (u - u_f) over one frame.
        self._u_pole = math.exp(-2.0 * math.pi * bandwidth_hz * fcc.frame_s) if bandwidth_hz else None
        scales = dict(OBSERVATION)
        scales["d_deg"] = scenario.monitor.threshold_deg
        scales["monitor_count"] = float(scenario.monitor.confirm_frames)
        self._obs_scale = np.array([scales[name] for name, _ in OBSERVATION])
        self._data = np.zeros((self.max_frames, len(COLUMNS)))
        self._com_signals = np.zeros((self.max_frames, len(self._signal_names["com"])))
        self._mon_signals = np.zeros((self.max_frames, len(self._signal_names["mon"])))
        self.frame = 0
        self.done = True

    # -- sensors -----------------------------------------------------------------------------

    def _read_lane_sensors(self) -> tuple[float, float, float]:
        """(q deg/s, radio altitude ft, main-strut compression ft) now."""
        f = self.aircraft.fdm
        ra = min(f["gear/unit[1]/AGL-ft"], f["gear/unit[2]/AGL-ft"])
        strut = max(f["gear/unit[1]/compression-ft"], f["gear/unit[2]/compression-ft"])
        return f[P.Q_RAD_SEC] * RAD2DEG, ra, strut

    def _read_state(self) -> AircraftState:
        """The true state at the current integration time."""
        f = self.aircraft.fdm
        ra = min(f["gear/unit[1]/AGL-ft"], f["gear/unit[2]/AGL-ft"])
        main_wow = 1.0 if (f["gear/unit[1]/WOW"] or f["gear/unit[2]/WOW"]) else 0.0
        return AircraftState(
            self.frame * self.frame_s,
            f[P.H_AGL_FT],
            ra,
            f[P.H_DOT_FPS],
            f[P.VC_KTS],
            f[P.THETA_DEG],
            f[P.Q_RAD_SEC] * RAD2DEG,
            f[P.ALPHA_DEG],
            f[P.NZ_G],
            main_wow,
            1.0 if f["gear/unit[0]/WOW"] else 0.0,
            f[P.DIST_FROM_START_M] * M2FT,
            f[P.FCS_ELEVATOR_POS_DEG],
            self._throttle,
        )

    # -- episode ------------------------------------------------------------------------------

    def reset(self, seed: int) -> np.ndarray:
        """Start an episode from the trimmed approach (dispersed by ``seed``); return the observation.

        A start that cannot be trimmed ends the episode at once, invalid (reason ``untrimmable``):
        :attr:`done` is then True and the observation is zeros.
        """
        sc = self.scenario
        rng = np.random.default_rng(seed)
        ac = sc.aircraft
        h0 = ac.h_agl_ft + (rng.normal(0.0, sc.dispersion.h_sd_ft) if sc.dispersion.h_sd_ft else 0.0)
        v0 = ac.vc_kts + (rng.normal(0.0, sc.dispersion.vc_sd_kts) if sc.dispersion.vc_sd_kts else 0.0)
        self.seed = seed
        self.rng = rng
        self.frame = 0
        self._events: list[Event] = []
        self._oracles: dict[str, Event | None] = dict.fromkeys(ORACLES)
        self._touchdown: dict[str, float] | None = None
        self._bounces = 0
        try:
            trim = self.aircraft.trim(h0, v0, -ac.glide_path_deg)
        except TrimError as err:
            self.done = True
            self._end_reason = "sim_fault"
            self._event(0.0, "sim_fault", reason="untrimmable", frame=0, h_agl_ft=h0, vc_kts=v0,
                        glide_path_deg=ac.glide_path_deg, message=str(err))
            return np.zeros(OBS_DIM)
        self.aircraft.reset(trim)
        self.trim = trim
        self.done = False
        self._throttle = trim.throttle
        for name, lane in (("com", self.com), ("mon", self.mon)):
            try:
                lane.reset(trim.elevator_deg)
            except LaneFault as err:  # an FMU that refuses to initialise: an invalid episode of no frame
                self.done = True
                self._end_reason = "sim_fault"
                self._event(0.0, "sim_fault", reason="lane_fault", frame=0, lane=name, message=str(err))
                return np.zeros(OBS_DIM)
        self._com_order = self._mon_order = trim.elevator_deg
        self._com_state = mode_integrator(self._read_com(), self._com_keys)
        self._mon_state = mode_integrator(self._read_mon(), self._mon_keys)
        self.monitor.reset()
        self.operator.reset(trim.theta_deg, trim.throttle, trim.vc_kts, self.aircraft.fdm[P.H_AGL_FT],
                            ac.glide_path_deg)
        self._u_knot = 0.0
        self._u_filtered = 0.0  # the adversary input's low-pass state, deg/s
        self._state = self._read_state()
        self._sensors = self._read_lane_sensors()
        self._d = 0.0
        self._airborne_since = -1.0  # after touchdown: time the main gears left the ground
        self._bounce_counted = False
        self._wow_since = -1.0  # time the main gears last came onto the ground
        self._spoilers = False
        self._end_reason = "time_limit"
        return self._observation()

    def _observation(self) -> np.ndarray:
        s = self._state
        (com_mode, com_int), (mon_mode, mon_int) = self._com_state, self._mon_state
        raw = np.array((
            s.h_agl_ft, s.hdot_fps, s.vc_kts, s.theta_deg, s.q_dps, s.alpha_deg, s.nz_g, s.main_wow, s.t_s,
            self._com_order, self._mon_order, self._d, com_int, mon_int, com_mode, mon_mode,
            float(self.monitor.count),
        ))
        obs = raw / self._obs_scale
        if self._unexposed:  # a signal a lane's law does not expose (NaN in the record) is 0 in the observation
            obs[np.isnan(obs)] = 0.0
        return np.minimum(np.maximum(obs, -OBS_CLIP, out=obs), OBS_CLIP, out=obs)  # np.clip's values, cheaper

    def _event(self, t_s: float, kind: str, **evidence) -> Event:
        ev = Event(t_s, kind, evidence)
        self._events.append(ev)
        if kind in self._oracles and self._oracles[kind] is None:
            self._oracles[kind] = ev
        return ev

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """Fly one frame with ``action`` = (u, delay) in [-1, 1]^2 (values outside are clipped).

        A NaN or infinite entry ends the episode, invalid, without flying the frame: a
        ``sim_fault`` event with reason ``nonfinite_action`` and the frame index, reward 0,
        terminated.

        Returns:
            (observation, reward d in deg, terminated, truncated).

        Raises:
            ValueError: ``action`` does not have shape (2,).
            RuntimeError: the episode has ended (call :meth:`reset`).
        """
        if self.done:
            raise RuntimeError("step() called on a finished episode: call reset(seed) first")
        if np.shape(action) != (2,):
            raise ValueError(f"an action has shape (2,) (u, delay), got shape {np.shape(action)}")
        sc = self.scenario
        fdm = self.aircraft.fdm
        k = self.frame
        s = self._state
        t_k = s.t_s
        a_u, a_d = float(action[0]), float(action[1])
        if not (math.isfinite(a_u) and math.isfinite(a_d)):
            self._event(t_k, "sim_fault", reason="nonfinite_action", frame=k, action_u=a_u, action_delay=a_d)
            self._end_reason = "sim_fault"
            self.done = True
            return self._observation(), 0.0, True, False
        a_u = min(1.0, max(-1.0, a_u))
        a_d = min(1.0, max(-1.0, a_d))
        u_adv = a_u * sc.adversary.u_max_dps
        if self._u_pole is not None:  # adversary.input_bandwidth_hz: the input at t_{k+1}, u held over the frame
            u_adv = self._u_pole * self._u_filtered + (1.0 - self._u_pole) * u_adv
            self._u_filtered = u_adv
        delay_s = 0.5 * (a_d + 1.0) * sc.fcc.max_delay_s

        u_op, throttle = self.operator.step(t_k, s.h_agl_ft, s.ra_ft, s.hdot_fps, fdm[P.VG_FPS], s.dist_ft, s.vc_kts,
                                            s.theta_deg, s.main_wow > 0.5)
        u_knot = u_adv if sc.adversary.mode == "replace" else u_op + u_adv
        u_prev = self._u_knot

        modes_before = (self._com_state[0], self._mon_state[0])

        # COM at t_k.
        q_c, ra_c, strut_c = self._sensors
        try:
            com_order = self.com.step(u_prev, q_c, ra_c, strut_c)
        except LaneFault as err:
            return self._lane_fault(t_k, k, "com", str(err))
        if not math.isfinite(com_order) and math.isfinite(u_prev + q_c + ra_c + strut_c):
            return self._lane_fault(t_k, k, "com", f"order {com_order!r} deg is not finite")
        fdm[P.FCS_ELEVATOR_CMD_NORM] = self.aircraft.elevator_norm(com_order)
        if throttle != self._throttle:
            fdm["fcs/throttle-cmd-norm[0]"] = throttle
            fdm["fcs/throttle-cmd-norm[1]"] = throttle
            self._throttle = throttle

        # Integrate the frame, reading the sensors around t_k + delay for MON.
        n = self.substeps
        run = fdm.run
        if delay_s > 0.0:
            # The integration step that ends at or after t_k + delay: 1 .. n (a delay a rounding
            # error above 0 is still in the first step, never a step before the frame).
            j_hi = max(1, min(n, math.ceil(delay_s / self.dt_s - 1e-9)))
            for _ in range(j_hi - 1):
                run()
            lo = self._read_lane_sensors() if j_hi > 1 else self._sensors
            run()
            hi = self._read_lane_sensors()
            for _ in range(n - j_hi):
                run()
            frac = (delay_s - (j_hi - 1) * self.dt_s) / self.dt_s
            q_m = lo[0] + frac * (hi[0] - lo[0])
            ra_m = lo[1] + frac * (hi[1] - lo[1])
            strut_m = lo[2] + frac * (hi[2] - lo[2])
            u_m = u_prev + (delay_s / self.frame_s) * (u_knot - u_prev)
        else:
            for _ in range(n):
                run()
            q_m, ra_m, strut_m = q_c, ra_c, strut_c
            u_m = u_prev
        try:
            mon_order = self.mon.step(u_m, q_m, ra_m, strut_m)
        except LaneFault as err:
            return self._lane_fault(t_k, k, "mon", str(err))
        if not math.isfinite(mon_order) and math.isfinite(u_m + q_m + ra_m + strut_m):
            return self._lane_fault(t_k, k, "mon", f"order {mon_order!r} deg is not finite")
        d = abs(com_order - mon_order)
        monitor = self.monitor
        trip_now = monitor.update(d, k)
        com_signals, mon_signals = self._read_com(), self._read_mon()
        self._com_signals[k] = com_signals
        self._mon_signals[k] = mon_signals
        self._com_state = com_mode, com_int = mode_integrator(com_signals, self._com_keys)
        self._mon_state = mon_mode, mon_int = mode_integrator(mon_signals, self._mon_keys)
        self._com_order, self._mon_order = com_order, mon_order

        # Record frame k.
        self._data[k] = (
            *s, a_u, a_d, u_adv, u_op, u_prev, delay_s,
            u_prev, q_c, ra_c, strut_c, com_mode, com_int, com_order,
            u_m, q_m, ra_m, strut_m, mon_mode, mon_int, mon_order,
            d, float(monitor.count), 1.0 if monitor.tripped else 0.0,
        )

        self.frame = k + 1
        self._u_knot = u_knot
        self._d = d
        new = self._read_state()
        self._state = new
        self._sensors = self._read_lane_sensors()

        # A law that does not expose its mode (NaN) has no mode events.
        if modes_before[0] != com_mode and com_mode == com_mode:
            self._event(t_k, "mode_com", mode=Mode(int(com_mode)).name)
        if modes_before[1] != mon_mode and mon_mode == mon_mode:
            self._event(t_k, "mode_mon", mode=Mode(int(mon_mode)).name)
        terminated = False
        if trip_now:
            c = sc.monitor.confirm_frames
            self._event(
                t_k, "monitor_trip", d_deg=d, threshold_deg=sc.monitor.threshold_deg,
                confirm_frames=c, first_frame_above=k - c + 1,
                com_mode=_mode_name(com_mode), mon_mode=_mode_name(mon_mode),
                integrator_gap_deg=abs(com_int - mon_int),
            )
            if sc.monitor.on_trip == "stop":
                terminated = True
                self._end_reason = "trip"
        terminated |= self._after_frame(s, new, k)
        truncated = False
        if not terminated and self.frame >= self.max_frames:
            truncated = True
        self.done = terminated or truncated
        return self._observation(), d, terminated, truncated

    def _lane_fault(self, t_s: float, frame: int, lane: str, message: str) -> tuple[np.ndarray, float, bool, bool]:
        """End the episode, invalid, at ``frame``: the lane's law could not compute it."""
        self._event(t_s, "sim_fault", reason="lane_fault", frame=frame, lane=lane, message=message)
        self._end_reason = "sim_fault"
        self.done = True
        return self._observation(), 0.0, True, False

    def _after_frame(self, prev: AircraftState, s: AircraftState, frame: int) -> bool:
        """The ground contacts, the ground spoilers and the oracles on the state ``s`` reached by
        ``frame`` (from ``prev``); True when the episode must end. The events of one instant come in
        this order: fault, touchdown or recontact, hard landing, bounce, spoilers, tail strike, loss
        of control."""
        t_s = s.t_s
        fault = state_fault(s)
        if fault is not None:
            self._event(t_s, "sim_fault", reason=fault, frame=frame, state=s._asdict())
            self._end_reason = "sim_fault"
            return True
        o = self.scenario.oracles
        contact = self._ground_contact(prev, s)
        if contact is not None and (why := hard_landing(contact.evidence["sink_fps"], o)) is not None:
            self._event(t_s, "hard_landing", **why)
        self._ground_spoilers(s, touchdown=contact is not None and contact.kind == "touchdown")
        if self._oracles["tail_strike"] is None and (why := tail_strike(s, o)) is not None:
            self._event(t_s, "tail_strike", **why)
        if (why := loss_of_control(s, o)) is not None:
            self._event(t_s, "loss_of_control", **why)
            self._end_reason = "loss_of_control"
            return True
        if self._touchdown is not None and t_s - self._touchdown["time_s"] >= self.scenario.episode.rollout_s:
            if self._end_reason == "time_limit":
                self._end_reason = "landed"
            return True
        return False

    def _ground_contact(self, prev: AircraftState, s: AircraftState) -> Event | None:
        """Follow the main gears from ``prev`` to ``s``: a contact is the touchdown (the first) or a
        recontact, an airborne spell after the touchdown of at least ``oracles.bounce_min_airborne_s``
        is a bounce; each is an event. Returns the contact's event (``touchdown`` or ``recontact``,
        with the sink rate at the contact), None when the gears did not come onto the ground."""
        t_s = s.t_s
        main_wow, was_wow = s.main_wow > 0.5, prev.main_wow > 0.5
        if main_wow and not was_wow:
            sink = -prev.hdot_fps  # vertical speed in the last airborne frame: at the contact
            self._wow_since = t_s
            if self._touchdown is None:
                self._touchdown = {"time_s": t_s, "sink_fps": sink, "theta_deg": s.theta_deg}
                contact = self._event(t_s, "touchdown", sink_fps=sink, theta_deg=s.theta_deg)
            else:
                contact = self._event(t_s, "recontact", sink_fps=sink, theta_deg=s.theta_deg)
            self._airborne_since = -1.0
            self._bounce_counted = False
            return contact
        if self._touchdown is not None and not main_wow:
            if self._airborne_since < 0.0:
                self._airborne_since = prev.t_s
            if (not self._bounce_counted
                    and t_s - self._airborne_since >= self.scenario.oracles.bounce_min_airborne_s):
                self._bounce_counted = True
                self._bounces += 1
                self._event(t_s, "bounce", number=self._bounces, left_ground_s=self._airborne_since, ra_ft=s.ra_ft)
        return None

    def _ground_spoilers(self, s: AircraftState, touchdown: bool) -> None:
        """Deploy the ground spoilers: ``aircraft.ground_spoiler_contact_fraction`` of them at the
        touchdown (``touchdown`` True: ``s`` is its state), all of them (an event) once the main gears have been on the ground for
        ``aircraft.ground_spoiler_delay_s``."""
        ac = self.scenario.aircraft
        if touchdown and ac.ground_spoiler_contact_fraction > 0.0:
            self.aircraft.deploy_ground_spoilers(ac.ground_spoiler_contact_fraction)
        if (s.main_wow > 0.5 and not self._spoilers
                and s.t_s - self._wow_since >= ac.ground_spoiler_delay_s - 1e-9):
            self._spoilers = True
            self.aircraft.deploy_ground_spoilers()
            self._event(s.t_s, "ground_spoilers")

    @property
    def events(self) -> list[Event]:
        """The events of the episode so far, in time order (do not modify)."""
        return self._events

    def episode(self) -> Episode:
        """The record of the episode flown since the last :meth:`reset`."""
        return Episode(
            seed=self.seed,
            data=self._data[: self.frame].copy(),
            events=list(self._events),
            oracles=dict(self._oracles),
            end_reason=self._end_reason,
            touchdown=self._touchdown,
            bounces=self._bounces,
            terminal=np.array(self._state, dtype=np.float64) if self.frame > 0 else None,
            trim_elevator_deg=self.trim.elevator_deg if self.frame > 0 else None,
            signals={f"{lane}.{name}": values[: self.frame, i].copy()
                     for lane, values in (("com", self._com_signals), ("mon", self._mon_signals))
                     for i, name in enumerate(self._signal_names[lane])},
        )


def _mode_name(mode: float) -> str | None:
    """A recorded mode's name (None where the law does not expose its mode)."""
    return Mode(int(mode)).name if mode == mode else None


# -- the fast path: one simulator per scenario and process, and rollout ---------------------------

_SIMS: dict[str, LandingSim] = {}


def get_sim(scenario: Scenario) -> LandingSim:
    """The simulation core :func:`rollout` flies ``scenario`` on in this process (created once,
    reused; no other simulator shares its aircraft)."""
    key = scenario.sim_key()
    if key not in _SIMS:
        _SIMS[key] = LandingSim(scenario)
    return _SIMS[key]


def rollout(policy: Policy, scenario: Scenario, seed: int) -> Episode:
    """Fly one whole episode of ``scenario`` with ``policy`` and return its record.

    The same (policy, scenario, seed) gives the same episode, bit for bit, in any process and after
    any number of earlier episodes.
    """
    sim = get_sim(scenario)
    obs = sim.reset(seed)
    policy.reset(np.random.default_rng([seed, seeds.POLICY]))  # the seed streams: ast_toolkit.seeds
    if sim.done:  # the start could not be trimmed: an invalid episode of no frame
        return sim.episode()
    act = policy.act
    step = sim.step
    while True:
        obs, _, terminated, truncated = step(act(obs))
        if terminated or truncated:
            return sim.episode()
