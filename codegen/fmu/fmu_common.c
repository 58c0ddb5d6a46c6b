/*
 * The core of the birthsim FMUs (see fmu_common.h), shared by the FMI 2.0 and FMI 3.0
 * wrappers: instance, values, state machine, checks, valve map.
 *
 * Compiled once per FMU with that FMU's generated fmu_model.h (its variable tables).
 * Every entry point checks the FMI state it is called in and each value reference; a
 * refused call returns FMU_ERROR and tells the logger why (the variable, the value, the
 * bound), it never crashes.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_common.h"

static const char *STATE_NAME[] = {"instantiated", "initialization mode", "step mode", "terminated", "error"};

#define FMU_I0 FMU_NR                 /* the first Integer value reference */
#define FMU_S0 (FMU_NR + FMU_NI)      /* the first String value reference */

void fmu_log(fmu_inst *c, fmu_status status, const char *fmt, ...)
{
    char buf[1024];
    const char *category = status == FMU_OK ? "logAll" : (status == FMU_WARNING ? "logStatusWarning"
                                                                               : "logStatusError");
    va_list ap;
    if (!c || !c->logger) return;
    if (status == FMU_OK && !c->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    c->logger(c, status, category, buf);
}

/* refuse a call outside the states that allow it (mask of 1 << fmu_state) */
static int state_ok(fmu_inst *c, const char *fn, unsigned mask)
{
    if (mask & (1u << c->state)) return 1;
    fmu_log(c, FMU_ERROR, "%s: not allowed in %s", fn, STATE_NAME[c->state]);
    return 0;
}
#define S_(x) (1u << (x))

static fmu_status fail(fmu_inst *c)
{
    c->state = ST_ERROR;
    return FMU_ERROR;
}

char *fmu_strdup(fmu_inst *c, const char *s)
{
    size_t n = strlen(s) + 1;
    char *d = (char *)c->alloc(n, 1);
    if (d) memcpy(d, s, n);
    return d;
}

void fmu_reset(fmu_inst *c)
{
    int k;
    for (k = 0; k < FMU_NR; ++k) c->r[k] = FMU_REALS[k].start;
    for (k = 0; k < FMU_NI; ++k) c->i[k] = (int)FMU_INTS[k].start;
    for (k = 0; k < FMU_NS; ++k) {
        if (c->s[k]) c->release(c->s[k]);
        c->s[k] = fmu_strdup(c, "");
    }
    c->t = 0.0;
    c->dirty = 1;
    c->ready = 0;
    memset(c->x, 0, sizeof c->x);
    memset(c->xi, 0, sizeof c->xi);
    memset(c->xi_dot, 0, sizeof c->xi_dot);
    c->state = ST_INSTANTIATED;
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
            fmu_log(c, FMU_ERROR, "p.S_n%d = %g m^2 must be smaller than p.S_p%d = %g m^2 (rod side)",
                    i + 1, p[S_n[i]], i + 1, p[S_p[i]]);
            return 1;
        }
    }
    if (p[BIRTHSIM_P_FRICTION_LUGRE] == 1.0) {
        for (i = 0; i < 2; ++i) {
            if (!(p[F_c[i]] > 0.0)) {
                fmu_log(c, FMU_ERROR, "p.F_c%d = %g N must be positive under p.friction_lugre = 1", i + 1, p[F_c[i]]);
                return 1;
            }
            if (!(p[F_s[i]] >= p[F_c[i]])) {
                fmu_log(c, FMU_ERROR, "p.F_s%d = %g N must be at least p.F_c%d = %g N under p.friction_lugre = 1",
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
        fmu_log(c, FMU_ERROR, "no valve map: valve_map_file is empty and fmuResourceLocation gave no local folder");
        return 1;
    }
    f = fopen(path, "r");
    if (!f) {
        fmu_log(c, FMU_ERROR, "valve_map_file %s: cannot open", path);
        return 1;
    }
    if (fscanf(f, "%63s %d %ld", magic, &version, &n) != 3 || strcmp(magic, FMU_MAP_MAGIC) != 0) {
        fclose(f);
        fmu_log(c, FMU_ERROR, "valve_map_file %s: not a packed valve map (first word must be %s; pack a map file "
                "with python -m birthsim_codegen.fmu pack-map)", path, FMU_MAP_MAGIC);
        return 1;
    }
    if (version != BIRTHSIM_VMAP_VERSION || n != BIRTHSIM_VMAP_N) {
        fclose(f);
        fmu_log(c, FMU_ERROR, "valve_map_file %s: version %d with %ld values, this FMU reads version %d with %d",
                path, version, n, BIRTHSIM_VMAP_VERSION, BIRTHSIM_VMAP_N);
        return 1;
    }
    while ((k = fgetc(f)) != EOF && k != '\n') {}     /* the rest of the header line: the source */
    for (k = 0; k < n; ++k) {
        if (fscanf(f, "%lf", &c->map[k]) != 1 || !isfinite(c->map[k])) {
            fclose(f);
            fmu_log(c, FMU_ERROR, "valve_map_file %s: value %ld of %ld is missing or not a finite number",
                    path, k + 1, n);
            return 1;
        }
    }
    fclose(f);
    if (birthsim_vmap_check(c->map)) {
        fmu_log(c, FMU_ERROR, "valve_map_file %s: refused by birthsim_vmap_check (version, sizes, lookup modes)",
                path);
        return 1;
    }
    return 0;
}

/* ------------------------------------------------------------------ life cycle */

fmu_inst *fmu_new(const char *fn, const char *instance_name, const char *token, const char *resources,
                  int logging, fmu_logger logger, void *api, void *(*alloc)(size_t, size_t),
                  void (*release)(void *))
{
    fmu_inst *c;
    if (!alloc || !release) return NULL;
    c = (fmu_inst *)alloc(1, sizeof(fmu_inst));
    if (!c) return NULL;
    c->alloc = alloc;
    c->release = release;
    c->logger = logger;
    c->api = api;
    c->logging = logging ? 1 : 0;
    c->name = fmu_strdup(c, instance_name && *instance_name ? instance_name : FMU_MODEL_IDENTIFIER);
    if (!instance_name || !*instance_name) {
        fmu_log(c, FMU_ERROR, "%s: missing instance name", fn);
        fmu_free(c);
        return NULL;
    }
    if (!token || strcmp(token, FMU_GUID) != 0) {
        fmu_log(c, FMU_ERROR, "%s: GUID %s does not match this binary's %s", fn, token ? token : "(null)", FMU_GUID);
        fmu_free(c);
        return NULL;
    }
    c->resources = resources ? fmu_strdup(c, resources) : NULL;
    c->map = (double *)alloc(BIRTHSIM_VMAP_N, sizeof(double));
    c->w = (casadi_real *)alloc(BIRTHSIM_SZ_W > 0 ? BIRTHSIM_SZ_W : 1, sizeof(casadi_real));
    if (!c->name || !c->map || !c->w || (resources && !c->resources)) {
        fmu_log(c, FMU_ERROR, "%s: out of memory", fn);
        fmu_free(c);
        return NULL;
    }
    fmu_reset(c);
    fmu_log(c, FMU_OK, "%s: %s, resources %s", fn, FMU_MODEL_IDENTIFIER, c->resources ? c->resources : "-");
    return c;
}

void fmu_free(fmu_inst *c)
{
    int k;
    if (!c) return;
    for (k = 0; k < FMU_NS; ++k)
        if (c->s[k]) c->release(c->s[k]);
    if (c->map) c->release(c->map);
    if (c->w) c->release(c->w);
    if (c->resources) c->release(c->resources);
    if (c->name) c->release(c->name);
    c->release(c);
}

fmu_status fmu_setup(fmu_inst *c, const char *fn, double start, int stop_defined, double stop)
{
    if (!state_ok(c, fn, S_(ST_INSTANTIATED))) return fail(c);
    if (!isfinite(start) || (stop_defined && !(stop >= start))) {
        fmu_log(c, FMU_ERROR, "%s: startTime %g, stopTime %g: need finite times with stop >= start", fn, start, stop);
        return fail(c);
    }
    c->t = start;
    return FMU_OK;
}

fmu_status fmu_enter_init(fmu_inst *c, const char *fn)
{
    if (!state_ok(c, fn, S_(ST_INSTANTIATED))) return fail(c);
    c->state = ST_INIT;
    return FMU_OK;
}

fmu_status fmu_exit_init(fmu_inst *c, const char *fn)
{
    if (!state_ok(c, fn, S_(ST_INIT))) return fail(c);
    if (!c->ready && model_initialize(c) != FMU_OK) return fail(c);
    c->state = ST_STEP;
    return FMU_OK;
}

fmu_status fmu_terminate(fmu_inst *c, const char *fn)
{
    if (!state_ok(c, fn, S_(ST_STEP) | S_(ST_INIT))) return fail(c);
    c->state = ST_TERMINATED;
    return FMU_OK;
}

/* ------------------------------------------------------------------ get and set */

/* bring the outputs up to date before they are read (initialization or step mode) */
static fmu_status refresh(fmu_inst *c)
{
    if (c->state != ST_INIT && c->state != ST_STEP) return FMU_OK;
    if (!c->ready && model_initialize(c) != FMU_OK) return FMU_ERROR;
    if (c->dirty && model_outputs(c) != FMU_OK) return FMU_ERROR;
    return FMU_OK;
}

/* the index of vr in the arrays of one type (base: its first value reference, n: how many), or -1 */
static long index_of(fmu_inst *c, const char *fn, unsigned vr, long base, long n, const char *type)
{
    if ((long)vr >= base && (long)vr < base + n) return (long)vr - base;
    fmu_log(c, FMU_ERROR, "%s: no %s variable has value reference %u (theirs: %ld to %ld)", fn, type, vr, base,
            base + n - 1);
    return -1;
}

/* may variable v be set now? */
static int settable(fmu_inst *c, const char *fn, const fmu_var *v)
{
    if (v->causality == FMU_INPUT) {
        if (c->state == ST_TERMINATED || c->state == ST_ERROR) {
            fmu_log(c, FMU_ERROR, "%s: input %s cannot be set in %s", fn, v->name, STATE_NAME[c->state]);
            return 0;
        }
        return 1;
    }
    if (v->causality == FMU_PARAMETER) {
        if (v->variability == FMU_TUNABLE ? (c->state == ST_TERMINATED || c->state == ST_ERROR)
                                          : !(c->state == ST_INSTANTIATED || c->state == ST_INIT)) {
            fmu_log(c, FMU_ERROR, "%s: parameter %s (variability %s) cannot be set in %s", fn, v->name,
                    v->variability == FMU_TUNABLE ? "tunable" : "fixed", STATE_NAME[c->state]);
            return 0;
        }
        return 1;
    }
    fmu_log(c, FMU_ERROR, "%s: %s is an %s and cannot be set", fn, v->name,
            v->causality == FMU_OUTPUT ? "output" : "internal variable");
    return 0;
}

/* is value x allowed for v?  (finite; a parameter inside its bounds and, a switch, one of its choices) */
static int value_ok(fmu_inst *c, const char *fn, const fmu_var *v, double x)
{
    int k;
    if (!isfinite(x)) {
        fmu_log(c, FMU_ERROR, "%s: %s = %g is not finite", fn, v->name, x);
        return 0;
    }
    if (x < v->min || x > v->max) {
        const char *sp = *v->unit ? " " : "";
        fmu_log(c, FMU_ERROR, "%s: %s %s = %g%s%s is outside its bounds [%g, %g]%s%s", fn,
                v->causality == FMU_PARAMETER ? "parameter" : "input", v->name, x, sp, v->unit, v->min, v->max, sp,
                v->unit);
        return 0;
    }
    if (v->n_choices) {
        for (k = 0; k < v->n_choices; ++k)
            if (x == v->choices[k]) return 1;
        fmu_log(c, FMU_ERROR, "%s: parameter %s = %g is a switch: one of %g, %g", fn, v->name, x, v->choices[0],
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

#define CHECK_ARRAYS(fn)                                                        \
    if (nvr && (!vr || !value)) {                                               \
        fmu_log(c, FMU_ERROR, "%s: NULL arrays", fn);                           \
        return fail(c);                                                         \
    }

fmu_status fmu_get_real(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, double *value)
{
    size_t k;
    CHECK_ARRAYS(fn)
    for (k = 0; k < nvr; ++k)
        if (index_of(c, fn, vr[k], 0, FMU_NR, "Real") < 0) return fail(c);
    if (c->state != ST_ERROR && refresh(c) != FMU_OK) return fail(c);
    for (k = 0; k < nvr; ++k) value[k] = c->r[vr[k]];
    return FMU_OK;
}

fmu_status fmu_set_real(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const double *value)
{
    size_t k;
    CHECK_ARRAYS(fn)
    for (k = 0; k < nvr; ++k) {
        const fmu_var *v;
        if (index_of(c, fn, vr[k], 0, FMU_NR, "Real") < 0) return fail(c);
        v = &FMU_REALS[vr[k]];
        if (!settable(c, fn, v) || !value_ok(c, fn, v, value[k])) return fail(c);
        c->r[vr[k]] = value[k];
        mark_changed(c, v);
    }
    return FMU_OK;
}

fmu_status fmu_get_int(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, int *value)
{
    size_t k;
    CHECK_ARRAYS(fn)
    for (k = 0; k < nvr; ++k) {
        long j = index_of(c, fn, vr[k], FMU_I0, FMU_NI, "Integer");
        if (j < 0) return fail(c);
        value[k] = c->i[j];
    }
    return FMU_OK;
}

fmu_status fmu_set_int(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const int *value)
{
    size_t k;
    CHECK_ARRAYS(fn)
    for (k = 0; k < nvr; ++k) {
        long j = index_of(c, fn, vr[k], FMU_I0, FMU_NI, "Integer");
        const fmu_var *v;
        if (j < 0) return fail(c);
        v = &FMU_INTS[j];
        if (!settable(c, fn, v) || !value_ok(c, fn, v, (double)value[k])) return fail(c);
        c->i[j] = value[k];
        mark_changed(c, v);
    }
    return FMU_OK;
}

fmu_status fmu_get_string(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const char **value)
{
    size_t k;
    CHECK_ARRAYS(fn)
    for (k = 0; k < nvr; ++k) {
        long j = index_of(c, fn, vr[k], FMU_S0, FMU_NS, "String");
        if (j < 0) return fail(c);
        value[k] = c->s[j];
    }
    return FMU_OK;
}

fmu_status fmu_set_string(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const char *const *value)
{
    size_t k;
    CHECK_ARRAYS(fn)
    for (k = 0; k < nvr; ++k) {
        long j = index_of(c, fn, vr[k], FMU_S0, FMU_NS, "String");
        char *d;
        if (j < 0) return fail(c);
        if (!settable(c, fn, &FMU_STRINGS[j])) return fail(c);
        d = fmu_strdup(c, value[k] ? value[k] : "");
        if (!d) {
            fmu_log(c, FMU_ERROR, "%s: out of memory", fn);
            return fail(c);
        }
        if (c->s[j]) c->release(c->s[j]);
        c->s[j] = d;
        mark_changed(c, &FMU_STRINGS[j]);
    }
    return FMU_OK;
}

/* a get or set of a type this FMU has no variables of */
fmu_status fmu_no_such(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const char *type)
{
    if (!nvr) return FMU_OK;
    fmu_log(c, FMU_ERROR, "%s: no %s variable has value reference %u (this FMU has none)", fn, type, vr ? vr[0] : 0u);
    return fail(c);
}

fmu_status fmu_unsupported(fmu_inst *c, const char *fn, const char *why)
{
    fmu_log(c, FMU_ERROR, "%s: not supported by %s (%s)", fn, FMU_MODEL_IDENTIFIER, why);
    return FMU_ERROR;
}

/* ------------------------------------------------------------------ stepping */

fmu_status fmu_do_step(fmu_inst *c, const char *fn, double t, double H)
{
    double tol;
    if (!state_ok(c, fn, S_(ST_STEP))) return fail(c);
    if (!(H > 0.0) || !isfinite(H)) {
        fmu_log(c, FMU_ERROR, "%s: communicationStepSize = %g s must be positive and finite", fn, H);
        return fail(c);
    }
    /* the master's time must be the FMU's: a step cannot be repeated or skipped without an FMU state */
    tol = 1e-9 * (fabs(c->t) > 1.0 ? fabs(c->t) : 1.0);
    if (!(fabs(t - c->t) <= tol)) {
        fmu_log(c, FMU_ERROR, "%s: currentCommunicationPoint = %.17g s is not the FMU's time %.17g s", fn, t, c->t);
        return fail(c);
    }
    if (refresh(c) != FMU_OK || model_step(c, H) != FMU_OK) return fail(c);
    c->t = t + H;
    c->dirty = 1;
    return FMU_OK;
}
