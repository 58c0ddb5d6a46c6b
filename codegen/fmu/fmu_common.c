/*
 * FMI 2.0 co-simulation functions shared by the birthsim FMUs (see fmu_common.h).
 *
 * Compiled once per FMU with that FMU's generated fmu_model.h (its variable tables) and
 * the standard FMI 2.0 headers of the importing environment (FMPy's c-code/ at build time).
 * Every entry point checks its instance, the FMI state it is called in and each value
 * reference; a refused call returns fmi2Error and tells the logger why (the variable, the
 * value, the bound), it never crashes.  Only the fmi2* symbols are exported.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_common.h"

static const char *STATE_NAME[] = {"instantiated", "initialization mode", "step mode", "terminated", "error"};

void fmu_log(fmu_inst *c, fmi2Status status, const char *fmt, ...)
{
    char buf[1024], esc[2048];
    const char *category = status == fmi2OK ? "logAll" : (status == fmi2Warning ? "logStatusWarning"
                                                                               : "logStatusError");
    size_t i, j = 0;
    va_list ap;
    if (!c || !c->cb.logger) return;
    if (status == fmi2OK && !c->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    /* the logger's message is a format string for printf-style environments: escape '%' */
    for (i = 0; buf[i] && j + 2 < sizeof esc; ++i) {
        if (buf[i] == '%') esc[j++] = '%';
        esc[j++] = buf[i];
    }
    esc[j] = '\0';
    c->cb.logger(c->cb.componentEnvironment, c->name ? c->name : FMU_MODEL_IDENTIFIER, status, category, esc);
}

/* refuse a call outside the states that allow it (mask of 1 << fmu_state) */
static int state_ok(fmu_inst *c, const char *fn, unsigned mask)
{
    if (mask & (1u << c->state)) return 1;
    fmu_log(c, fmi2Error, "%s: not allowed in %s", fn, STATE_NAME[c->state]);
    return 0;
}
#define S_(x) (1u << (x))
#define ANY_STATE (S_(ST_INSTANTIATED) | S_(ST_INIT) | S_(ST_STEP) | S_(ST_TERMINATED) | S_(ST_ERROR))

static fmi2Status fail(fmu_inst *c, fmi2Status status)
{
    if (status == fmi2Error || status == fmi2Fatal) c->state = ST_ERROR;
    return status;
}

static char *dup_string(fmu_inst *c, const char *s)
{
    size_t n = strlen(s) + 1;
    char *d = (char *)c->cb.allocateMemory(n, 1);
    if (d) memcpy(d, s, n);
    return d;
}

