/*
 * The pitch law as an FMI 3.0 co-simulation FMU (the FMI standard (Modelica Association), version
 * 3.0): the functions of fmi3Functions.h over the model of pitch_model.h. The variables are those of
 * the FMI 2.0 FMU (Float64 for Real, Int32 for Integer), plus the independent variable time
 * (value reference 0).
 *
 * Supported: co-simulation without event mode, fixed communication steps (one step = one lane
 * frame), getting, setting and serializing the FMU state. Model exchange, scheduled execution,
 * configuration mode, clocks, derivatives and the other variable types are not: those functions
 * return fmi3Error (a get or set of no variables returns fmi3OK).
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "pitch_config.h"
#include "pitch_model.h"

#define VR_TIME 0

typedef struct {
    PitchModel model;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log;
    char instance_name[128];
    int logging_on;
} Instance;

/* Log the model's message and return fmi3Error (every failure is logged, logging on or off). */
static fmi3Status failed(Instance *inst) {
    if (inst->log != NULL) inst->log(inst->environment, fmi3Error, "logStatusError", inst->model.message);
    return fmi3Error;
}

static fmi3Status fail(fmi3Instance instance, const char *message) {
    Instance *inst = (Instance *)instance;
    if (inst == NULL) return fmi3Error;
    pitch_model_fail(&inst->model, "%s", message);
    return failed(inst);
}

static fmi3Status status_of(Instance *inst, PitchStatus status) {
    return status == PITCH_OK ? fmi3OK : failed(inst);
}

static fmi3Status check_sizes(Instance *inst, size_t nValueReferences, size_t nValues) {
    if (nValues != nValueReferences) {
        pitch_model_fail(&inst->model, "%lu values for %lu value references: every variable is a scalar",
                         (unsigned long)nValues, (unsigned long)nValueReferences);
        return failed(inst);
    }
    return fmi3OK;
}

/* Inquire version numbers and set debug logging */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    Instance *inst = (Instance *)instance;
    (void)nCategories;
    (void)categories;
    if (inst == NULL) return fmi3Error;
    inst->logging_on = loggingOn;
    return fmi3OK;
}

/* Creation and destruction of FMU instances */

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    if (logMessage != NULL) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError", "this FMU supports co-simulation only");
    }
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance *inst;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (instantiationToken == NULL || strcmp(instantiationToken, PITCH_GUID) != 0) {
        if (logMessage != NULL) {
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "the instantiationToken does not match this FMU's (" PITCH_GUID ")");
        }
        return NULL;
    }
    if (eventModeUsed) {
        if (logMessage != NULL) {
            logMessage(instanceEnvironment, fmi3Error, "logStatusError", "this FMU has no event mode");
        }
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance));
    if (inst == NULL) return NULL;
    pitch_model_init(&inst->model);
    inst->environment = instanceEnvironment;
    inst->log = logMessage;
    strncpy(inst->instance_name, instanceName != NULL ? instanceName : "pitch_law", sizeof inst->instance_name - 1);
    inst->logging_on = loggingOn;
    return inst;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage != NULL) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError", "this FMU supports co-simulation only");
    }
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

/* Enter and exit initialization mode, enter event mode, terminate and reset */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Instance *inst = (Instance *)instance;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (inst == NULL) return fmi3Error;
    return status_of(inst, pitch_model_enter_initialization(&inst->model, startTime));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Instance *inst = (Instance *)instance;
    if (inst == NULL) return fmi3Error;
    return status_of(inst, pitch_model_exit_initialization(&inst->model));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return fail(instance, "this FMU has no event mode"); }

fmi3Status fmi3Terminate(fmi3Instance instance) {
    Instance *inst = (Instance *)instance;
    if (inst == NULL) return fmi3Error;
    return status_of(inst, pitch_model_terminate(&inst->model));
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    Instance *inst = (Instance *)instance;
    if (inst == NULL) return fmi3Error;
    pitch_model_init(&inst->model);
    return fmi3OK;
}

