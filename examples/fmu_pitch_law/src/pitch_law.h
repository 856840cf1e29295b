/*
 * One lane of the toolkit's pitch-rate law (ast_toolkit/lanes/pitch.py, class Lane), in C.
 *
 * The law, in nose-up degrees of elevator order:
 *
 *     e      = u - q                                  pitch-rate error, deg/s
 *     n      = kff * u + kp * e + I                   nose-up demand, deg
 *     order  = rate_limit(clip(-n + bias))            JSBSim sign: positive = nose down, deg
 *     I     += ki(mode) * e * frame_s                 unless the order is saturated the same way
 *                                                     (anti-windup), clipped to the integrator limits
 *
 * Modes FLIGHT -> FLARE below flare_ra_ft (back above flare_exit_ra_ft), -> GROUND after
 * ground_debounce_frames frames of weight on wheels, back to FLARE after air_debounce_frames
 * frames without. FLARE ramps a nose-down bias in; GROUND washes the integrator and the bias out.
 *
 * Every floating-point operation is the Python law's, in the same order, so that the two agree bit
 * for bit: build with -ffp-contract=off (no fused multiply-add) and without -ffast-math.
 */
#ifndef PITCH_LAW_H
#define PITCH_LAW_H

#include <stdint.h>

#include "pitch_vars.h"

enum { PITCH_FLIGHT = 0, PITCH_FLARE = 1, PITCH_GROUND = 2 };

/* The force_mode value that leaves the mode to the law's own logic. */
#define PITCH_OWN_MODES (-1)

#define PITCH_CTYPE_REAL double
#define PITCH_CTYPE_INTEGER int

/* The law's parameters (the fields of LaneParams) and the trim. */
typedef struct {
#define PITCH_FIELD(type, name, vr, start, description) PITCH_CTYPE_##type name;
    PITCH_PARAMETERS(PITCH_FIELD)
#undef PITCH_FIELD
} PitchParams;

/* What the law derives from its parameters and the frame, once (as the Python Lane's __init__). */
typedef struct {
    double frame_s;
    double washout;        /* exp(-frame_s / ground_washout_s) */
    double rate_step;      /* rate_limit_dps * frame_s */
    double ki_frame;       /* ki * frame_s */
    double ki_flare_frame; /* ki_flare * frame_s */
} PitchFrameConstants;

/* The lane's state: everything a frame reads from the previous one. */
typedef struct {
    int mode;
    double integrator_deg;
    double order_deg;
    double bias_deg;
    double flare_time_s;
    int64_t wow_frames;
    int64_t air_frames;
    /* The previous frame's samples (read by the planted defects only). */
    int has_previous;
    double previous_q_dps;
    double previous_strut_ft;
} PitchLaw;

/* The parameters' default values (LaneParams' defaults, trim 0). */
void pitch_params_default(PitchParams *p);

/* The constants the law uses at the frame frame_s. */
void pitch_frame_constants(const PitchParams *p, double frame_s, PitchFrameConstants *k);

/* Start in FLIGHT holding the trim elevator trim_order_deg (deg, JSBSim sign). */
void pitch_law_reset(PitchLaw *law, double trim_order_deg);

/*
 * Advance one frame on the lane's samples and return the elevator order (deg, JSBSim sign).
 * forced_mode is PITCH_OWN_MODES or the mode this frame runs in: the mode changes it makes reset
 * what the law's own changes reset (FLIGHT -> FLARE: the flare time; FLARE -> FLIGHT: the bias), and
 * the weight-on-wheels counters are counted either way.
 */
double pitch_law_step(PitchLaw *law, const PitchParams *p, const PitchFrameConstants *k, double u_dps,
                      double q_dps, double ra_ft, double strut_ft, int forced_mode);

#endif /* PITCH_LAW_H */
