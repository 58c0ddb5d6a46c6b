/*
 * The FMI 2.0 co-simulation boundary shared by the birthsim FMUs (fmu_common.c), and the
 * four hooks each model implements (fmu_plant.c, fmu_controller.c).
 *
 * Values live in one array per type, indexed by value reference (the generated
 * fmu_model.h tables: name, unit, start, bounds, causality, variability).  The common part
 * checks every call against the FMI 2.0 state machine and every parameter against its
 * bounds (fmi2Error, with a logger message naming the variable, the value and the bound),
 * allocates the instance and the work buffers once (the environment's allocateMemory), and
 * loads the valve map (resources/ or the String parameter valve_map_file).
 */
#ifndef FMU_COMMON_H
#define FMU_COMMON_H

#include "fmi2Functions.h"
#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_vmap.h"
#include "fmu_model.h"

typedef enum { ST_INSTANTIATED, ST_INIT, ST_STEP, ST_TERMINATED, ST_ERROR } fmu_state;

typedef struct fmu_inst {
    fmi2CallbackFunctions cb;
    char *name;
    char *resources;              /* the resources folder as a path (decoded from the URI), or NULL */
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

/* Report through the environment's logger (errors always, the rest when logging is on). */
void fmu_log(fmu_inst *c, fmi2Status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* The model's hooks; each returns fmi2OK or logs and returns fmi2Error. */
/* parameters -> initial state and outputs (at exitInitializationMode, or a read in initialization mode) */
fmi2Status model_initialize(fmu_inst *c);
/* the outputs of the current state and inputs (when inputs changed since the last evaluation) */
fmi2Status model_outputs(fmu_inst *c);
/* advance from c->t by H */
fmi2Status model_step(fmu_inst *c, double H);

/* The parameter vector p (models/params.py order) inside r: its block starts at FMU_VR_R_P. */
#define FMU_P(c) ((c)->r + FMU_VR_R_P)

/* 0 when the parameters obey the relations of models/params.py check_consistency, else 1 (logged). */
int fmu_check_consistency(fmu_inst *c);

/* Load the valve map (valve_map_file or the default resource) into c->map; 0 on success (else logged). */
int fmu_load_map(fmu_inst *c);

#endif