/* the resources folder from fmuResourceLocation, a file URI (file:///abs, file:/abs, file://localhost/abs) */
static char *resource_path(fmu_inst *c, const char *uri)
{
    const char *p = uri;
    char *out, *o;
    if (!uri || !*uri) return NULL;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file:/", 6) == 0) p += 5;
    else if (strncmp(p, "file:", 5) == 0) return NULL;     /* file://host/...: not a local folder */
    out = o = (char *)c->cb.allocateMemory(strlen(p) + 1, 1);
    if (!out) return NULL;
    /* a drive letter after the slash (file:///C:/...): drop the slash */
    if (p[0] == '/' && p[1] && p[2] == ':') ++p;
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

static void reset_values(fmu_inst *c)
{
    int k;
    for (k = 0; k < FMU_NR; ++k) c->r[k] = FMU_REALS[k].start;
    for (k = 0; k < FMU_NI; ++k) c->i[k] = (int)FMU_INTS[k].start;
    for (k = 0; k < FMU_NS; ++k) {
        if (c->s[k]) c->cb.freeMemory(c->s[k]);
        c->s[k] = dup_string(c, "");
    }
    c->t = 0.0;
    c->dirty = 1;
    c->ready = 0;
    memset(c->x, 0, sizeof c->x);
    memset(c->xi, 0, sizeof c->xi);
    memset(c->xi_dot, 0, sizeof c->xi_dot);
}

/* ------------------------------------------------------------------ consistency, valve map */

int fmu_check_consistency(fmu_inst *c)
{
    /* the relations of models/params.py check_consistency */
    const double *p = FMU_P(c);
    const int S_p[2] = {BIRTHSIM_P_S_P1, BIRTHSIM_P_S_P2}, S_n[2] = {BIRTHSIM_P_S_N1, BIRTHSIM_P_S_N2};
    const int F_c[2] = {BIRTHSIM_P_F_C1, BIRTHSIM_P_F_C2}, F_s[2] = {BIRTHSIM_P_F_S1, BIRTHSIM_P_F_S2};
    int i;
    for (i = 0; i < 2; ++i) {
        if (!(p[S_n[i]] < p[S_p[i]])) {
            fmu_log(c, fmi2Error, "p.S_n%d = %g m^2 must be smaller than p.S_p%d = %g m^2 (rod side)",
                    i + 1, p[S_n[i]], i + 1, p[S_p[i]]);
            return 1;
        }
    }
    if (p[BIRTHSIM_P_FRICTION_LUGRE] == 1.0) {
        for (i = 0; i < 2; ++i) {
            if (!(p[F_c[i]] > 0.0)) {
                fmu_log(c, fmi2Error, "p.F_c%d = %g N must be positive under p.friction_lugre = 1", i + 1, p[F_c[i]]);
                return 1;
            }
            if (!(p[F_s[i]] >= p[F_c[i]])) {
                fmu_log(c, fmi2Error, "p.F_s%d = %g N must be at least p.F_c%d = %g N under p.friction_lugre = 1",
                        i + 1, p[F_s[i]], i + 1, p[F_c[i]]);
                return 1;
            }
        }
    }
    return 0;
}

int fmu_load_map(fmu_inst *c)
{
    const char *file = c->s[FMU_VR_S_MAP];
    char path[4096], magic[64];
    int version = 0;
    long n = 0, k;
    FILE *f;
    if (file && *file) {
        snprintf(path, sizeof path, "%s", file);
    } else if (c->resources) {
        snprintf(path, sizeof path, "%s/%s", c->resources, FMU_MAP_RESOURCE);
    } else {
        fmu_log(c, fmi2Error, "no valve map: valve_map_file is empty and fmuResourceLocation gave no local folder");
        return 1;
    }
    f = fopen(path, "r");
    if (!f) {
        fmu_log(c, fmi2Error, "valve_map_file %s: cannot open", path);
        return 1;
    }
    if (fscanf(f, "%63s %d %ld", magic, &version, &n) != 3 || strcmp(magic, FMU_MAP_MAGIC) != 0) {
        fclose(f);
        fmu_log(c, fmi2Error, "valve_map_file %s: not a packed valve map (first word must be %s; pack a map file "
                "with python -m birthsim_codegen.fmu pack-map)", path, FMU_MAP_MAGIC);
        return 1;
    }
    if (version != BIRTHSIM_VMAP_VERSION || n != BIRTHSIM_VMAP_N) {
        fclose(f);
        fmu_log(c, fmi2Error, "valve_map_file %s: version %d with %ld values, this FMU reads version %d with %d",
                path, version, n, BIRTHSIM_VMAP_VERSION, BIRTHSIM_VMAP_N);
        return 1;
    }
    while ((k = fgetc(f)) != EOF && k != '\n') {}     /* the rest of the header line: the source */
    for (k = 0; k < n; ++k) {
        if (fscanf(f, "%lf", &c->map[k]) != 1 || !isfinite(c->map[k])) {
            fclose(f);
            fmu_log(c, fmi2Error, "valve_map_file %s: value %ld of %ld is missing or not a finite number",
                    path, k + 1, n);
            return 1;
        }
    }
    fclose(f);
    if (birthsim_vmap_check(c->map)) {
        fmu_log(c, fmi2Error, "valve_map_file %s: refused by birthsim_vmap_check (version, sizes, lookup modes)",
                path);
        return 1;
    }
    return 0;
}

/* ------------------------------------------------------------------ version, logging */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    fmu_inst *c = (fmu_inst *)comp;
    size_t k;
    if (!c) return fmi2Error;
    for (k = 0; k < nCategories; ++k) {
        if (!categories || !categories[k] || (strcmp(categories[k], "logStatusError") != 0
                                              && strcmp(categories[k], "logStatusWarning") != 0
                                              && strcmp(categories[k], "logAll") != 0)) {
            fmu_log(c, fmi2Error, "fmi2SetDebugLogging: unknown log category %s (known: logStatusError, "
                    "logStatusWarning, logAll)", categories && categories[k] ? categories[k] : "(null)");
            return fmi2Error;
        }
    }
    c->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* ------------------------------------------------------------------ life cycle */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    fmu_inst *c;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    c = (fmu_inst *)functions->allocateMemory(1, sizeof(fmu_inst));
    if (!c) return NULL;
    c->cb = *functions;
    c->logging = loggingOn ? 1 : 0;
    c->name = dup_string(c, instanceName ? instanceName : FMU_MODEL_IDENTIFIER);
    if (!instanceName || !*instanceName) {
        fmu_log(c, fmi2Error, "fmi2Instantiate: missing instance name");
        fmi2FreeInstance(c);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        fmu_log(c, fmi2Error, "fmi2Instantiate: %s is a co-simulation FMU only (fmuType %d)",
                FMU_MODEL_IDENTIFIER, (int)fmuType);
        fmi2FreeInstance(c);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, FMU_GUID) != 0) {
        fmu_log(c, fmi2Error, "fmi2Instantiate: GUID %s does not match this binary's %s", fmuGUID ? fmuGUID : "(null)",
                FMU_GUID);
        fmi2FreeInstance(c);
        return NULL;
    }
    c->resources = resource_path(c, fmuResourceLocation);
    c->map = (double *)functions->allocateMemory(BIRTHSIM_VMAP_N, sizeof(double));
    c->w = (casadi_real *)functions->allocateMemory(BIRTHSIM_SZ_W > 0 ? BIRTHSIM_SZ_W : 1, sizeof(casadi_real));
    if (!c->name || !c->map || !c->w) {
        fmu_log(c, fmi2Error, "fmi2Instantiate: out of memory");
        fmi2FreeInstance(c);
        return NULL;
    }
    reset_values(c);
    c->state = ST_INSTANTIATED;
    fmu_log(c, fmi2OK, "fmi2Instantiate: %s, resources %s", FMU_MODEL_IDENTIFIER, c->resources ? c->resources : "-");
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    fmu_inst *c = (fmu_inst *)comp;
    int k;
    if (!c) return;
    for (k = 0; k < FMU_NS; ++k)
        if (c->s[k]) c->cb.freeMemory(c->s[k]);
    if (c->map) c->cb.freeMemory(c->map);
    if (c->w) c->cb.freeMemory(c->w);
    if (c->resources) c->cb.freeMemory(c->resources);
    if (c->name) c->cb.freeMemory(c->name);
    c->cb.freeMemory(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    fmu_inst *c = (fmu_inst *)comp;
    (void)toleranceDefined; (void)tolerance;
    if (!c) return fmi2Error;
    if (!state_ok(c, "fmi2SetupExperiment", S_(ST_INSTANTIATED))) return fail(c, fmi2Error);
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        fmu_log(c, fmi2Error, "fmi2SetupExperiment: startTime %g, stopTime %g: need finite times with stop >= start",
                startTime, stopTime);
        return fail(c, fmi2Error);
    }
    c->t = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    fmu_inst *c = (fmu_inst *)comp;
    if (!c) return fmi2Error;
    if (!state_ok(c, "fmi2EnterInitializationMode", S_(ST_INSTANTIATED))) return fail(c, fmi2Error);
    c->state = ST_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    fmu_inst *c = (fmu_inst *)comp;
    if (!c) return fmi2Error;
    if (!state_ok(c, "fmi2ExitInitializationMode", S_(ST_INIT))) return fail(c, fmi2Error);
    if (!c->ready && model_initialize(c) != fmi2OK) return fail(c, fmi2Error);
    c->state = ST_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    fmu_inst *c = (fmu_inst *)comp;
    if (!c) return fmi2Error;
    if (!state_ok(c, "fmi2Terminate", S_(ST_STEP) | S_(ST_INIT))) return fail(c, fmi2Error);
    c->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    fmu_inst *c = (fmu_inst *)comp;
    if (!c) return fmi2Error;
    reset_values(c);
    c->state = ST_INSTANTIATED;
    return fmi2OK;
}

