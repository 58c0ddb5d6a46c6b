/*
 * The FMI 2.0 co-simulation interface of the birthsim FMUs: thin wrappers of the core
 * (fmu_common.c) with the environment's callbacks (logger, memory).  Only the fmi2*
 * symbols are exported (built with hidden visibility, FMI2_Export on these).
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_common.h"

#define INST(comp) fmu_inst *c = (fmu_inst *)(comp); if (!c) return fmi2Error

/* the logger's message is a format string for printf-style environments: escape '%' */
static void fmi2_logger(fmu_inst *c, fmu_status status, const char *category, const char *message)
{
    const fmi2CallbackFunctions *cb = (const fmi2CallbackFunctions *)c->api;
    char esc[2048];
    size_t i, j = 0;
    if (!cb || !cb->logger) return;
    for (i = 0; message[i] && j + 2 < sizeof esc; ++i) {
        if (message[i] == '%') esc[j++] = '%';
        esc[j++] = message[i];
    }
    esc[j] = '\0';
    cb->logger(cb->componentEnvironment, c->name ? c->name : FMU_MODEL_IDENTIFIER, (fmi2Status)status, category,
               esc);
}

/* the resources folder from fmuResourceLocation, a file URI (file:///abs, file:/abs, file://localhost/abs) */
static char *resource_path(const fmi2CallbackFunctions *cb, const char *uri)
{
    const char *p = uri;
    char *out, *o;
    if (!uri || !*uri) return NULL;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file:/", 6) == 0) p += 5;
    else if (strncmp(p, "file:", 5) == 0) return NULL;     /* file://host/...: not a local folder */
    out = o = (char *)cb->allocateMemory(strlen(p) + 1, 1);
    if (!out) return NULL;
    if (p[0] == '/' && p[1] && p[2] == ':') ++p;           /* file:///C:/...: a drive letter */
    while (*p) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            *o++ = (char)strtol(hex, NULL, 16);
            p += 3;
        } else {
            *o++ = *p++;
        }
    }
    *o = '\0';
    return out;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    size_t k;
    INST(comp);
    for (k = 0; k < nCategories; ++k) {
        if (!categories || !categories[k] || (strcmp(categories[k], "logStatusError") != 0
                                              && strcmp(categories[k], "logStatusWarning") != 0
                                              && strcmp(categories[k], "logAll") != 0)) {
            fmu_log(c, FMU_ERROR, "fmi2SetDebugLogging: unknown log category %s (known: logStatusError, "
                    "logStatusWarning, logAll)", categories && categories[k] ? categories[k] : "(null)");
            return fmi2Error;
        }
    }
    c->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    fmi2CallbackFunctions *cb;
    fmu_inst *c;
    char *res;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    cb = (fmi2CallbackFunctions *)functions->allocateMemory(1, sizeof *cb);
    if (!cb) return NULL;
    *cb = *functions;
    if (fmuType != fmi2CoSimulation) {
        if (cb->logger)
            cb->logger(cb->componentEnvironment, instanceName ? instanceName : FMU_MODEL_IDENTIFIER, fmi2Error,
                       "logStatusError", "fmi2Instantiate: " FMU_MODEL_IDENTIFIER " is a co-simulation FMU only");
        functions->freeMemory(cb);
        return NULL;
    }
    res = resource_path(cb, fmuResourceLocation);
    c = fmu_new("fmi2Instantiate", instanceName, fmuGUID, res, loggingOn, fmi2_logger, cb, cb->allocateMemory,
                cb->freeMemory);
    if (res) functions->freeMemory(res);
    if (!c) functions->freeMemory(cb);
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    fmu_inst *c = (fmu_inst *)comp;
    fmi2CallbackFunctions *cb;
    if (!c) return;
    cb = (fmi2CallbackFunctions *)c->api;
    fmu_free(c);
    cb->freeMemory(cb);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    INST(comp);
    (void)toleranceDefined; (void)tolerance;
    return (fmi2Status)fmu_setup(c, "fmi2SetupExperiment", startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{ INST(comp); return (fmi2Status)fmu_enter_init(c, "fmi2EnterInitializationMode"); }
fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{ INST(comp); return (fmi2Status)fmu_exit_init(c, "fmi2ExitInitializationMode"); }
fmi2Status fmi2Terminate(fmi2Component comp)
{ INST(comp); return (fmi2Status)fmu_terminate(c, "fmi2Terminate"); }
fmi2Status fmi2Reset(fmi2Component comp)
{ INST(comp); fmu_reset(c); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{ INST(comp); return (fmi2Status)fmu_get_real(c, "fmi2GetReal", vr, nvr, value); }
fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{ INST(comp); return (fmi2Status)fmu_set_real(c, "fmi2SetReal", vr, nvr, value); }
fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{ INST(comp); return (fmi2Status)fmu_get_int(c, "fmi2GetInteger", vr, nvr, value); }
fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{ INST(comp); return (fmi2Status)fmu_set_int(c, "fmi2SetInteger", vr, nvr, value); }
fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{ INST(comp); (void)value; return (fmi2Status)fmu_no_such(c, "fmi2GetBoolean", vr, nvr, "Boolean"); }
fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{ INST(comp); (void)value; return (fmi2Status)fmu_no_such(c, "fmi2SetBoolean", vr, nvr, "Boolean"); }
fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{ INST(comp); return (fmi2Status)fmu_get_string(c, "fmi2GetString", vr, nvr, value); }
fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{ INST(comp); return (fmi2Status)fmu_set_string(c, "fmi2SetString", vr, nvr, value); }

/* not supported (the capability flags of modelDescription.xml say so) */
#define NO(fn, why) INST(comp); return (fmi2Status)fmu_unsupported(c, fn, why)
fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *s)
{ (void)s; NO("fmi2GetFMUstate", "canGetAndSetFMUstate = false"); }
fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate s)
{ (void)s; NO("fmi2SetFMUstate", "canGetAndSetFMUstate = false"); }
fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *s)
{ (void)s; NO("fmi2FreeFMUstate", "canGetAndSetFMUstate = false"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate s, size_t *n)
{ (void)s; (void)n; NO("fmi2SerializedFMUstateSize", "canSerializeFMUstate = false"); }
fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ (void)s; (void)b; (void)n; NO("fmi2SerializeFMUstate", "canSerializeFMUstate = false"); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{ (void)s; (void)b; (void)n; NO("fmi2DeSerializeFMUstate", "canSerializeFMUstate = false"); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    NO("fmi2GetDirectionalDerivative", "providesDirectionalDerivative = false");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    NO("fmi2SetRealInputDerivatives", "canInterpolateInputs = false: inputs are held");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    NO("fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder = 0");
}
fmi2Status fmi2CancelStep(fmi2Component comp) { NO("fmi2CancelStep", "fmi2DoStep completes before it returns"); }
fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{ (void)s; (void)value; NO("fmi2GetIntegerStatus", "no integer status"); }
fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value)
{ (void)s; (void)value; NO("fmi2GetStringStatus", "no asynchronous step"); }

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    INST(comp);
    (void)noSetFMUStatePriorToCurrentPoint;
    return (fmi2Status)fmu_do_step(c, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    INST(comp);
    if (value && s == fmi2DoStepStatus) { *value = fmi2OK; return fmi2OK; }
    return (fmi2Status)fmu_unsupported(c, "fmi2GetStatus", "only fmi2DoStepStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    INST(comp);
    if (value && s == fmi2LastSuccessfulTime) { *value = c->t; return fmi2OK; }
    return (fmi2Status)fmu_unsupported(c, "fmi2GetRealStatus", "only fmi2LastSuccessfulTime");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    INST(comp);
    if (value && s == fmi2Terminated) { *value = fmi2False; return fmi2OK; }
    return (fmi2Status)fmu_unsupported(c, "fmi2GetBooleanStatus", "only fmi2Terminated");
}
