/*
 * The pitch-law FMU's model (see pitch_model.h).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "pitch_config.h"
#include "pitch_model.h"

static const char STATE_MAGIC[8] = {'P', 'I', 'T', 'C', 'H', 'S', 'T', '1'};
#define STATE_GUID_BYTES 40

static const char *phase_name(int phase) {
    switch (phase) {
    case PITCH_INSTANTIATED: return "instantiated";
    case PITCH_INITIALIZATION: return "initialization mode";
    case PITCH_STEP: return "step mode";
    case PITCH_TERMINATED: return "terminated";
    default: return "error";
    }
}

PitchStatus pitch_model_fail(PitchModel *m, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(m->message, sizeof m->message, format, args);
    va_end(args);
    return PITCH_FAIL;
}

void pitch_model_init(PitchModel *m) {
    memset(&m->s, 0, sizeof m->s);
    m->s.phase = PITCH_INSTANTIATED;
    pitch_params_default(&m->s.params);
#define PITCH_START(type, name, vr, start, description) m->s.inputs.name = start;
    PITCH_INPUTS(PITCH_START)
#undef PITCH_START
    pitch_law_reset(&m->s.law, m->s.params.trim_order_deg);
    m->message[0] = '\0';
}

PitchStatus pitch_model_enter_initialization(PitchModel *m, double start_time_s) {
    if (m->s.phase != PITCH_INSTANTIATED) {
        return pitch_model_fail(m, "enterInitializationMode called in %s", phase_name(m->s.phase));
    }
    m->s.phase = PITCH_INITIALIZATION;
    m->s.time_s = start_time_s;
    return PITCH_OK;
}

PitchStatus pitch_model_exit_initialization(PitchModel *m) {
    if (m->s.phase != PITCH_INITIALIZATION) {
        return pitch_model_fail(m, "exitInitializationMode called in %s", phase_name(m->s.phase));
    }
    pitch_law_reset(&m->s.law, m->s.params.trim_order_deg);
    m->s.constants_valid = 0;
    m->s.frames = 0;
    m->s.phase = PITCH_STEP;
    return PITCH_OK;
}

PitchStatus pitch_model_do_step(PitchModel *m, double t_s, double h_s) {
    PitchState *s = &m->s;
    if (s->phase != PITCH_STEP) {
        return pitch_model_fail(m, "doStep called in %s", phase_name(s->phase));
    }
    if (!(h_s > 0.0) || !isfinite(h_s)) {
        return pitch_model_fail(m, "the communication step size %.17g s is not > 0", h_s);
    }
#ifdef PITCH_FAULT_AFTER_FRAMES
    if (s->frames >= PITCH_FAULT_AFTER_FRAMES) {
        s->phase = PITCH_ERROR;
        return pitch_model_fail(m, "this fault variant fails every step from frame %d on",
                                PITCH_FAULT_AFTER_FRAMES);
    }
#endif
    if (!s->constants_valid || s->constants.frame_s != h_s) {
        pitch_frame_constants(&s->params, h_s, &s->constants);
        s->constants_valid = 1;
    }
    pitch_law_step(&s->law, &s->params, &s->constants, s->inputs.u_dps, s->inputs.q_dps, s->inputs.ra_ft,
                   s->inputs.strut_ft, s->inputs.force_mode);
    s->time_s = t_s + h_s;
    s->frames += 1;
    return PITCH_OK;
}

PitchStatus pitch_model_terminate(PitchModel *m) {
    if (m->s.phase != PITCH_STEP && m->s.phase != PITCH_INITIALIZATION) {
        return pitch_model_fail(m, "terminate called in %s", phase_name(m->s.phase));
    }
    m->s.phase = PITCH_TERMINATED;
    return PITCH_OK;
}

static int32_t clamp_int32(int64_t value) {
    if (value > INT32_MAX) return INT32_MAX;
    if (value < INT32_MIN) return INT32_MIN;
    return (int32_t)value;
}

static PitchStatus set_parameter_allowed(PitchModel *m, const char *name) {
    if (m->s.phase != PITCH_INSTANTIATED && m->s.phase != PITCH_INITIALIZATION) {
        return pitch_model_fail(m, "parameter %s is fixed: it cannot be set in %s", name, phase_name(m->s.phase));
    }
    return PITCH_OK;
}

static PitchStatus set_input_allowed(PitchModel *m, const char *name) {
    if (m->s.phase == PITCH_TERMINATED || m->s.phase == PITCH_ERROR) {
        return pitch_model_fail(m, "input %s cannot be set in %s", name, phase_name(m->s.phase));
    }
    return PITCH_OK;
}

/* The initial outputs follow the trim while the parameters can still change. */
static void parameters_changed(PitchModel *m) {
    pitch_law_reset(&m->s.law, m->s.params.trim_order_deg);
}

