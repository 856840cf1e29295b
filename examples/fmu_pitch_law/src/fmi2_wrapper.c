/*
 * The pitch law as an FMI 2.0 co-simulation FMU (the FMI standard (Modelica Association), version
 * 2.0): the functions of fmi2Functions.h over the model of pitch_model.h.
 *
 * Supported: co-simulation, fixed communication steps (one step = one lane frame), getting, setting
 * and serializing the FMU state. Model exchange, directional derivatives, input derivatives and
 * asynchronous steps are not: those functions return fmi2Error.
 */
#include <string.h>

#include "fmi2Functions.h"
#include "pitch_config.h"
#include "pitch_model.h"

typedef struct {
    PitchModel model;
    fmi2CallbackFunctions callbacks;
    char instance_name[128];
    int logging_on;
    double start_time_s;
} Instance;

static void log_message(const fmi2CallbackFunctions *callbacks, fmi2ComponentEnvironment environment,
                        const char *instance_name, fmi2Status status, const char *category, const char *message) {
    if (callbacks != NULL && callbacks->logger != NULL) {
        callbacks->logger(environment, instance_name, status, category, "%s", message);
    }
}

/* Log the model's message and return fmi2Error (every failure is logged, logging on or off). */
static fmi2Status failed(Instance *inst) {
    log_message(&inst->callbacks, inst->callbacks.componentEnvironment, inst->instance_name, fmi2Error,
                "logStatusError", inst->model.message);
    return fmi2Error;
}

static fmi2Status fail(Instance *inst, const char *message) {
    pitch_model_fail(&inst->model, "%s", message);
    return failed(inst);
}

static fmi2Status status_of(Instance *inst, PitchStatus status) {
    return status == PITCH_OK ? fmi2OK : failed(inst);
}

/* Inquire version numbers and set debug logging */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *inst = (Instance *)c;
    (void)nCategories;
    (void)categories;
    if (inst == NULL) return fmi2Error;
    inst->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

/* Creation and destruction of FMU instances */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    const char *name = instanceName != NULL ? instanceName : "pitch_law";
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_message(functions, functions->componentEnvironment, name, fmi2Error, "logStatusError",
                    "this FMU supports co-simulation only");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, PITCH_GUID) != 0) {
        log_message(functions, functions->componentEnvironment, name, fmi2Error, "logStatusError",
                    "the guid does not match this FMU's (" PITCH_GUID ")");
        return NULL;
    }
    inst = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    if (inst == NULL) return NULL;
    pitch_model_init(&inst->model);
    inst->callbacks = *functions;
    strncpy(inst->instance_name, name, sizeof inst->instance_name - 1);
    inst->instance_name[sizeof inst->instance_name - 1] = '\0';
    inst->logging_on = loggingOn != fmi2False;
    inst->start_time_s = 0.0;
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst != NULL) inst->callbacks.freeMemory(inst);
}

/* Enter and exit initialization mode, terminate and reset */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *inst = (Instance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (inst == NULL) return fmi2Error;
    if (inst->model.s.phase != PITCH_INSTANTIATED) return fail(inst, "fmi2SetupExperiment called after initialization");
    inst->start_time_s = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst == NULL) return fmi2Error;
    return status_of(inst, pitch_model_enter_initialization(&inst->model, inst->start_time_s));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst == NULL) return fmi2Error;
    return status_of(inst, pitch_model_exit_initialization(&inst->model));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst == NULL) return fmi2Error;
    return status_of(inst, pitch_model_terminate(&inst->model));
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst == NULL) return fmi2Error;
    pitch_model_init(&inst->model);
    inst->start_time_s = 0.0;
    return fmi2OK;
}

/* Getting and setting variable values */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (inst == NULL) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (pitch_model_get_real(&inst->model, vr[i], &value[i]) != PITCH_OK) return failed(inst);
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (inst == NULL) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        int32_t v;
        if (pitch_model_get_integer(&inst->model, vr[i], &v) != PITCH_OK) return failed(inst);
        value[i] = (fmi2Integer)v;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    Instance *inst = (Instance *)c;
    (void)vr;
    (void)value;
    if (inst == NULL) return fmi2Error;
    return nvr == 0 ? fmi2OK : fail(inst, "this FMU has no Boolean variables");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    Instance *inst = (Instance *)c;
    (void)vr;
    (void)value;
    if (inst == NULL) return fmi2Error;
    return nvr == 0 ? fmi2OK : fail(inst, "this FMU has no String variables");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (inst == NULL) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (pitch_model_set_real(&inst->model, vr[i], value[i]) != PITCH_OK) return failed(inst);
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (inst == NULL) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (pitch_model_set_integer(&inst->model, vr[i], (int32_t)value[i]) != PITCH_OK) return failed(inst);
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Instance *inst = (Instance *)c;
    (void)vr;
    (void)value;
    if (inst == NULL) return fmi2Error;
    return nvr == 0 ? fmi2OK : fail(inst, "this FMU has no Boolean variables");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    Instance *inst = (Instance *)c;
    (void)vr;
    (void)value;
    if (inst == NULL) return fmi2Error;
    return nvr == 0 ? fmi2OK : fail(inst, "this FMU has no String variables");
}

