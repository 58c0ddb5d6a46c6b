/*
 * birthsim map probe (host): the compiled-in inverse (birthsim_mcu_vmap.c with a table of
 * birthsim_codegen.mcu) at many points, to measure a coarser or float table against the full
 * one.  `map_probe in.bin out.bin`: in.bin holds (q_m, P) pairs of doubles (kg/s, Pa), out.bin
 * receives (U, q_sat) per pair.
 */
#include <stdio.h>

#include "birthsim_mcu_vmap.h"

int main(int argc, char **argv) {
    FILE *fi, *fo;
    double qp[2], o[2];
    casadi_real q[4] = {0}, P[4] = {0}, U[4], qs[4];
    const casadi_real *arg[3];
    casadi_real *res[2];
    if (argc != 3 || !(fi = fopen(argv[1], "rb")) || !(fo = fopen(argv[2], "wb"))) {
        fprintf(stderr, "usage: map_probe in.bin out.bin\n");
        return 2;
    }
    arg[0] = q; arg[1] = P; arg[2] = 0; res[0] = U; res[1] = qs;
    while (fread(qp, sizeof(double), 2, fi) == 2) {
        q[0] = (casadi_real)qp[0];
        P[0] = (casadi_real)qp[1];
        if (birthsim_vmap_inverse(arg, res, 0, 0, 0)) return 1;
        o[0] = (double)U[0];
        o[1] = (double)qs[0];
        if (fwrite(o, sizeof(double), 2, fo) != 2) return 2;
    }
    fclose(fi);
    return fclose(fo) ? 2 : 0;
}