#define PITCH_GET_REAL(name, vr, where) case vr: *value = m->s.where; return PITCH_OK;
#define PITCH_GET_INTEGER(name, vr, where)
#define PITCH_GET_PARAM(type, name, vr, start, description) PITCH_GET_##type(name, vr, params.name)
#define PITCH_GET_INPUT(type, name, vr, start, description) PITCH_GET_##type(name, vr, inputs.name)
#define PITCH_GET_OUTPUT(type, name, vr, start, description) PITCH_GET_##type(name, vr, law.name)

PitchStatus pitch_model_get_real(PitchModel *m, uint32_t vr, double *value) {
    switch (vr) {
        PITCH_PARAMETERS(PITCH_GET_PARAM)
        PITCH_INPUTS(PITCH_GET_INPUT)
        PITCH_OUTPUTS(PITCH_GET_OUTPUT)
    default: return pitch_model_fail(m, "no Real variable has value reference %u", (unsigned)vr);
    }
}

#undef PITCH_GET_REAL
#undef PITCH_GET_INTEGER
#define PITCH_GET_REAL(name, vr, where)
#define PITCH_GET_INTEGER(name, vr, where) case vr: *value = clamp_int32(m->s.where); return PITCH_OK;

PitchStatus pitch_model_get_integer(PitchModel *m, uint32_t vr, int32_t *value) {
    switch (vr) {
        PITCH_PARAMETERS(PITCH_GET_PARAM)
        PITCH_INPUTS(PITCH_GET_INPUT)
        PITCH_OUTPUTS(PITCH_GET_OUTPUT)
    default: return pitch_model_fail(m, "no Integer variable has value reference %u", (unsigned)vr);
    }
}

static PitchStatus check_integer_input(PitchModel *m, const char *name, int32_t value) {
    if (strcmp(name, "force_mode") == 0 && (value < PITCH_OWN_MODES || value > PITCH_GROUND)) {
        return pitch_model_fail(m, "force_mode %d: allowed are -1 (the law's own modes), 0, 1 and 2", (int)value);
    }
    return PITCH_OK;
}