/* ------------------------------------------------------------------ get and set */

/* bring the outputs up to date before they are read (initialization or step mode) */
static fmi2Status refresh(fmu_inst *c)
{
    if (c->state != ST_INIT && c->state != ST_STEP) return fmi2OK;
    if (!c->ready && model_initialize(c) != fmi2OK) return fmi2Error;
    if (c->dirty && model_outputs(c) != fmi2OK) return fmi2Error;
    return fmi2OK;
}

static int vr_ok(fmu_inst *c, const char *fn, fmi2ValueReference vr, int n, const char *type)
{
    if ((long)vr < n) return 1;
    fmu_log(c, fmi2Error, "%s: no %s variable has value reference %u (%d of them)", fn, type, (unsigned)vr, n);
    return 0;
}

/* may variable v be set now? */
static int settable(fmu_inst *c, const char *fn, const fmu_var *v)
{
    if (v->causality == FMU_INPUT) {
        if (c->state == ST_TERMINATED || c->state == ST_ERROR) {
            fmu_log(c, fmi2Error, "%s: input %s cannot be set in %s", fn, v->name, STATE_NAME[c->state]);
            return 0;
        }
        return 1;
    }
    if (v->causality == FMU_PARAMETER) {
        if (v->variability == FMU_TUNABLE ? (c->state == ST_TERMINATED || c->state == ST_ERROR)
                                          : !(c->state == ST_INSTANTIATED || c->state == ST_INIT)) {
            fmu_log(c, fmi2Error, "%s: parameter %s (variability %s) cannot be set in %s", fn, v->name,
                    v->variability == FMU_TUNABLE ? "tunable" : "fixed", STATE_NAME[c->state]);
            return 0;
        }
        return 1;
    }
    fmu_log(c, fmi2Error, "%s: %s is an %s and cannot be set", fn, v->name,
            v->causality == FMU_OUTPUT ? "output" : "internal variable");
    return 0;
}

