"""The nominal operator: an autopilot/autothrust that flies the approach, flares and lands.

It reads the true aircraft state at each frame boundary and outputs a pitch-rate set-point (deg/s)
for the flight-control computer and a throttle for both engines:

* approach: vertical-speed target from the glide path, ``hdot_ref = -vg * tan(gp) + k_gs * (h_gs - h)``;
* flare (radio altitude below ``flare_ra_ft``): ``hdot_ref = -(ra / flare_tau_s + touchdown_sink_fps)``,
  never steeper than the approach target; thrust to idle below ``retard_ra_ft``;
* the pitch target is the trim attitude plus a PI on the vertical-speed error, and the set-point is
  proportional to the pitch error;
* after main-gear touchdown: derotation at ``derotation_rate_dps`` to a level attitude, idle thrust.
"""

from __future__ import annotations

import math

from ast_toolkit.scenario import OperatorConfig


class Operator:
    """The nominal pilot. Call :meth:`reset` at the start of an episode, then :meth:`step` per frame."""

    __slots__ = (
        "c", "frame_s", "theta_trim_deg", "throttle_trim", "vc_ref_kts", "h0_ft", "tan_gp",
        "hdot_int", "speed_int", "flaring", "touchdown_time_s", "touchdown_theta_deg", "retard_time_s",
        "retard_from", "throttle",
    )

    def __init__(self, config: OperatorConfig, frame_s: float):
        self.c = config
        self.frame_s = frame_s

    def reset(self, theta_trim_deg: float, throttle_trim: float, vc_ref_kts: float, h0_ft: float,
              glide_path_deg: float) -> None:
        self.theta_trim_deg = theta_trim_deg
        self.throttle_trim = throttle_trim
        self.vc_ref_kts = vc_ref_kts
        self.h0_ft = h0_ft
        self.tan_gp = math.tan(math.radians(glide_path_deg))
        self.hdot_int = 0.0
        self.speed_int = 0.0
        self.flaring = False
        self.touchdown_time_s = -1.0
        self.touchdown_theta_deg = 0.0
        self.retard_time_s = -1.0
        self.retard_from = throttle_trim
        self.throttle = throttle_trim

    def step(self, t_s: float, h_ft: float, ra_ft: float, hdot_fps: float, vg_fps: float,
             dist_ft: float, vc_kts: float, theta_deg: float, main_wow: bool) -> tuple[float, float]:
        """One frame: return (pitch-rate set-point deg/s, throttle in [0, 1])."""
        c = self.c
        if main_wow and self.touchdown_time_s < 0.0:
            self.touchdown_time_s = t_s
            self.touchdown_theta_deg = theta_deg
        if self.touchdown_time_s >= 0.0:
            theta_cmd = max(self.touchdown_theta_deg - c.derotation_rate_dps * (t_s - self.touchdown_time_s), -0.5)
            u = c.pitch_gain_per_s * (theta_cmd - theta_deg)
            return max(-c.max_pitch_rate_dps, min(c.max_pitch_rate_dps, u)), 0.0

        hdot_approach = -vg_fps * self.tan_gp
        if ra_ft < c.flare_ra_ft:
            self.flaring = True
        if self.flaring:
            # The flare law on the radio altitude predicted flare_lead_s ahead: it starts the
            # round-out earlier and damps it.
            ra_pred = max(ra_ft + c.flare_lead_s * hdot_fps, 0.0)
            hdot_ref = max(hdot_approach, -(ra_pred / c.flare_tau_s + c.touchdown_sink_fps))
        else:
            h_gs = self.h0_ft - dist_ft * self.tan_gp
            hdot_ref = hdot_approach + c.glide_gain_fps_per_ft * (h_gs - h_ft)
        err = hdot_ref - hdot_fps
        self.hdot_int += err * self.frame_s
        # Feed-forward: the pitch change that turns the glide path into the commanded path.
        gamma_ff_deg = math.degrees((hdot_ref - hdot_approach) / max(vg_fps, 1.0))
        theta_cmd = self.theta_trim_deg + gamma_ff_deg + c.hdot_gain * err + c.hdot_int_gain * self.hdot_int
        u = c.pitch_gain_per_s * (theta_cmd - theta_deg)
        u = max(-c.max_pitch_rate_dps, min(c.max_pitch_rate_dps, u))

        if ra_ft < c.retard_ra_ft:
            if self.retard_time_s < 0.0:
                self.retard_time_s = t_s
                self.retard_from = self.throttle
            # Thrust levers come back to idle over two seconds ("RETARD").
            throttle = self.retard_from * max(0.0, 1.0 - (t_s - self.retard_time_s) / 2.0)
        else:
            v_err = self.vc_ref_kts - vc_kts
            self.speed_int += v_err * self.frame_s
            throttle = self.throttle_trim + c.speed_gain * v_err + c.speed_int_gain * self.speed_int
        self.throttle = min(1.0, max(0.0, throttle))
        return u, self.throttle
