/*
 * The pitch law (see pitch_law.h). The comments name the Python statement each block mirrors.
 */
#include <math.h>

#include "pitch_config.h"
#include "pitch_law.h"

/* The planted defects, selected by PITCH_DEFECT (pitch_config.h or -DPITCH_DEFECT=name). */
#define PITCH_DEFECT_ID_none 1
#define PITCH_DEFECT_ID_stale_q 2
#define PITCH_DEFECT_ID_debounce_gt 3
#define PITCH_DEFECT_ID_mode_prev_strut 4
#define PITCH_PASTE_(a, b) a##b
#define PITCH_PASTE(a, b) PITCH_PASTE_(a, b)
#ifndef PITCH_DEFECT
#define PITCH_DEFECT none
#endif
#define PITCH_DEFECT_ID PITCH_PASTE(PITCH_DEFECT_ID_, PITCH_DEFECT)
#if PITCH_DEFECT_ID == 0 /* an unknown name pastes to an undefined identifier, which #if reads as 0 */
#error "PITCH_DEFECT must be none, stale_q, debounce_gt or mode_prev_strut"
#endif

#if PITCH_DEFECT_ID == PITCH_DEFECT_ID_debounce_gt
/* Defect: the ground debounce counts one frame too many. */
#define PITCH_GROUND_DEBOUNCED(frames, limit) ((frames) > (limit))
#else
#define PITCH_GROUND_DEBOUNCED(frames, limit) ((frames) >= (limit))
#endif

void pitch_params_default(PitchParams *p) {
#define PITCH_DEFAULT(type, name, vr, start, description) p->name = start;
    PITCH_PARAMETERS(PITCH_DEFAULT)
#undef PITCH_DEFAULT
}

void pitch_frame_constants(const PitchParams *p, double frame_s, PitchFrameConstants *k) {
    k->frame_s = frame_s;
    k->washout = exp(-frame_s / p->ground_washout_s);
    k->rate_step = p->rate_limit_dps * frame_s;
    k->ki_frame = p->ki * frame_s;
    k->ki_flare_frame = p->ki_flare * frame_s;
}

void pitch_law_reset(PitchLaw *law, double trim_order_deg) {
    law->mode = PITCH_FLIGHT;
    law->integrator_deg = -trim_order_deg;
    law->order_deg = trim_order_deg;
    law->bias_deg = 0.0;
    law->flare_time_s = 0.0;
    law->wow_frames = 0;
    law->air_frames = 0;
    law->has_previous = 0;
    law->previous_q_dps = 0.0;
    law->previous_strut_ft = 0.0;
}

static void count_contact(PitchLaw *law, int wow) {
    if (wow) {
        law->wow_frames += 1;
        law->air_frames = 0;
    } else {
        law->air_frames += 1;
        law->wow_frames = 0;
    }
}

/* Lane._update_mode */
static void update_mode(PitchLaw *law, const PitchParams *p, double ra_ft, int wow) {
    count_contact(law, wow);
    if (law->mode == PITCH_GROUND) {
        if (law->air_frames >= p->air_debounce_frames) {
            law->mode = PITCH_FLARE;
        }
    } else if (PITCH_GROUND_DEBOUNCED(law->wow_frames, p->ground_debounce_frames)) {
        law->mode = PITCH_GROUND;
    } else if (law->mode == PITCH_FLIGHT) {
        if (ra_ft < p->flare_ra_ft) {
            law->mode = PITCH_FLARE;
            law->flare_time_s = 0.0;
        }
    } else if (ra_ft > p->flare_exit_ra_ft) { /* FLARE, climbing away */
        law->mode = PITCH_FLIGHT;
        law->bias_deg = 0.0;
    }
}

/* A forced mode, with the mode change's own resets. */
static void force_mode(PitchLaw *law, int wow, int mode) {
    count_contact(law, wow);
    if (law->mode == PITCH_FLIGHT && mode == PITCH_FLARE) {
        law->flare_time_s = 0.0;
    } else if (law->mode == PITCH_FLARE && mode == PITCH_FLIGHT) {
        law->bias_deg = 0.0;
    }
    law->mode = mode;
}

/* Lane.step */
double pitch_law_step(PitchLaw *law, const PitchParams *p, const PitchFrameConstants *k, double u_dps,
                      double q_dps, double ra_ft, double strut_ft, int forced_mode) {
    double q_law_dps = q_dps;
    double strut_mode_ft = strut_ft;
#if PITCH_DEFECT_ID == PITCH_DEFECT_ID_stale_q
    /* Defect: the law reads the previous frame's pitch-rate sample. */
    if (law->has_previous) q_law_dps = law->previous_q_dps;
#elif PITCH_DEFECT_ID == PITCH_DEFECT_ID_mode_prev_strut
    /* Defect: the mode machine reads the previous frame's strut sample. */
    if (law->has_previous) strut_mode_ft = law->previous_strut_ft;
#endif
    law->has_previous = 1;
    law->previous_q_dps = q_dps;
    law->previous_strut_ft = strut_ft;

    {
        int wow = strut_mode_ft > p->wow_compression_ft;
        if (forced_mode == PITCH_OWN_MODES) {
            update_mode(law, p, ra_ft, wow);
        } else {
            force_mode(law, wow, forced_mode);
        }
    }

    {
        double e = u_dps - q_law_dps;
        double ki, unsat, order, prev, step;
        int windup;
        if (law->mode == PITCH_GROUND) {
            law->integrator_deg *= k->washout;
            law->bias_deg *= k->washout;
            if (p->flare_bias_deg != 0.0) { /* the flare time that gives this bias on the ramp */
                law->flare_time_s = p->flare_bias_ramp_s * law->bias_deg / p->flare_bias_deg;
            }
            ki = 0.0;
        } else if (law->mode == PITCH_FLARE) {
            double ramp;
            law->flare_time_s += k->frame_s;
            ramp = law->flare_time_s / p->flare_bias_ramp_s;
            law->bias_deg = p->flare_bias_deg * (ramp < 1.0 ? ramp : 1.0); /* min(1.0, ramp) */
            ki = k->ki_flare_frame;
        } else {
            ki = k->ki_frame;
        }
        unsat = law->bias_deg - (p->kff * u_dps + p->kp * e + law->integrator_deg);
        if (unsat < p->order_min_deg) {
            order = p->order_min_deg;
            windup = e > 0.0; /* more nose-up demand would push further into the limit */
        } else if (unsat > p->order_max_deg) {
            order = p->order_max_deg;
            windup = e < 0.0;
        } else {
            order = unsat;
            windup = 0;
        }
        if (ki != 0.0 && !windup) { /* Python's truth value of a float: NaN is true, +-0.0 false */
            double i = law->integrator_deg + ki * e;
            double low = p->integrator_min_deg > i ? p->integrator_min_deg : i; /* max(i, min) */
            law->integrator_deg = p->integrator_max_deg < low ? p->integrator_max_deg : low; /* min(., max) */
        }
        prev = law->order_deg;
        step = k->rate_step;
        if (order > prev + step) {
            order = prev + step;
        } else if (order < prev - step) {
            order = prev - step;
        }
        law->order_deg = order;
        return order;
    }
}
