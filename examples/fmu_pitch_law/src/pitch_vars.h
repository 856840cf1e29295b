/*
 * The pitch-law FMU's variables: the one table the C code and build.py (which writes
 * modelDescription.xml from it) both read. Each entry is
 *
 *     X(TYPE, name, valueReference, start, "description")
 *
 * TYPE is REAL (fmi2Real / fmi3Float64) or INTEGER (fmi2Integer / fmi3Int32). build.py parses these
 * lines with a regular expression: keep one entry per line, the start a C literal, the description a
 * plain string without double quotes. Outputs have no start value (their start column is 0).
 *
 * The parameters are the fields of the toolkit's LaneParams, with the same names, units and
 * defaults, plus the trim elevator the lane starts an episode with (trim_order_deg). All are
 * fixed parameters: set before or during initialization, constant over a run.
 */
#ifndef PITCH_VARS_H
#define PITCH_VARS_H

#define PITCH_PARAMETERS(X) \
    X(REAL, kff, 1, 0.8, "Feed-forward gain on the pitch-rate set-point, deg/(deg/s)") \
    X(REAL, kp, 2, 1.5, "Proportional gain on pitch-rate error, deg/(deg/s)") \
    X(REAL, ki, 3, 1.5, "Integral gain on pitch-rate error, deg/deg") \
    X(REAL, ki_flare, 4, 0.4, "Integral gain in FLARE mode, deg/deg") \
    X(REAL, integrator_min_deg, 5, -25.0, "Integrator lower limit, deg of nose-up order") \
    X(REAL, integrator_max_deg, 6, 30.0, "Integrator upper limit, deg of nose-up order") \
    X(REAL, order_min_deg, 7, -25.0, "Elevator order lower limit (nose up), deg") \
    X(REAL, order_max_deg, 8, 25.0, "Elevator order upper limit (nose down), deg") \
    X(REAL, rate_limit_dps, 9, 2000.0, "Elevator order rate limit, deg/s") \
    X(REAL, flare_ra_ft, 10, 50.0, "FLIGHT to FLARE below this radio altitude, ft") \
    X(REAL, flare_exit_ra_ft, 11, 100.0, "FLARE back to FLIGHT above this radio altitude, ft") \
    X(REAL, flare_bias_deg, 12, 2.0, "Nose-down order added progressively in FLARE, deg") \
    X(REAL, flare_bias_ramp_s, 13, 8.0, "Time to reach the full flare bias, s") \
    X(REAL, wow_compression_ft, 14, 0.01, "Main-strut compression read as weight on wheels, ft") \
    X(INTEGER, ground_debounce_frames, 15, 50, "Frames of weight on wheels to enter GROUND") \
    X(INTEGER, air_debounce_frames, 16, 10, "Frames without weight on wheels to leave GROUND") \
    X(REAL, ground_washout_s, 17, 0.2, "Time constant of the integrator and bias washout in GROUND, s") \
    X(REAL, trim_order_deg, 18, 0.0, "Trim elevator the lane starts with (integrator = -trim), deg, JSBSim sign")

#define PITCH_INPUTS(X) \
    X(REAL, u_dps, 20, 0.0, "Sampled pitch-rate set-point, deg/s") \
    X(REAL, q_dps, 21, 0.0, "Sampled pitch rate, deg/s") \
    X(REAL, ra_ft, 22, 0.0, "Sampled radio altitude of the lower main gear, ft") \
    X(REAL, strut_ft, 23, 0.0, "Sampled larger main-strut compression, ft") \
    X(INTEGER, force_mode, 24, -1, "-1: the law's own mode logic; 0, 1, 2: FLIGHT, FLARE, GROUND from this step on")

#define PITCH_OUTPUTS(X) \
    X(REAL, order_deg, 30, 0, "Elevator order, deg, JSBSim sign (positive = trailing edge down)") \
    X(INTEGER, mode, 31, 0, "Lane mode: 0 FLIGHT, 1 FLARE, 2 GROUND") \
    X(REAL, integrator_deg, 32, 0, "Integrator, deg of nose-up order") \
    X(REAL, bias_deg, 33, 0, "Flare bias now in the order, deg") \
    X(REAL, flare_time_s, 34, 0, "Time on the flare-bias ramp, s") \
    X(INTEGER, wow_frames, 35, 0, "Consecutive frames with weight on wheels") \
    X(INTEGER, air_frames, 36, 0, "Consecutive frames without weight on wheels")

#endif /* PITCH_VARS_H */
