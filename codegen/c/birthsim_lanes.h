/*
 * birthsim batch of runs in lanes (hand-written; copied into generated/ by codegen): see birthsim_lanes.c.
 */
#ifndef BIRTHSIM_LANES_H
#define BIRTHSIM_LANES_H

/* instruction sets of the lane kernels (birthsim_lanes_isa) */
#define BIRTHSIM_LANES_ISA_BEST (-1)   /* the widest this CPU runs */
#define BIRTHSIM_LANES_ISA_SSE2 0      /* x86-64 baseline */
#define BIRTHSIM_LANES_ISA_AVX2 1
#define BIRTHSIM_LANES_ISA_AVX512 2    /* AVX-512F */

/* Runs per call (the lane count the kernels were generated for). */
int birthsim_lanes_n(void);
/* The widest instruction set of the lane kernels this CPU runs (BIRTHSIM_LANES_ISA_*). */
int birthsim_lanes_isa(void);

/*
 * n_lanes (1 .. birthsim_lanes_n()) closed-loop runs of birthsim_simulate in one call, without
 * sensing (the controller sees the exact state), all with the same controller, n_periods,
 * n_sub and h.  Everything else is per run, given as arrays of n_lanes pointers: the
 * parameters, the valve maps, the initial states x and xi (hold the final ones on return),
 * ref, sched, fext (n_periods rows each) and log, as birthsim_simulate takes them.
 * status[l] and n_done[l] receive what birthsim_simulate would return for run l: a run that
 * diverges or leaves the model stops with its status and its periods logged, its lane is
 * masked (filled with a running lane's data, its results no longer written) and the others
 * go on.  isa: BIRTHSIM_LANES_ISA_*; exact: 1 evaluates the transcendental functions with the
 * scalar libm per lane (every lane bit for bit its birthsim_simulate run), 0 with glibc's
 * vector math library.  The runs of one call share their plant's friction law (parameter
 * friction_lugre; each law has its kernel, as birthsim_plant_step_fn picks a step).  Returns
 * BIRTHSIM_OK, or BIRTHSIM_BAD_ARGS (nothing run) for bad arguments, runs of both friction
 * laws, an unusable map, or an instruction set this CPU does not run.
 */
int birthsim_simulate_lanes(int controller, int n_lanes, long n_periods, long n_sub, double h,
                            const double *const *p_plant, const double *const *p_ctl,
                            const double *const *map_plant, const double *const *map_ctl,
                            double *const *x, double *const *xi,
                            const double *const *ref, const double *const *sched, const double *const *fext,
                            double *const *log, long *n_done, int *status, int isa, int exact);

#endif
