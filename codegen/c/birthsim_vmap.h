/*
 * birthsim valve-map lookup (hand-written; copied into generated/ by codegen): the one
 * place that reads a packed valve map.
 *
 * A map is run-time data, not constants compiled in: every generated function that reads
 * one (valve_flow, valve_voltage, plant_rhs, plant_step, the controllers) takes the packed
 * vector as its input valve_map and calls the two kernels below through CasADi's
 * external-function interface.  The layout (header, grids, tables; BIRTHSIM_VMAP_* of
 * birthsim_vmap_layout.h) is models/valve_data.py's; the runtime packs and checks a map
 * file before any call (birthsim.valve), birthsim_vmap_check re-checks what the lookup
 * trusts (version, sizes, lookup modes) for C callers.
 *
 * The arithmetic is casadi_interpn's linear mode, operation for operation (index by
 * casadi_low's "exact" formula on uniform grids, by its binary search otherwise; weights
 * 1 - a and a multiplied corner by corner and summed in the same order), and the
 * inverse's saturation is the symbolic model's, so that a map gives the same numbers to
 * the last bit as when it was compiled into the code.  The kernels are written out per
 * valve, specialised to uniform grids where the map's header declares them, and the
 * inverse's three lookups on one pressure share its cell and weight (birthsim_vmap.c).
 */
#ifndef BIRTHSIM_VMAP_H
#define BIRTHSIM_VMAP_H

#include "birthsim_vmap_layout.h"

/* 0 if map is usable by the kernels (version, sizes within the maxima, lookup modes), else 1. */
int birthsim_vmap_check(const double *map);

/*
 * Forward map (Fig. 5), CasADi function ABI: arg[0] = U (4 voltages, V), arg[1] = P (4 chamber
 * pressures, Pa), arg[2] = the packed map; res[0] = the 4 chamber mass flows (kg/s), bilinear in
 * (U, P) with both clamped to the grid.
 */
int birthsim_vmap_forward(const double **arg, double **res, long long *iw, double *w, int mem);

/*
 * Inverse map, saturated: arg[0] = q_m (4 requested chamber flows, kg/s), arg[1] = P (4 pressures,
 * Pa), arg[2] = the packed map; res[0] = U (4 voltages, V), res[1] = q_sat (4 flows the valves can
 * deliver at those pressures, kg/s).
 */
int birthsim_vmap_inverse(const double **arg, double **res, long long *iw, double *w, int mem);

#endif