/* Getting and setting variable values */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    Instance *inst = (Instance *)instance;
    size_t i;
    if (inst == NULL) return fmi3Error;
    if (check_sizes(inst, nValueReferences, nValues) != fmi3OK) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        if (valueReferences[i] == VR_TIME) {
            values[i] = inst->model.s.time_s;
        } else if (pitch_model_get_real(&inst->model, valueReferences[i], &values[i]) != PITCH_OK) {
            return failed(inst);
        }
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues) {
    Instance *inst = (Instance *)instance;
    size_t i;
    if (inst == NULL) return fmi3Error;
    if (check_sizes(inst, nValueReferences, nValues) != fmi3OK) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        if (pitch_model_get_integer(&inst->model, valueReferences[i], &values[i]) != PITCH_OK) return failed(inst);
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    Instance *inst = (Instance *)instance;
    size_t i;
    if (inst == NULL) return fmi3Error;
    if (check_sizes(inst, nValueReferences, nValues) != fmi3OK) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        if (valueReferences[i] == VR_TIME) return fail(instance, "time is the independent variable: it cannot be set");
        if (pitch_model_set_real(&inst->model, valueReferences[i], values[i]) != PITCH_OK) return failed(inst);
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues) {
    Instance *inst = (Instance *)instance;
    size_t i;
    if (inst == NULL) return fmi3Error;
    if (check_sizes(inst, nValueReferences, nValues) != fmi3OK) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        if (pitch_model_set_integer(&inst->model, valueReferences[i], values[i]) != PITCH_OK) return failed(inst);
    }
    return fmi3OK;
}

/* The variable types this FMU has none of: an empty get or set is fine, any other is an error. */
#define NO_VARIABLES_OF(function, value_type, type_name) \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                        value_type values[], size_t nValues) { \
        (void)valueReferences; \
        (void)values; \
        (void)nValues; \
        if (instance == NULL) return fmi3Error; \
        return nValueReferences == 0 ? fmi3OK : fail(instance, "this FMU has no " type_name " variables"); \
    }

NO_VARIABLES_OF(fmi3GetFloat32, fmi3Float32, "Float32")
NO_VARIABLES_OF(fmi3GetInt8, fmi3Int8, "Int8")
NO_VARIABLES_OF(fmi3GetUInt8, fmi3UInt8, "UInt8")
NO_VARIABLES_OF(fmi3GetInt16, fmi3Int16, "Int16")
NO_VARIABLES_OF(fmi3GetUInt16, fmi3UInt16, "UInt16")
NO_VARIABLES_OF(fmi3GetUInt32, fmi3UInt32, "UInt32")
NO_VARIABLES_OF(fmi3GetInt64, fmi3Int64, "Int64")
NO_VARIABLES_OF(fmi3GetUInt64, fmi3UInt64, "UInt64")
NO_VARIABLES_OF(fmi3GetBoolean, fmi3Boolean, "Boolean")
NO_VARIABLES_OF(fmi3GetString, fmi3String, "String")
NO_VARIABLES_OF(fmi3SetFloat32, const fmi3Float32, "Float32")
NO_VARIABLES_OF(fmi3SetInt8, const fmi3Int8, "Int8")
NO_VARIABLES_OF(fmi3SetUInt8, const fmi3UInt8, "UInt8")
NO_VARIABLES_OF(fmi3SetInt16, const fmi3Int16, "Int16")
NO_VARIABLES_OF(fmi3SetUInt16, const fmi3UInt16, "UInt16")
NO_VARIABLES_OF(fmi3SetUInt32, const fmi3UInt32, "UInt32")
NO_VARIABLES_OF(fmi3SetInt64, const fmi3Int64, "Int64")
NO_VARIABLES_OF(fmi3SetUInt64, const fmi3UInt64, "UInt64")
NO_VARIABLES_OF(fmi3SetBoolean, const fmi3Boolean, "Boolean")
NO_VARIABLES_OF(fmi3SetString, const fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    if (instance == NULL) return fmi3Error;
    return nValueReferences == 0 ? fmi3OK : fail(instance, "this FMU has no Binary variables");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    if (instance == NULL) return fmi3Error;
    return nValueReferences == 0 ? fmi3OK : fail(instance, "this FMU has no Binary variables");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    if (instance == NULL) return fmi3Error;
    return nValueReferences == 0 ? fmi3OK : fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    if (instance == NULL) return fmi3Error;
    return nValueReferences == 0 ? fmi3OK : fail(instance, "this FMU has no clocks");
}

