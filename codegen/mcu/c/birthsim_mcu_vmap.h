/*
 * birthsim valve-map lookup for a microcontroller: the controller's inverse map (eq. 59's
 * u_AT -> U step, the saturated inverse of the servovalve map of Fig. 5) compiled in as a
 * const table in flash.
 *
 * On the host the inverse reads a packed run-time map (birthsim_vmap.h); a firmware is built
 * for one map, so birthsim_codegen.mcu writes that map's inverse tables (sigma grid, pressure
 * grid, voltages, flow limits) into build/mcu/birthsim_mcu_map_<name>.c in the chosen
 * precision (bsm_map_t: double or float) and resolution (every k-th sigma point and pressure
 * row of the synthesized map).  The arithmetic is birthsim_vmap.c's, operation for operation,
 * in casadi_real: with double arithmetic and a full-resolution double table it gives the
 * host's numbers to the last bit.
 */
#ifndef BIRTHSIM_MCU_VMAP_H
#define BIRTHSIM_MCU_VMAP_H

#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif

#ifndef BIRTHSIM_MCU_MAP_FLOAT
#define BIRTHSIM_MCU_MAP_FLOAT 0
#endif
#if BIRTHSIM_MCU_MAP_FLOAT
typedef float bsm_map_t;
#else
typedef double bsm_map_t;
#endif

/* The compiled-in inverse map: grids and tables at their actual sizes.  inv[i * n_s + j] is the
 * voltage at pressure pi[i] and sigma s[j]; qmax, qmin the flow limits at pi[i]. */
typedef struct {
    int n_s, n_pi, mode_s, mode_pi;   /* sizes; lookup modes BIRTHSIM_VMAP_LOOKUP_* */
    bsm_map_t pi_lo, pi_hi;           /* the pressure range the inverse clamps to (Pa) */
    const bsm_map_t *s, *pi, *inv, *qmax, *qmin;
} birthsim_mcu_map;

/* the map the firmware was built with (build/mcu/birthsim_mcu_map_<name>.c) */
extern const birthsim_mcu_map birthsim_mcu_inverse_map;
/* its description: source file, SHA-256 of the file, precision, strides */
extern const char birthsim_mcu_map_info[];

/*
 * The controller's saturated inverse with the generated code's external-function ABI
 * (birthsim_vmap.h): arg[0] = q_m (4 flows, kg/s), arg[1] = P (4 pressures, Pa); arg[2] (the
 * packed map of the host) is not read: the compiled-in map is.  res[0] = U (4 voltages, V),
 * res[1] = q_sat (4 deliverable flows, kg/s).
 */
int birthsim_vmap_inverse(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);

/* The forward map is the plant's, not the controller's: not on the microcontroller (returns 1, an
 * evaluation failure, if anything calls it). */
int birthsim_vmap_forward(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);

#endif
