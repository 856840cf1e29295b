/*
 * The pitch-law FMU's model, independent of the FMI version: its variables by value reference, its
 * phases (instantiated, initialization, step, terminated, error), and one communication step. The
 * FMI 2.0 and FMI 3.0 wrappers (fmi2_wrapper.c, fmi3_wrapper.c) translate their calls into these.
 *
 * One step is one lane frame: doStep(t, h) runs the law once on the inputs set before it, with the
 * frame frame_s = h. The constants the law derives from h (pitch_frame_constants) are computed at the
 * first step after initialization and again whenever h changes, with the Python law's operations.
 */
#ifndef PITCH_MODEL_H
#define PITCH_MODEL_H

#include <stddef.h>
#include <stdint.h>

#include "pitch_law.h"

typedef enum {
    PITCH_INSTANTIATED = 0,
    PITCH_INITIALIZATION = 1,
    PITCH_STEP = 2,
    PITCH_TERMINATED = 3,
    PITCH_ERROR = 4
} PitchPhase;

typedef struct {
#define PITCH_FIELD(type, name, vr, start, description) PITCH_CTYPE_##type name;
    PITCH_INPUTS(PITCH_FIELD)
#undef PITCH_FIELD
} PitchInputs;

/* The whole state of an instance: an FMU state (get/set/serialize) is a copy of this struct. */
typedef struct {
    int phase; /* a PitchPhase */
    PitchParams params;
    PitchInputs inputs;
    PitchLaw law;
    PitchFrameConstants constants;
    int constants_valid;
    double time_s;
    int64_t frames; /* steps since initialization */
} PitchState;

typedef struct {
    PitchState s;
    char message[256]; /* why the last call failed */
} PitchModel;

/* Status of the model functions. */
typedef enum { PITCH_OK = 0, PITCH_FAIL = 1 } PitchStatus;

void pitch_model_init(PitchModel *m);
PitchStatus pitch_model_enter_initialization(PitchModel *m, double start_time_s);
PitchStatus pitch_model_exit_initialization(PitchModel *m);
PitchStatus pitch_model_do_step(PitchModel *m, double t_s, double h_s);
PitchStatus pitch_model_terminate(PitchModel *m);

/* Get or set one Real or Integer variable by value reference. */
PitchStatus pitch_model_get_real(PitchModel *m, uint32_t vr, double *value);
PitchStatus pitch_model_set_real(PitchModel *m, uint32_t vr, double value);
PitchStatus pitch_model_get_integer(PitchModel *m, uint32_t vr, int32_t *value);
PitchStatus pitch_model_set_integer(PitchModel *m, uint32_t vr, int32_t value);

/* Record why a call fails (printf format) and return PITCH_FAIL. */
PitchStatus pitch_model_fail(PitchModel *m, const char *format, ...);

/* The serialized form of a state: a header (magic and guid) and the PitchState. */
size_t pitch_state_serialized_size(void);
void pitch_state_serialize(const PitchState *s, unsigned char *buffer);
PitchStatus pitch_state_deserialize(PitchModel *m, const unsigned char *buffer, size_t size, PitchState *s);

#endif /* PITCH_MODEL_H */