/* Getting variable dependency information */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    return fail(instance, "variable dependencies are not provided");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return fail(instance, "variable dependencies are not provided");
}

/* Getting and setting the internal FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    Instance *inst = (Instance *)instance;
    if (inst == NULL || FMUState == NULL) return fmi3Error;
    if (*FMUState == NULL) {
        *FMUState = malloc(sizeof(PitchState));
        if (*FMUState == NULL) return fail(instance, "out of memory for an FMU state");
    }
    memcpy(*FMUState, &inst->model.s, sizeof(PitchState));
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    Instance *inst = (Instance *)instance;
    if (inst == NULL) return fmi3Error;
    if (FMUState == NULL) return fail(instance, "fmi3SetFMUState: no state given");
    memcpy(&inst->model.s, FMUState, sizeof(PitchState));
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    if (instance == NULL || FMUState == NULL) return fmi3Error;
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    if (instance == NULL || size == NULL) return fmi3Error;
    *size = pitch_state_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    if (instance == NULL) return fmi3Error;
    if (FMUState == NULL || serializedState == NULL) return fail(instance, "fmi3SerializeFMUState: no state given");
    if (size < pitch_state_serialized_size()) return fail(instance, "fmi3SerializeFMUState: the buffer is too small");
    pitch_state_serialize((const PitchState *)FMUState, serializedState);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    Instance *inst = (Instance *)instance;
    PitchState state;
    if (inst == NULL || FMUState == NULL) return fmi3Error;
    if (serializedState == NULL) return fail(instance, "fmi3DeserializeFMUState: no state given");
    if (pitch_state_deserialize(&inst->model, serializedState, size, &state) != PITCH_OK) return failed(inst);
    if (*FMUState == NULL) {
        *FMUState = malloc(sizeof(PitchState));
        if (*FMUState == NULL) return fail(instance, "out of memory for an FMU state");
    }
    memcpy(*FMUState, &state, sizeof state);
    return fmi3OK;
}

/* Unsupported: partial derivatives */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return fail(instance, "directional derivatives are not provided");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return fail(instance, "adjoint derivatives are not provided");
}

/* Unsupported: configuration mode, clocks, event mode */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return fail(instance, "this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return fail(instance, "this FMU has no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return fail(instance, "this FMU has no clocks");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { return fail(instance, "this FMU has no event mode"); }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    return fail(instance, "this FMU has no event mode");
}

/* Unsupported: model exchange */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return fail(instance, "this FMU supports co-simulation only");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return fail(instance, "this FMU supports co-simulation only");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return fail(instance, "this FMU supports co-simulation only");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    return fail(instance, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives;
    (void)nContinuousStates;
    return fail(instance, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators;
    (void)nEventIndicators;
    return fail(instance, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    return fail(instance, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals;
    (void)nContinuousStates;
    return fail(instance, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    return fail(instance, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    return fail(instance, "this FMU supports co-simulation only");
}

/* Co-simulation */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return fail(instance, "this FMU has no event mode: it is in step mode after initialization");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    return fail(instance, "output derivatives are not provided");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Instance *inst = (Instance *)instance;
    PitchStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (inst == NULL) return fmi3Error;
    status = pitch_model_do_step(&inst->model, currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded != NULL) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi3False;
    if (earlyReturn != NULL) *earlyReturn = fmi3False;
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = inst->model.s.time_s;
    return status_of(inst, status);
}

/* Unsupported: scheduled execution */

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    return fail(instance, "this FMU supports co-simulation only");
}
