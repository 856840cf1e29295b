"""Every JSBSim property string the toolkit reads or writes, in one place.

Property names carry their units, as in JSBSim itself (``velocities/q-rad_sec``). Nothing else in
the package spells a property path; import it from here.
"""

from __future__ import annotations

# Initial conditions.
IC_H_AGL_FT = "ic/h-agl-ft"
IC_TERRAIN_FT = "ic/terrain-elevation-ft"
IC_VC_KTS = "ic/vc-kts"
IC_GAMMA_DEG = "ic/gamma-deg"
IC_ALPHA_DEG = "ic/alpha-deg"
IC_BETA_DEG = "ic/beta-deg"
IC_PHI_DEG = "ic/phi-deg"
IC_PSI_DEG = "ic/psi-true-deg"
IC_LAT_DEG = "ic/lat-geod-deg"
IC_LON_DEG = "ic/long-gc-deg"
IC_Q_RAD_SEC = "ic/q-rad_sec"
IC_P_RAD_SEC = "ic/p-rad_sec"
IC_R_RAD_SEC = "ic/r-rad_sec"

# Controls.
FCS_ELEVATOR_CMD_NORM = "fcs/elevator-cmd-norm"
FCS_PITCH_TRIM_CMD_NORM = "fcs/pitch-trim-cmd-norm"
FCS_AILERON_CMD_NORM = "fcs/aileron-cmd-norm"
FCS_RUDDER_CMD_NORM = "fcs/rudder-cmd-norm"
FCS_FLAP_CMD_NORM = "fcs/flap-cmd-norm"
FCS_FLAP_POS_DEG = "fcs/flap-pos-deg"
FCS_ELEVATOR_POS_DEG = "fcs/elevator-pos-deg"
GEAR_CMD_NORM = "gear/gear-cmd-norm"
GEAR_POS_NORM = "gear/gear-pos-norm"
PROP_SET_RUNNING = "propulsion/set-running"
FCS_THROTTLE_CMD_NORM = "fcs/throttle-cmd-norm[{i}]"

# State.
SIM_TIME_S = "simulation/sim-time-sec"
H_AGL_FT = "position/h-agl-ft"
H_DOT_FPS = "velocities/h-dot-fps"
VC_KTS = "velocities/vc-kts"
VG_FPS = "velocities/vg-fps"
THETA_DEG = "attitude/theta-deg"
PHI_DEG = "attitude/phi-deg"
Q_RAD_SEC = "velocities/q-rad_sec"
ALPHA_DEG = "aero/alpha-deg"
GAMMA_DEG = "flight-path/gamma-deg"
NZ_G = "accelerations/Nz"
DIST_FROM_START_M = "position/distance-from-start-mag-mt"
UDOT_FPS2 = "accelerations/udot-ft_sec2"
WDOT_FPS2 = "accelerations/wdot-ft_sec2"
QDOT_RAD_SEC2 = "accelerations/qdot-rad_sec2"

# Landing gear: unit 0 is the nose gear, 1 and 2 the main gears (the A320 file's order).
GEAR_WOW = "gear/unit[{i}]/WOW"
GEAR_COMPRESSION_FT = "gear/unit[{i}]/compression-ft"
GEAR_AGL_FT = "gear/unit[{i}]/AGL-ft"
NOSE_GEAR = 0
MAIN_GEARS = (1, 2)
