/*
 * The core shared by the birthsim FMUs, FMI 2.0 and FMI 3.0 alike (fmu_common.c), the API
 * wrappers (fmu_fmi2.c, fmu_fmi3.c) and the three hooks each model implements
 * (fmu_plant.c, fmu_controller.c).
 *
 * Values live in one array per type (Real/Float64, Integer/Int32, String), indexed by the
 * position in the generated fmu_model.h tables (name, unit, start, bounds, causality,
 * variability); value references are unique across types (FMI 3.0 requires it): Reals
 * first, then Integers, then Strings.  The core checks every call against the FMI state
 * machine and every parameter against its bounds (an error, with a logger message naming
 * the variable, the value and the bound), allocates the instance and the work buffers once,
 * and loads the valve map (resources/ or the String parameter valve_map_file).
 */
#ifndef FMU_COMMON_H
#define FMU_COMMON_H

#include <stddef.h>

#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_vmap.h"
#include "fmu_model.h"

/* the status codes of fmi2Status and fmi3Status (the same numbers in both standards) */
typedef int fmu_status;
#define FMU_OK 0
#define FMU_WARNING 1
#define FMU_ERROR 3

typedef enum { ST_INSTANTIATED, ST_INIT, ST_STEP, ST_TERMINATED, ST_ERROR } fmu_state;

struct fmu_inst;
/* the API's logger: status, category, the formatted message */
typedef void (*fmu_logger)(struct fmu_inst *c, fmu_status status, const char *category, const char *message);

typedef struct fmu_inst {
    fmu_logger logger;
    void *api;                    /* the API wrapper's data (its callbacks) */
    void *(*alloc)(size_t n, size_t size);   /* zeroed, as calloc */
    void (*release)(void *p);
    char *name;
    char *resources;              /* the resources folder as a path, or NULL */
    int logging;
    fmu_state state;
    double t;                     /* the current communication point */
    int dirty;                    /* outputs to recompute before they are read */
    int ready;                    /* map loaded and initial state made for the current parameters */
    double r[FMU_NR];
    int i[FMU_NI > 0 ? FMU_NI : 1];
    char *s[FMU_NS > 0 ? FMU_NS : 1];
    double *map;                  /* the packed valve map (BIRTHSIM_VMAP_N) */
    casadi_real *w;               /* work of the generated functions (BIRTHSIM_SZ_W) */
    casadi_int iw[BIRTHSIM_SZ_IW > 0 ? BIRTHSIM_SZ_IW : 1];
    const casadi_real *arg[BIRTHSIM_SZ_ARG];
    casadi_real *res[BIRTHSIM_SZ_RES];
    double x[BIRTHSIM_STATE_N];   /* plant: the state (layout state) */
    double xi[BIRTHSIM_XI_N];     /* controller: the integrators (layout xi) and their rates */
    double xi_dot[BIRTHSIM_XI_N];
} fmu_inst;

/* Report through the API's logger (errors always, the rest when logging is on). */
void fmu_log(fmu_inst *c, fmu_status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* ---- the model's hooks; each returns FMU_OK or logs and returns FMU_ERROR ---- */
/* parameters -> initial state and outputs (at exit of initialization mode, or a read in it) */
fmu_status model_initialize(fmu_inst *c);
/* the outputs of the current state and inputs (when inputs changed since the last evaluation) */
fmu_status model_outputs(fmu_inst *c);
/* advance from c->t by H */
fmu_status model_step(fmu_inst *c, double H);

/* The parameter vector p (models/params.py order) inside r: its block starts at FMU_VR_R_P. */
#define FMU_P(c) ((c)->r + FMU_VR_R_P)

/* 0 when the parameters obey the relations of models/params.py check_consistency, else 1 (logged). */
int fmu_check_consistency(fmu_inst *c);
/* Load the valve map (valve_map_file or the default resource) into c->map; 0 on success (else logged). */
int fmu_load_map(fmu_inst *c);

/* ---- the core the API wrappers call (fn: the API function's name, for the messages) ---- */
/* a new instance in the instantiated state, or NULL (logged through logger when it can) */
fmu_inst *fmu_new(const char *fn, const char *instance_name, const char *token, const char *resources,
                  int logging, fmu_logger logger, void *api, void *(*alloc)(size_t, size_t),
                  void (*release)(void *));
void fmu_free(fmu_inst *c);
char *fmu_strdup(fmu_inst *c, const char *s);
void fmu_reset(fmu_inst *c);
fmu_status fmu_setup(fmu_inst *c, const char *fn, double start, int stop_defined, double stop);
fmu_status fmu_enter_init(fmu_inst *c, const char *fn);
fmu_status fmu_exit_init(fmu_inst *c, const char *fn);
fmu_status fmu_terminate(fmu_inst *c, const char *fn);
fmu_status fmu_get_real(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, double *value);
fmu_status fmu_set_real(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const double *value);
fmu_status fmu_get_int(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, int *value);
fmu_status fmu_set_int(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const int *value);
fmu_status fmu_get_string(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const char **value);
fmu_status fmu_set_string(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const char *const *value);
fmu_status fmu_no_such(fmu_inst *c, const char *fn, const unsigned *vr, size_t nvr, const char *type);
fmu_status fmu_do_step(fmu_inst *c, const char *fn, double t, double H);
fmu_status fmu_unsupported(fmu_inst *c, const char *fn, const char *why);

#endif