/* is value x allowed for v?  (finite; a parameter inside its bounds and, a switch, one of its choices) */
static int value_ok(fmu_inst *c, const char *fn, const fmu_var *v, double x)
{
    int k;
    if (!isfinite(x)) {
        fmu_log(c, fmi2Error, "%s: %s = %g is not finite", fn, v->name, x);
        return 0;
    }
    if (x < v->min || x > v->max) {
        const char *sp = *v->unit ? " " : "";
        fmu_log(c, fmi2Error, "%s: %s %s = %g%s%s is outside its bounds [%g, %g]%s%s", fn,
                v->causality == FMU_PARAMETER ? "parameter" : "input", v->name, x, sp, v->unit, v->min, v->max, sp,
                v->unit);
        return 0;
    }
    if (v->n_choices) {
        for (k = 0; k < v->n_choices; ++k)
            if (x == v->choices[k]) return 1;
        fmu_log(c, fmi2Error, "%s: parameter %s = %g is a switch: one of %g, %g", fn, v->name, x, v->choices[0],
                v->choices[v->n_choices - 1]);
        return 0;
    }
    return 1;
}

static void mark_changed(fmu_inst *c, const fmu_var *v)
{
    c->dirty = 1;
    if (v->causality == FMU_PARAMETER) c->ready = 0;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    fmu_inst *c = (fmu_inst *)comp;
    size_t k;
    if (!c) return fmi2Error;
    if (nvr && (!vr || !value)) { fmu_log(c, fmi2Error, "fmi2GetReal: NULL arrays"); return fail(c, fmi2Error); }
    for (k = 0; k < nvr; ++k)
        if (!vr_ok(c, "fmi2GetReal", vr[k], FMU_NR, "Real")) return fail(c, fmi2Error);
    if (c->state != ST_ERROR && refresh(c) != fmi2OK) return fail(c, fmi2Error);
    for (k = 0; k < nvr; ++k) value[k] = c->r[vr[k]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    fmu_inst *c = (fmu_inst *)comp;
    size_t k;
    if (!c) return fmi2Error;
    if (nvr && (!vr || !value)) { fmu_log(c, fmi2Error, "fmi2SetReal: NULL arrays"); return fail(c, fmi2Error); }
    for (k = 0; k < nvr; ++k) {
        const fmu_var *v;
        if (!vr_ok(c, "fmi2SetReal", vr[k], FMU_NR, "Real")) return fail(c, fmi2Error);
        v = &FMU_REALS[vr[k]];
        if (!settable(c, "fmi2SetReal", v) || !value_ok(c, "fmi2SetReal", v, value[k])) return fail(c, fmi2Error);
        c->r[vr[k]] = value[k];
        mark_changed(c, v);
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    fmu_inst *c = (fmu_inst *)comp;
    size_t k;
    if (!c) return fmi2Error;
    if (nvr && (!vr || !value)) { fmu_log(c, fmi2Error, "fmi2GetInteger: NULL arrays"); return fail(c, fmi2Error); }
    for (k = 0; k < nvr; ++k) {
        if (!vr_ok(c, "fmi2GetInteger", vr[k], FMU_NI, "Integer")) return fail(c, fmi2Error);
        value[k] = c->i[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    fmu_inst *c = (fmu_inst *)comp;
    size_t k;
    if (!c) return fmi2Error;
    if (nvr && (!vr || !value)) { fmu_log(c, fmi2Error, "fmi2SetInteger: NULL arrays"); return fail(c, fmi2Error); }
    for (k = 0; k < nvr; ++k) {
        const fmu_var *v;
        if (!vr_ok(c, "fmi2SetInteger", vr[k], FMU_NI, "Integer")) return fail(c, fmi2Error);
        v = &FMU_INTS[vr[k]];
        if (!settable(c, "fmi2SetInteger", v) || !value_ok(c, "fmi2SetInteger", v, (double)value[k]))
            return fail(c, fmi2Error);
        c->i[vr[k]] = value[k];
        mark_changed(c, v);
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    fmu_inst *c = (fmu_inst *)comp;
    (void)value;
    if (!c) return fmi2Error;
    if (nvr) return vr_ok(c, "fmi2GetBoolean", vr ? vr[0] : 0, 0, "Boolean"), fail(c, fmi2Error);
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    fmu_inst *c = (fmu_inst *)comp;
    (void)value;
    if (!c) return fmi2Error;
    if (nvr) return vr_ok(c, "fmi2SetBoolean", vr ? vr[0] : 0, 0, "Boolean"), fail(c, fmi2Error);
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    fmu_inst *c = (fmu_inst *)comp;
    size_t k;
    if (!c) return fmi2Error;
    if (nvr && (!vr || !value)) { fmu_log(c, fmi2Error, "fmi2GetString: NULL arrays"); return fail(c, fmi2Error); }
    for (k = 0; k < nvr; ++k) {
        if (!vr_ok(c, "fmi2GetString", vr[k], FMU_NS, "String")) return fail(c, fmi2Error);
        value[k] = c->s[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    fmu_inst *c = (fmu_inst *)comp;
    size_t k;
    if (!c) return fmi2Error;
    if (nvr && (!vr || !value)) { fmu_log(c, fmi2Error, "fmi2SetString: NULL arrays"); return fail(c, fmi2Error); }
    for (k = 0; k < nvr; ++k) {
        const fmu_var *v;
        char *d;
        if (!vr_ok(c, "fmi2SetString", vr[k], FMU_NS, "String")) return fail(c, fmi2Error);
        v = &FMU_STRINGS[vr[k]];
        if (!settable(c, "fmi2SetString", v)) return fail(c, fmi2Error);
        d = dup_string(c, value[k] ? value[k] : "");
        if (!d) { fmu_log(c, fmi2Error, "fmi2SetString: out of memory"); return fail(c, fmi2Error); }
        if (c->s[vr[k]]) c->cb.freeMemory(c->s[vr[k]]);
        c->s[vr[k]] = d;
        mark_changed(c, v);
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------ not supported (capability flags false) */

static fmi2Status unsupported(fmi2Component comp, const char *fn, const char *why)
{
    fmu_inst *c = (fmu_inst *)comp;
    if (!c) return fmi2Error;
    fmu_log(c, fmi2Error, "%s: not supported by %s (%s)", fn, FMU_MODEL_IDENTIFIER, why);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{ (void)s; return unsupported(c, "fmi2GetFMUstate", "canGetAndSetFMUstate = false"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{ (void)s; return unsupported(c, "fmi2SetFMUstate", "canGetAndSetFMUstate = false"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{ (void)s; return unsupported(c, "fmi2FreeFMUstate", "canGetAndSetFMUstate = false"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{ (void)s; (void)n; return unsupported(c, "fmi2SerializedFMUstateSize", "canSerializeFMUstate = false"); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ (void)s; (void)b; (void)n; return unsupported(c, "fmi2SerializeFMUstate", "canSerializeFMUstate = false"); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{ (void)s; (void)b; (void)n; return unsupported(c, "fmi2DeSerializeFMUstate", "canSerializeFMUstate = false"); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative = false");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs = false: inputs are held");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder = 0");
}
fmi2Status fmi2CancelStep(fmi2Component c)
{ return unsupported(c, "fmi2CancelStep", "fmi2DoStep always completes before it returns"); }

/* ------------------------------------------------------------------ stepping and status */

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    fmu_inst *c = (fmu_inst *)comp;
    double tol;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c) return fmi2Error;
    if (!state_ok(c, "fmi2DoStep", S_(ST_STEP))) return fail(c, fmi2Error);
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize)) {
        fmu_log(c, fmi2Error, "fmi2DoStep: communicationStepSize = %g s must be positive and finite",
                communicationStepSize);
        return fail(c, fmi2Error);
    }
    /* the master's time must be the FMU's: a step cannot be repeated or skipped without an FMU state */
    tol = 1e-9 * (fabs(c->t) > 1.0 ? fabs(c->t) : 1.0);
    if (!(fabs(currentCommunicationPoint - c->t) <= tol)) {
        fmu_log(c, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %.17g s is not the FMU's time %.17g s",
                currentCommunicationPoint, c->t);
        return fail(c, fmi2Error);
    }
    if (refresh(c) != fmi2OK || model_step(c, communicationStepSize) != fmi2OK) return fail(c, fmi2Error);
    c->t = currentCommunicationPoint + communicationStepSize;
    c->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    fmu_inst *c = (fmu_inst *)comp;
    if (!c || !value) return fmi2Error;
    if (s == fmi2DoStepStatus) { *value = fmi2OK; return fmi2OK; }
    fmu_log(c, fmi2Error, "fmi2GetStatus: status kind %d is not a fmi2Status", (int)s);
    return fmi2Error;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    fmu_inst *c = (fmu_inst *)comp;
    if (!c || !value) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) { *value = c->t; return fmi2OK; }
    fmu_log(c, fmi2Error, "fmi2GetRealStatus: status kind %d is not a real", (int)s);
    return fmi2Error;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)value;
    return unsupported(comp, "fmi2GetIntegerStatus", s == fmi2PendingStatus ? "no asynchronous step" : "no kind");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    fmu_inst *c = (fmu_inst *)comp;
    if (!c || !value) return fmi2Error;
    if (s == fmi2Terminated) { *value = fmi2False; return fmi2OK; }
    fmu_log(c, fmi2Error, "fmi2GetBooleanStatus: status kind %d is not a boolean", (int)s);
    return fmi2Error;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value)
{
    (void)value;
    return unsupported(comp, "fmi2GetStringStatus", s == fmi2PendingStatus ? "no asynchronous step" : "no kind");
}
