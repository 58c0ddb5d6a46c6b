/* The variable table entry of the generated fmu_model.h (codegen/fmu/__init__.py c_header). */
#ifndef FMU_COMMON_TYPES_H
#define FMU_COMMON_TYPES_H

#include <math.h>

enum { FMU_PARAMETER, FMU_INPUT, FMU_OUTPUT, FMU_LOCAL };
enum { FMU_FIXED, FMU_TUNABLE, FMU_DISCRETE, FMU_CONTINUOUS };

typedef struct {
    const char *name;
    const char *unit;            /* "" for a dimensionless quantity */
    double start, min, max;      /* Integer variables: the same, as doubles */
    int causality, variability;
    const double *choices;       /* a switch: the only values allowed (NULL: any inside [min, max]) */
    int n_choices;
} fmu_var;

#endif
