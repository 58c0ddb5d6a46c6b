/*
 * The FMI 3.0 co-simulation interface of the birthsim FMUs: thin wrappers of the core
 * (fmu_common.c), the same variables, checks and model as the FMI 2.0 interface
 * (fmu_fmi2.c), with FMI 3.0's independent variable `time` (value reference FMU_VR_TIME),
 * its logger (no memory callbacks: calloc/free) and its function set.  No event mode, no
 * clocks, no FMU state: those functions refuse with a message.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_common.h"

#define INST(inst) fmu_inst *c = (fmu_inst *)(inst); if (!c) return fmi3Error

typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} api3;

static void fmi3_logger(fmu_inst *c, fmu_status status, const char *category, const char *message)
{
    const api3 *a = (const api3 *)c->api;
    if (a && a->log) a->log(a->env, (fmi3Status)status, category, message);
}

static void *zalloc(size_t n, size_t size) { return calloc(n, size); }

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance inst, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    size_t k;
    INST(inst);
    for (k = 0; k < nCategories; ++k) {
        if (!categories || !categories[k] || (strcmp(categories[k], "logStatusError") != 0
                                              && strcmp(categories[k], "logStatusWarning") != 0
                                              && strcmp(categories[k], "logAll") != 0)) {
            fmu_log(c, FMU_ERROR, "fmi3SetDebugLogging: unknown log category %s (known: logStatusError, "
                    "logStatusWarning, logAll)", categories && categories[k] ? categories[k] : "(null)");
            return fmi3Error;
        }
    }
    c->logging = loggingOn ? 1 : 0;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    api3 *a = (api3 *)calloc(1, sizeof *a);
    fmu_inst *c;
    (void)visible; (void)earlyReturnAllowed; (void)requiredIntermediateVariables; (void)intermediateUpdate;
    if (!a) return NULL;
    a->env = instanceEnvironment;
    a->log = logMessage;
    if (eventModeUsed || nRequiredIntermediateVariables) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError", "fmi3InstantiateCoSimulation: "
                       FMU_MODEL_IDENTIFIER " has no event mode and no intermediate variables");
        free(a);
        return NULL;
    }
    c = fmu_new("fmi3InstantiateCoSimulation", instanceName, instantiationToken, resourcePath, loggingOn,
                fmi3_logger, a,
                zalloc, free);
    if (!c) free(a);
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: " FMU_MODEL_IDENTIFIER " is a co-simulation FMU only");
    (void)instanceName;
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: " FMU_MODEL_IDENTIFIER " is a co-simulation FMU only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance inst)
{
    fmu_inst *c = (fmu_inst *)inst;
    void *a;
    if (!c) return;
    a = c->api;
    fmu_free(c);
    free(a);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance inst, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    INST(inst);
    (void)toleranceDefined; (void)tolerance;
    if (fmu_setup(c, "fmi3EnterInitializationMode", startTime, stopTimeDefined, stopTime) != FMU_OK) return fmi3Error;
    return (fmi3Status)fmu_enter_init(c, "fmi3EnterInitializationMode");
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance inst)
{ INST(inst); return (fmi3Status)fmu_exit_init(c, "fmi3ExitInitializationMode"); }
fmi3Status fmi3Terminate(fmi3Instance inst) { INST(inst); return (fmi3Status)fmu_terminate(c, "fmi3Terminate"); }
fmi3Status fmi3Reset(fmi3Instance inst) { INST(inst); fmu_reset(c); return fmi3OK; }

/* scalar variables only: one value per value reference */
static int counts_ok(fmu_inst *c, const char *fn, size_t nvr, size_t nValues)
{
    if (nvr == nValues) return 1;
    fmu_log(c, FMU_ERROR, "%s: %zu values for %zu value references (the variables are scalars)", fn, nValues, nvr);
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues)
{
    size_t k;
    INST(inst);
    if (!counts_ok(c, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    for (k = 0; k < nvr; ++k) {
        if (vr[k] == FMU_VR_TIME) values[k] = c->t;
        else if (fmu_get_real(c, "fmi3GetFloat64", &vr[k], 1, &values[k]) != FMU_OK) return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[],
                          size_t nValues)
{
    size_t k;
    INST(inst);
    if (!counts_ok(c, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
    for (k = 0; k < nvr; ++k) {
        if (vr[k] == FMU_VR_TIME) {
            fmu_log(c, FMU_ERROR, "fmi3SetFloat64: time is the independent variable and cannot be set");
            return fmi3Error;
        }
    }
    return (fmi3Status)fmu_set_real(c, "fmi3SetFloat64", vr, nvr, values);
}

fmi3Status fmi3GetInt32(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues)
{
    int buf[FMU_NI > 0 ? FMU_NI : 1];
    size_t k;
    INST(inst);
    if (!counts_ok(c, "fmi3GetInt32", nvr, nValues)) return fmi3Error;
    for (k = 0; k < nvr; ++k) {
        if (fmu_get_int(c, "fmi3GetInt32", &vr[k], 1, buf) != FMU_OK) return fmi3Error;
        values[k] = (fmi3Int32)buf[0];
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues)
{
    size_t k;
    INST(inst);
    if (!counts_ok(c, "fmi3SetInt32", nvr, nValues)) return fmi3Error;
    for (k = 0; k < nvr; ++k) {
        int v = (int)values[k];
        if (fmu_set_int(c, "fmi3SetInt32", &vr[k], 1, &v) != FMU_OK) return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3GetString(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, fmi3String values[],
                         size_t nValues)
{
    INST(inst);
    if (!counts_ok(c, "fmi3GetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmu_get_string(c, "fmi3GetString", vr, nvr, values);
}

fmi3Status fmi3SetString(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, const fmi3String values[],
                         size_t nValues)
{
    INST(inst);
    if (!counts_ok(c, "fmi3SetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmu_set_string(c, "fmi3SetString", vr, nvr, values);
}

/* the types this FMU has no variables of */
#define NONE(name, T, what)                                                                                    \
    fmi3Status fmi3Get##name(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, T values[],          \
                             size_t nValues)                                                                   \
    { INST(inst); (void)values; (void)nValues; return (fmi3Status)fmu_no_such(c, "fmi3Get" #name, vr, nvr, what); } \
    fmi3Status fmi3Set##name(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, const T values[],    \
                             size_t nValues)                                                                   \
    { INST(inst); (void)values; (void)nValues; return (fmi3Status)fmu_no_such(c, "fmi3Set" #name, vr, nvr, what); }
NONE(Float32, fmi3Float32, "Float32")
NONE(Int8, fmi3Int8, "Int8")
NONE(UInt8, fmi3UInt8, "UInt8")
NONE(Int16, fmi3Int16, "Int16")
NONE(UInt16, fmi3UInt16, "UInt16")
NONE(UInt32, fmi3UInt32, "UInt32")
NONE(Int64, fmi3Int64, "Int64")
NONE(UInt64, fmi3UInt64, "UInt64")
NONE(Boolean, fmi3Boolean, "Boolean")

fmi3Status fmi3GetBinary(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues)
{
    INST(inst);
    (void)valueSizes; (void)values; (void)nValues;
    return (fmi3Status)fmu_no_such(c, "fmi3GetBinary", vr, nvr, "Binary");
}
fmi3Status fmi3SetBinary(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    INST(inst);
    (void)valueSizes; (void)values; (void)nValues;
    return (fmi3Status)fmu_no_such(c, "fmi3SetBinary", vr, nvr, "Binary");
}
fmi3Status fmi3GetClock(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
{ INST(inst); (void)values; return (fmi3Status)fmu_no_such(c, "fmi3GetClock", vr, nvr, "Clock"); }
fmi3Status fmi3SetClock(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
{ INST(inst); (void)values; return (fmi3Status)fmu_no_such(c, "fmi3SetClock", vr, nvr, "Clock"); }

/* not supported (the capability flags of modelDescription.xml say so) */
#define NO(fn, why) INST(inst); return (fmi3Status)fmu_unsupported(c, fn, why)
fmi3Status fmi3EnterEventMode(fmi3Instance inst) { NO("fmi3EnterEventMode", "no event mode"); }
fmi3Status fmi3EnterStepMode(fmi3Instance inst)
{
    NO("fmi3EnterStepMode", "no event mode: step mode follows initialization");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance inst)
{
    NO("fmi3EnterConfigurationMode", "no structural parameters");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance inst) { NO("fmi3ExitConfigurationMode", "no structural parameters"); }
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance inst) { NO("fmi3EvaluateDiscreteStates", "no event mode"); }
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance inst) { NO("fmi3EnterContinuousTimeMode", "co-simulation only"); }
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance inst, fmi3ValueReference vr, size_t *n)
{ (void)vr; (void)n; NO("fmi3GetNumberOfVariableDependencies", "the dependencies are in modelDescription.xml"); }
fmi3Status fmi3GetVariableDependencies(fmi3Instance inst, fmi3ValueReference dependent, size_t ei[],
                                       fmi3ValueReference independents[], size_t eii[], fmi3DependencyKind kinds[],
                                       size_t n)
{
    (void)dependent; (void)ei; (void)independents; (void)eii; (void)kinds; (void)n;
    NO("fmi3GetVariableDependencies", "the dependencies are in modelDescription.xml");
}
fmi3Status fmi3GetFMUState(fmi3Instance inst, fmi3FMUState *s)
{
    (void)s; NO("fmi3GetFMUState", "canGetAndSetFMUState = false");
}
fmi3Status fmi3SetFMUState(fmi3Instance inst, fmi3FMUState s)
{
    (void)s; NO("fmi3SetFMUState", "canGetAndSetFMUState = false");
}
fmi3Status fmi3FreeFMUState(fmi3Instance inst, fmi3FMUState *s)
{
    (void)s; NO("fmi3FreeFMUState", "canGetAndSetFMUState = false");
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance inst, fmi3FMUState s, size_t *n)
{ (void)s; (void)n; NO("fmi3SerializedFMUStateSize", "canSerializeFMUState = false"); }
fmi3Status fmi3SerializeFMUState(fmi3Instance inst, fmi3FMUState s, fmi3Byte b[], size_t n)
{ (void)s; (void)b; (void)n; NO("fmi3SerializeFMUState", "canSerializeFMUState = false"); }
fmi3Status fmi3DeserializeFMUState(fmi3Instance inst, const fmi3Byte b[], size_t n, fmi3FMUState *s)
{ (void)s; (void)b; (void)n; NO("fmi3DeserializeFMUState", "canSerializeFMUState = false"); }
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance inst, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[],
                                        size_t ns, fmi3Float64 sens[], size_t nsens)
{
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)ns; (void)sens; (void)nsens;
    NO("fmi3GetDirectionalDerivative", "providesDirectionalDerivatives = false");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance inst, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[], size_t ns,
                                    fmi3Float64 sens[], size_t nsens)
{
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)ns; (void)sens; (void)nsens;
    NO("fmi3GetAdjointDerivative", "providesAdjointDerivatives = false");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3Float64 iv[],
                                  fmi3IntervalQualifier q[])
{ (void)vr; (void)n; (void)iv; (void)q; NO("fmi3GetIntervalDecimal", "no clocks"); }
fmi3Status fmi3GetIntervalFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3UInt64 cn[],
                                   fmi3UInt64 rs[], fmi3IntervalQualifier q[])
{ (void)vr; (void)n; (void)cn; (void)rs; (void)q; NO("fmi3GetIntervalFraction", "no clocks"); }
fmi3Status fmi3GetShiftDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3Float64 sh[])
{ (void)vr; (void)n; (void)sh; NO("fmi3GetShiftDecimal", "no clocks"); }
fmi3Status fmi3GetShiftFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, fmi3UInt64 cn[],
                                fmi3UInt64 rs[])
{ (void)vr; (void)n; (void)cn; (void)rs; NO("fmi3GetShiftFraction", "no clocks"); }
fmi3Status fmi3SetIntervalDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3Float64 iv[])
{ (void)vr; (void)n; (void)iv; NO("fmi3SetIntervalDecimal", "no clocks"); }
fmi3Status fmi3SetIntervalFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 cn[],
                                   const fmi3UInt64 rs[])
{ (void)vr; (void)n; (void)cn; (void)rs; NO("fmi3SetIntervalFraction", "no clocks"); }
fmi3Status fmi3SetShiftDecimal(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3Float64 sh[])
{ (void)vr; (void)n; (void)sh; NO("fmi3SetShiftDecimal", "no clocks"); }
fmi3Status fmi3SetShiftFraction(fmi3Instance inst, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 cn[],
                                const fmi3UInt64 rs[])
{ (void)vr; (void)n; (void)cn; (void)rs; NO("fmi3SetShiftFraction", "no clocks"); }
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance inst, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *d,
                                    fmi3Boolean *e, fmi3Boolean *f, fmi3Float64 *g)
{ (void)a; (void)b; (void)d; (void)e; (void)f; (void)g; NO("fmi3UpdateDiscreteStates", "no event mode"); }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance inst, fmi3Boolean no, fmi3Boolean *a, fmi3Boolean *b)
{ (void)no; (void)a; (void)b; NO("fmi3CompletedIntegratorStep", "co-simulation only"); }
fmi3Status fmi3SetTime(fmi3Instance inst, fmi3Float64 t) { (void)t; NO("fmi3SetTime", "co-simulation only"); }
fmi3Status fmi3SetContinuousStates(fmi3Instance inst, const fmi3Float64 x[], size_t n)
{ (void)x; (void)n; NO("fmi3SetContinuousStates", "co-simulation only"); }
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance inst, fmi3Float64 d[], size_t n)
{ (void)d; (void)n; NO("fmi3GetContinuousStateDerivatives", "co-simulation only"); }
fmi3Status fmi3GetEventIndicators(fmi3Instance inst, fmi3Float64 e[], size_t n)
{ (void)e; (void)n; NO("fmi3GetEventIndicators", "co-simulation only"); }
fmi3Status fmi3GetContinuousStates(fmi3Instance inst, fmi3Float64 x[], size_t n)
{ (void)x; (void)n; NO("fmi3GetContinuousStates", "co-simulation only"); }
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance inst, fmi3Float64 x[], size_t n)
{ (void)x; (void)n; NO("fmi3GetNominalsOfContinuousStates", "co-simulation only"); }
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance inst, size_t *n)
{ (void)n; NO("fmi3GetNumberOfEventIndicators", "co-simulation only"); }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance inst, size_t *n)
{ (void)n; NO("fmi3GetNumberOfContinuousStates", "co-simulation only"); }
fmi3Status fmi3GetOutputDerivatives(fmi3Instance inst, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    NO("fmi3GetOutputDerivatives", "maxOutputDerivativeOrder = 0");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance inst, fmi3ValueReference clk, fmi3Float64 t)
{ (void)clk; (void)t; NO("fmi3ActivateModelPartition", "co-simulation only"); }

fmi3Status fmi3DoStep(fmi3Instance inst, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    fmu_status st;
    INST(inst);
    (void)noSetFMUStatePriorToCurrentPoint;
    st = fmu_do_step(c, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = c->t;
    return (fmi3Status)st;
}