#define PITCH_SET_PARAM_OF(name, vr) \
    case vr: \
        if (set_parameter_allowed(m, #name) != PITCH_OK) return PITCH_FAIL; \
        m->s.params.name = value; \
        parameters_changed(m); \
        return PITCH_OK;
#define PITCH_SET_INPUT_OF(name, vr) \
    case vr: \
        if (set_input_allowed(m, #name) != PITCH_OK || check_input(m, #name, value) != PITCH_OK) return PITCH_FAIL; \
        m->s.inputs.name = value; \
        return PITCH_OK;
#define PITCH_SET_PARAM(type, name, vr, start, description) PITCH_SET_PARAM_##type(name, vr)
#define PITCH_SET_INPUT(type, name, vr, start, description) PITCH_SET_INPUT_##type(name, vr)
#define PITCH_SET_OUTPUT(type, name, vr, start, description) \
    case vr: return pitch_model_fail(m, "%s is an output: it cannot be set", #name);

#define PITCH_SET_PARAM_REAL PITCH_SET_PARAM_OF
#define PITCH_SET_INPUT_REAL PITCH_SET_INPUT_OF
#define PITCH_SET_PARAM_INTEGER(name, vr)
#define PITCH_SET_INPUT_INTEGER(name, vr)
#define check_input(m, name, value) PITCH_OK

PitchStatus pitch_model_set_real(PitchModel *m, uint32_t vr, double value) {
    switch (vr) {
        PITCH_PARAMETERS(PITCH_SET_PARAM)
        PITCH_INPUTS(PITCH_SET_INPUT)
        PITCH_OUTPUTS(PITCH_SET_OUTPUT)
    default: return pitch_model_fail(m, "no Real variable has value reference %u", (unsigned)vr);
    }
}

#undef PITCH_SET_PARAM_REAL
#undef PITCH_SET_INPUT_REAL
#undef PITCH_SET_PARAM_INTEGER
#undef PITCH_SET_INPUT_INTEGER
#undef check_input
#define PITCH_SET_PARAM_REAL(name, vr)
#define PITCH_SET_INPUT_REAL(name, vr)
#define PITCH_SET_PARAM_INTEGER PITCH_SET_PARAM_OF
#define PITCH_SET_INPUT_INTEGER PITCH_SET_INPUT_OF
#define check_input check_integer_input

PitchStatus pitch_model_set_integer(PitchModel *m, uint32_t vr, int32_t value) {
    switch (vr) {
        PITCH_PARAMETERS(PITCH_SET_PARAM)
        PITCH_INPUTS(PITCH_SET_INPUT)
        PITCH_OUTPUTS(PITCH_SET_OUTPUT)
    default: return pitch_model_fail(m, "no Integer variable has value reference %u", (unsigned)vr);
    }
}

#undef check_input

size_t pitch_state_serialized_size(void) {
    return sizeof STATE_MAGIC + STATE_GUID_BYTES + sizeof(uint32_t) + sizeof(PitchState);
}

void pitch_state_serialize(const PitchState *s, unsigned char *buffer) {
    char guid[STATE_GUID_BYTES] = {0};
    uint32_t size = (uint32_t)sizeof(PitchState);
    strncpy(guid, PITCH_GUID, sizeof guid - 1);
    memcpy(buffer, STATE_MAGIC, sizeof STATE_MAGIC);
    buffer += sizeof STATE_MAGIC;
    memcpy(buffer, guid, sizeof guid);
    buffer += sizeof guid;
    memcpy(buffer, &size, sizeof size);
    buffer += sizeof size;
    memcpy(buffer, s, sizeof *s);
}

PitchStatus pitch_state_deserialize(PitchModel *m, const unsigned char *buffer, size_t size, PitchState *s) {
    char guid[STATE_GUID_BYTES] = {0};
    uint32_t state_size;
    strncpy(guid, PITCH_GUID, sizeof guid - 1);
    if (size != pitch_state_serialized_size() || memcmp(buffer, STATE_MAGIC, sizeof STATE_MAGIC) != 0) {
        return pitch_model_fail(m, "the serialized state (%lu bytes) is not a state of this FMU", (unsigned long)size);
    }
    buffer += sizeof STATE_MAGIC;
    if (memcmp(buffer, guid, sizeof guid) != 0) {
        return pitch_model_fail(m, "the serialized state comes from another FMU (guid %.40s)", (const char *)buffer);
    }
    buffer += sizeof guid;
    memcpy(&state_size, buffer, sizeof state_size);
    buffer += sizeof state_size;
    if (state_size != sizeof(PitchState)) {
        return pitch_model_fail(m, "the serialized state comes from another build of this FMU");
    }
    memcpy(s, buffer, sizeof *s);
    return PITCH_OK;
}