/* Getting and setting the internal FMU state */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || FMUstate == NULL) return fmi2Error;
    if (*FMUstate == NULL) {
        *FMUstate = inst->callbacks.allocateMemory(1, sizeof(PitchState));
        if (*FMUstate == NULL) return fail(inst, "out of memory for an FMU state");
    }
    memcpy(*FMUstate, &inst->model.s, sizeof(PitchState));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *inst = (Instance *)c;
    if (inst == NULL) return fmi2Error;
    if (FMUstate == NULL) return fail(inst, "fmi2SetFMUstate: no state given");
    memcpy(&inst->model.s, FMUstate, sizeof(PitchState));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || FMUstate == NULL) return fmi2Error;
    if (*FMUstate != NULL) inst->callbacks.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    Instance *inst = (Instance *)c;
    (void)FMUstate;
    if (inst == NULL || size == NULL) return fmi2Error;
    *size = pitch_state_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    Instance *inst = (Instance *)c;
    if (inst == NULL) return fmi2Error;
    if (FMUstate == NULL || serializedState == NULL) return fail(inst, "fmi2SerializeFMUstate: no state given");
    if (size < pitch_state_serialized_size()) return fail(inst, "fmi2SerializeFMUstate: the buffer is too small");
    pitch_state_serialize((const PitchState *)FMUstate, (unsigned char *)serializedState);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    PitchState state;
    if (inst == NULL || FMUstate == NULL) return fmi2Error;
    if (serializedState == NULL) return fail(inst, "fmi2DeSerializeFMUstate: no state given");
    if (pitch_state_deserialize(&inst->model, (const unsigned char *)serializedState, size, &state) != PITCH_OK) {
        return failed(inst);
    }
    if (*FMUstate == NULL) {
        *FMUstate = inst->callbacks.allocateMemory(1, sizeof(PitchState));
        if (*FMUstate == NULL) return fail(inst, "out of memory for an FMU state");
    }
    memcpy(*FMUstate, &state, sizeof state);
    return fmi2OK;
}

/* Unsupported: partial derivatives */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    if (c == NULL) return fmi2Error;
    return fail((Instance *)c, "directional derivatives are not provided");
}

/* Co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    if (c == NULL) return fmi2Error;
    return fail((Instance *)c, "input derivatives are not supported");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    if (c == NULL) return fmi2Error;
    return fail((Instance *)c, "output derivatives are not provided");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *inst = (Instance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (inst == NULL) return fmi2Error;
    if (pitch_model_do_step(&inst->model, currentCommunicationPoint, communicationStepSize) != PITCH_OK) {
        return failed(inst);
    }
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    if (c == NULL) return fmi2Error;
    return fail((Instance *)c, "steps are synchronous: there is none to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    if (c == NULL) return fmi2Error;
    return fail((Instance *)c, "fmi2GetStatus: steps are synchronous, there is no pending status");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || value == NULL) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return fail(inst, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is provided");
    *value = inst->model.s.time_s;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    if (c == NULL) return fmi2Error;
    return fail((Instance *)c, "fmi2GetIntegerStatus: no integer status is provided");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || value == NULL) return fmi2Error;
    if (s != fmi2Terminated) return fail(inst, "fmi2GetBooleanStatus: only fmi2Terminated is provided");
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    if (c == NULL) return fmi2Error;
    return fail((Instance *)c, "fmi2GetStringStatus: no string status is provided");
}

/* Unsupported: model exchange (declared by the standard's header; a co-simulation FMU refuses them) */

static fmi2Status no_model_exchange(fmi2Component c) {
    if (c == NULL) return fmi2Error;
    return fail((Instance *)c, "this FMU supports co-simulation only");
}

fmi2Status fmi2EnterEventMode(fmi2Component c) { return no_model_exchange(c); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *fmi2eventInfo) {
    (void)fmi2eventInfo;
    return no_model_exchange(c);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return no_model_exchange(c); }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return no_model_exchange(c);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return no_model_exchange(c);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return no_model_exchange(c);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives;
    (void)nx;
    return no_model_exchange(c);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    (void)ni;
    return no_model_exchange(c);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return no_model_exchange(c);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal;
    (void)nx;
    return no_model_exchange(c);
}
